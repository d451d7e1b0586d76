# Experiment 1 with EXPLORED cells only within 3 m (params.memory.explore_range = the agent's fuse_range):
# The config this store was run with (configs/objectnav_explore3m.yaml, code of 1ba9739 with memory.max_instances=128).
# A record of RESULTS_VERSION 2 (before the persistence gate for small instances): it no longer resumes.
name: objectnav_explore3m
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
