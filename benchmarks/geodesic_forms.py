"""The geodesic's compiled forms side by side (`geodesic` module docstring): "span" and "scan" (XLA
loops over the grid rows) and "kernel" (all sweeps of a grid in one Pallas-Triton kernel), on a batch of
house-like grids (8 x 8 rooms with doors and furniture, `search.house`) with random sources, on the
default backend. Every form's field, flag and pass count is checked bit for bit against "span".

    python benchmarks/geodesic_forms.py [--rows 1024] [--size 200] [--forms span,scan,kernel] [--record]

On the CPU "kernel" runs in Pallas' interpreter (exact, slow: leave it out there).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import best_of, record, table  # noqa: E402
from search import CELL, house  # noqa: E402

from omninav_jax.search import geodesic  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1024)
    ap.add_argument("--size", type=int, default=200)
    ap.add_argument("--forms", default="span,scan,kernel")
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    grids = [house(a.size, seed=s)[0] for s in range(16)]
    trav = np.stack([grids[k % 16] for k in range(a.rows)])
    src = np.zeros((a.rows, 2), np.int32)
    for k in range(a.rows):
        cells = np.argwhere(trav[k])
        src[k] = cells[rng.integers(len(cells))]
    trav, src = jnp.asarray(trav), jnp.asarray(src)
    rows, ref = [], None
    for form in a.forms.split(","):
        f = jax.jit(jax.vmap(lambda t, s, form=form: geodesic.geodesic_distance(t, s, CELL, 64, loop=form)))
        t0 = time.perf_counter()
        out = jax.block_until_ready(f(trav, src))
        first = time.perf_counter() - t0
        ref = out if ref is None else ref
        same = all(bool(jnp.array_equal(x, y)) for x, y in zip(out, ref))
        sec = best_of(lambda: jax.block_until_ready(f(trav, src)), repeats=5)
        n = np.asarray(out[2])
        rows.append([form, f"{1e3 * sec:.2f}", f"{1e6 * sec / a.rows:.1f}", f"{first:.1f}",
                     f"{n.mean():.2f} / {n.max()}", "yes" if same else "NO"])
        print(rows[-1], flush=True)
    txt = table([f"form ({a.rows} grids of {a.size}^2)", "ms / batch", "µs / grid", "first call s",
                 "passes mean / max", f"bit-equal to {a.forms.split(',')[0]}"], rows)
    print(txt)
    if a.record:
        record(f"Geodesic forms (benchmarks/geodesic_forms.py, {jax.default_backend()})",
               f"`python benchmarks/geodesic_forms.py --rows {a.rows} --size {a.size} --forms {a.forms}`\n\n{txt}")


if __name__ == "__main__":
    main()
