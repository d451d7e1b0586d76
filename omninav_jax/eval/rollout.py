"""Batched rollouts: a whole episode is one `lax.scan` of (perceive → agent step → world step); the scan is
vmapped over rows (one row = one method's params and one episode) and the row batch is sharded over all
local devices with `jax.sharding` (a 1-D mesh over the batch axis; XLA partitions the program, the only
communication is gathering the per-row records).

Common random numbers: an episode's key depends on the episode only, so every method meets the same
sensor noise and detector draws, and a row gives the same record alone or batched with other methods.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..agent import policy
from ..agent.params import AgentConfig, AgentParams
from ..sim import perception as per
from ..sim.camera import Image
from ..sim.env import WorldEnv
from . import tasks
from .tasks import Episode


@struct.dataclass
class Record:
    """What one episode leaves, per subtask [S] (padding subtasks stay False / 0)."""

    ended: jax.Array          # bool [S]
    stopped: jax.Array        # bool [S]: the agent stopped (did not give up or run out of steps)
    success: jax.Array        # bool [S]
    steps: jax.Array          # int32 [S]
    path_length: jax.Array    # float32 [S] (m)
    start_xy: jax.Array       # float32 [S, 2]: where the subtask started
    obj_pos: jax.Array        # float32 [O, 3]: object positions at the end (d0 of a relocated target)
    overflow: jax.Array       # bool: memory capacity ran out


@dataclasses.dataclass(frozen=True, eq=False)
class Rollout:
    """Everything static about a run: the env (with its house bank), agent config, perception models,
    steps per subtask. `run(episodes, params, keys)` takes rows on the leading axis."""

    env: WorldEnv
    config: AgentConfig
    ctx: policy.Context
    perception: per.PerceptionParams
    captions: per.CaptionTable
    max_steps: int
    num_steps: int             # scan length: max_steps x the most subtasks of the batch's task
    trace: bool = False        # also return per-step traces (base, mode, goal, ...) for pictures and debugging

    def episode(self, ep: Episode, params: AgentParams, key) -> Record:
        env, cfg = self.env, self.config
        S = ep.goal.shape[0]
        detector = per.SimDetector(max_detections=cfg.memory.max_new_per_frame)
        captioner = per.SimCaptioner(self.captions)
        vlm_model = per.SimVLM(max_nodes=cfg.search.max_subgraph)
        k_reset, k_run = jax.random.split(key)
        es = env.reset_to(k_reset, ep.house, ep.start, schedule=ep.schedule)
        base0 = es.obs["base"]
        ag = policy.init(cfg, base0)
        z = jnp.zeros(S, bool)
        rec = Record(ended=z, stopped=z, success=z, steps=jnp.zeros(S, jnp.int32), path_length=jnp.zeros(S),
                     start_xy=jnp.zeros((S, 2)).at[0].set(base0[:2]), obj_pos=env.object_positions(es.pipeline_state),
                     overflow=jnp.bool_(False))

        def body(carry, k):
            es, ag, rec = carry
            k_per, k_ag = jax.random.split(k)
            obs, ws = es.obs, es.info["world"]
            truth = per.Truth.from_house(ws.house, ws.present)
            image = Image(depth=obs["depth"], geom=obs["instance"], instance=obs["instance"],
                          category=obs["category"], rgb=jnp.zeros(obs["depth"].shape + (3,)), pose=obs["camera"],
                          camera=env.head_camera)
            dets, _ = per.perceive(k_per, image, truth, self.perception, detector, captioner)
            vlm = lambda kk, mask: vlm_model(kk, mask, image, truth, self.perception)
            base = obs["base"]
            s_now = ag.subtask
            ag, action, info = policy.step(ag, image.frame(), dets, vlm, base, ep.query, ep.num_subtasks,
                                           ag.t_sub >= self.max_steps - 1, k_ag, params, cfg, self.ctx)
            # Success of the subtask that ended (habitat-lab: stopped within SUCCESS_DIST of a goal).
            obj = env.object_positions(es.pipeline_state)
            lo, hi = _footprints(ws.house, obj)
            s = jnp.clip(info["ended_subtask"], 0, S - 1)
            d = _box_distance(base[:2], lo, hi)
            hit = jnp.any(ep.goal[s] & (d <= tasks.SUCCESS_DIST) & jnp.concatenate([ws.house.furn_mask, ws.present]))
            onehot = (jnp.arange(S) == s) & info["ended"]
            nxt = (jnp.arange(S) == s + 1) & info["ended"]
            active = (s_now < ep.num_subtasks)
            cur = (jnp.arange(S) == s_now) & active
            rec = rec.replace(ended=rec.ended | onehot, stopped=rec.stopped | (onehot & info["stopped"]),
                              success=rec.success | (onehot & info["stopped"] & hit),
                              steps=rec.steps + cur.astype(jnp.int32),
                              start_xy=jnp.where(nxt[:, None], base[None, :2], rec.start_xy))
            ws = ws.replace(subtask=ag.subtask)
            es2 = env.step(es.replace(info={**es.info, "world": ws}), action)
            moved = jnp.linalg.norm(es2.obs["base"][:2] - base[:2])
            rec = rec.replace(path_length=rec.path_length + jnp.where(cur, moved, 0.0),
                              overflow=rec.overflow | ag.overflow)
            out = None
            if self.trace:
                out = dict(base=base, action=action, subtask=s_now, mode=info["mode"], goal=info["goal"], waypoint=info["waypoint"],
                           cand=info["cand"], exhausted=info["exhausted"], s_best=info["s_best"],
                           stopped=info["stopped"], ended=info["ended"], detections=jnp.sum(dets.valid),
                           instances=jnp.sum(ag.memory.objects.instances.valid), inst_px=jnp.sum(obs["instance"] >= 0))
            return (es2, ag, rec), out

        (es, ag, rec), tr = jax.lax.scan(body, (es, ag, rec), jax.random.split(k_run, self.num_steps))
        rec = rec.replace(obj_pos=env.object_positions(es.pipeline_state))
        return (rec, tr, ag) if self.trace else rec

    def compiled(self, rows: int):
        """The jitted, vmapped, sharded program for `rows` rows (a multiple of the device count)."""
        devices = np.array(jax.devices())
        if rows % len(devices):
            raise ValueError(f"{rows} rows do not split over {len(devices)} devices")
        sh = NamedSharding(Mesh(devices, ("batch",)), PartitionSpec("batch"))
        fn = jax.vmap(self.episode)
        return jax.jit(fn, in_shardings=(sh, sh, sh), out_shardings=sh)


def _footprints(house, obj_pos):
    lo = jnp.concatenate([house.furn_lo[:, :2], obj_pos[:, :2] - house.obj_half[:, :2]])
    hi = jnp.concatenate([house.furn_hi[:, :2], obj_pos[:, :2] + house.obj_half[:, :2]])
    return lo, hi


def _box_distance(xy, lo, hi):
    d = jnp.maximum(jnp.maximum(lo - xy, xy - hi), 0.0)
    return jnp.sqrt(jnp.sum(d * d, -1))
