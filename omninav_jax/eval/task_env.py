"""The task layer: a brax `Wrapper` over the `WorldEnv` that owns an episode's task.

`TaskEnv.reset_to(key, episode)` starts the world at the episode's house, start pose and event schedule;
`TaskEnv.step(state, command)` scores the agent's `Command` against the ground truth, advances the
subtask, steps the world and keeps the per-episode metrics in `state.metrics["task"]` (a `TaskRecord`)
and the end of the episode in `state.done`. The world knows nothing of tasks; the agent knows nothing of
the ground truth; the rollout (`eval.rollout`) only batches, pools and records.

Success (habitat-lab's ObjectNav v2 rule): the subtask ended by the agent's stop with the base within
SUCCESS_DIST (1 m, xy) of the footprint of one of the subtask's goal instances, and that instance visible
from there (`nav_hit`, `visible`: no success through walls). Pick-and-place (`manipulation`): subtask 0
succeeds when a goal object is in the gripper, subtask 1 when such an object rests on a goal receptacle
(`pickplace_hit`).

How each subtask ended (`TaskRecord.stop_reason`, codes into `metrics.STOP_REASONS`): success; wrong_stop
(the agent stopped, the goal not reached); give_up (the agent ended it without a stop before its step
budget ran out, or abandoned it with the episode); out_of_steps (it never ended, or ended without a stop
on the step its budget ran out: the budget's end is the agent's signal to end it); STOP_UNKNOWN (-1) for
a padding subtask.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from .. import geometry, xla
from ..agent.io import Command, Instruction
from ..sim.env import WorldEnv
from . import metrics, tasks
from .tasks import Episode

PLACE_Z_TOL = 0.05   # m: a placed object rests at its support's top + its half height, within this


@struct.dataclass
class TaskRecord:
    """What the task layer records of one episode, per subtask [S] (padding subtasks stay False / 0).

    ended, stopped (ended by the agent's stop), success [S] bool; steps [S] int32; path_length [S] (m,
    base travel in the plane); start_xy [S, 2]: where each subtask started; end_xy [S, 2]: where it
    ended: the base pose the success check used when the agent ended it, else (the step limit, or the
    episode ended without ending it) the base after its last step (the distance to the goal at its end,
    `d_end`, is measured from there); obj_pos [O, 3]: object positions when the episode ended (a
    relocated target's d0 is measured to where it was); stop_reason [S] int32: how it ended (module
    docstring; metrics.STOP_REASONS, -1 padding); stop_category [S] int32, stop_dist [S] (m): at a stop,
    the category of the true instance nearest where the agent believed its target was (`stop_instance`)
    and the xy distance from the stop's base to that instance's footprint (-1 / NaN without a stop or a
    believed target)."""

    ended: Bool[Array, "s"]
    stopped: Bool[Array, "s"]
    success: Bool[Array, "s"]
    steps: Int[Array, "s"]
    path_length: Float[Array, "s"]
    start_xy: Float[Array, "s 2"]
    end_xy: Float[Array, "s 2"]
    obj_pos: Float[Array, "o 3"]
    stop_reason: Int[Array, "s"]
    stop_category: Int[Array, "s"]
    stop_dist: Float[Array, "s"]


@struct.dataclass
class TaskState:
    """The episode, its current subtask (num_subtasks once all ended), steps taken, and whether it is
    over (every subtask ended, or `num_steps` taken: the record is then frozen)."""

    episode: Episode
    subtask: Int[Array, ""]
    t: Int[Array, ""]
    done: Bool[Array, ""]


class TaskEnv(brax_base.Wrapper):
    """Episodes of `eval.tasks` over a `WorldEnv`. num_steps: the episode's step limit (max_steps per
    subtask x the subtasks of the batch's task); manipulation: score pick-and-place subtasks by the
    objects' state (compiled only for the manipulation agent); max_steps: a subtask's step budget (the
    rollout's, which tells the agent when it is spent; default num_steps), for `stop_reason`.
    view_height: the success rule's view point height (m): the world's head camera (`view_camera`)."""

    def __init__(self, env: WorldEnv, num_steps: int, manipulation: bool = False, max_steps: int | None = None):
        super().__init__(env)
        self.num_steps = num_steps
        self.manipulation = manipulation
        self.max_steps = num_steps if max_steps is None else max_steps
        self.view_height = view_camera(env).height

    def reset(self, rng: jax.Array) -> brax_base.State:
        raise NotImplementedError("TaskEnv starts given episodes (tasks.sample): use reset_to(key, episode)")

    def reset_to(self, key: jax.Array, ep: Episode) -> brax_base.State:
        """The episode at step 0: the world at its start, subtask 0 starting where the base stands."""
        env = self.env
        state = env.reset_to(key, ep.house, ep.start, schedule=ep.schedule)
        S = ep.goal.shape[0]
        z = jnp.zeros(S, bool)
        real = jnp.arange(S) < ep.num_subtasks
        rec = TaskRecord(ended=z, stopped=z, success=z, steps=jnp.zeros(S, jnp.int32), path_length=jnp.zeros(S),
                         start_xy=jnp.zeros((S, 2)).at[0].set(state.obs["base"][:2]), end_xy=jnp.zeros((S, 2)),
                         obj_pos=env.object_positions(state.pipeline_state),
                         stop_reason=jnp.where(real, metrics.OUT_OF_STEPS, metrics.STOP_UNKNOWN).astype(jnp.int32),
                         stop_category=jnp.full(S, -1, jnp.int32), stop_dist=jnp.full(S, jnp.nan, jnp.float32))
        ts = TaskState(episode=ep, subtask=jnp.int32(0), t=jnp.int32(0), done=jnp.bool_(False))
        return state.replace(info={**state.info, "task": ts}, metrics={**state.metrics, "task": rec})

    @staticmethod
    def instruction(state: brax_base.State) -> Instruction:
        """What the robot is told: every subtask's query and their number."""
        ep = state.info["task"].episode
        return Instruction(query=ep.query, num_subtasks=ep.num_subtasks)

    def step(self, state: brax_base.State, command: Command) -> brax_base.State:
        """Score the command's subtask ending, advance the subtask, step the world with its control."""
        env = self.env
        ts, rec = state.info["task"], state.metrics["task"]
        ep, ws = ts.episode, state.info["world"]
        S = ep.goal.shape[0]
        base = state.obs["base"]
        s = jnp.clip(ts.subtask, 0, S - 1)
        obj_pos = env.object_positions(state.pipeline_state)
        live = ~ts.done
        hit = self.goal_reached(ep, ws, obj_pos, base, s, when=command.stop & live)
        ends = command.end_subtask & live
        onehot = (jnp.arange(S) == s) & ends
        nxt = (jnp.arange(S) == s + 1) & ends
        cur = (jnp.arange(S) == ts.subtask) & (ts.subtask < ep.num_subtasks) & live
        rec = rec.replace(ended=rec.ended | onehot, stopped=rec.stopped | (onehot & command.stop),
                          success=rec.success | (onehot & command.stop & hit),
                          steps=rec.steps + cur.astype(jnp.int32),
                          start_xy=jnp.where(nxt[:, None], base[None, :2], rec.start_xy))
        rec = self._stop_record(rec, ep, ws, command, onehot, hit, live, s, base, obj_pos)
        subtask = ts.subtask + command.end_subtask.astype(jnp.int32)
        subtask = jnp.where(command.end_episode, jnp.maximum(subtask, ep.num_subtasks), subtask)
        with jax.named_scope("world_step"):
            nstate = env.step(state.replace(info={**state.info, "world": ws.replace(subtask=subtask)}),
                              command.control)
        moved = jnp.linalg.norm(nstate.obs["base"][:2] - base[:2])
        # the current subtask's end: the checked pose where it ends now, else where the base is after this step
        end_xy = jnp.where(cur[:, None], nstate.obs["base"][None, :2], rec.end_xy)
        rec = rec.replace(path_length=rec.path_length + jnp.where(cur, moved, 0.0),
                          end_xy=jnp.where(onehot[:, None], base[None, :2], end_xy))
        t = ts.t + 1
        done = ts.done | (subtask >= ep.num_subtasks) | (t >= self.num_steps)
        rec = rec.replace(obj_pos=jnp.where(live & done, env.object_positions(nstate.pipeline_state), rec.obj_pos))
        ts = ts.replace(subtask=subtask, t=t, done=done)
        return nstate.replace(info={**nstate.info, "task": ts}, metrics={**nstate.metrics, "task": rec},
                              done=done.astype(jnp.float32))

    def _stop_record(self, rec: TaskRecord, ep: Episode, ws, command: Command, onehot, hit, live, s, base, obj_pos):
        """rec with stop_reason, stop_category and stop_dist of the subtask ending now (onehot [S]) and of
        those the command abandons with the episode (TaskRecord; module docstring); rec.steps counts this step."""
        S = onehot.shape[0]
        out = jnp.where(rec.steps >= self.max_steps, metrics.OUT_OF_STEPS, metrics.GIVE_UP)
        why = jnp.where(command.stop, jnp.where(hit, metrics.SUCCESS, metrics.WRONG_STOP), out)
        idx = jnp.arange(S)
        dropped = command.end_episode & live & (idx > s) & (idx < ep.num_subtasks) & ~rec.ended
        reason = jnp.where(onehot, why, jnp.where(dropped, metrics.GIVE_UP, rec.stop_reason))
        cat, dist = stop_instance(ws.house, ws.present, obj_pos, command.target, base[:2])
        at = onehot & command.stop
        return rec.replace(stop_reason=reason.astype(jnp.int32),
                           stop_category=jnp.where(at, cat, rec.stop_category),
                           stop_dist=jnp.where(at, dist, rec.stop_dist).astype(jnp.float32))

    def goal_reached(self, ep: Episode, ws, obj_pos, base, s, when=True) -> Bool[Array, ""]:
        """Whether subtask s's goal is reached with the base at `base` (module docstring): `nav_hit`,
        or for pick-and-place (`manipulation`) `pickplace_hit`. `when` False gives False for a navigation
        subtask: under vmap only the rows that stop now run the view test (`xla.sparse_cond`; on every row
        it cost 0.9 ms a row and step, 64 rows on 2 CPU cores, against a few ms for a whole agent step)."""
        ops = (ws.house, ws.present, obj_pos, ep.goal[s], base[:2])
        hit = xla.sparse_cond(jnp.asarray(when), lambda o: nav_hit(*o, view_height=self.view_height),
                              lambda o: jnp.bool_(False), ops)
        if self.manipulation:
            hit = jnp.where(ep.task == tasks.PICKPLACE, pickplace_hit(ep, ws, obj_pos, s), hit)
        return hit


def view_camera(env: WorldEnv | None) -> tasks.ViewCamera:
    """The head camera of a `WorldEnv` as the view rules see it (`tasks.ViewCamera.of` its world and head
    image size); the default camera without an env."""
    return tasks.HEAD if env is None else tasks.ViewCamera.of(env.config.world, env.config.head)


def footprints(house, obj_pos):
    """xy boxes (lo, hi) [F + O, 2] of every instance: furniture as built, objects where they are now."""
    lo, hi = boxes(house, obj_pos)
    return lo[:, :2], hi[:, :2]


def boxes(house, obj_pos):
    """3-D boxes (lo, hi) [F + O, 3] of every instance: furniture as built, objects where they are now."""
    return (jnp.concatenate([house.furn_lo, obj_pos - house.obj_half]),
            jnp.concatenate([house.furn_hi, obj_pos + house.obj_half]))


def nav_hit(house, present, obj_pos, goal, xy, view_height: float = tasks.VIEW_HEIGHT) -> Bool[Array, ""]:
    """A navigation subtask's success with the base at xy [2] (goal [F + O] bool): a goal instance (present)
    within SUCCESS_DIST of xy (its footprint) and `visible` from there (the camera at view_height m):
    habitat-lab ObjectNav v2, where the stop must be one of the goal's view points (`tasks.viewpoints`,
    the same rule on the host)."""
    lo, hi = footprints(house, obj_pos)
    near = (geometry.box_distance(xy, lo, hi) <= tasks.SUCCESS_DIST) & jnp.concatenate([house.furn_mask, present])
    return jnp.any(goal & near & visible(house, obj_pos, xy, view_height))


def visible(house, obj_pos, xy, view_height: float = tasks.VIEW_HEIGHT) -> Bool[Array, "n"]:
    """[F + O] bool: whether each instance is visible from view point (xy [2], view_height m), any
    heading: a segment to one of its sample points (`view_targets`) clear of every wall box and of every
    furniture box but its own (`tasks.viewpoints` states the rule; objects never occlude). Fixed shapes:
    [F + O, targets, W + F] slab tests (geometry.segment_hits_box), no loop over boxes."""
    W, F = house.wall_mask.shape[0], house.furn_mask.shape[0]
    lo, hi = boxes(house, obj_pos)
    pts = view_targets(lo, hi, xy)                                                   # [N, P, 3]
    olo = jnp.concatenate([house.wall_lo, house.furn_lo])
    ohi = jnp.concatenate([house.wall_hi, house.furn_hi])
    own = jnp.arange(W + F)[None, :] == W + jnp.arange(lo.shape[0])[:, None]       # [N, W + F]
    use = jnp.concatenate([house.wall_mask, house.furn_mask])[None, :] & ~own
    p0 = jnp.concatenate([xy, jnp.full((1,), view_height, xy.dtype)])
    hits = geometry.segment_hits_box(p0, pts[:, :, None, :], olo, ohi)               # [N, P, W + F]
    return jnp.any(~jnp.any(hits & use[:, None, :], -1), -1)


def stop_instance(house, present, obj_pos, target, xy):
    """(category int32, distance m) at a stop: the true instance (present) whose 3-D box is nearest the
    agent's believed target point target [3] (`io.Command.target`), and the xy distance from the base xy
    [2] to its footprint; (-1, NaN) for a non-finite target. The box, not the footprint: an object's
    centroid lies in its support's footprint too, and the height tells the mug from its table."""
    lo, hi = boxes(house, obj_pos)
    valid = jnp.concatenate([house.furn_mask, present])
    known = jnp.all(jnp.isfinite(target)) & jnp.any(valid)
    d = jnp.where(valid, geometry.box_distance(jnp.where(known, target, 0.0), lo, hi), jnp.inf)
    i = jnp.argmin(d)
    cat = jnp.concatenate([house.furn_category, house.obj_category])[i]
    dist = geometry.box_distance(xy, lo[i, :2], hi[i, :2])
    return jnp.where(known, cat, -1).astype(jnp.int32), jnp.where(known, dist, jnp.nan)


def view_targets(lo, hi, xy) -> Float[Array, "n p 3"]:
    """Sample points [N, 2 * len(tasks.VIEW_TARGETS), 3] of boxes [N, 3] seen from xy [2]: at each
    VIEW_TARGETS fraction of the height, the box's xy centre and its xy point nearest xy (as
    `tasks.view_targets` on the host)."""
    z = lo[:, None, 2] + jnp.asarray(tasks.VIEW_TARGETS, lo.dtype)[None, :] * (hi[:, None, 2] - lo[:, None, 2])
    P = z.shape[1]
    pts = [jnp.concatenate([jnp.broadcast_to(q[:, None, :], (q.shape[0], P, 2)), z[..., None]], -1)
           for q in ((lo[:, :2] + hi[:, :2]) / 2, jnp.clip(xy, lo[:, :2], hi[:, :2]))]
    return jnp.concatenate(pts, 1)


def pickplace_hit(ep: Episode, ws, obj_pos, s) -> Bool[Array, ""]:
    """Ground truth of a pick-and-place subtask that ends now: subtask 0 (pick): a goal object of
    subtask 0 is in the gripper; subtask 1 (place): such an object is out of the gripper, present, with
    its centre over the top of a goal receptacle of subtask 1 (xy inside its footprint) and resting on
    it (height = top + half height, within PLACE_Z_TOL)."""
    h = ws.house
    F = h.furn_mask.shape[0]
    obj_goal = ep.goal[0, F:]
    rec_goal = ep.goal[1, :F] & h.furn_mask
    n_obj = obj_goal.shape[0]
    held = ws.held
    picked = (held >= 0) & obj_goal[jnp.clip(held, 0, n_obj - 1)]
    xy, z = obj_pos[:, None, :2], obj_pos[:, None, 2]
    over = jnp.all((xy >= h.furn_lo[None, :, :2]) & (xy <= h.furn_hi[None, :, :2]), -1)        # [O, F]
    rest = jnp.abs(z - h.obj_half[:, None, 2] - h.furn_hi[None, :, 2]) <= PLACE_Z_TOL
    on = jnp.any(over & rest & rec_goal[None, :], -1)
    placed = jnp.any(obj_goal & on & ws.present & (jnp.arange(n_obj) != held))
    return jnp.where(s == 0, picked, placed)
