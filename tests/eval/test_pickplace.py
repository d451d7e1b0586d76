"""Pick-and-place pieces that need no rollout (the end-to-end episodes are tests/eval/
test_pickplace_sampled.py's, on sampled level-1 episodes): the level-1 sampler's in-view, graspable
episode; levels 2 and 3 starting out of view, level 3's disturbance on the object's support; the place
point and the skill's inputs from memory; the navigation agent carrying no manipulation state.

The house: seed 11 of a 2-room generator (a mug on a 0.53 m table; cabinets of 0.72 m, same room, and
0.82 m)."""
import functools

import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax.agent import pick_place, policy
from omninav_jax.agent import manipulate as M
from omninav_jax.agent.params import AgentConfig
from omninav_jax.eval import tasks
from omninav_jax.memory.params import MemoryConfig
from omninav_jax.sim import env as wenv
from omninav_jax.sim import houses, world

HC = houses.HouseConfig(min_rooms=2, max_rooms=2)
BANK, _ = houses.generate_batch((11,), HC)
ENV = wenv.WorldEnv(BANK, wenv.EnvConfig(world=world.WorldConfig(house=HC), head=(64, 48), rgb=False,
                                         starts_per_house=32))
# 16 detections a frame: the detector keeps a frame's largest, and a cluttered view of a table holds
# more than 8 things larger than a mug.
CFG = AgentConfig(memory=MemoryConfig(max_instances=64, max_voxels=8192, max_points=128, max_regions=16,
                                      voxel_size=0.1, max_new_per_frame=16), manipulation=True)


def house():
    return jax.tree.map(lambda x: np.asarray(x[0]), BANK)


@functools.lru_cache(maxsize=None)
def level1_episode():
    """The first sampling seed whose level-1 episode asks for a hand-sized object (half height 4-10 cm)
    on a low top (<= 0.6 m): the case the arm handles best, so the test checks the loop, not the arm's
    limits."""
    h = house()
    F = h.furn_mask.shape[0]
    for seed in range(50):
        eps, infos = tasks.sample("pickplace", BANK, np.asarray(ENV.starts), 1, seed, levels=(1,), config=HC)
        o = infos[0].goals[0][0] - F
        if 0.04 <= h.obj_half[o, 2] <= 0.13 and h.furn_hi[h.obj_support[o], 2] <= 0.6:
            return jax.tree.map(lambda x: x[0], eps), infos[0]
    raise AssertionError("no hand-sized object on a low top in the test house")


def test_level1_episode_is_sampled_in_view_and_graspable():
    ep, info = level1_episode()
    h = house()
    F = h.furn_mask.shape[0]
    assert int(ep.task) == tasks.PICKPLACE and int(ep.level) == 1 and int(ep.num_subtasks) == 2
    (a,), recs = info.goals
    o = a - F
    sup = int(h.obj_support[o])
    assert sup >= 0 and h.furn_hi[sup, 2] <= tasks.MAX_TOP and sup not in recs
    assert all(f < F and h.furn_mask[f] for f in recs)
    # the start faces the object from 1.2-2.5 m
    d = np.asarray(h.obj_pos[o, :2]) - np.asarray(ep.start[:2])
    err = np.arctan2(np.sin(np.arctan2(d[1], d[0]) - float(ep.start[2])), np.cos(np.arctan2(d[1], d[0]) - float(ep.start[2])))
    assert abs(err) < 0.2 and 0.8 <= np.linalg.norm(d) <= 1.3 + 0.5
    assert tasks.in_line_of_sight(h, np.asarray(ep.start), o)
    assert not np.asarray(ep.schedule.slot >= 0).any()


def test_levels_2_and_3_start_out_of_view_and_level_3_moves_the_object_on_its_support():
    eps, infos = tasks.sample("pickplace", BANK, np.asarray(ENV.starts), 6, 3, levels=(2, 3), config=HC)
    h = house()
    F = h.furn_mask.shape[0]
    for i, info in enumerate(infos):
        o = info.goals[0][0] - F
        room = int(h.obj_room[o])
        start = np.asarray(eps.start[i, :2])
        assert tasks.room_of(h, start[None])[0] != room, "level 2 / 3 start in another room"
        sched = jax.tree.map(lambda x: np.asarray(x[i]), eps.schedule)
        if info.level == 2:
            assert not (sched.slot >= 0).any()
            continue
        assert sched.slot[0] == o and sched.within[0] == tasks.DISTURB_WITHIN and sched.after_subtask[0] == -1
        new = sched.new_pos[0]
        shift = np.linalg.norm(new[:2] - h.obj_pos[o, :2])
        assert tasks.DISTURB_SHIFT[0] - 1e-5 <= shift <= tasks.DISTURB_SHIFT[1] + 1e-5
        sup = int(h.obj_support[o])
        assert np.all(new[:2] - h.obj_half[o, :2] >= h.furn_lo[sup, :2] - 1e-5)
        assert np.all(new[:2] + h.obj_half[o, :2] <= h.furn_hi[sup, :2] + 1e-5)
        assert new[2] == np.float32(h.obj_pos[o, 2])


def test_place_point_and_skill_inputs_from_memory():
    """Host-side (eager) checks of what the agent hands the skill."""
    lo, hi = jnp.array([0.0, 0.0, 0.0]), jnp.array([1.0, 0.6, 0.5])
    p = np.asarray(pick_place.place_point(lo, hi, jnp.array([0.5, -1.0]), 0.05))
    np.testing.assert_allclose(p, [0.5, pick_place.PLACE_INSET, 0.5 + 0.05 + pick_place.PLACE_CLEAR], atol=1e-6)
    # a thin slab (only the near face seen): the point goes past it, away from the robot
    slab = np.asarray(pick_place.place_point(jnp.array([0.0, 1.0, 0.0]), jnp.array([1.0, 1.02, 0.7]),
                                         jnp.array([0.5, 0.0]), 0.05))
    np.testing.assert_allclose(slab[:2], [0.5, 1.0 + pick_place.PLACE_INSET], atol=1e-6)
    # the robot inside the footprint (bad input): toward the centre, finite
    inside = np.asarray(pick_place.place_point(lo, hi, jnp.array([0.2, 0.3]), 0.05))
    assert np.all(np.isfinite(inside)) and inside[0] > 0.2
    # memory with two instances: the target's own points are excluded, far points are masked
    from omninav_jax.memory import step as memory_step
    mem = memory_step.init(CFG.memory)
    inst = mem.objects.instances
    pts = inst.points.at[0, :3].set(jnp.array([[1.0, 1.0, 0.7], [1.1, 1.0, 0.7], [5.0, 5.0, 0.5]]))
    pts = pts.at[1, :2].set(jnp.array([[1.0, 1.2, 0.5], [1.2, 1.2, 0.5]]))
    pv = inst.point_valid.at[0, :3].set(True).at[1, :2].set(True)
    mem = mem.replace(objects=mem.objects.replace(instances=inst.replace(
        points=pts, point_valid=pv, valid=inst.valid.at[:2].set(True))))
    g = CFG.memory.grid_shape
    occ = jnp.zeros(g, bool).at[110, 110].set(True)
    origin = jnp.asarray(CFG.memory.world_origin[:2], jnp.float32)
    sel, msk, ow, nw, o = pick_place.skill_inputs(mem.objects.instances, jnp.array([1.0, 1.2, 0.5]), 1, occ, ~occ, origin, CFG)
    assert sel.shape == (CFG.manip_points, 3) and ow.shape == (CFG.manip_window,) * 2
    got = {tuple(np.round(np.asarray(x, np.float64), 2).tolist()) for x in np.asarray(sel)[np.asarray(msk)]}
    assert got == {(1.0, 1.0, 0.7), (1.1, 1.0, 0.7)}, got
    ij = np.floor((np.array([1.05, 1.05]) - np.asarray(o)) / CFG.memory.cell_size).astype(int)
    assert bool(ow[ij[0], ij[1]]) and int(np.asarray(ow).sum()) == 1
    # the held object's half height: its centroid above the box under it (its support), else its own box
    mi = mem.objects.instances
    mi = mi.replace(position_sum=mi.position_sum.at[0].set([1.0, 1.0, 0.6]).at[1].set([1.0, 1.0, 0.3]),
                    n_fused=mi.n_fused.at[:2].set(1),
                    bbox_min=mi.bbox_min.at[0].set([0.95, 0.95, 0.57]).at[1].set([0.5, 0.5, 0.0]),
                    bbox_max=mi.bbox_max.at[0].set([1.05, 1.05, 0.63]).at[1].set([1.5, 1.5, 0.52]))
    assert abs(float(pick_place.held_half_height(mi, 0)) - 0.08) < 1e-5
    assert abs(float(pick_place.held_half_height(mi.replace(valid=mi.valid.at[1].set(False)), 0)) - 0.03) < 1e-5
    # a support seen only as a slab along its front face (footprint 0.15 m from the centroid) still counts;
    # one 0.5 m away does not
    slab = mi.replace(bbox_min=mi.bbox_min.at[1].set([0.5, 0.7, 0.0]), bbox_max=mi.bbox_max.at[1].set([1.5, 0.85, 0.52]))
    assert abs(float(pick_place.held_half_height(slab, 0)) - 0.08) < 1e-5
    far = mi.replace(bbox_min=mi.bbox_min.at[1].set([0.5, 0.0, 0.0]), bbox_max=mi.bbox_max.at[1].set([1.5, 0.5, 0.52]))
    assert abs(float(pick_place.held_half_height(far, 0)) - 0.03) < 1e-5
    # a non-finite target masks every point
    _, msk, *_ = pick_place.skill_inputs(mem.objects.instances, jnp.array([np.nan, 1.0, 0.5]), -1, occ, ~occ, origin, CFG)
    assert not bool(jnp.any(msk))


def test_navigation_agent_has_no_manipulation_state():
    cfg = AgentConfig(memory=CFG.memory)
    assert policy.init(cfg, jnp.zeros(3)).manip is None
    assert policy.init(CFG, jnp.zeros(3)).manip.ms.phase == M.DONE
