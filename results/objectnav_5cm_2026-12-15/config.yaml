# Experiment 1 (paper Table ON, in our houses): ObjectNav, 500 steps, success = stop within 1 m.
# The config this store was run with (commit be858a8, 5 cm voxels): resume with
#   omninav run results/objectnav_5cm_2026-12-15/config.yaml out=results/objectnav_5cm_2026-12-15 (a record: its hash no longer matches, see results/README.md)
name: objectnav
task: objectnav
methods: [omninav, without_progress, without_dpa, nearest_frontier, semantic_prior_only]
episodes: 1000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, seed: 1000, min_rooms: 3, max_rooms: 8}
world: {head: [64, 48]}
