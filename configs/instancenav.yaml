# Experiment 2: fine-grained InstanceNav (attributes + a relation, same-category distractors).
task: instancenav
methods: [omninav, without_vlm, without_ee]
episodes: 1000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, seed: 2000, min_rooms: 3, max_rooms: 8}
world: {head: [64, 48]}
