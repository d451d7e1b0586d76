# InstanceNav on the DEV houses (eval/splits.py): tuning, traces, videos; otherwise the experiment of
# configs/instancenav.yaml (the Habitat-like regime, corridor houses, success with the goal in view).
task: instancenav
split: dev
methods: [omninav, without_vlm, without_ee]
episodes: 256
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, layout: corridor, min_rooms: 8, max_rooms: 15}
# KNOWN PROBLEM (measured 2026-12-24, CPU, code of ef63c35): on 16 dev episodes the agent with the mast
# never stops (16 / 16 out of steps, 40-64 m walked, for all three methods alike); the same episodes with
# world.head_height=null (0.35 m): 4 successes, 3 wrong stops, 3 give-ups, 6 out of steps. In the quick
# config's small houses at 10 Hz the mast works (4 / 8 successes against 2 / 8 at 0.35 m), so the failure
# needs this regime. Being traced (issue 37) before this config is run on the test houses.
world: {head: [64, 48], head_height: 0.88, substeps: 25}     # the mast of configs/instancenav.yaml
memory: {voxel_size: 0.1, max_instances: 192, max_voxels: 32768, max_new_per_frame: 16,
         world_origin: [-15.0, -15.0, -0.5], world_extent: [30.0, 30.0, 3.5]}
params:
  agent: {stuck_steps: 6, backoff_steps: 2}
  search: {commit_steps: 8, lam: 1.0}
