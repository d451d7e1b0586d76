# Experiment 4: pick-and-place (pick A, place it on B), levels 1 (A in the initial view), 2 (out of view),
# 3 (disturbed: A moves 0.3-0.5 m on its support when the robot comes within 1.5 m); SR, step-wise SR
# (alignment, grasp, place), recovery rate. On the TEST houses (eval/splits.py: run once per result version;
# no single episode looked at before the table is written); configs/pickplace_dev.yaml is for tuning and
# traces. 3,000 episodes: 1,000 per level (episode i has level levels[i mod 3]).
task: pickplace
split: test
methods: [omninav, okrobot_star, without_base_alignment, without_recovery]
levels: [1, 2, 3]
episodes: 3000
max_steps: 500
chunk_size: 1024
seed: 0
houses: {count: 64, min_rooms: 3, max_rooms: 8}
# The head camera on a 0.88 m mast (Habitat's ObjectNav / InstanceNav agent height): at the MJCF's 0.35 m
# it sits below most tops, and only 32% of the objects on furniture are mappable (>= 8 px in line of sight
# from some view cell of their support; 66% at 0.6 m, 93% at 0.88 m; 8 corridor houses, n = 472;
# resolution hardly matters: 33 / 67 / 97% at 128 x 96). docs/tasks.md, "The head camera".
world: {head: [64, 48], head_height: 0.88}
# 10 cm voxels: at 64 x 48 a pixel spans ~7 cm at 3 m, so 5 cm voxels rarely overlap between views and
# every view of an object starts a new instance (measured on objectnav episodes 2 and 9: all 64 slots
# full with 5 cm voxels, 16 and 41 instances with 10 cm). 128 instance slots and 16 detections a frame: the
# manipulation test needed 16 (a cluttered top holds more than 8 things larger than a mug), and the
# ObjectNav houses of this size filled up to 128 slots (results/README.md, version 5).
memory: {voxel_size: 0.1, max_instances: 128, max_new_per_frame: 16}
