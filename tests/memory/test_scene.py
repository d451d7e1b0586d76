"""The memory factor on an analytic scene (boxes on a floor, exact ray casting, no simulator).

A mug stands on a table in front of the camera. The mug becomes an instance; when it is taken away its
belief falls below τ_death within a few frames and its voxels are cleared; when instead a box is put between
camera and mug, the belief does not change."""
import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax import analytic, geometry
from omninav_jax import memory
from omninav_jax.memory import instances
from omninav_jax.text import vocabulary
from omninav_jax.types import Camera, DepthFrame

CFG = memory.MemoryConfig(max_instances=8, max_points=128, max_voxels=4096, max_regions=4, embed_dim=8,
                          world_origin=(-1.0, -2.0, -0.2), world_extent=(5.0, 4.0, 2.0), cell_size=0.1,
                          voxel_size=0.05)        # the instance counts below were worked out with 5 cm voxels
PARAMS = memory.MemoryParams()
CAM = Camera.from_fov(64, 48, hfov_deg=79.0, min_depth=0.3, max_depth=5.0)
MUG, TABLE, OCCLUDER, WALL = 0, 1, 2, 3
LO = jnp.array([[1.5, -0.1, 0.60], [1.2, -0.5, 0.0], [0.8, -0.3, 0.0], [3.0, -3.0, 0.0]])
HI = jnp.array([[1.7, 0.1, 0.80], [2.0, 0.5, 0.60], [0.9, 0.3, 1.2], [3.1, 3.0, 2.5]])
CATS = jnp.array([vocabulary.category_id("mug"), vocabulary.category_id("table"), vocabulary.category_id("box")])
POSE = geometry.camera_pose_from_base(0.0, 0.0, 0.0, 1.0, 0.3)


@jax.jit
def _step(state, present, key):
    depth, ids = analytic.render(CAM, POSE, LO, HI, present)
    frame = DepthFrame.create(depth, POSE, CAM)
    # the occluder is perceived as geometry only: no detection for it
    dets = analytic.detections_from_ids(ids, CATS[:2], jnp.eye(2, 8), jnp.zeros((2, CFG.num_attributes)), 4, 8)
    return memory.update(state, frame, dets, key, PARAMS, CFG)


def _run(schedule):
    state = memory.init(CFG)
    key = jax.random.PRNGKey(0)
    beliefs, infos, states = [], [], []
    for present in schedule:
        key, k = jax.random.split(key)
        state, info = _step(state, jnp.asarray(present), k)
        inst = state.objects.instances
        uid_mug = np.asarray(inst.uid) == 0                    # the mug is the first instance created
        beliefs.append(float(np.asarray(inst.belief)[uid_mug & np.asarray(inst.valid)].max(initial=0.0)))
        infos.append(info)
        states.append(state)
    return states, beliefs, infos


def _voxels_of(state, slot):
    vox = state.objects.voxels
    occ = np.asarray(vox.occupied)
    return {int(k): set(int(i) for i in ids if i >= 0) for k, ids in zip(np.asarray(vox.keys)[occ],
                                                                     np.asarray(vox.ids)[occ])}


def test_renderer_matches_brute_force_marching():
    depth, ids = analytic.render(CAM, POSE, LO, HI, jnp.asarray([True, True, False, True]))
    rays = np.asarray(geometry.pixel_rays(CAM)) @ np.asarray(POSE.rot).T
    o = np.asarray(POSE.trans)
    rng = np.random.default_rng(0)
    for i, j in zip(rng.integers(0, CAM.height, 40), rng.integers(0, CAM.width, 40)):
        ts = np.linspace(0.0, 6.0, 60001)
        p = o + ts[:, None] * rays[i, j]
        inside = np.zeros_like(ts, bool)
        for b in (MUG, TABLE, WALL):
            inside |= np.all((p >= np.asarray(LO[b])) & (p <= np.asarray(HI[b])), 1)
        inside |= p[:, 2] <= 0.0
        hit = np.argmax(inside) if inside.any() else None
        want = ts[hit] if hit is not None and ts[hit] <= 5.0 else 0.0
        assert abs(float(depth[i, j]) - want) < 2e-4, (i, j)


def test_seen_object_becomes_instance_then_dies_when_removed_and_voxels_clear():
    schedule = [[True, True, False, True]] * 3 + [[False, True, False, True]] * 5
    states, beliefs, infos = _run(schedule)
    assert min(beliefs[:3]) > 0.99
    died_at = [t for t, info in enumerate(infos) if bool(np.asarray(info["died"]).any())]
    assert died_at and 3 <= died_at[0] <= 5                       # within a few frames of the removal
    before = states[2].objects.instances
    mug = int(np.argmax(np.asarray(before.uid) == 0))
    assert int(before.category[mug]) == int(CATS[MUG]) and bool(before.valid[mug])
    mug_voxels = {k for k, ids in _voxels_of(states[2], mug).items() if ids == {mug}}
    assert len(mug_voxels) >= 10
    state = states[-1]
    inst = state.objects.instances
    assert not (np.asarray(inst.valid) & (np.asarray(inst.uid) == 0)).any()       # gone from Γ_t
    table = int(np.argmax(np.asarray(inst.valid) & (np.asarray(inst.category) == int(CATS[TABLE]))))
    assert bool(inst.valid[table]) and float(inst.belief[table]) > 0.9   # the table stays
    after = _voxels_of(state, mug)
    assert not mug_voxels & set(after)                           # all the mug's voxels are cleared
    valid_slots = set(np.flatnonzero(np.asarray(inst.valid)).tolist())
    assert all(ids <= valid_slots for ids in after.values())      # no voxel points at a dead slot


def test_occluder_leaves_belief_unchanged():
    schedule = [[True, True, False, True]] * 3 + [[True, True, True, True]] * 5
    _, beliefs, infos = _run(schedule)
    assert beliefs[3:] == [beliefs[2]] * 5                        # exactly unchanged while occluded
    # the occluder really hides the mug: its points are classified occluded, none support / empty
    counts = np.asarray(infos[-1]["counts"])
    mug_counts = counts[np.argmax(counts[:, 2])]
    assert mug_counts[2] > 0 and mug_counts[0] + mug_counts[1] < PARAMS.min_points


def test_state_is_consistent_and_batched_over_episodes():
    """vmap over two episodes in one program: one with the mug removed, one without."""
    batch = jax.vmap(_step)
    state = jax.vmap(lambda _: memory.init(CFG))(jnp.arange(2))
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    for t in range(6):
        present = jnp.asarray([[True, True, False, True], [t < 2, True, False, True]])
        state, _ = batch(state, present, keys)
    n_valid = np.asarray(state.objects.instances.valid.sum(-1))
    assert n_valid.tolist() == [2, 1]
    assert not np.asarray(state.overflow).any()
