"""Two batched forms the closed loop's device profile flagged, each timed against its alternatives at the
loop's sizes (1,024 rows, 64 x 48 frames, 8 detections, a 200 x 200 grid):

* bbox   the per-detection box of its voxels' representative points (memory.instances._fuse_one): min / max
         over the m pixels of points stored [m, 3] (a reduction over the middle axis, 3 values kept per
         row) or [3, m] (over the last axis).
* mark   the progress map's scatter of "seen" into a flat grid (memory.progress_map._mark): ~100k indices a
         row with many repeats (every ray starts in the robot's cell), as bool set, uint8 / int32 max,
         and bool set declared unique (duplicates write the same value).

Usage: python benchmarks/batched_forms.py [--rows 1024] [--reps 20]. Prints a table; every form of one
kernel is checked equal to the first."""
from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np


def timed(f, *args, reps):
    out = jax.block_until_ready(f(*args))
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t0)
    return out, 1e3 * float(np.median(ts))


def bbox_forms(rows, d, m, key):
    k1, k2, k3 = jax.random.split(key, 3)
    pts = jax.random.normal(k1, (rows, m, 3))
    first = jax.random.randint(k2, (rows, d, m), 0, m)
    uvalid = jax.random.uniform(k3, (rows, d, m)) < 0.1

    def scan_of(one):
        def row(p, f, u):
            return jax.lax.scan(lambda c, x: (c, one(p, *x)), 0, (f, u))[1]
        return jax.jit(jax.vmap(row))

    def mid(p, f, u):                                  # [m, 3], reduce axis 0
        up = p[f]
        return jnp.min(jnp.where(u[:, None], up, jnp.inf), 0), jnp.max(jnp.where(u[:, None], up, -jnp.inf), 0)

    def last(p, f, u):                                 # [3, m], reduce axis 1
        up = p.T[:, f]
        return jnp.min(jnp.where(u[None], up, jnp.inf), 1), jnp.max(jnp.where(u[None], up, -jnp.inf), 1)

    def per_axis(p, f, u):                             # three [m] vectors
        lo, hi = [], []
        for a in range(3):
            v = p[:, a][f]
            lo.append(jnp.min(jnp.where(u, v, jnp.inf)))
            hi.append(jnp.max(jnp.where(u, v, -jnp.inf)))
        return jnp.stack(lo), jnp.stack(hi)

    return {"[m,3] axis 0 (now)": (scan_of(mid), (pts, first, uvalid)),
            "[3,m] axis 1": (scan_of(last), (pts, first, uvalid)),
            "3 x [m]": (scan_of(per_axis), (pts, first, uvalid))}


def mark_forms(rows, rays, per_ray, ncell, key):
    """Ray-like indices: rays from the grid centre in a 79° fan, per_ray cells each along it, 10% masked."""
    side = int(np.sqrt(ncell))
    k1, k2, k3, k4 = jax.random.split(key, 4)
    yaw = jax.random.uniform(k1, (rows, 1, 1), minval=-np.pi, maxval=np.pi)
    ang = yaw + jax.random.uniform(k2, (rows, rays, 1), minval=-0.69, maxval=0.69)
    length = jax.random.uniform(k3, (rows, rays, 1), minval=5.0, maxval=50.0)
    s = jnp.linspace(0.0, 1.0, per_ray)[None, None] * length
    ix = (side / 2 + s * jnp.cos(ang)).astype(jnp.int32)
    iy = (side / 2 + s * jnp.sin(ang)).astype(jnp.int32)
    ok = jax.random.uniform(k4, ix.shape) < 0.9
    lin = jnp.where(ok, ix * side + iy, ncell).reshape(rows, -1)

    def form(dtype, op, unique=False):
        def one(l):
            z = jnp.zeros(ncell, dtype)
            if op == "set":
                return z.at[l].set(jnp.ones((), dtype), mode="drop", unique_indices=unique) > 0
            return z.at[l].max(jnp.ones((), dtype), mode="drop") > 0
        return jax.jit(jax.vmap(one)), (lin,)

    return {"bool set (now)": form(bool, "set"), "bool set, unique": form(bool, "set", True),
            "uint8 max": form(jnp.uint8, "max"), "int32 max": form(jnp.int32, "max"),
            "int32 set": form(jnp.int32, "set")}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=1024)
    ap.add_argument("--reps", type=int, default=20)
    a = ap.parse_args()
    key = jax.random.PRNGKey(0)
    print(f"{jax.devices()[0].device_kind}; jax {jax.__version__}; {a.rows} rows")
    print("| kernel | form | ms |\n|---|---|---|")
    for name, forms in (("bbox", bbox_forms(a.rows, 8, 64 * 48, key)),
                        ("mark", mark_forms(a.rows, 64 * 48, 33, 200 * 200, key))):
        ref = None
        for label, (f, args) in forms.items():
            out, ms = timed(f, *args, reps=a.reps)
            if ref is None:
                ref = out
            same = all(bool(jnp.array_equal(x, y)) for x, y in zip(jax.tree.leaves(out), jax.tree.leaves(ref)))
            print(f"| {name} | {label} | {ms:.3f}{'' if same else ' (DIFFERS)'} |")


if __name__ == "__main__":
    main()
