# The README's main job: ObjectNav with OmniNav, its two ablations and the two baselines, small enough to
# finish on a 2-core CPU in a few minutes (compile included). The full-size experiment is objectnav.yaml.
name: quick
task: objectnav
methods: [omninav, without_progress, without_dpa, nearest_frontier, semantic_prior_only]
episodes: 2
max_steps: 300
chunk_size: 10
seed: 0
houses: {count: 2, seed: 0, min_rooms: 2, max_rooms: 2}
world: {head: [32, 24]}
# 10 cm voxels: at 32 x 24 a pixel spans ~9 cm at 2 m, and 5 cm voxels would rarely overlap between views.
memory: {max_instances: 64, max_voxels: 8192, max_points: 128, max_regions: 16, voxel_size: 0.1}
