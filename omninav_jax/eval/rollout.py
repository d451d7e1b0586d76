"""Batched rollouts: a whole episode is one `lax.scan` of (perceive → agent step → world step); the scan is
vmapped over rows (one row = one method's params and one episode) and the row batch is sharded over all
local devices with `jax.sharding` (a 1-D mesh over the batch axis; XLA partitions the program, the only
communication is gathering the per-row records).

Common random numbers: an episode's key depends on the episode only, so every method meets the same
sensor noise and detector draws, and a row gets the same draws alone or batched with other methods. Its
floats need not be the same bits: XLA vectorises a program per batch shape, and on the CPU one row traced
in programs of 6 and of 8 rows differed by ~2e-6 m from step 1 (experiments/counterfactual.py, measured
2026-12-24), enough for a long episode to take another branch later; compare rows at one batch shape.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .. import xla
from ..agent import policy
from ..agent.io import Observation
from ..agent.params import AgentConfig, AgentParams
from ..memory import progress_map
from ..sim import perception as per
from ..sim.camera import Image
from ..sim.env import WorldEnv
from . import metrics, tasks
from .task_env import TaskEnv
from .tasks import Episode


@struct.dataclass
class Record:
    """What one episode leaves, per subtask [S] (padding subtasks stay False / 0): the task layer's
    `TaskRecord` fields (ended, stopped, success, steps, path_length, start_xy, end_xy, obj_pos, stop_reason,
    stop_category, stop_dist) and the agent's
    own account and the static capacities: overflow (any capacity ran out: capacity != 0), capacity (which:
    a bitmask over metrics.CAPACITY_FLAGS, OR-ed over the episode's steps) and, for the manipulation agent,
    the stage flags of
    the episode's skills OR-ed (policy.STAGES; `placed` also needs the true outcome), the recovery
    counts of the whole task, the agent's failure account (pp_cause, pp_started, pp_replanned, pp_fatal:
    `state.ManipTrack`'s cause, started, replanned, fatal) and pp_reason, how a pick-and-place episode
    ended (`pickplace_reason`; metrics.PP_REASONS, PP_UNKNOWN for the other tasks) (False / 0 / -1 for the
    navigation agent)."""

    ended: jax.Array          # bool [S]
    stopped: jax.Array        # bool [S]: the agent stopped (did not give up or run out of steps)
    success: jax.Array        # bool [S]
    steps: jax.Array          # int32 [S]
    path_length: jax.Array    # float32 [S] (m)
    start_xy: jax.Array       # float32 [S, 2]: where the subtask started
    end_xy: jax.Array         # float32 [S, 2]: where it ended (TaskRecord; d_end is measured from there)
    obj_pos: jax.Array        # float32 [O, 3]: object positions at the end (d0 of a relocated target)
    stop_reason: jax.Array    # int32 [S]: metrics.STOP_REASONS code, -1 padding (TaskRecord)
    stop_category: jax.Array  # int32 [S]: at a stop, the true category where the agent believed its target (-1)
    stop_dist: jax.Array      # float32 [S]: m, from the stop's base to that instance's footprint (NaN)
    overflow: jax.Array       # bool: some static capacity ran out (capacity != 0)
    capacity: jax.Array = 0   # int32 bitmask over metrics.CAPACITY_FLAGS
    align_reached: jax.Array = False
    aligned: jax.Array = False
    grasp_reached: jax.Array = False
    grasped: jax.Array = False
    place_reached: jax.Array = False
    placed: jax.Array = False
    anomalies: jax.Array = 0.0
    resolved: jax.Array = 0.0
    pp_cause: jax.Array = -1
    pp_started: jax.Array = None      # bool [2]
    pp_replanned: jax.Array = False
    pp_fatal: jax.Array = False
    pp_reason: jax.Array = -1


def capacity_bits(memory, camera_rays, house, detections, subgraph, geodesic) -> jax.Array:
    """The bitmask (int32) of metrics.CAPACITY_FLAGS from one step's flags, in that order: the agent's
    memory (instances, voxels, regions, rays, dropped detections), the head camera's culling pools, the
    house generator's capacities, the detector's slots (more instances detected than it reports), the
    confirmation's subgraphs (memory or VLM graph cut to max_subgraph), the search's geodesic passes
    (SearchConfig.max_passes reached before the field settled)."""
    flags = (memory, camera_rays, house, detections, subgraph, geodesic)
    return sum(jnp.asarray(f, bool).astype(jnp.int32) << k for k, f in enumerate(flags))


@struct.dataclass
class Slot:
    """One episode in progress: the task env's state (world, task, record), the agent's state and its own
    account (`agent_record`: overflow and the manipulation fields of Record), the per-step keys."""

    es: object                # brax State of the TaskEnv
    ag: policy.AgentState
    agent_record: dict
    keys: jax.Array           # [num_steps, 2]: step t uses keys[t] (common random numbers, however split)

    @property
    def t(self) -> jax.Array:
        """int32: steps taken."""
        return self.es.info["task"].t

    @property
    def done(self) -> jax.Array:
        """bool: every subtask ended, or num_steps taken."""
        return self.es.info["task"].done


@dataclasses.dataclass(frozen=True, eq=False)
class Rollout:
    """Everything static about a run: the world env (with its house bank), agent config, perception
    models, steps per subtask. `run(episodes, params, keys)` takes rows on the leading axis."""

    env: WorldEnv
    config: AgentConfig
    ctx: policy.Context
    perception: per.PerceptionParams
    captions: per.CaptionTable
    max_steps: int
    num_steps: int             # scan length: max_steps x the most subtasks of the batch's task
    trace: bool = False        # also return per-step traces (base, mode, goal, ...) for pictures and debugging

    @functools.cached_property
    def task_env(self) -> TaskEnv:
        return TaskEnv(self.env, self.num_steps, manipulation=self.config.manipulation, max_steps=self.max_steps)

    def start(self, ep: Episode, params: AgentParams, key) -> Slot:
        """An episode at step 0: the world reset to its start, a fresh agent, an empty record."""
        k_reset, k_run = jax.random.split(key)
        es = self.task_env.reset_to(k_reset, ep)
        ag = policy.init(self.config, es.obs["base"])
        return Slot(es=es, ag=ag, agent_record=dict(_manip_record(ag), overflow=jnp.bool_(False),
                                                    capacity=jnp.int32(0)),
                    keys=jax.random.split(k_run, self.num_steps))

    def step(self, slot: Slot, ep: Episode, params: AgentParams):
        """One closed-loop step (sense -> agent -> task and world) of an episode: (slot, trace of the step
        or None). Once every subtask has ended (or the scan length is reached) the slot is `done` and its
        record is frozen, so stepping a finished episode further changes nothing the results read."""
        cfg = self.config
        es, ag = slot.es, slot.ag
        k_per, k_ag = jax.random.split(slot.keys[jnp.minimum(slot.t, self.num_steps - 1)])
        obs, raw, vlm = self.sense(k_per, es)
        ag, command, info = policy.step(ag, obs, self.task_env.instruction(es), vlm, ag.nav.t_sub >= self.max_steps - 1,
                                        k_ag, params, cfg, self.ctx)
        live = ~slot.done
        es2 = self.task_env.step(es, command)
        cap = slot.agent_record["capacity"] | capacity_bits(ag.overflow, es.obs["ray_overflow"],
                                                            es.info["world"].house.overflow, raw.overflow,
                                                            info["subgraph_overflow"], info["geodesic_overflow"])
        mine = dict(_manip_record(ag), overflow=cap != 0, capacity=cap)
        agent_record = jax.tree.map(lambda new, old: jnp.where(live, new, old), mine, slot.agent_record)
        out = None
        if self.trace:
            wobs = es.obs
            out = dict(base=obs.base, action=command.control, subtask=es.info["task"].subtask, mode=info["mode"],
                       goal=info["goal"], waypoint=info["waypoint"], cand=info["cand"], exhausted=info["exhausted"],
                       s_best=info["s_best"], stopped=info["stopped"], ended=info["ended"],
                       detections=jnp.sum(obs.detections.valid), instances=jnp.sum(ag.memory.objects.instances.valid),
                       inst_px=jnp.sum(wobs["instance"] >= 0), manip_phase=info.get("manip_phase", jnp.int32(-1)),
                       held=wobs["held"], **_trace_goals(ep, wobs, raw),
                       **_trace_maps(ag, info, params, es2.info["events"]))
        return Slot(es=es2, ag=ag, agent_record=agent_record, keys=slot.keys), out

    def sense(self, key, es):
        """The robot's observation of the world state `es` (the agent's only input from the world): the
        head frame, the simulated perception stack's detections, the base pose, the arm joints and the
        finger encoder (not the world's held slot: the agent infers a hold, `agent.gripper`); with the perception's raw detections (ground truth, for traces) and the VLM as the
        robot asks it: `vlm(key, candidate_mask [h, w]) -> LocalGraph`."""
        cfg = self.config
        detector = per.SimDetector(max_detections=cfg.memory.max_new_per_frame)
        captioner = per.SimCaptioner(self.captions)
        vlm_model = per.SimVLM(max_nodes=cfg.search.max_subgraph)
        obs, ws = es.obs, es.info["world"]
        truth = per.Truth.from_house(ws.house, ws.present)
        image = Image(depth=obs["depth"], geom=obs["instance"], instance=obs["instance"],
                      category=obs["category"], rgb=jnp.zeros(obs["depth"].shape + (3,)), pose=obs["camera"],
                      camera=self.env.head_camera)
        dets, raw = per.perceive(key, image, truth, self.perception, detector, captioner)
        vlm = lambda kk, mask: vlm_model(kk, mask, image, truth, self.perception)
        robot = Observation(frame=image.frame(), detections=dets, base=obs["base"], arm_qpos=obs["arm_qpos"],
                            gripper=obs["gripper"])
        return robot, raw, vlm

    def finish(self, slot: Slot, ep: Episode) -> Record:
        """The record of a slot (final once `slot.done`)."""
        tr = slot.es.metrics["task"]
        rec = Record(**{f.name: getattr(tr, f.name) for f in dataclasses.fields(tr)}, **slot.agent_record)
        if self.config.manipulation:
            # `placed` is the ground truth (the object rests on a goal receptacle when the place ended:
            # success of subtask 1); the skill's own flag only sees its gripper near the place point.
            rec = rec.replace(placed=rec.placed & jnp.where(ep.task == tasks.PICKPLACE, rec.success[1], True))
            rec = rec.replace(pp_reason=jnp.where(ep.task == tasks.PICKPLACE, pickplace_reason(rec),
                                                  metrics.PP_UNKNOWN).astype(jnp.int32))
        else:
            rec = rec.replace(pp_reason=jnp.int32(metrics.PP_UNKNOWN))
        return rec

    def episode(self, ep: Episode, params: AgentParams, key) -> Record:
        """A whole episode: `num_steps` steps from the start (with `trace`: (record, traces, agent state))."""
        slot = xla.batch_empty(self.start(ep, params, key))
        slot, tr = jax.lax.scan(lambda s, _: self.step(s, ep, params), slot, None, length=self.num_steps)
        rec = self.finish(slot, ep)
        return (rec, tr, slot.ag) if self.trace else rec

    def advance(self, slot: Slot, ep: Episode, params: AgentParams, key, fresh, steps: int):
        """The episode pool's step: a slot marked `fresh` starts episode (`ep`, `key`) anew, then every
        slot runs `steps` steps. Returns (slot, record). A row's record is the same as `episode` gives it,
        however its steps are split into calls."""
        new = self.start(ep, params, key)
        slot = xla.batch_empty(jax.tree.map(lambda a, b: jnp.where(fresh, a, b), new, slot))
        slot, _ = jax.lax.scan(lambda s, _: self.step(s, ep, params), slot, None, length=steps)
        return slot, self.finish(slot, ep)

    def digest(self) -> str:
        """A digest of everything the compiled programs are built from: the static configs and the bytes of
        every array closed over (house bank, world params, context, perception params, caption embeddings).
        Rollouts with equal digests compile the same programs (`eval.run` shares one episode pool)."""
        trees = (self.env.bank, self.env.params, self.ctx, self.perception, self.captions)
        h = hashlib.sha256(repr((self.config, self.env.config, self.max_steps, self.num_steps, self.trace,
                                 jax.tree.structure(trees))).encode())
        for leaf in jax.tree.leaves(trees):
            a = np.asarray(leaf)
            h.update(repr((a.dtype.str, a.shape)).encode() + a.tobytes())
        return h.hexdigest()

    def _sharded(self, rows: int):
        """(this rollout with its constants replicated over the devices, the batch-axis sharding)."""
        devices = np.array(jax.devices())
        if rows % len(devices):
            raise ValueError(f"{rows} rows do not split over {len(devices)} devices")
        mesh = Mesh(devices, ("batch",))
        sh = NamedSharding(mesh, PartitionSpec("batch"))
        # Constants the program closes over (the house bank, the MJX model from mjx.put_model, tables) sit
        # on the first device; XLA needs them on every device of the mesh, so replicate them once.
        rep = NamedSharding(mesh, PartitionSpec())
        this = dataclasses.replace(self, env=self.env.placed(rep), ctx=_replicate(self.ctx, rep),
                                   perception=_replicate(self.perception, rep), captions=_replicate(self.captions, rep))
        return this, sh

    def compiled(self, rows: int):
        """The jitted, vmapped, sharded whole-episode program for `rows` rows (a multiple of the device
        count): fn(episodes, params, keys) -> Record."""
        this, sh = self._sharded(rows)
        return batch_program(jax.jit(jax.vmap(this.episode), in_shardings=(sh, sh, sh), out_shardings=sh), sh)

    def pool(self, rows: int, steps: int) -> "Pool":
        """The episode pool for `rows` slots (a multiple of the device count), `steps` steps a call."""
        this, sh = self._sharded(rows)
        fn = jax.jit(jax.vmap(functools.partial(this.advance, steps=steps)), in_shardings=(sh,) * 5,
                     out_shardings=sh, donate_argnums=0)
        return Pool(this, fn, sh, rows, steps)


@dataclasses.dataclass
class Pool:
    """A fixed number of row slots stepped together, each refilled with the next row as soon as its episode
    ends, so no slot idles through the rest of the longest episode of a batch (the whole-episode program
    steps every row `num_steps` times). Slot states stay on the devices between calls; each call's
    records and done flags come back to the host (every process, multi-host).

    pool.advance(ep, params, keys, fresh) -> (Record, done) as NumPy, [rows] each: slots with `fresh`
    start rows (ep, params, keys) anew, the others go on (their rows must be passed again: the step reads
    the episode and the params), then every slot takes `steps` steps. Under vmap the start is computed
    for every slot and selected where fresh: about one step's cost per call."""

    rollout: Rollout
    fn: object
    sharding: NamedSharding
    rows: int
    steps: int
    slots: object = None

    def advance(self, ep, params, keys, fresh):
        put = functools.partial(_put, sharding=self.sharding)
        args = jax.tree.map(put, (ep, params, keys, np.asarray(fresh, bool)))
        if self.slots is None:         # zeros of the slots' shapes (every slot starts fresh on the first call)
            shapes = jax.eval_shape(jax.vmap(self.rollout.start), *args[:3])
            self.slots = jax.jit(lambda: jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes),
                                 out_shardings=self.sharding)()
        self.slots, rec = self.fn(self.slots, *args)
        return _gather((rec, self.slots.done))


TRACE_FRONTIERS = 16   # best-scored frontier cells kept per step in a trace


def _trace_goals(ep: Episode, obs: dict, raw: per.RawDetections) -> dict:
    """Whether each subtask's goal was in view this step ([S] each): goal_px, the head image's pixels
    with valid depth on a goal instance; goal_detected, whether a detection's ground truth is one (the
    memory still drops detections of fewer than min_detection_points pixels)."""
    inst = jnp.where(obs["depth"] > 0, obs["instance"], -1).ravel()
    on_goal = ep.goal[:, jnp.maximum(inst, 0)] & (inst >= 0)                     # [S, pixels]
    hit = ep.goal[:, jnp.maximum(raw.instance, 0)] & (raw.instance >= 0) & raw.valid
    return dict(goal_px=on_goal.sum(-1).astype(jnp.int32), goal_detected=hit.any(-1))


def _trace_maps(ag: policy.AgentState, info: dict, params: AgentParams, ev: dict) -> dict:
    """Per-step maps of a traced rollout, compactly (eval.viz draws them): the progress map (int8),
    occupancy, the cell -> region map (int8), the region posterior, the frontier mask and the
    TRACE_FRONTIERS best-scored frontier cells, the instances (xy, belief, category, validity, stored
    points) and this frame's persistence filter on the slots of the step before (counts n_s, n_e, n_o;
    whether it ran), and the world's events of the step."""
    mem, m = ag.memory, info["maps"]
    inst = mem.objects.instances
    fs = m["frontier_score"]
    flat = jnp.where(m["frontier"], fs, -jnp.inf).reshape(-1)
    top, idx = jax.lax.top_k(flat, TRACE_FRONTIERS)
    cells = jnp.stack(jnp.unravel_index(idx, fs.shape), -1).astype(jnp.int16)
    return dict(progress=mem.progress.state, occupied=progress_map.occupied(mem.progress, params.memory),
                cell_region=m["cell_region"].astype(jnp.int8), posterior=info["posterior"],
                frontier=m["frontier"], frontier_cells=cells, frontier_scores=top,
                inst_xy=inst.centroid[:, :2], inst_belief=inst.belief, inst_category=inst.category,
                inst_valid=inst.valid, inst_points=jnp.sum(inst.point_valid, -1).astype(jnp.int16),
                inst_counts=m["persistence_counts"].astype(jnp.int16), inst_checked=m["persistence_checked"],
                events=ev)


def _manip_record(ag: policy.AgentState) -> dict:
    """The Record's pick-and-place fields from the agent state (zeros without the manipulation agent)."""
    if ag.manip is None:
        f, z = jnp.bool_(False), jnp.float32(0.0)
        return {**{k: f for k in policy.STAGES}, "anomalies": z, "resolved": z, "pp_cause": jnp.int32(-1),
                "pp_started": jnp.zeros(2, bool), "pp_replanned": f, "pp_fatal": f}
    t = ag.manip
    out = {k: t.stages[i] for i, k in enumerate(policy.STAGES)}
    return dict(out, anomalies=t.ms.rec.anomalies, resolved=t.ms.rec.resolved, pp_cause=t.cause,
                pp_started=t.started, pp_replanned=t.replanned, pp_fatal=t.fatal)


# the skill's failure causes (manipulate.CAUSE_NAMES order) as pick-and-place reasons
_CAUSE_REASON = (metrics.PP_ALIGN_FAILED, metrics.PP_GRASP_MISSED, metrics.PP_SLIPPED, metrics.PP_PLACE_FAILED,
                 metrics.PP_TARGET_LOST)


def pickplace_reason(rec: Record) -> jax.Array:
    """How a pick-and-place episode ended (int32, metrics.PP_REASONS; the rule is metrics' module
    docstring, "Pick-and-place reasons"), from its task record (success, stopped of subtasks 0 / 1) and
    the agent's failure account (pp_cause, pp_started, pp_replanned, pp_fatal). The failing subtask s is
    the pick unless it succeeded."""
    s = jnp.where(rec.success[0], 1, 0)
    cause = jnp.asarray(_CAUSE_REASON, jnp.int32)[jnp.clip(rec.pp_cause, 0, len(_CAUSE_REASON) - 1)]
    cause = jnp.where(rec.pp_cause >= 0, cause, metrics.PP_OUT_OF_STEPS)
    never = jnp.where(s == 0, metrics.PP_NOT_FOUND, metrics.PP_RECEPTACLE_NOT_FOUND)
    return jnp.select(
        [rec.success[1], rec.stopped[s] & (s == 0), rec.stopped[s], rec.pp_fatal, rec.pp_replanned,
         ~rec.pp_started[s]],
        [metrics.PP_SUCCESS, metrics.PP_WRONG_OBJECT, metrics.PP_PLACE_FAILED, cause, metrics.PP_REPLAN_EXHAUSTED,
         never], metrics.PP_OUT_OF_STEPS).astype(jnp.int32)


def batch_program(fn, sharding: NamedSharding):
    """`fn` (jitted, batch axis sharded by `sharding`) as a function of host arrays of the whole batch.

    One process (one host): `fn` itself; jit places the host arrays. Several processes
    (`jax.distributed.initialize`, the mesh spans every host's devices): each process is given the whole
    batch (rows are cheap to rebuild from the config, so every process builds the same ones), hands each
    of its own devices that device's rows (`jax.make_array_from_callback`), and gets back the whole
    output gathered to every process as NumPy (`process_allgather`): the only communication."""
    if jax.process_count() == 1:
        return fn

    def call(*args):
        return _gather(fn(*jax.tree.map(lambda x: _put(x, sharding), args)))

    return call


def _put(x, sharding: NamedSharding):
    """A host array of the whole batch as a global array (one process: jit places it itself)."""
    if jax.process_count() == 1:
        return x
    a = np.asarray(x)
    return jax.make_array_from_callback(a.shape, sharding, lambda i: a[i])


def _gather(tree):
    """Global arrays of the batch as NumPy on every process."""
    if jax.process_count() == 1:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def _replicate(tree, sharding):
    return jax.tree.map(lambda x: jax.device_put(x, sharding) if isinstance(x, jax.Array) else x, tree)
