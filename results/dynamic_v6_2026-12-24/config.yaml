# Experiment 3 (paper Table DYN): dynamic long-horizon ObjectNav, 4 sequential targets, the 4th relocated
# after subtask 1, on the TEST houses (eval/splits.py: run once per result version, no single episode
# looked at before the table is written). The Habitat-like regime of configs/objectnav.yaml (docs/regime.md:
# 0.5 s decisions, corridor houses of 8-15 rooms, success with the goal in view); 500 decisions a subtask.
name: dynamic
task: dynamic
split: test
# without_dynamic_memory (persistence off, confirmation kept) separates the stale instance's effect from
# OmniNav*'s trust on arrival (results/README.md, dynamic).
methods: [omninav, omninav_star, without_dynamic_memory]
episodes: 1000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, layout: corridor, min_rooms: 8, max_rooms: 15}
world: {head: [64, 48], substeps: 25}
# 256 instance slots: four targets over up to 2,000 decisions in houses twice the old size (the 20 x 20 m
# houses filled 160 in some of 2,000 steps: results/README.md); the map covers the 30 x 30 m box.
memory: {voxel_size: 0.1, max_instances: 256, max_voxels: 32768, world_origin: [-15.0, -15.0, -0.5],
         world_extent: [30.0, 30.0, 3.5]}
params:
  agent: {stuck_steps: 6, backoff_steps: 2}
  # lam 1.0: chosen on the dev houses by the lambda study (results/lambda_dev: the best SR averaged over
  # the four methods, and OmniNav's best), 2026-12-24; never on test.
  search: {commit_steps: 8, lam: 1.0}
