"""Hierarchical closed-loop recovery (paper Section "Robust Hierarchical Closed-Loop Recovery") as a
batched state machine.

The task Navigate(A) → Pick(A) → Navigate(B) → Place(A, B) is tracked by a phase (PICK, PLACE, DONE,
FAILED). After each manipulation attempt the executor reports one event; `step` answers with the action
to take, resolving each anomaly at the lowest level that can restore execution:

  OK           the attempt succeeded: advance the phase (budgets of the lower levels reset).
  MANIP_FAIL   grasp slip / closure failure / bad placement: RETRY_MANIP (re-perceive with the wrist
               camera, update the grasp or place pose, retry) while the manipulation budget lasts;
               then escalate to the reachability level.
  REACH_FAIL   target still identified but the base-arm configuration is unsuitable (local displacement,
               IK failure): REOPT_BASE (re-optimise the base pose with the reachability energy, move
               there, resume) while the budget lasts and a reachable pose exists; then escalate.
  TASK_FAIL    the task state is invalid (target gone, candidate no longer matches, receptacle changed):
               REPLAN_TASK (invalidate the stale instance in memory, re-enter search / confirmation)
               while the budget lasts and search has a candidate; otherwise TERMINATE.

With `params.recovery` False (w/o hierarchical recovery; OK-Robot*, open loop with one try) every failure
terminates. Escalation is written as composed level functions selected by `lax.switch` on the event,
so `step` is pure, jit- and vmap-able.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from .params import InteractParams

# phases
PICK, PLACE, DONE, FAILED = 0, 1, 2, 3
# events reported by the executor
OK, MANIP_FAIL, REACH_FAIL, TASK_FAIL = 0, 1, 2, 3
# actions
CONTINUE, RETRY_MANIP, REOPT_BASE, REPLAN_TASK, TERMINATE, IDLE = 0, 1, 2, 3, 4, 5
ACTION_NAMES = ("continue", "retry_manipulation", "reoptimise_base", "replan_task", "terminate", "idle")


@struct.dataclass
class RecoveryState:
    """phase; retries used at each level (a success resets them all; a higher-level recovery resets the
    levels below it); anomaly counts for
    the Recovery Rate (RR = resolved / anomalies: an anomaly is resolved when the phase it occurred in
    later succeeds, i.e. without termination)."""

    phase: Int[Array, ""]
    manip_used: Float[Array, ""]
    reach_used: Float[Array, ""]
    task_used: Float[Array, ""]
    anomalies: Float[Array, ""]
    pending: Float[Array, ""]
    resolved: Float[Array, ""]

    @classmethod
    def init(cls) -> "RecoveryState":
        z = jnp.float32(0.0)
        return cls(phase=jnp.int32(PICK), manip_used=z, reach_used=z, task_used=z, anomalies=z, pending=z,
                   resolved=z)


def _terminate(s: RecoveryState):
    return s.replace(phase=jnp.int32(FAILED), pending=jnp.float32(0.0)), jnp.int32(TERMINATE)


def _task_level(s, p: InteractParams, pose_feasible, candidate_available):
    ok = p.recovery & (s.task_used < p.task_retries) & candidate_available
    s2 = s.replace(task_used=s.task_used + 1.0, manip_used=jnp.float32(0.0), reach_used=jnp.float32(0.0))
    t_s, t_a = _terminate(s)
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), (s2, jnp.int32(REPLAN_TASK)), (t_s, t_a))


def _reach_level(s, p, pose_feasible, candidate_available):
    ok = p.recovery & (s.reach_used < p.reach_retries) & pose_feasible
    s2 = s.replace(reach_used=s.reach_used + 1.0, manip_used=jnp.float32(0.0))
    esc = _task_level(s, p, pose_feasible, candidate_available)
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), (s2, jnp.int32(REOPT_BASE)), esc)


def _manip_level(s, p, pose_feasible, candidate_available):
    ok = p.recovery & (s.manip_used < p.manip_retries)
    s2 = s.replace(manip_used=s.manip_used + 1.0)
    esc = _reach_level(s, p, pose_feasible, candidate_available)
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), (s2, jnp.int32(RETRY_MANIP)), esc)


def _success(s, p, pose_feasible, candidate_available):
    phase = jnp.minimum(s.phase + 1, DONE)
    z = jnp.float32(0.0)
    s2 = s.replace(phase=phase, manip_used=z, reach_used=z, task_used=z, resolved=s.resolved + s.pending,
                   pending=z)
    return s2, jnp.int32(CONTINUE)


def _anomaly(level):
    def f(s, p, pose_feasible, candidate_available):
        s = s.replace(anomalies=s.anomalies + 1.0, pending=s.pending + 1.0)
        return level(s, p, pose_feasible, candidate_available)
    return f


_BRANCHES = (_success, _anomaly(_manip_level), _anomaly(_reach_level), _anomaly(_task_level))


def step(state: RecoveryState, event: Int[Array, ""], pose_feasible: Bool[Array, ""],
         candidate_available: Bool[Array, ""], params: InteractParams):
    """One transition. `pose_feasible`: base-pose re-optimisation found a reachable pose
    (`BasePoseResult.reachable`); `candidate_available`: search can offer a (new) candidate.
    Events outside 0..3 are treated as TASK_FAIL (the most conservative reading).
    Returns (new state, action). In DONE or FAILED the state is kept and the action is IDLE."""
    event = jnp.asarray(event, jnp.int32)
    idx = jnp.where((event >= OK) & (event <= TASK_FAIL), event, TASK_FAIL)
    new, action = jax.lax.switch(idx, _BRANCHES, state, params, jnp.asarray(pose_feasible),
                                 jnp.asarray(candidate_available))
    active = state.phase < DONE
    new = jax.tree.map(lambda a, b: jnp.where(active, a, b), new, state)
    return new, jnp.where(active, action, IDLE)


def step_batch(states: RecoveryState, events, pose_feasible, candidate_available, params: InteractParams):
    """`step` over a batch of episodes (params shared)."""
    return jax.vmap(lambda s, e, f, c: step(s, e, f, c, params))(states, events, pose_feasible, candidate_available)


def init_batch(n: int) -> RecoveryState:
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,)), RecoveryState.init())


def recovery_rate(state: RecoveryState) -> Float[Array, ""]:
    """RR = resolved anomalies / detected anomalies; 0 with no anomaly (nothing to recover)."""
    return jnp.where(state.anomalies > 0, state.resolved / jnp.maximum(state.anomalies, 1.0), 0.0)
