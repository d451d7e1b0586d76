"""Persistence update (projection, depth-consistency counts, filter, death) for 1024 instances x 512
surface points: the JAX kernel against a per-instance NumPy loop, on the same inputs, in one run.

    python benchmarks/memory.py [--instances 1024] [--points 512] [--record]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import best_of, record, table  # noqa: E402

from omninav_jax import geometry  # noqa: E402
from omninav_jax.memory import persistence  # noqa: E402
from omninav_jax.memory.params import MemoryParams  # noqa: E402
from omninav_jax.types import Camera, DepthFrame  # noqa: E402


def numpy_loop(belief, active, points, point_valid, category, last_check, t, depth, dvalid, rot, trans, cam, p):
    """The straightforward implementation: for each instance, NumPy over its points."""
    out_b = belief.copy()
    died = np.zeros_like(active)
    fx, fy, cx, cy = cam
    h, w = depth.shape
    # the EMPTY test's windows: smallest depth within r pixels, invalid / outside the image reading 0
    pooled = [np.where(dvalid, depth, 0.0)]
    for _ in range(p["margin_px"]):
        q = np.pad(pooled[-1], 1)
        pooled.append(np.min([q[i:i + h, j:j + w] for i in range(3) for j in range(3)], axis=0))
    pooled = np.stack(pooled)
    log1 = np.log([p["phi_s_pos"], 1 - p["phi_s_pos"] - p["phi_o"], p["phi_o"]])
    log0 = np.log([p["phi_s_neg"], 1 - p["phi_s_neg"] - p["phi_o"], p["phi_o"]])
    for i in range(belief.shape[0]):
        if not active[i]:
            continue
        pc = (points[i] - trans) @ rot                    # world -> camera (R^T (p - t))
        z = pc[:, 2]
        front = z > 0
        zs = np.where(front, z, 1.0)
        col = np.floor(fx * pc[:, 0] / zs + cx)
        row = np.floor(fy * pc[:, 1] / zs + cy)
        ok = point_valid[i] & front & (col >= 0) & (col < w) & (row >= 0) & (row < h) & (z <= p["max_depth"])
        r = np.clip(row, 0, h - 1).astype(int)
        c = np.clip(col, 0, w - 1).astype(int)
        d = depth[r, c]
        ok &= dvalid[r, c]
        tau = p["tau0"] + p["kappa"] * z**2
        ns = np.count_nonzero(ok & (np.abs(d - z) < tau))
        rad = np.clip(np.ceil(fx * p["empty_margin"] / zs), 0, p["margin_px"]).astype(int)
        ne = np.count_nonzero(ok & (pooled[rad, r, c] > z + tau))
        no = np.count_nonzero(ok & (d < z - tau))
        sched = p["movable"][category[i]] or (t - last_check[i] >= p["check_period"])
        need = min(p["min_points"], max(1.0, np.ceil(p["min_point_fraction"] * point_valid[i].sum())))
        if sched and ns + ne >= need:
            n = np.array([ns, ne, no], float)
            b_hat = (1 - p["epsilon"]) * belief[i]
            l1, l0 = n @ log1, n @ log0
            out_b[i] = 1.0 / (1.0 + np.exp(l0 - l1) * (1 - b_hat) / b_hat) if b_hat > 0 else 0.0
        died[i] = out_b[i] < p["tau_death"]
    return out_b, died


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--instances", type=int, default=1024)
    ap.add_argument("--points", type=int, default=512)
    ap.add_argument("--record", action="store_true", help="write the result into BENCHMARKS.md")
    a = ap.parse_args(argv)
    n, p = a.instances, a.points
    rng = np.random.default_rng(0)
    cam = Camera.from_fov(64, 48)
    pose = geometry.camera_pose_from_base(0.0, 0.0, 0.3, 1.0, 0.2)
    depth = rng.uniform(0.5, 5.0, (48, 64)).astype(np.float32)
    frame = DepthFrame.create(depth, pose, cam)
    centres = np.stack([rng.uniform(0.5, 5, n), rng.uniform(-3, 3, n), rng.uniform(0, 2, n)], 1)
    points = (centres[:, None] + rng.normal(0, 0.15, (n, p, 3))).astype(np.float32)
    point_valid = rng.random((n, p)) < 0.95
    belief = rng.uniform(0.2, 1.0, n).astype(np.float32)
    active = rng.random(n) < 0.95
    category = rng.integers(0, 40, n).astype(np.int32)
    last_check = rng.integers(0, 20, n).astype(np.int32)
    params = MemoryParams()
    t = 20

    f = jax.jit(persistence.update)
    args = (jnp.asarray(belief), jnp.asarray(active), jnp.asarray(points), jnp.asarray(point_valid),
            jnp.asarray(category), jnp.asarray(last_check), t, frame, params)
    out = f(*args)
    jax.block_until_ready(out)
    t_jax = best_of(lambda: jax.block_until_ready(f(*args)), repeats=7, number=10)

    pd = {k: np.asarray(getattr(params, k)) for k in params.__dataclass_fields__}
    pd = {k: (v if v.ndim else v.item()) for k, v in pd.items()}
    pd["max_depth"] = float(cam.max_depth)
    pd["margin_px"] = persistence.MARGIN_PX
    np_args = (belief.astype(np.float64), active, points.astype(np.float64), point_valid, category, last_check, t,
               np.asarray(frame.depth, np.float64), np.asarray(frame.valid), np.asarray(pose.rot, np.float64),
               np.asarray(pose.trans, np.float64), (float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)), pd)
    ref_b, ref_died = numpy_loop(*np_args)
    t_np = best_of(lambda: numpy_loop(*np_args), repeats=3)

    # Same answer, or the comparison means nothing.
    np.testing.assert_allclose(np.asarray(out["belief"]), ref_b, rtol=1e-3, atol=1e-5)
    assert np.array_equal(np.asarray(out["died"]), ref_died)

    rows = [["JAX kernel (jit)", f"{t_jax * 1e3:.3f}", f"{n / t_jax:,.0f}", "1.0x"],
            ["per-instance NumPy loop", f"{t_np * 1e3:.2f}", f"{n / t_np:,.0f}", f"{t_np / t_jax:.0f}x slower"]]
    txt = (f"Persistence update, {n} instances x {p} surface points, 64 x 48 depth "
           f"(`python benchmarks/memory.py`). Bar: JAX >= 100x the NumPy loop.\n\n"
           + table(["implementation", "ms / update", "instances / s", "relative"], rows)
           + f"\n\nspeed-up: {t_np / t_jax:.0f}x; checked {int(np.asarray(out['checked']).sum())} instances,"
           f" same beliefs and deaths as the loop.")
    print(txt)
    if a.record:
        record("Persistence update (memory)", txt)


if __name__ == "__main__":
    main()
