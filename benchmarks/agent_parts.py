"""Where a closed-loop step spends its time: each stage of the OmniNav loop jitted and vmapped alone over a
batch of mid-episode agent states (taken from a real rollout), so the table shows which stage to speed up.

    python benchmarks/agent_parts.py [--batch 64] [--warm 40] [--width 64 --height 48] [--record]

Stages: perceive (simulated detector + captioner on the head image), memory.update, planning map +
geodesic field, region posterior + frontier scores, confirmation scores, path extraction (waypoint),
the whole policy.step, and the world step (physics + head render). A stage's loops (geodesic sweeps,
path descent) run as many iterations as the states need, so the states come from `--warm` steps of a
real episode rather than a fresh memory.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, record, table  # noqa: E402

from omninav_jax.agent.io import Instruction, Observation
from omninav_jax.agent import nav, policy  # noqa: E402
from omninav_jax.eval import config as cfg_mod  # noqa: E402
from omninav_jax.eval import run as run_mod  # noqa: E402
from omninav_jax.memory import instances, persistence, progress_map, scene_graph  # noqa: E402
from omninav_jax.memory import step as memory_step  # noqa: E402
from omninav_jax.search import frontier, geodesic  # noqa: E402
from omninav_jax.search import step as search_step  # noqa: E402
from omninav_jax.sim import perception as per  # noqa: E402
from omninav_jax.sim.camera import Image  # noqa: E402
from omninav_jax.text.embedding import hash_encode  # noqa: E402


def _time(fn, *args, repeats=3):
    out = fn(*args)
    jax.block_until_ready(out)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--warm", type=int, default=40, help="rollout steps before the states are taken")
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--height", type=int, default=48)
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args(argv)
    b = a.batch
    config = cfg_mod.validate({"name": "parts", "task": "objectnav", "episodes": b, "max_steps": a.warm,
                               "chunk_size": b, "houses": {"count": 16, "seed": 0, "min_rooms": 3, "max_rooms": 8},
                               "world": {"head": [a.width, a.height]}, "progress": False})
    exp = run_mod.build(config, captions=per.CaptionTable.build(hash_encode))
    ro = dataclasses.replace(exp.rollout, trace=True)
    ep, pr, keys, _, _ = exp.rows(np.arange(b))
    _, _, ag = jax.jit(jax.vmap(ro.episode))(ep, pr, keys)       # mid-episode agent states [B]
    env, cfg, ctx = ro.env, ro.config, ro.ctx
    mc = cfg.memory
    es = jax.jit(jax.vmap(lambda k, e: env.reset_to(k, e.house, e.start, schedule=e.schedule)))(keys, ep)
    detector = per.SimDetector(max_detections=mc.max_new_per_frame)
    captioner = per.SimCaptioner(ro.captions)
    vlm_model = per.SimVLM(max_nodes=cfg.search.max_subgraph)

    def image_of(es):
        obs = es.obs
        return Image(depth=obs["depth"], geom=obs["instance"], instance=obs["instance"], category=obs["category"],
                     rgb=jnp.zeros(obs["depth"].shape + (3,)), pose=obs["camera"], camera=env.head_camera)

    def perceive(es, k):
        ws = es.info["world"]
        truth = per.Truth.from_house(ws.house, ws.present)
        return per.perceive(k, image_of(es), truth, ro.perception, detector, captioner)[0]

    dets = jax.jit(jax.vmap(perceive))(es, keys)
    frames = jax.vmap(lambda e: image_of(e).frame())(es)

    def mem_update(ag, frame, d, k, p):
        return memory_step.update(ag.memory, frame, d, k, p.memory, mc)

    def mem_persistence(ag, frame, p):
        st = ag.memory
        inst = st.objects.instances
        return persistence.update(inst.belief, inst.valid, inst.points, inst.point_valid, inst.category,
                                  inst.last_check, st.t, frame, p.memory)

    def mem_remove(ag, p):
        died = ag.memory.objects.instances.valid & (jnp.arange(mc.max_instances) % 7 == 0)
        return instances.remove(ag.memory.objects, died, mc)

    def mem_fuse(ag, frame, d, k, p, merge=mc.voxel_merge):
        return instances.fuse(ag.memory.objects, d, frame, ag.memory.t, k, p.memory,
                              dataclasses.replace(mc, voxel_merge=merge))

    def mem_integrate(ag, frame, p):
        return progress_map.integrate(ag.memory.progress, frame, p.memory, mc)

    def mem_graph(ag, p):
        mem = ag.memory
        inst = mem.objects.instances
        return scene_graph.update(mem.graph, inst.valid, inst.centroid, inst.bbox_min, inst.bbox_max,
                                  progress_map.occupied(mem.progress, p.memory), p.memory, mc)

    def planning(ag, base, p):
        return search_step.planning(ag.memory.progress, base, p.memory, mc, cfg.search)

    def field(ag, base, p):
        _, _, rc, plan = planning(ag, base, p)
        return geodesic.geodesic_distance(plan, rc, mc.cell_size, cfg.search.max_passes)

    def search(ag, dist, ep, p):
        mem = ag.memory
        qg = search_step.subtask_query(ep.query, ag.subtask)
        cr, rb = search_step.region_beliefs(mem, qg.target, ctx.cooccurrence, p.memory, p.search, mc, cfg.search)
        front = search_step.frontier_mask(mem.progress, progress_map.traversable(mem.progress, p.memory), dist,
                                          ag.search.blocked, p.memory, p.search)
        fs = frontier.scores(front, dist, cr, rb["posterior"], mem.graph.region_valid, p.search)
        return frontier.select(fs, dist)

    def confirm_scores(ag, d, k, p, ep, es):
        qg = search_step.subtask_query(ep.query, ag.subtask)
        ws = es.info["world"]
        truth = per.Truth.from_house(ws.house, ws.present)
        img = image_of(es)
        vlm = lambda kk, mask: vlm_model(kk, mask, img, truth, ro.perception)
        assigned = jnp.arange(d.valid.shape[0]) % mc.max_instances
        return search_step.candidate_scores(ag.memory, qg, ag.search, assigned, d, vlm, k, p.search, cfg.search)[0]

    def path(dist, goal):
        return nav.waypoint(dist, goal, cfg.lookahead_cells * mc.cell_size, cfg.max_backtrack)

    def full(ag, es, d, k, p, ep):
        ws = es.info["world"]
        truth = per.Truth.from_house(ws.house, ws.present)
        img = image_of(es)
        vlm = lambda kk, mask: vlm_model(kk, mask, img, truth, ro.perception)
        obs = Observation(frame=img.frame(), detections=d, base=es.obs["base"], arm_qpos=es.obs["arm_qpos"],
                          gripper=es.obs["gripper"])
        task = Instruction(query=ep.query, num_subtasks=ep.num_subtasks)
        return policy.step(ag, obs, task, vlm, False, k, p, cfg, ctx)

    base = es.obs["base"]
    dist, _, passes = jax.jit(jax.vmap(field))(ag, base, pr)
    reach = jnp.isfinite(dist).reshape(b, -1)
    far = jnp.argmax(jnp.where(reach, dist.reshape(b, -1), -1.0), axis=1)
    goal = jnp.stack(jnp.unravel_index(far, mc.grid_shape), -1).astype(jnp.int32)
    action = jnp.zeros((b, 10)).at[:, 0].set(0.3)
    stages = [
        ("perceive (detector + captioner)", jax.jit(jax.vmap(perceive)), (es, keys)),
        ("memory.update", jax.jit(jax.vmap(mem_update)), (ag, frames, dets, keys, pr)),
        ("  persistence filter", jax.jit(jax.vmap(mem_persistence)), (ag, frames, pr)),
        ("  remove (1 in 7 instances die)", jax.jit(jax.vmap(mem_remove)), (ag, pr)),
        (f"  fuse detections (voxel_merge {mc.voxel_merge}: "
         f"{'scatter' if mc.merge_by_scatter else 'sort'})", jax.jit(jax.vmap(mem_fuse)), (ag, frames, dets, keys, pr)),
        ("  fuse detections, sort merge", jax.jit(jax.vmap(lambda *a: mem_fuse(*a, merge="sort"))),
         (ag, frames, dets, keys, pr)),
        ("  fuse detections, scatter merge", jax.jit(jax.vmap(lambda *a: mem_fuse(*a, merge="scatter"))),
         (ag, frames, dets, keys, pr)),
        ("  progress map integrate", jax.jit(jax.vmap(mem_integrate)), (ag, frames, pr)),
        ("  scene graph update", jax.jit(jax.vmap(mem_graph)), (ag, pr)),
        ("planning map", jax.jit(jax.vmap(planning)), (ag, base, pr)),
        ("planning map + geodesic field", jax.jit(jax.vmap(field)), (ag, base, pr)),
        ("region posterior + frontier", jax.jit(jax.vmap(search)), (ag, dist, ep, pr)),
        ("confirmation scores (+ VLM)", jax.jit(jax.vmap(confirm_scores)), (ag, dets, keys, pr, ep, es)),
        ("waypoint (path descent)", jax.jit(jax.vmap(path)), (dist, goal)),
        ("policy.step (all of the above but perceive)", jax.jit(jax.vmap(full)), (ag, es, dets, keys, pr, ep)),
        ("world step (physics + head render)", jax.jit(jax.vmap(env.step)), (es, action)),
    ]
    rows = []
    for name, fn, args in stages:
        t = _time(fn, *args)
        rows.append([name, f"{1e3 * t:.2f}", f"{1e6 * t / b:.1f}"])
        print(rows[-1], flush=True)
    text = table([f"stage (batch {b}, {a.width}x{a.height}, states after {a.warm} steps)", "ms / batch",
                  "µs / agent-step"], rows)
    text += f"\n\nGeodesic sweeps passes: mean {float(jnp.mean(passes)):.1f}, max {int(jnp.max(passes))}."
    print(machine())
    print(text)
    if a.record:
        record(f"Closed-loop stages (benchmarks/agent_parts.py, {jax.devices()[0].platform}, batch {b})", text)


if __name__ == "__main__":
    main()
