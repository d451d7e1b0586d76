# Experiment 1 with EXPLORED cells only within 3 m (params.memory.explore_range = the agent's fuse_range):
# negative exploration evidence only where a target would have been detected. Same houses, episodes and
# methods as objectnav.yaml; compare the two stores' tables (results/README.md).
task: objectnav
methods: [omninav, without_progress, without_dpa, nearest_frontier, semantic_prior_only]
episodes: 1000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, seed: 1000, min_rooms: 3, max_rooms: 8}
world: {head: [64, 48]}
memory: {voxel_size: 0.1, max_instances: 128}
params: {memory: {explore_range: 3.0}}
