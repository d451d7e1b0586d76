"""One frontier decision of the search factor on a 256 x 256 grid with 64 regions and 256 instances, on
CPU: region posterior (DA-RPA prior, η from cell counts, Eq. ee_posterior) + geodesic distance from the
robot + frontier scores and f*. The geodesic field is checked against SciPy's Dijkstra on the same
8-connected graph (also timed, as a peer), so a fast wrong answer cannot pass.

    python benchmarks/search.py [--size 256] [--cooccur-images 108077] [--record]

The house: 8 x 8 rooms of 32 cells (one region each), walls with one door per shared wall, three
pieces of furniture per room; the left half EXPLORED, the right half OBSERVED (frontier in between);
the robot in a corner room and in the centre. Paper: 0.52 s per frontier selection. Bar: <= 5 ms.

Also times `cooccurrence.main` (the `omninav cooccur build` command: parse, normalise, count, save) on the
shipped commonsense set and on a synthetic set of Visual Genome's size (108,077 images, sampled from the
same templates; not VG itself, which is not available here). Paper: 15.71 s.
"""
from __future__ import annotations

import argparse
import contextlib
import io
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import best_of, record, table  # noqa: E402

from omninav_jax.memory import progress_map as pm  # noqa: E402
from omninav_jax.search import commonsense, cooccurrence, frontier, geodesic, region_belief  # noqa: E402
from omninav_jax.search.params import SearchConfig, SearchParams  # noqa: E402

CELL = 0.1


def house(h: int, rooms: int = 8, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.ones((h, h), bool)
    s = h // rooms
    region = np.zeros((h, h), np.int32)
    for a in range(rooms):
        for b in range(rooms):
            region[a * s:(a + 1) * s, b * s:(b + 1) * s] = a * rooms + b
    for k in range(rooms):
        t[k * s, :] = False
        t[:, k * s] = False
    t[-1, :] = t[:, -1] = False
    for a in range(rooms):
        for b in range(rooms):
            if a > 0:
                o = b * s + rng.integers(2, s - 8)
                t[a * s, o:o + 6] = True
            if b > 0:
                o = a * s + rng.integers(2, s - 8)
                t[o:o + 6, b * s] = True
            for _ in range(3):
                x, y = a * s + rng.integers(3, s - 10), b * s + rng.integers(3, s - 10)
                t[x:x + rng.integers(2, 7), y:y + rng.integers(2, 7)] = False
    return t, region


def scipy_geodesic(trav, src):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra
    h, w = trav.shape
    t = trav.copy()
    t[src] = True
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == dj == 0:
                continue
            i0, i1 = max(0, -di), h - max(0, di)
            j0, j1 = max(0, -dj), w - max(0, dj)
            ok = t[i0:i1, j0:j1] & t[i0 + di:i1 + di, j0 + dj:j1 + dj]
            if di and dj:
                ok &= t[i0 + di:i1 + di, j0:j1] & t[i0:i1, j0 + dj:j1 + dj]
            rows.append(idx[i0:i1, j0:j1][ok]); cols.append(idx[i0 + di:i1 + di, j0 + dj:j1 + dj][ok])
            vals.append(np.full(ok.sum(), math.sqrt(2) if di and dj else 1.0))
    g = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w))
    return dijkstra(g.tocsr(), indices=idx[src]).reshape(h, w) * CELL


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--instances", type=int, default=256)
    ap.add_argument("--regions", type=int, default=64)
    ap.add_argument("--cooccur-images", type=int, default=108077, help="images of the VG-sized build")
    ap.add_argument("--record", action="store_true", help="write the result into BENCHMARKS.md")
    a = ap.parse_args(argv)
    h, n, r = a.size, a.instances, a.regions
    rooms = int(round(math.sqrt(r)))
    trav, cell_region = house(h, rooms)
    state = np.where(np.arange(h)[None, :] < h // 2, pm.EXPLORED, pm.OBSERVED).astype(np.int8)
    state = np.broadcast_to(state, (h, h)).copy()
    ex = np.pad(state == pm.EXPLORED, 1)
    front = trav & (state == pm.OBSERVED) & (ex[:-2, 1:-1] | ex[2:, 1:-1] | ex[1:-1, :-2] | ex[1:-1, 2:])
    rng = np.random.default_rng(1)
    valid = rng.random(n) < 0.95
    cat = rng.integers(0, 40, n).astype(np.int32)
    belief = rng.uniform(0.3, 1, n).astype(np.float32)
    inst_region = rng.integers(0, rooms * rooms, n).astype(np.int32)
    region_valid = np.ones(rooms * rooms, bool)
    q = cooccurrence.default_table()
    params, cfg = SearchParams(), SearchConfig()

    def decision(robot):
        n_e, n_o = pm.region_cell_counts(state_j, cell_region_j, rooms * rooms)
        post = region_belief.region_posterior(valid_j, cat_j, belief_j, inst_region_j, region_valid_j, n_e, n_o,
                                              jnp.int32(2), q_j, params, cfg)
        return frontier.decide(trav_j, front_j, cell_region_j, post["posterior"], region_valid_j, robot, CELL,
                               params, cfg)

    state_j, cell_region_j, trav_j, front_j = map(jnp.asarray, (state, cell_region, trav, front))
    valid_j, cat_j, belief_j, inst_region_j, region_valid_j, q_j = map(
        jnp.asarray, (valid, cat, belief, inst_region, region_valid, q))
    f = jax.jit(decision)
    geo = jax.jit(lambda t, s: geodesic.geodesic_distance(t, s, CELL, cfg.max_passes))
    rows = []
    for name, robot in (("corner room", (5, 5)), ("centre", (h // 2 + 5, h // 2 - 11))):
        rb = jnp.asarray(robot, jnp.int32)
        out = jax.block_until_ready(f(rb))
        d, conv, passes = jax.block_until_ready(geo(trav_j, rb))
        want = scipy_geodesic(trav, robot)
        d = np.asarray(d)
        assert np.array_equal(np.isfinite(d), np.isfinite(want)) and bool(conv) and bool(out.converged)
        m = np.isfinite(want)
        err = float(np.abs(d[m] - want[m]).max())
        assert err < 1e-3, err
        t_dec = best_of(lambda: jax.block_until_ready(f(rb)), repeats=15, number=5)
        med = float(np.median([best_of(lambda: jax.block_until_ready(f(rb)), repeats=1, number=5)
                               for _ in range(15)]))
        t_geo = best_of(lambda: jax.block_until_ready(geo(trav_j, rb)), repeats=15, number=5)
        t_sp = best_of(lambda: scipy_geodesic(trav, robot), repeats=3)
        rows.append([name, f"{t_dec * 1e3:.2f}", f"{med * 1e3:.2f}", f"{t_geo * 1e3:.2f}", int(passes),
                     f"{t_sp * 1e3:.1f}", f"{err:.1e}", "yes" if t_dec <= 5e-3 else "no"])
    load = os.getloadavg()[0]
    txt = (f"One frontier decision (posterior + geodesic distance + scores), {h} x {h} grid, {rooms * rooms} "
           f"regions, {n} instances, after compilation (`python benchmarks/search.py`). Bar: <= 5 ms; "
           f"paper: 0.52 s. Best of 15 x 5 calls; 1-minute load average {load:.2f} on {os.cpu_count()} cores "
           f"when measured.\n\n"
           + table(["robot", "decision ms (best)", "decision ms (median)", "geodesic alone ms", "sweep passes",
                    "SciPy Dijkstra ms (peer)", "max |d - Dijkstra| m", "<= 5 ms"], rows))
    crow = []
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "objects_vg_sized.json"
        big.write_text(json.dumps(commonsense.generate(seed=1, num_images=a.cooccur_images)))
        for name, src in (("shipped commonsense set", cooccurrence.DEFAULT_ANNOTATIONS),
                          ("VG-sized synthetic", big)):
            images = json.loads(Path(src).read_text())
            n_img, n_obj = len(images), sum(len(i["objects"]) for i in images)
            cooccurrence.names.normalise.cache_clear()                  # cold: nothing cached from before
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(io.StringIO()):
                cooccurrence.main(["--annotations", str(src), "--out", str(Path(tmp) / "t.npz")])
            crow.append([name, f"{n_img:,}", f"{n_obj:,}", f"{time.perf_counter() - t0:.2f}"])
    txt += ("\n\nCo-occurrence table build (`omninav cooccur build`: parse JSON, normalise names, count, save)."
            " Paper: 15.71 s on Visual Genome.\n\n"
            + table(["annotations", "images", "objects", "seconds"], crow))
    print(txt)
    if a.record:
        record("Frontier decision (search)", txt)


if __name__ == "__main__":
    main()
