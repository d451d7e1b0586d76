"""The recovery state machine against its if/else reference, on random event sequences, for every method."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, strategies as st

from omninav_jax.agent.methods import get as method_params
from omninav_jax.interact import recovery as rc
from omninav_jax.interact.params import InteractParams
from reference import interact as ref

_step = jax.jit(rc.step)
_batch = jax.jit(rc.step_batch)


def _ref_params(p):
    return {k: (bool(np.asarray(getattr(p, k))) if k == "recovery" else float(np.asarray(getattr(p, k))))
            for k in ("recovery", "manip_retries", "reach_retries", "task_retries")}


def _run(events, feasible, candidates, params):
    s = rc.RecoveryState.init()
    actions = []
    for e, f, c in zip(events, feasible, candidates):
        s, a = _step(s, jnp.int32(e), jnp.bool_(f), jnp.bool_(c), params)
        actions.append(int(a))
    return actions, s


def test_constants_agree_with_reference():
    assert (rc.PICK, rc.PLACE, rc.DONE, rc.FAILED) == (ref.PICK, ref.PLACE, ref.DONE, ref.FAILED)
    assert (rc.OK, rc.MANIP_FAIL, rc.REACH_FAIL, rc.TASK_FAIL) == (ref.OK, ref.MANIP_FAIL, ref.REACH_FAIL, ref.TASK_FAIL)
    assert (rc.CONTINUE, rc.RETRY_MANIP, rc.REOPT_BASE, rc.REPLAN_TASK, rc.TERMINATE, rc.IDLE) == \
        (ref.CONTINUE, ref.RETRY_MANIP, ref.REOPT_BASE, ref.REPLAN_TASK, ref.TERMINATE, ref.IDLE)


methods = st.sampled_from(["omninav", "without_base_alignment", "without_recovery", "okrobot_star"])
seq = st.lists(st.tuples(st.integers(-1, 4), st.booleans(), st.booleans()), min_size=1, max_size=14)


@given(seq, methods, st.integers(0, 3), st.integers(0, 3), st.integers(0, 2))
def test_machine_matches_reference(events, method, m_r, r_r, t_r):
    p = method_params(method).interact.replace(manip_retries=jnp.float32(m_r), reach_retries=jnp.float32(r_r),
                                              task_retries=jnp.float32(t_r))
    ev, fe, ca = zip(*events)
    got, s = _run(ev, fe, ca, p)
    want, ws = ref.recovery_run(ev, fe, ca, _ref_params(p))
    assert got == want
    assert int(s.phase) == ws["phase"]
    assert float(s.anomalies) == ws["anomalies"] and float(s.resolved) == ws["resolved"]
    assert 0.0 <= float(rc.recovery_rate(s)) <= 1.0


def test_open_loop_terminates_on_first_failure():
    """OK-Robot* and w/o hierarchical recovery: one try; any failure terminates, whatever the budgets."""
    for name in ("okrobot_star", "without_recovery"):
        p = method_params(name).interact
        for ev in (rc.MANIP_FAIL, rc.REACH_FAIL, rc.TASK_FAIL):
            actions, s = _run([rc.OK, ev, rc.OK], [True] * 3, [True] * 3, p)
            assert actions == [rc.CONTINUE, rc.TERMINATE, rc.IDLE]
            assert int(s.phase) == rc.FAILED and float(rc.recovery_rate(s)) == 0.0


def test_escalation_order_and_budgets():
    p = InteractParams()            # budgets 2, 2, 1
    ev = [rc.MANIP_FAIL] * 7
    actions, s = _run(ev, [True] * 7, [True] * 7, p)
    # Manipulation twice, then the base (which resets the manipulation budget), ...
    assert actions[:3] == [rc.RETRY_MANIP, rc.RETRY_MANIP, rc.REOPT_BASE]
    assert actions[3:5] == [rc.RETRY_MANIP, rc.RETRY_MANIP]
    assert actions[5] == rc.REOPT_BASE
    # ... then the task level once (which resets both), and the machine keeps recovering from there.
    actions, s = _run([rc.MANIP_FAIL] * 9 + [rc.OK, rc.OK], [True] * 11, [True] * 11, p)
    assert actions[8] == rc.REPLAN_TASK and int(s.phase) == rc.DONE
    assert float(rc.recovery_rate(s)) == 1.0
    # No reachable pose: the reachability level is skipped; no candidate either: terminate.
    actions, s = _run([rc.REACH_FAIL], [False], [False], p)
    assert actions == [rc.TERMINATE]
    actions, s = _run([rc.REACH_FAIL, rc.TASK_FAIL, rc.TASK_FAIL], [False] * 3, [True] * 3, p)
    assert actions == [rc.REPLAN_TASK, rc.TERMINATE, rc.IDLE]


def test_batch_matches_single():
    rng = np.random.default_rng(0)
    n, T = 16, 10
    ev = rng.integers(0, 4, (T, n))
    fe = rng.random((T, n)) < 0.7
    ca = rng.random((T, n)) < 0.7
    p = InteractParams()
    s = rc.init_batch(n)
    acts = []
    for t in range(T):
        s, a = _batch(s, jnp.asarray(ev[t], jnp.int32), jnp.asarray(fe[t]), jnp.asarray(ca[t]), p)
        acts.append(np.asarray(a))
    acts = np.stack(acts)
    for i in range(n):
        want, ws = ref.recovery_run(ev[:, i], fe[:, i], ca[:, i], _ref_params(p))
        assert acts[:, i].tolist() == want
        assert int(s.phase[i]) == ws["phase"]
