"""Pick-and-place end to end on SAMPLED episodes of levels 1-3 (issue 37, item 4; paper, Long-Horizon Mobile
Manipulation Tasks): `tasks.sample` draws the first two level-1 episodes (seed 0) and the first level-2 and
level-3 ones of a second draw, in small generated houses (2-3 rooms, seeds 11 and 12, the configs' 0.88 m
mast, 64 x 48 depth, rgb off), not hand-picked; one compiled, vmapped, traced program (tests/golden.py's
"pick" program, `golden.pick_setup`) runs OmniNav on each and every ablation (OK-Robot*, w/o base
alignment, w/o recovery) on the first, through the same rollout as the navigation tasks:
perceive → memory → search → verified stop → manipulate.start → manipulate.step until the skill ends.
- Every row succeeds or ends with a recorded reason consistent with its stage flags and recovery counts
  (metrics' "Pick-and-place reasons").
- OmniNav places the object in a level-1 episode (0): the skill ran its phases, the object was held and
  carried with the gripper closed, and it rests on a goal receptacle's top; `run.results_table` carries the
  stage flags. The level-3 row honours its disturbance schedule.
- The run's per-step arrays and records are the stored golden ones (tests/golden/episodes.npz, "pick/*";
  tests/test_golden_episodes.py compares the navigation program's). Adding the last four rows moved none of
  the first three's arrays (bit for bit, 2026-12-25).

Budget: golden.PICK_STEPS per subtask, golden.PICK_NUM_STEPS for the whole episode (fewer than 2 x STEPS: a level-1 pick and
place takes ~200 steps when it works, measured 202 on episode 0; a row still carrying the object when the
scan ends fails with a reason like any other). CI time on 2 shared CPU cores (load ~4 from other jobs),
XLA at optimisation level 0 (conftest.py), this program not in the compilation cache: 4 min 58 s for the
module with 3 rows; 7 rows, compile cache warm, beside a full suite: 4 min 40 s. Measured (a test, not a
result: these houses are no split's): episode 0 OmniNav and w/o recovery success (80 + 122 steps, no
anomaly, so recovery never acted), episode 1 OmniNav receptacle_not_found, episode 0 OK-Robot* and w/o
base alignment out_of_steps (the same rows: without an anomaly OK-Robot* is w/o base alignment), level 2
OmniNav out_of_steps carrying the object, level 3 OmniNav not_found (never within 1.5 m of the target).

What it took (issue 37, traced on these houses): the sampler drew a 0.37 x 0.58 m plant whose centre no
grasp point reaches (`tasks.pickplace.GRASP_DEPTH`), and the loaded arm's REACH ended mid-swing above the
place point, releasing the mug 2.9 cm under the cabinet's top (`ManipConfig.arm_still`).
"""
import jax
import numpy as np
import pytest

import golden
from omninav_jax.agent import manipulate as M
from omninav_jax.agent import policy
from omninav_jax.eval import metrics, tasks

S = golden.pick_setup()
ROWS, EPISODES, BANK, CAMERA = golden.PICK_ROWS, golden.PICK_EPISODES, S.bank, S.camera
STORED = np.load(golden.PATH, allow_pickle=False)
SAME_CPU = str(STORED["_cpu"]) == golden.cpu_model()
PICK = sorted(k for k in STORED.files if k.startswith("pick/"))


def episodes():
    """The first EPISODES level-1 episodes sampled (seed 0) over the bank: (Episode [E], infos)."""
    return S.episodes, S.infos


def run():
    """Every row of ROWS: Record [rows] as NumPy (golden.outputs("pick"), computed once)."""
    return golden.outputs("pick")[0]


def trace():
    """Every row's per-step outputs (golden.STEP_KEYS) [rows, T, ...]."""
    return golden.outputs("pick")[1]


def _row(rec, i):
    return jax.tree.map(lambda x: x[i], rec)


def _describe(rec):
    out = []
    for i, (e, m) in enumerate(ROWS):
        r = _row(rec, i)
        why = metrics.PP_REASONS[int(r.pp_reason)] if r.pp_reason >= 0 else "?"
        stages = "".join(k[0].upper() if bool(getattr(r, k)) else "." for k in policy.STAGES)
        out.append(f"ep {e} (level {golden.PICK_LEVELS[e]}) {m:22s} {why:22s} stages {stages} anomalies {float(r.anomalies):.0f} resolved "
                   f"{float(r.resolved):.0f} steps {r.steps[:2].tolist()} cause {int(r.pp_cause)} started "
                   f"{r.pp_started.tolist()} replanned {bool(r.pp_replanned)} fatal {bool(r.pp_fatal)}")
    return "\n".join(out)


def _consistent(r, method):
    """The reason agrees with the stage flags and recovery counts (metrics' "Pick-and-place reasons")."""
    why = metrics.PP_REASONS[int(r.pp_reason)]
    an, rs = float(r.anomalies), float(r.resolved)
    assert 0 <= rs <= an
    assert (why == "success") == bool(r.placed) == bool(r.success[1])
    s = 1 if r.success[0] else 0
    if why == "success":
        assert r.success[0] and r.aligned and r.grasped and r.place_reached and rs == an
    elif why == "not_found":
        assert not r.pp_started[0] and not r.align_reached and not r.grasped and not r.stopped[0]
    elif why == "receptacle_not_found":
        assert r.success[0] and r.grasped and not r.pp_started[1] and not r.stopped[1]
    elif why == "wrong_object":
        assert r.stopped[0] and not r.success[0]
    elif why == "align_failed":
        assert r.pp_started[s] and r.pp_fatal and an >= 1 and rs < an
    elif why == "grasp_missed":      # the arm went in (IK succeeded), the gripper closed on nothing
        assert r.pp_started[0] and r.aligned and not r.success[0] and r.pp_fatal and an >= 1 and rs < an
    elif why == "slipped":
        assert r.grasped and r.pp_fatal
    elif why == "place_failed":
        assert r.success[0] and r.pp_started[1] and (r.stopped[1] or (r.pp_fatal and an >= 1 and rs < an))
    elif why == "target_lost":
        assert r.pp_fatal and an >= 1
    elif why == "replan_exhausted":
        assert r.pp_replanned and an >= 1 and not r.pp_fatal and not r.stopped[s]
    elif why == "out_of_steps":
        assert r.pp_started[s] and not r.pp_fatal and not r.pp_replanned
    if method in ("without_recovery", "okrobot_star"):     # open loop: the first failure ends the episode
        assert an <= 1 and rs == 0
        assert an == 0 or r.pp_fatal


def test_the_episodes_are_sampled_at_their_levels_and_graspable():
    """Level 1: the target in line of sight and view from the start; levels 2 and 3: the start in another
    room; level 3 alone schedules the target's move (tasks.pickplace.DISTURB_WITHIN); every target graspable."""
    eps, infos = episodes()
    h = jax.tree.map(np.asarray, BANK)
    F = h.furn_mask.shape[1]
    assert [i.level for i in infos] == list(golden.PICK_LEVELS)
    for k, info in enumerate(infos):
        o = info.goals[0][0] - F
        house = jax.tree.map(lambda x: x[int(eps.house[k])], h)
        start = np.asarray(eps.start[k])
        slot = np.asarray(eps.schedule.slot[k])
        if info.level == 1:
            assert tasks.in_line_of_sight(house, start, o, CAMERA)
            assert tasks.view_pixels(house, start[None, :2], o, CAMERA)[0] >= tasks.MIN_VIEW_PIXELS
        else:
            assert tasks.room_of(house, start[None, :2])[0] != house.obj_room[o]
        assert tasks.pickplace.grasp_depth(house.obj_half[o]) <= tasks.pickplace.GRASP_DEPTH
        assert (slot >= 0).any() == (info.level == 3)
        if info.level == 3:
            assert set(slot[slot >= 0]) == {o}
            assert np.isclose(np.asarray(eps.schedule.within[k])[slot >= 0], tasks.pickplace.DISTURB_WITHIN).all()


def test_the_level_3_target_moves_when_the_robot_comes_close():
    """The OmniNav row of the level-3 episode honours its schedule: once the base came within DISTURB_WITHIN of
    the target, the world moved it to the scheduled place (unless the robot had it in the gripper by then);
    a row that never came that close finds it where it started (measured: this one, out of steps in
    another room, came no closer than 2.85 m; tests/sim/test_events.py fires the trigger itself)."""
    rec, tr = run(), trace()
    (i,) = [i for i, (e, m) in enumerate(ROWS) if golden.PICK_LEVELS[e] == 3 and m == "omninav"]
    e = ROWS[i][0]
    h = jax.tree.map(lambda x: np.asarray(x[int(S.episodes.house[e])]), BANK)
    o = S.infos[e].goals[0][0] - h.furn_mask.shape[0]
    ev = int(np.flatnonzero(np.asarray(S.episodes.schedule.slot[e]) == o)[0])
    new = np.asarray(S.episodes.schedule.new_pos[e])[ev]
    near = np.linalg.norm(tr["base"][i, :, :2] - h.obj_pos[o, :2], axis=-1) <= tasks.pickplace.DISTURB_WITHIN
    print(f"\nlevel-3 row {i}: first within {tasks.pickplace.DISTURB_WITHIN} m at step "
          f"{int(np.argmax(near)) if near.any() else None}; end {rec.obj_pos[i, o].tolist()}, new {new.tolist()}")
    if not near.any():
        np.testing.assert_array_equal(rec.obj_pos[i, o], h.obj_pos[o])
    elif (tr["held"][i] != o).all():
        np.testing.assert_allclose(rec.obj_pos[i, o, :2], new[:2], atol=1e-3)


def test_every_row_succeeds_or_fails_for_a_recorded_reason():
    rec = run()
    print("\n" + _describe(rec))
    assert np.all(rec.pp_reason >= 0), "every pick-and-place row has a reason"
    for i, (_, m) in enumerate(ROWS):
        _consistent(_row(rec, i), m)


def test_omninav_places_in_a_sampled_level_1_episode():
    rec = run()
    ok = [bool(rec.placed[i]) for i, (e, m) in enumerate(ROWS) if m == "omninav" and golden.PICK_LEVELS[e] == 1]
    assert any(ok), _describe(rec)


def _summary(tr):
    """(step, subtask, mode, skill phase) at every change of one row's trace, for failure messages."""
    out, last = [], None
    for i in range(len(tr["mode"])):
        k = (int(tr["subtask"][i]), int(tr["mode"][i]), int(tr["manip_phase"][i]))
        if k != last:
            out.append((i,) + k)
            last = k
    return out


def test_omninav_picks_carries_and_places_episode_0_end_to_end():
    """Row 0 (episode 0, OmniNav): the pick's verified stop starts the skill, which runs its phases to the
    object in the gripper; the gripper stays closed on it while navigating to a receptacle; the place skill
    runs its phases and the object rests on the receptacle's top (the Record's `placed` is the ground truth,
    and agrees with subtask 1's success); every anomaly on the way is resolved."""
    rec, tr = _row(run(), 0), jax.tree.map(lambda x: x[0], trace())
    assert ROWS[0] == (0, "omninav")
    info = S.infos[0]
    h = jax.tree.map(lambda x: np.asarray(x[int(S.episodes.house[0])]), BANK)
    o = info.goals[0][0] - h.furn_mask.shape[0]
    summary = _summary(tr)
    modes, phases = tr["mode"], tr["manip_phase"]
    assert np.all(np.isfinite(tr["action"]))
    pick = (tr["subtask"] == 0) & (modes == policy.MANIP)
    assert pick.any(), summary
    for ph in (M.ALIGN, M.REACH_PRE, M.REACH, M.CLOSE, M.LIFT):
        assert (phases[pick] == ph).any(), (M.PHASE_NAMES[ph], summary)
    assert rec.ended[0] and rec.stopped[0] and rec.success[0], "subtask 0 ends with the object in the gripper"
    assert rec.align_reached and rec.aligned and rec.grasp_reached and rec.grasped
    end0 = int(np.flatnonzero(tr["ended"] & (tr["subtask"] == 0))[0])
    assert tr["held"][end0 + 1] == o, "held after the pick"
    carry = (tr["subtask"] == 1) & (modes <= policy.VERIFY) & (tr["held"] == o)
    assert carry.any() and np.all(tr["action"][carry, 9] == 1.0), "the gripper stays closed while carrying"
    place = (tr["subtask"] == 1) & (modes == policy.MANIP)
    assert place.any(), summary
    for ph in (M.ALIGN, M.REACH_PRE, M.REACH, M.OPEN, M.RETRACT):
        assert (phases[place] == ph).any(), (M.PHASE_NAMES[ph], summary)
    assert rec.ended[1] and rec.place_reached
    assert rec.placed and rec.success[1], "the object rests on the receptacle"
    rc = np.array(info.goals[1])
    assert np.isclose(rec.obj_pos[o, 2], h.furn_hi[rc, 2] + h.obj_half[o, 2], atol=1e-4).any()
    assert rec.anomalies == rec.resolved >= 0, "a successful pick and place resolves every anomaly on the way"


def test_results_table_carries_the_stage_flags():
    """run.results_table's pickplace fields come from the Record (validated by metrics.validate)."""
    from omninav_jax.eval import run as run_mod

    rec = run()
    exp = run_mod.Experiment(config={"seed": 0}, rollout=S.rollout, episodes=S.episodes, infos=S.infos,
                             methods=list(S.names), params=None, house_config=S.house_config, bank=BANK,
                             camera=CAMERA)
    table = run_mod.results_table(exp, rec, S.e_idx, S.p_idx)
    metrics.validate(table, num_methods=len(S.names))
    for i in range(len(ROWS)):
        for k in policy.STAGES:
            assert table[k][i] == bool(getattr(rec, k)[i]), (i, k)
        assert table["placed"][i] == table["success"][i, 1]
        assert table["anomalies"][i] == rec.anomalies[i] and table["resolved"][i] == rec.resolved[i]
    assert table["grasped"][0] and table["success"][0, 0]


def test_the_same_arrays_are_recorded():
    now = golden.run("pick")
    assert set(PICK) == set(now), sorted(set(PICK) ^ set(now))


@pytest.mark.parametrize("name", PICK)
def test_identical_to_the_stored_episodes(name):
    golden.assert_same(name, STORED[name], golden.run("pick")[name], SAME_CPU)
