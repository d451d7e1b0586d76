# ObjectNav on the DEV houses (eval/splits.py): tuning, traces, videos and the lambda study. Otherwise the
# experiment of configs/objectnav.yaml (Habitat-like regime, corridor houses, success with the goal in
# view). The lambda study, one curve per method (nearest frontier is lambda 0 by its name: left out):
#   omninav sweep configs/objectnav_dev.yaml --grid params.search.lam=0,0.25,0.5,0.75,1 \
#     methods=[omninav,without_progress,without_dpa,semantic_prior_only]
name: objectnav_dev
task: objectnav
split: dev
methods: [omninav, without_progress, without_dpa, nearest_frontier, semantic_prior_only]
episodes: 256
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
  search: {commit_steps: 8}
