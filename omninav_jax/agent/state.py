"""The agent's state and its typed stage outputs: modes, `AgentState`, `NavDecision`, the run's `Context`.

Modes (`MODE_NAMES`): EXPLORE (go to the chosen frontier), APPROACH (go to a candidate), VERIFY (face
and watch it, then stop or reject it), DONE (every subtask ended), MANIP (the pick-and-place skill
runs; the manipulation agent only). The transitions are in `policy.pursuit_mode` and the subtask
bookkeeping (`policy` module docstring).
"""
from __future__ import annotations

from flax import struct
from jaxtyping import Array, Bool, Float, Int

from ..interact.robot import ArmChain
from ..interact.shell import Shell
from ..memory.step import MemoryState
from ..search.step import SearchState
from . import manipulate

EXPLORE, APPROACH, VERIFY, DONE, MANIP = 0, 1, 2, 3, 4
MODE_NAMES = ("explore", "approach", "verify", "done", "manip")
# The pick-and-place skill's stage flags, in the order `ManipTrack.stages` keeps them.
STAGES = ("align_reached", "aligned", "grasp_reached", "grasped", "place_reached", "placed")
PICK_SUBTASK, PLACE_SUBTASK = 0, 1


@struct.dataclass
class Context:
    """Constants of a run: the co-occurrence table q [K, K] and the arm's rest pose [6]; for the
    manipulation agent (AgentConfig.manipulation) also the arm chain (`interact.robot.chain_for`)
    and the reachability shell (`interact.shell_store.get_shell`), None otherwise."""

    cooccurrence: Float[Array, "k k"]
    arm_home: Float[Array, "6"]
    chain: ArmChain | None = None
    shell: Shell | None = None


@struct.dataclass
class ManipTrack:
    """The manipulation agent's state (AgentConfig.manipulation only).

    ms: the skill's state (inert, phase DONE, between skills); its `rec` (the task's recovery state) is
    threaded from skill to skill, so rec.anomalies / rec.resolved count the whole episode. target: the
    skill's target (pick: the candidate's last perceived centroid; place: the place point). held_half:
    half height (m) of the picked instance's memory box, for the place height. stages: the stage flags
    of every skill run in the episode, OR-ed (order `STAGES`). closed: consecutive steps the gripper was
    commanded closed (`gripper.closed_steps`, for `gripper.holds`). The episode's failure account (the
    record's pick-and-place reason, eval/rollout.py): cause, the last failure's cause
    (manipulate.CAUSE_NAMES; SLIPPED also for a place started with nothing in the gripper after a
    successful grasp; NO_CAUSE);
    started [2]: a pick / place skill started; replanned: the last failure was answered by a task replan
    and no skill started since; fatal: the episode ended on a failure (the skill's terminate, or a place
    with nothing to place after a successful grasp)."""

    ms: manipulate.ManipState
    target: Float[Array, "3"]
    held_half: Float[Array, ""]
    stages: Bool[Array, "6"]
    closed: Int[Array, ""]
    cause: Int[Array, ""]
    started: Bool[Array, "2"]
    replanned: Bool[Array, ""]
    fatal: Bool[Array, ""]


@struct.dataclass
class NavState:
    """The navigation controller's counters: verify (frames the candidate was watched), turned (rad turned
    in place with nothing to do), backoff (steps left of backing off), spin (rad left of the initial
    look-around), anchor [2] (base xy at the last stuck check), t_sub (steps in the current subtask)."""

    verify: Float[Array, ""]
    turned: Float[Array, ""]
    backoff: Float[Array, ""]
    spin: Float[Array, ""]
    anchor: Float[Array, "2"]
    t_sub: Int[Array, ""]


@struct.dataclass
class AgentState:
    """memory: the memory factor's state; search: the search factor's (`search.step.SearchState`); nav:
    the controller's `NavState`; mode, subtask; cand / cand_uid: the memory slot pursued (-1 none) and its
    uid (a reused slot is another instance); overflow: a capacity ran out at some step; manip: the
    manipulation agent's `ManipTrack` (None otherwise)."""

    memory: MemoryState
    search: SearchState
    nav: NavState
    mode: Int[Array, ""]
    subtask: Int[Array, ""]
    cand: Int[Array, ""]
    cand_uid: Int[Array, ""]
    overflow: Bool[Array, ""]
    manip: ManipTrack | None = None


@struct.dataclass
class NavDecision:
    """What the navigation stages decide in one step, before the subtask's bookkeeping.

    mode (EXPLORE / APPROACH / VERIFY; DONE kept), cand / cand_uid (the slot pursued, -1 none), stop (a
    verified stop, or OmniNav*'s arrival), give_up (turned in place give_up_turns times with nothing to
    do), goal [2] (the cell driven to), waypoint [2], vx, wz (the base command); and the state it leaves:
    search (`SearchState`: blocked, rejected, the VLM cache, goal = the frontier cell chosen) and nav
    (`NavState`), before the subtask's bookkeeping resets them."""

    mode: Int[Array, ""]
    cand: Int[Array, ""]
    cand_uid: Int[Array, ""]
    stop: Bool[Array, ""]
    give_up: Bool[Array, ""]
    goal: Int[Array, "2"]
    waypoint: Int[Array, "2"]
    vx: Float[Array, ""]
    wz: Float[Array, ""]
    search: SearchState
    nav: NavState
