"""The paper's runtime table (Section "Runtime Analysis", Table tab:runtime) measured on this code.

    python experiments/runtime.py [--repeats K] [--skip-shell] [--full] [--record]
    python experiments/runtime.py --quick        # tiny sizes, no shell build: every row, seconds to run

Each online module is one jitted call, timed as the best of K calls after a warm-up call that compiles
it (block_until_ready inside the timed call). The inputs are built, not measured:

- Scene memory update: `memory.update` at the default MemoryConfig (200 x 200 grid, 64 instance slots) on
  a 64 x 48 depth frame of an analytic room (omninav_jax/analytic.py: a table with two mugs and a book,
  a desk with a laptop, a chair, a sofa, four walls), after 8 frames of a robot turning on the spot, so
  instances, regions, edges and the map are non-empty. Detections are perfect and precomputed (ids of
  the rendered boxes); the paper's 0.30 s also includes its detector and segmenter, which we do not run.
- Frontier selection: region centroids + `cell_regions` + `region_cell_counts` + `region_posterior` +
  `frontier.decide` (geodesic distance, scores, f*) on that memory, as one call; its parts separately;
  and the same decision on benchmarks/search.py's 256 x 256 house (64 regions, 256 instances).
- Target confirmation: the simulated VLM's local graph (`sim.perception.SimVLM` on the rendered view)
  + `memory_subgraph` + `confirm_score` for "the red mug on the table", one candidate. No VLM network
  latency: a real VLM call replaces SimVLM.
- Base-pose optimization: `interact.base_pose.optimize` (two-stage PSO + Adam polish) with the cached
  reachability shell and benchmarks/interact.py's 256 obstacle points (a table and a wall).
Offline (one run each, cold: nothing cached from before):
- Co-occurrence prior: parse + `cooccurrence.build` on the shipped annotation set; with --full also a
  synthetic set of Visual Genome's size (108,077 images; VG itself is not available here).
- Reachability shell: `shell_store.build_shell` into a temporary folder, compiles included.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))
from common import best_of, machine, record, table  # noqa: E402

from omninav_jax import analytic, geometry, memory  # noqa: E402
from omninav_jax.memory import progress_map as pm, scene_graph as sg  # noqa: E402
from omninav_jax.types import PREDICATES  # noqa: E402
from omninav_jax.search import colour, commonsense, confirm, cooccurrence, frontier, query, region_belief  # noqa: E402
from omninav_jax.search.params import SearchConfig, SearchParams  # noqa: E402
from omninav_jax.sim import camera as sim_camera, perception  # noqa: E402
from omninav_jax.text import lexicon, vocabulary  # noqa: E402
from omninav_jax.types import Camera, DepthFrame  # noqa: E402

# Table tab:runtime of the paper: (module, seconds, invocation).
PAPER = {"Scene memory update": (0.30, "per frame"), "Frontier selection": (0.52, "per decision"),
         "Target confirmation": (4.58, "per candidate"), "Base-pose optimization": (2.85, "per call"),
         "Co-occurrence prior construction": (15.71, "one-time"),
         "Reachability-shell construction": (1125.40, "one-time")}
# The paper's co-occurrence time is for Visual Genome: compare it with the VG-sized build only.
PAPER_FOR = {"↳ VG-sized synthetic set": "Co-occurrence prior construction"}
NOT_COMPARABLE = {"Co-occurrence prior construction"}

# The analytic room: name, category, caption, (colour, material, shape, size), box lo, box hi, support.
# The first DETECTED are objects the detector reports; the walls are geometry only.
OBJECTS = [
    ("red mug", "mug", "a small red ceramic mug", ("red", "ceramic", "cylindrical", "small"),
     (1.50, -0.30, 0.60), (1.62, -0.18, 0.72), "table"),
    ("blue mug", "mug", "a small blue ceramic mug", ("blue", "ceramic", "cylindrical", "small"),
     (1.45, 0.30, 0.60), (1.57, 0.42, 0.72), "table"),
    ("book", "book", "a brown paper book", ("brown", "paper", "rectangular", "medium"),
     (1.70, -0.10, 0.60), (1.92, 0.10, 0.66), "table"),
    ("table", "table", "a large brown wooden table", ("brown", "wood", "rectangular", "large"),
     (1.20, -0.60, 0.00), (2.00, 0.60, 0.60), None),
    ("desk", "desk", "a brown wooden desk", ("brown", "wood", "rectangular", "large"),
     (-2.20, 1.40, 0.00), (-1.40, 2.40, 0.75), None),
    ("laptop", "laptop", "a black metal laptop", ("black", "metal", "flat", "medium"),
     (-2.00, 1.70, 0.75), (-1.70, 2.00, 0.78), "desk"),
    ("chair", "chair", "a black plastic chair", ("black", "plastic", None, "medium"),
     (-1.20, 1.60, 0.00), (-0.80, 2.00, 0.90), None),
    ("sofa", "sofa", "a large grey fabric sofa", ("grey", "fabric", None, "large"),
     (0.40, -3.40, 0.00), (2.20, -2.60, 0.80), None),
] + [(f"wall {i}", "door", "a white wall", ("white", None, None, None), lo, hi, None) for i, (lo, hi) in enumerate([
    ((4.0, -4.0, 0.0), (4.1, 4.0, 2.5)), ((-4.1, -4.0, 0.0), (-4.0, 4.0, 2.5)),
    ((-4.0, 4.0, 0.0), (4.0, 4.1, 2.5)), ((-4.0, -4.1, 0.0), (4.0, -4.0, 2.5))])]
DETECTED = 8
QUERY = "the red mug on the table"


def fmt_s(t: float) -> str:
    return f"{t:.3g}"


class Room:
    """Frames, detections and the ground truth of the analytic room, for one memory configuration."""

    def __init__(self, cfg: memory.MemoryConfig):
        self.cfg, self.params = cfg, memory.MemoryParams()
        self.cam = Camera.from_fov(64, 48)
        self.lo = jnp.asarray([o[4] for o in OBJECTS], jnp.float32)
        self.hi = jnp.asarray([o[5] for o in OBJECTS], jnp.float32)
        self.present = jnp.ones(len(OBJECTS), bool)
        self.cats = jnp.asarray([vocabulary.category_id(o[1]) for o in OBJECTS[:DETECTED]])
        # Stand-in caption embeddings (fixed unit vectors): the cost of fusion does not depend on their
        # values, and this keeps the sentence model (torch) out of the process.
        e = np.random.default_rng(0).normal(size=(DETECTED, cfg.embed_dim)).astype(np.float32)
        self.emb = jnp.asarray(e / np.linalg.norm(e, axis=1, keepdims=True))
        self.attrs = jnp.asarray(np.stack([lexicon.caption_attributes(o[2]) for o in OBJECTS[:DETECTED]]))

    def view(self, yaw: float):
        pose = geometry.camera_pose_from_base(jnp.float32(0.0), jnp.float32(0.0), jnp.float32(yaw), 1.0, 0.3)
        depth, ids = analytic.render(self.cam, pose, self.lo, self.hi, self.present)
        dets = analytic.detections_from_ids(ids, self.cats, self.emb, self.attrs, self.cfg.max_new_per_frame, 8)
        return DepthFrame.create(depth, pose, self.cam), dets, ids, pose

    def truth(self) -> perception.Truth:
        n = len(OBJECTS)
        names = [o[0] for o in OBJECTS]
        attr = np.full((n, 4), -1, np.int32)
        for i, o in enumerate(OBJECTS):
            for k, (kind, word) in enumerate(zip(perception.KINDS, o[3])):
                if word is not None:
                    attr[i, k] = lexicon.KINDS[kind].index(word)
        on = np.zeros((n, n), bool)
        for i, o in enumerate(OBJECTS):
            if o[6] is not None:
                on[i, names.index(o[6])] = True
        near = np.zeros((n, n), bool)
        near[names.index("chair"), names.index("desk")] = True
        near |= near.T
        rel = np.stack([on, near, on, on.T], -1)          # PREDICATES order: on, near, above, below
        assert PREDICATES == ("on", "near", "above", "below")
        cat = [vocabulary.category_id(o[1]) for o in OBJECTS]
        return perception.Truth(category=jnp.asarray(cat, jnp.int32), attr=jnp.asarray(attr),
                                valid=jnp.ones(n, bool), relations=jnp.asarray(rel))

    def image(self, ids, pose, truth) -> sim_camera.Image:
        inst = jnp.where(ids >= 0, ids, -1)
        depth, _ = analytic.render(self.cam, pose, self.lo, self.hi, self.present)
        return sim_camera.Image(depth=depth, geom=inst, instance=inst,
                                category=jnp.where(inst >= 0, truth.category[jnp.maximum(inst, 0)], -1),
                                rgb=jnp.zeros(ids.shape + (3,)), pose=pose, camera=self.cam)


def timed(fn, repeats: int) -> tuple[float, float]:
    """(first call incl. compile, best of `repeats` after it), seconds; fn blocks until done."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    return first, best_of(fn, repeats=repeats)


def memory_rows(room: Room, frames: int, repeats: int):
    cfg, params = room.cfg, room.params
    step = jax.jit(memory.update, static_argnums=5)
    state, key = memory.init(cfg), jax.random.PRNGKey(0)
    for k in range(frames):                       # the robot turns on the spot
        frame, dets, _, _ = room.view(2 * math.pi * k / frames)
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(step(state, frame, dets, jax.random.fold_in(key, k), params, cfg))
        if k == 0:
            first = time.perf_counter() - t0      # the compile happens here, on an empty memory
    frame, dets, ids, pose = room.view(0.0)       # facing the table again: persistence checks + fusion
    k = jax.random.fold_in(key, frames)
    best = best_of(lambda: jax.block_until_ready(step(state, frame, dets, k, params, cfg)), repeats=repeats)
    new, info = step(state, frame, dets, k, params, cfg)
    inst = new.objects.instances
    n_inst, n_reg = int(inst.valid.sum()), int(new.graph.region_valid.sum())
    n_edges = int(new.graph.edges.any(-1).sum())
    n_exp = int((new.progress.state == pm.EXPLORED).sum())
    gx, gy = cfg.grid_shape
    assert n_inst > 0 and n_reg > 0 and n_exp > 0, (n_inst, n_reg, n_exp)
    note = (f"memory.update, {gx}x{gy} grid, {cfg.max_instances} slots, 64x48 depth, after {frames} frames: "
            f"{n_inst} instances, {n_reg} regions, {n_edges} edges, {n_exp} explored cells; perception not "
            f"included; first call (compiles) {first:.1f} s")
    row = ["Scene memory update", best, note]
    return [row], new, info, (frame, ids, pose)


def frontier_rows(mem, mcfg, mparams, repeats: int, house_size: int):
    sp, sc = SearchParams(), SearchConfig()
    q = jnp.asarray(cooccurrence.default_table())
    target = jnp.int32(vocabulary.category_id("mug"))
    robot = geometry.world_to_cell(jnp.zeros(2), jnp.asarray(mcfg.world_origin[:2]), mcfg.cell_size)

    def regions(mem):
        inst, g = mem.objects.instances, mem.graph
        rc, _ = sg.region_centroids(g, inst.centroid, inst.valid)
        return pm.cell_regions(rc, g.region_valid, inst.bbox_min, inst.bbox_max, g.region_of, inst.valid,
                               mparams, mcfg)

    def post(mem, cell_region):
        inst, g = mem.objects.instances, mem.graph
        n_e, n_o = pm.region_cell_counts(mem.progress.state, cell_region, mcfg.max_regions)
        return region_belief.region_posterior(inst.valid, inst.category, inst.belief, g.region_of, g.region_valid,
                                              n_e, n_o, target, q, sp, sc)["posterior"]

    def choose(mem, cell_region, p):
        return frontier.decide(pm.traversable(mem.progress, mparams), pm.frontier(mem.progress, mparams),
                               cell_region, p, mem.graph.region_valid, robot, mcfg.cell_size, sp, sc)

    def whole(mem):
        cr = regions(mem)
        return choose(mem, cr, post(mem, cr))

    f_whole, f_reg, f_post, f_choose = (jax.jit(f) for f in (whole, regions, post, choose))
    first, t = timed(lambda: jax.block_until_ready(f_whole(mem)), repeats)
    out = f_whole(mem)
    assert not bool(out.exhausted) and bool(out.converged)
    cr = f_reg(mem)
    p = f_post(mem, cr)
    gx, gy = mcfg.grid_shape
    rows = [["Frontier selection", t, f"the whole decision on the memory above ({gx}x{gy}); first call (compiles) {first:.1f} s"]]
    for name, fn in (("↳ region centroids + cell_regions", lambda: f_reg(mem)),
                     ("↳ region_cell_counts + region_posterior", lambda: f_post(mem, cr)),
                     ("↳ frontier.decide (geodesic, scores, f*)", lambda: f_choose(mem, cr, p))):
        rows.append([name, timed(lambda: jax.block_until_ready(fn()), repeats)[1], "part of the row above"])
    rows.append([f"↳ same decision, {house_size}x{house_size} house", house_decision(house_size, repeats, q, target, sp, sc),
                 "benchmarks/search.py's house: 64 rooms/regions, 256 instances, half explored"])
    return rows


def house_decision(h: int, repeats: int, q, target, sp, sc) -> float:
    """benchmarks/search.py's setup: 8 x 8 rooms, left half EXPLORED, right half OBSERVED; robot in a corner."""
    from search import house                         # benchmarks/search.py
    rooms = 8
    trav, cell_region = house(h, rooms)
    st = np.broadcast_to(np.where(np.arange(h)[None, :] < h // 2, pm.EXPLORED, pm.OBSERVED), (h, h)).astype(np.int8)
    ex = np.pad(st == pm.EXPLORED, 1)
    front = trav & (st == pm.OBSERVED) & (ex[:-2, 1:-1] | ex[2:, 1:-1] | ex[1:-1, :-2] | ex[1:-1, 2:])
    rng = np.random.default_rng(1)
    n = 256
    inst = dict(valid=rng.random(n) < 0.95, cat=rng.integers(0, 40, n).astype(np.int32),
                belief=rng.uniform(0.3, 1, n).astype(np.float32),
                region=rng.integers(0, rooms * rooms, n).astype(np.int32))
    args = tuple(map(jnp.asarray, (st, cell_region, trav, front, inst["valid"], inst["cat"], inst["belief"],
                                   inst["region"], np.ones(rooms * rooms, bool))))

    @jax.jit
    def decision(st, cr, trav, front, valid, cat, belief, region, region_valid):
        n_e, n_o = pm.region_cell_counts(st, cr, rooms * rooms)
        p = region_belief.region_posterior(valid, cat, belief, region, region_valid, n_e, n_o, target, q, sp, sc)
        return frontier.decide(trav, front, cr, p["posterior"], region_valid, jnp.asarray((5, 5), jnp.int32),
                               0.1, sp, sc)

    return timed(lambda: jax.block_until_ready(decision(*args)), repeats)[1]


def confirm_rows(room: Room, mem, info, view, repeats: int):
    frame, ids, pose = view
    truth = room.truth()
    image = room.image(ids, pose, truth)
    sc, sp = SearchConfig(), SearchParams()
    qg = query.parse(QUERY)
    cand = info["assigned"][0]                    # memory slot of the red mug (detection 0 of this frame)
    cand_mask = image.instance == 0               # its pixels in the view
    assert int(cand) >= 0 and bool(cand_mask.any())
    vlm = perception.SimVLM(max_nodes=sc.max_subgraph)
    pparams = perception.PerceptionParams()

    def mem_graph(mem):
        inst = mem.objects.instances
        return confirm.memory_subgraph(cand, inst.valid, inst.category, inst.attributes, inst.n_obs,
                                       mem.graph.edges, sc.max_subgraph)

    def whole(key, mem):
        g_vlm = vlm(key, cand_mask, image, truth, pparams)
        return confirm.confirm_score(qg, mem_graph(mem), g_vlm, sp)

    # palette_distance computes its table with jnp on first use; inside a jit trace that first use
    # fails (TracerArrayConversionError in colour.palette_lab), so fill its cache outside any trace.
    colour.palette_distance()
    f = jax.jit(whole)
    key = jax.random.PRNGKey(3)
    first, t = timed(lambda: jax.block_until_ready(f(key, mem)), repeats)
    s, s_mem, s_vlm = (float(x) for x in f(key, mem))
    assert all(math.isfinite(x) for x in (s, s_mem, s_vlm))
    f_vlm = jax.jit(lambda k: vlm(k, cand_mask, image, truth, pparams))
    g_vlm = f_vlm(key)
    f_score = jax.jit(lambda mem, g: confirm.confirm_score(qg, mem_graph(mem), g, sp))
    return [["Target confirmation", t, f"\"{QUERY}\", one candidate: SimVLM local graph + memory_subgraph + "
             f"confirm_score (S_confirm {s:.2f}, S_mem {s_mem:.2f}, S_vlm {s_vlm:.2f}); no VLM network latency; "
             f"first call (compiles) {first:.1f} s"],
            ["↳ SimVLM local graph (stands in for the VLM call)",
             timed(lambda: jax.block_until_ready(f_vlm(key)), repeats)[1], "part of the row above"],
            ["↳ memory_subgraph + confirm_score",
             timed(lambda: jax.block_until_ready(f_score(mem, g_vlm)), repeats)[1], "part of the row above"]]


def base_pose_rows(shell, shell_note: str, repeats: int):
    from interact import scene                     # benchmarks/interact.py: a table and a wall, 256 points
    from omninav_jax.interact import base_pose as bp
    from omninav_jax.interact.params import InteractConfig, InteractParams

    target, obs = scene(np.random.default_rng(0))
    t_j, o_j = jnp.asarray(target, jnp.float32), jnp.asarray(obs, jnp.float32)
    valid = jnp.ones(len(obs), bool)
    cfg = InteractConfig()
    f = jax.jit(lambda k: bp.optimize(k, t_j, o_j, valid, shell, InteractParams(), cfg))
    first, t = timed(lambda: jax.block_until_ready(f(jax.random.PRNGKey(1))), repeats)
    res = f(jax.random.PRNGKey(0))
    assert bool(res.valid_input) and math.isfinite(float(res.energy))
    return [["Base-pose optimization", t, f"two-stage PSO ({cfg.particles} particles x {cfg.iters_coarse} + "
             f"{cfg.iters_fine} iterations) + {cfg.polish_steps} Adam steps, {len(obs)} obstacle points, "
             f"{shell_note}; J = {float(res.energy):.3f}, reachable {bool(res.reachable)}; first call (compiles) {first:.1f} s"]]


def cooccurrence_rows(full: bool, repeats: int):
    def cold_build(path):
        cooccurrence.names.normalise.cache_clear()    # cold: no name normalised before
        return cooccurrence.build(cooccurrence.load_annotations(path), str(path))

    src = cooccurrence.DEFAULT_ANNOTATIONS
    tab = cold_build(src)                             # and a warm-up: file cache, imports
    t = best_of(lambda: cold_build(src), repeats=repeats)
    rows = [["Co-occurrence prior construction", t,
             f"parse + normalise + count, shipped set ({tab['images']:,} images); best of {repeats}; no speed-up: "
             f"the paper's set (Visual Genome, 108,077 images) is far larger, see the next row"]]
    if full:
        with tempfile.TemporaryDirectory() as tmp:
            big = Path(tmp) / "objects_vg_sized.json"
            big.write_text(json.dumps(commonsense.generate(seed=1, num_images=108077)))
            t0 = time.perf_counter()
            tab = cold_build(big)
            rows.append(["↳ VG-sized synthetic set", time.perf_counter() - t0,
                         f"{tab['images']:,} images sampled from the shipped templates (not VG itself); one run"])
    else:
        rows.append(["↳ VG-sized synthetic set", None, "not run: needs --full"])
    return rows


def shell_rows():
    from omninav_jax.interact import reachability, shell_store
    cfg = reachability.ShellConfig()
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        shell, info, _ = shell_store.build_shell(cfg, d)
        t = time.perf_counter() - t0
    note = (f"cold, compiles included; N_IK = {cfg.n_ik}, {len(cfg.grid())} grid positions ({cfg.grid_step} m), "
            f"{info['problems']:,} IK hypotheses; one run")
    return [["Reachability-shell construction", t, note]], shell


def fallback_shell():
    """A hand-made shell (two ellipsoids about the arm's mount) for --quick when none is cached."""
    from omninav_jax.interact.shell import Shell
    return Shell(c_out=jnp.array([0.1, 0.0, 0.5]), E_out=jnp.diag(jnp.array([1 / 0.6**2, 1 / 0.6**2, 1 / 0.5**2])),
                 c_in=jnp.array([0.0, 0.0, 0.35]), E_in=jnp.diag(jnp.array([1 / 0.3**2, 1 / 0.3**2, 1 / 0.35**2])))


def render(rows) -> str:
    out = []
    for name, t, note in rows:
        paper, inv = PAPER.get(PAPER_FOR.get(name, name), (None, ""))
        ours = "not run" if t is None else fmt_s(t)
        speed = "" if (t is None or paper is None or name in NOT_COMPARABLE) else f"{paper / t:,.0f}x" if paper / t >= 10 else f"{paper / t:.1f}x"
        out.append([name, ours, "" if paper is None else f"{paper:.2f}", inv, speed, note])
    return table(["module", "ours (s)", "paper (s)", "invocation", "speed-up", "how measured"], out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=10, help="timed calls per module after the warm-up (best of K)")
    ap.add_argument("--skip-shell", action="store_true", help="leave out the reachability-shell build (~7 s)")
    ap.add_argument("--full", action="store_true", help="also the VG-sized co-occurrence build")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, no shell build, 2 repeats (for tests)")
    ap.add_argument("--record", action="store_true", help="write the table into BENCHMARKS.md")
    a = ap.parse_args(argv)
    repeats = 2 if a.quick else a.repeats
    skip_shell = a.skip_shell or a.quick
    load = os.getloadavg()[0]
    if a.quick:
        mcfg = memory.MemoryConfig(max_instances=16, max_points=64, max_voxels=4096, max_regions=8,
                                   world_origin=(-5.0, -5.0, -0.5), world_extent=(10.0, 10.0, 3.0))
        frames, house_size = 4, 128                 # 128: the smallest house with 8 x 8 furnished rooms
    else:
        mcfg, frames, house_size = memory.MemoryConfig(), 8, 256

    # The shell build first, so that it is cold (nothing of the IK compiled in this process before it).
    shell, shell_note = None, ""
    if skip_shell:
        s_rows = [["Reachability-shell construction", None, "not run: --quick" if a.quick else "not run: --skip-shell"]]
    else:
        s_rows, shell = shell_rows()
        shell_note = "the shell just built"
    if shell is None:
        from omninav_jax.interact import reachability, shell_store
        path = shell_store.shell_path(reachability.ShellConfig())
        if path.is_file() or not a.quick:
            shell, shell_note = shell_store.get_shell(), f"shell {path.name}"
        else:
            shell, shell_note = fallback_shell(), "hand-made shell (none cached)"

    room = Room(mcfg)
    rows, mem, info, view = memory_rows(room, frames, repeats)
    rows += frontier_rows(mem, mcfg, room.params, repeats, house_size)
    rows += confirm_rows(room, mem, info, view, repeats)
    rows += base_pose_rows(shell, shell_note, repeats)
    rows += cooccurrence_rows(a.full, repeats)
    rows += s_rows
    mode = " (--quick: tiny sizes, not the paper's setting)" if a.quick else ""
    txt = (f"Runtime of the paper's modules (Table tab:runtime) on this code{mode}: `python experiments/runtime.py"
           f"{' --quick' if a.quick else ''}{' --full' if a.full else ''}`. Online modules: best of {repeats} "
           f"jitted calls after a warm-up (compiling) call; offline: as noted. Machine: {machine()}; 1-minute load "
           f"average {load:.2f} on {os.cpu_count()} cores at the start. Speed-up = paper / ours. Not like for like: the "
           f"paper does not say which of its GPUs (RTX 4090 in simulation, RTX 3090 on the robot) the table was "
           f"measured on, its memory update includes its perception networks and its target confirmation a "
           f"GPT-4o call, which are not run here.\n\n"
           + render(rows))
    print(txt)
    if a.record:
        record("Runtime table (experiments/runtime.py)", txt)


if __name__ == "__main__":
    main()
