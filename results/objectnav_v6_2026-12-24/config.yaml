# Experiment 1 (paper Table ON): ObjectNav on the TEST houses (eval/splits.py: run once per result
# version; no single episode is looked at before this table is written). Habitat-like regime
# (docs/regime.md): 500 decisions of up to 0.25 m / 29 deg (0.5 s control period: world.substeps 25), in
# corridor houses of 8-15 rooms (docs/houses.md); success = stop within 1 m of a goal that is in view
# (habitat's ObjectNav v2 view points; docs/tasks.md). lambda is the one every method shares: chosen on the
# dev houses by the lambda study (configs/objectnav_dev.yaml, results/README.md), never here.
name: objectnav
task: objectnav
split: test
methods: [omninav, without_progress, without_dpa, nearest_frontier, semantic_prior_only]
episodes: 1000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, layout: corridor, min_rooms: 8, max_rooms: 15}
world: {head: [64, 48], substeps: 25}
# 10 cm voxels (a 64 x 48 pixel spans ~7 cm at 3 m: 5 cm voxels rarely overlap between views); the memory's
# map covers the corridor houses' 30 x 30 m box; 192 instance slots and 32,768 voxels for houses with up to
# ~67 pieces of furniture and ~100 objects (the 20 x 20 m houses needed 128 and 16,384: results/README.md).
memory: {voxel_size: 0.1, max_instances: 192, max_voxels: 32768, world_origin: [-15.0, -15.0, -0.5],
         world_extent: [30.0, 30.0, 3.5]}
# Step-counted parameters at the 0.5 s control period, the same seconds as the 10 Hz defaults
# (docs/regime.md): stuck window 3 s, back-off 1 s, a frontier kept 4 s.
params:
  agent: {stuck_steps: 6, backoff_steps: 2}
  # lam 1.0: chosen on the dev houses by the lambda study (results/lambda_dev: the best SR averaged over
  # the four methods, and OmniNav's best), 2026-12-24; never on test.
  search: {commit_steps: 8, lam: 1.0}
