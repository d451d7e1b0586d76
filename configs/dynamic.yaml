# Experiment 3: dynamic long-horizon ObjectNav, 4 sequential targets, the 4th relocated after subtask 1.
task: dynamic
methods: [omninav, omninav_star]
episodes: 1000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, seed: 3000, min_rooms: 3, max_rooms: 8}
world: {head: [64, 48]}
