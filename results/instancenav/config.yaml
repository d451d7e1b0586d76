# Experiment 2 (paper Table INS): fine-grained InstanceNav (attributes + a relation, same-category
# distractors) on the TEST houses (eval/splits.py: run once per result version; no single episode is
# looked at before this table is written). The Habitat-like regime of configs/objectnav.yaml
# (docs/regime.md: 500 decisions of up to 0.25 m / 29 deg, corridor houses of 8-15 rooms, success with the
# goal in view); the paper's InstanceNav is habitat's, on HM3D.
task: instancenav
name: instancenav
split: test
methods: [omninav, without_vlm, without_ee]
episodes: 1000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, layout: corridor, min_rooms: 8, max_rooms: 15}
# The head camera on a 0.88 m mast (Habitat's ObjectNav / InstanceNav agent height): at the MJCF's 0.35 m
# it sits below most tops, and only 32% of the objects on furniture are mappable (>= 8 px in line of sight
# from some view cell of their support; 66% at 0.6 m, 93% at 0.88 m; 8 corridor houses, n = 472;
# resolution hardly matters: 33 / 67 / 97% at 128 x 96). docs/tasks.md, "The head camera".
# The mast sees the floor only beyond 1.76 m (docs/tasks.md, "The floor's blind zone"): a near frontier is
# never EXPLORED by driving to it, and without reach_radius the robot shuttled between two such frontiers
# (6 / 6 dev episodes out of steps, 21-76 m2 covered). reach_radius 0.5 m blacklists a frontier reached
# unexplored; inflate_cells 2 keeps 1 m doors open in the planning map (3 cells closed them where the map's
# wall cells intrude into the opening). Chosen on 6 dev episodes (CPU, 2026-12-24): both 3 successes, 3 out
# of steps; reach_radius alone 0 successes, 4 give-ups; inflate 2 alone 6 / 6 out of steps. To be confirmed
# on the 256 dev episodes (issue 37) before this config runs on the test houses.
world: {head: [64, 48], head_height: 0.88, substeps: 25}
# The memory of configs/objectnav.yaml (10 cm voxels, the 30 x 30 m box, 192 instance slots); 16 detections
# a frame: an instance goal is often a small object among larger ones on a cluttered top, and the
# detector keeps a frame's largest (8 ran out in 73 of ObjectNav's 1,000 test episodes: results/README.md).
memory: {voxel_size: 0.1, max_instances: 192, max_voxels: 32768, max_new_per_frame: 16,
         world_origin: [-15.0, -15.0, -0.5], world_extent: [30.0, 30.0, 3.5]}
# Step-counted parameters at the 0.5 s control period (docs/regime.md); lam 1.0: the one lambda every task
# shares, chosen on the ObjectNav dev houses (results/lambda_dev_v6_2026-12-24), never on test.
params:
  agent: {stuck_steps: 6, backoff_steps: 2}
  search: {commit_steps: 8, lam: 1.0, reach_radius: 0.5}
# max_subgraph 16: a candidate's local graph (the candidate and its related instances, what S_mem and
# the VLM read) was cut at 8 nodes in 174 of the 2,304 rows of the dev sweep (results/README.md, range_dev):
# a cluttered top holds more related instances than that, and a cut can drop the relation's anchor.
agent: {search: {inflate_cells: 2, max_subgraph: 16}}
