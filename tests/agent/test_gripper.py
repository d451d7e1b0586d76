"""The sensed grasp (issue 37): the env's finger-encoder model (`sim.env.finger_opening`) and the agent's
holding rule (`agent.gripper`); the alignment's progress detector (`manipulate.alignment_progress`) on
constructed sequences; floor-height obstacle points left out of the endpoint search
(`skill_endpoint.obstacle_points_ok`); the pick-and-place failure reason (`rollout.pickplace_reason`).
Eager or small jitted functions: no world or agent program is compiled here."""

import jax.numpy as jnp
import numpy as np
import pytest

from omninav_jax.agent import gripper, manipulate as M, skill_endpoint
from omninav_jax.eval import metrics
from omninav_jax.eval.rollout import Record, pickplace_reason
from omninav_jax.sim import env as wenv, houses, world

BOX, SPHERE = houses.GEOMS.index("box"), houses.GEOMS.index("sphere")
INSET, STROKE = 0.002, world.GRIP_MAX


def _opening(q, held, half, kind=BOX, axis=(0.0, 1.0, 0.0)):
    halves = jnp.asarray([[0.3, 0.3, 0.3], half], jnp.float32)          # slot 1 is the one of interest
    kinds = jnp.asarray([BOX, kind], jnp.int32)
    return float(wenv.finger_opening(jnp.float32(q), jnp.int32(held), halves, kinds, jnp.asarray(axis, jnp.float32),
                                     INSET, STROKE))


@pytest.mark.parametrize("w", [0.006, 0.02, 0.03, 0.043, 0.08])
def test_a_held_object_of_half_width_w_leaves_its_width_between_the_fingers(w):
    # the closing axis along y: the box's y half width, less the pad inset, clipped to the stroke; the
    # physical finger (closed through the object, which the physics does not see) reads 0
    got = _opening(0.0, 1, (0.3, w, 0.05))
    assert got == pytest.approx(min(w - INSET, STROKE), abs=1e-7)
    assert bool(gripper.holds(jnp.float32(got), gripper.SETTLE_STEPS))


def test_the_opening_follows_the_closing_axis_and_the_shape():
    a = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    # a box across a diagonal axis: its support Σ|u_i| h_i
    assert _opening(0.0, 1, (0.02, 0.03, 0.05), axis=a) == pytest.approx((0.02 + 0.03) / np.sqrt(2) - INSET, abs=1e-6)
    # a round object: the ellipsoid norm
    assert _opening(0.0, 1, (0.02, 0.03, 0.05), SPHERE, a) == pytest.approx(
        np.sqrt((0.02 ** 2 + 0.03 ** 2) / 2) - INSET, abs=1e-6)
    # fingers still wider than the object (closing onto it): the encoder reads the fingers
    assert _opening(0.04, 1, (0.3, 0.02, 0.05)) == pytest.approx(0.04)


def test_an_empty_or_released_gripper_reads_the_physical_fingers():
    for q in (0.0, 0.0004, 0.044):
        assert _opening(q, -1, (0.3, 0.03, 0.05)) == pytest.approx(q)
    # closed on nothing (a miss, or a slip: held -1 and the fingers shut): ~0, not holding
    assert not bool(gripper.holds(jnp.float32(_opening(0.0004, -1, (0.3, 0.03, 0.05))), 10))


def test_the_holding_rule_needs_a_settled_close_command_and_an_opening():
    o = jnp.float32(0.02)
    assert not bool(gripper.holds(o, 0))                       # open: the opening says nothing
    assert not bool(gripper.holds(o, gripper.SETTLE_STEPS - 1))  # fingers still on their way
    assert bool(gripper.holds(o, gripper.SETTLE_STEPS))
    assert bool(gripper.holds(jnp.array([gripper.HOLD_MIN_OPENING + 1e-4]), 5))
    assert not bool(gripper.holds(jnp.array([gripper.HOLD_MIN_OPENING]), 5))
    c = jnp.int32(0)
    seen = []
    for g in (0.0, 1.0, 1.0, 1.0, 0.0, 1.0):
        c = gripper.closed_steps(c, jnp.float32(g))
        seen.append(int(c))
    assert seen == [0, 1, 2, 3, 0, 1]


def _progress(seq, cfg=M.ManipConfig()):
    best, stale = jnp.full(2, jnp.inf), jnp.int32(0)
    out = []
    for d, y in seq:
        best, stale = M.alignment_progress(best, stale, jnp.float32(d), jnp.float32(y), cfg)
        out.append(int(stale))
    return np.array(out)


def test_a_base_that_cycles_without_approaching_is_caught():
    """The case of issue 37: the base cycles between 0.07 and 0.15 m of its pose, its final turn blocked
    (the heading error swings and never betters its best); a sound approach (turn, drive, final turn)
    keeps progressing. progress_steps (60) of no progress count as a stall."""
    cfg = M.ManipConfig()
    t = np.arange(200)
    cycle = list(zip(0.11 + 0.04 * np.sin(t / 5.0), 0.6 + 0.3 * np.cos(t / 7.0)))
    stale = _progress(cycle)
    first = int(np.argmax(stale >= cfg.progress_steps))
    assert stale.max() >= cfg.progress_steps and first < 100, first
    # a sound approach: turn in place toward the goal (π, distance constant, heading error growing),
    # drive 2 m at 0.5 m/s, turn to the final heading: the count never reaches the limit
    turn = [(2.0, 0.5 + 0.1 * k) for k in range(32)]
    drive = [(2.0 - 0.05 * k, 3.6) for k in range(40)]
    final = [(0.02, 3.6 - 0.1 * k) for k in range(36)]
    ok = _progress(turn + drive + final)
    assert ok.max() < cfg.progress_steps, ok.max()
    # non-finite gaps are no progress
    assert _progress([(np.nan, np.nan)] * 3).tolist() == [1, 2, 3]


def test_floor_points_are_not_obstacles():
    pts = jnp.asarray([[1.0, 1.0, 0.01], [1.0, 1.2, 0.0], [1.0, 1.4, skill_endpoint.FLOOR_CLEARANCE],
                       [1.0, 1.6, 0.4], [np.nan, 1.0, 0.5], [1.0, 1.8, 0.9]], jnp.float32)
    mask = jnp.asarray([True, True, True, True, True, False])
    ok = np.asarray(skill_endpoint.obstacle_points_ok(pts, mask))
    assert ok.tolist() == [False, False, True, True, False, False]


def _rec(**kw):
    f = np.zeros(4, bool)
    base = dict(ended=f, stopped=f, success=f, steps=np.zeros(4, np.int32), path_length=np.zeros(4),
                start_xy=np.zeros((4, 2)), end_xy=np.zeros((4, 2)), obj_pos=np.zeros((1, 3)),
                stop_reason=np.zeros(4, np.int32), stop_category=np.zeros(4, np.int32), stop_dist=np.zeros(4),
                overflow=False, pp_cause=-1, pp_started=np.zeros(2, bool), pp_replanned=False, pp_fatal=False)
    kw = dict(kw)
    for k in ("success", "stopped", "pp_started"):
        if k in kw:
            flags = kw.pop(k)
            v = np.zeros(4 if k != "pp_started" else 2, bool)
            v[:len(flags)] = flags
            base[k] = v
    base.update(kw)
    return Record(**{k: jnp.asarray(v) for k, v in base.items()})


@pytest.mark.parametrize("kw, want", [
    (dict(success=[1, 1], stopped=[1, 1], pp_started=[1, 1]), "success"),
    (dict(), "not_found"),
    (dict(stopped=[1], pp_started=[1]), "wrong_object"),
    (dict(pp_started=[1], pp_cause=M.GRASP_MISSED, pp_fatal=True), "grasp_missed"),
    (dict(pp_started=[1], pp_cause=M.ALIGN_FAILED, pp_fatal=True), "align_failed"),
    (dict(pp_started=[1], pp_cause=M.TARGET_LOST, pp_fatal=True), "target_lost"),
    (dict(pp_started=[1], pp_cause=M.ALIGN_FAILED, pp_replanned=True), "replan_exhausted"),
    (dict(pp_started=[1], pp_cause=M.ALIGN_FAILED), "out_of_steps"),
    (dict(success=[1], stopped=[1], pp_started=[1]), "receptacle_not_found"),
    (dict(success=[1], stopped=[1], pp_started=[1], pp_cause=M.SLIPPED, pp_fatal=True), "slipped"),
    (dict(success=[1], stopped=[1, 1], pp_started=[1, 1]), "place_failed"),
    (dict(success=[1], stopped=[1], pp_started=[1, 1], pp_cause=M.PLACE_FAILED, pp_fatal=True), "place_failed"),
])
def test_pickplace_reason(kw, want):
    got = int(pickplace_reason(_rec(**kw)))
    assert metrics.PP_REASONS[got] == want


def test_reason_names_cover_the_skill_causes():
    assert len(M.CAUSE_NAMES) == 5 and {c for c in M.CAUSE_NAMES} <= set(metrics.PP_REASONS)
