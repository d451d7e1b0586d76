"""Pick-and-place end to end in the MJX world (paper, Long-Horizon Mobile Manipulation Tasks): OmniNav
with the manipulation skill (AgentConfig.manipulation) runs a level-1 episode of `tasks.sample` through
the same rollout as the navigation tasks — perceive → memory → search → verified stop → manipulate.start
→ manipulate.step until the skill ends — and the Record carries the stage flags and recovery counts that
`run.results_table` turns into the results table.

The house: seed 11 of a 2-room generator (a mug on a 0.53 m table; cabinets of 0.72 m, same room, and 0.82 m); the episode: the first sampled level-1 episode asking for a
hand-sized object on a low top (`level1_episode`; within the arm's reach of ~0.8 m height at <= 0.64 m
forward), the start facing it.

One compiled program: the episode, jitted unbatched (`xla.sparse_cond` inside the skill then runs its IK / PSO
branches only on the steps that need them), 64 x 48 head depth (the experiments'; at 32 x 24 a mug 1.5 m
away covers under the detector's 3 pixels), small memory."""
import functools

import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax.agent import methods, pick_place, policy
from omninav_jax.agent import manipulate as M
from omninav_jax.agent.params import AgentConfig
from omninav_jax.eval import metrics, tasks
from omninav_jax.eval.rollout import Rollout
from omninav_jax.interact import robot, shell_store
from omninav_jax.memory.params import MemoryConfig
from omninav_jax.search import cooccurrence
from omninav_jax.sim import env as wenv
from omninav_jax.sim import houses, perception as per, world
from stand_ins import fake_encode

HC = houses.HouseConfig(min_rooms=2, max_rooms=2)
BANK, _ = houses.generate_batch((11,), HC)
ENV = wenv.WorldEnv(BANK, wenv.EnvConfig(world=world.WorldConfig(house=HC), head=(64, 48), rgb=False,
                                         starts_per_house=32))
# 16 detections a frame: the detector keeps a frame's largest, and a cluttered view of a table holds
# more than 8 things larger than a mug.
CFG = AgentConfig(memory=MemoryConfig(max_instances=64, max_voxels=8192, max_points=128, max_regions=16,
                                      voxel_size=0.1, max_new_per_frame=16), manipulation=True)
STEPS = 400
RO = Rollout(env=ENV, config=CFG,
             ctx=policy.Context(cooccurrence=jnp.asarray(cooccurrence.default_table()),
                                arm_home=ENV.arm_home,
                                chain=robot.chain_for(), shell=shell_store.get_shell()),
             perception=per.PerceptionParams(), captions=per.CaptionTable.build(fake_encode), max_steps=STEPS,
             num_steps=2 * STEPS, trace=True)
RUN = jax.jit(RO.episode)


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


@functools.lru_cache(maxsize=None)
def run(method):
    ep, _ = level1_episode()
    rec, tr, ag = RUN(ep, methods.get(method), jax.random.PRNGKey(7))
    return jax.tree.map(np.asarray, rec), jax.tree.map(np.asarray, tr), ag


def _summary(tr):
    """(step, subtask, mode, skill phase) at every change, for failure messages."""
    out, last = [], None
    for i in range(len(tr["mode"])):
        k = (int(tr["subtask"][i]), int(tr["mode"][i]), int(tr["manip_phase"][i]))
        if k != last:
            out.append((i,) + k)
            last = k
    return out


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


def test_omninav_picks_carries_and_places_end_to_end():
    """The pick succeeds end to end, the object is carried to a receptacle, and the place skill puts it on
    the receptacle's top: the Record's `placed` is the ground truth (the object rests on a goal receptacle),
    and it agrees with subtask 1's success."""
    rec, tr, ag = run("omninav")
    ep, info = level1_episode()
    F = house().furn_mask.shape[0]
    o = info.goals[0][0] - F
    summary = _summary(tr)
    print("trace (step, subtask, mode, skill phase):", summary)
    print("record:", {k: getattr(rec, k) for k in ("ended", "stopped", "success", "steps", "align_reached",
                                                     "aligned", "grasp_reached", "grasped", "place_reached",
                                                     "placed", "anomalies", "resolved")}, "object", rec.obj_pos[o])
    modes, phases = tr["mode"], tr["manip_phase"]
    assert np.all(np.isfinite(tr["action"]))
    # pick: a verified stop started the skill, which ran its phases to DONE with the object in the gripper
    pick = (tr["subtask"] == 0) & (modes == policy.MANIP)
    assert pick.any(), summary
    for ph in (M.ALIGN, M.REACH_PRE, M.REACH, M.CLOSE, M.LIFT):
        assert (phases[pick] == ph).any(), (M.PHASE_NAMES[ph], summary)
    assert rec.ended[0] and rec.stopped[0] and rec.success[0], "subtask 0 ends with the object in the gripper"
    assert rec.align_reached and rec.aligned and rec.grasp_reached and rec.grasped
    end0 = int(np.flatnonzero(tr["ended"] & (tr["subtask"] == 0))[0])
    assert tr["held"][end0 + 1] == o, "held after the pick"
    # carried to the receptacle: the gripper stays closed on it while navigating
    carry = (tr["subtask"] == 1) & (modes <= policy.VERIFY) & (tr["held"] == o)
    assert carry.any() and np.all(tr["action"][carry, 9] == 1.0)
    # place: a verified stop at a receptacle started the place skill, which reached the place point. At
    # RESULTS_VERSION 6 this episode's first place endpoint cannot be reached (the base cycles against the
    # table while turning to its heading, and the alignment times out); the reachability level of the
    # recovery re-optimises the base pose and the place succeeds from there (issue 37): every anomaly of
    # the episode is resolved.
    place = (tr["subtask"] == 1) & (modes == policy.MANIP)
    assert place.any(), summary
    for ph in (M.ALIGN, M.REACH_PRE, M.REACH, M.OPEN, M.RETRACT):
        assert (phases[place] == ph).any(), (M.PHASE_NAMES[ph], summary)
    assert rec.ended[1] and rec.place_reached
    assert rec.placed and rec.success[1], "the object rests on the receptacle"
    rc = np.array(info.goals[1])
    top = house().furn_hi[rc, 2]
    assert np.isclose(rec.obj_pos[o, 2], top + house().obj_half[o, 2], atol=1e-4).any()
    assert rec.anomalies == rec.resolved, "a successful pick and place resolves every anomaly on the way"
    assert rec.anomalies >= rec.resolved >= 0


def test_results_table_carries_the_stage_flags():
    """run.results_table's pickplace fields come from the Record (validated by metrics.validate)."""
    from omninav_jax.eval import run as run_mod

    rec, _, _ = run("omninav")
    ep, info = level1_episode()
    eps = jax.tree.map(lambda x: np.asarray(x)[None], ep)
    exp = run_mod.Experiment(config={"seed": 0}, rollout=RO, episodes=eps, infos=[info], methods=["omninav"],
                             params=None, house_config=HC, bank=BANK)
    table = run_mod.results_table(exp, jax.tree.map(lambda x: np.asarray(x)[None], rec), np.array([0]), np.array([0]))
    metrics.validate(table, num_methods=1)
    for k in policy.STAGES:
        assert table[k][0] == bool(getattr(rec, k)), k
    assert table["grasped"][0] and table["success"][0, 0]
    assert table["placed"][0] == table["success"][0, 1]
    assert table["anomalies"][0] == rec.anomalies and table["resolved"][0] == rec.resolved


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
