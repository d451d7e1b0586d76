# Experiment 1 (paper Table ON, in our houses): ObjectNav, 500 steps, success = stop within 1 m.
# The config this store was run with (configs/objectnav.yaml at commit fd5a5a9). A record of the code
# before RESULTS_VERSION 2 (the class-gated association, 2026-12-21): it no longer resumes (hash mismatch).
name: objectnav
task: objectnav
methods: [omninav, without_progress, without_dpa, nearest_frontier, semantic_prior_only]
episodes: 1000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, seed: 1000, min_rooms: 3, max_rooms: 8}
world: {head: [64, 48]}
memory: {voxel_size: 0.1}
