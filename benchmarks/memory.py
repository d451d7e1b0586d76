"""Persistence update (projection, depth-consistency counts, filter, death) for 1024 instances x 512
surface points: the JAX kernel against a per-instance NumPy loop, on the same inputs, in one run.

    python benchmarks/memory.py [--instances 1024] [--points 512] [--record]
    python benchmarks/memory.py --bandwidth [--instances 10000000] [--points 64] [--record]

--bandwidth (for an accelerator): one update over many instances, inputs drawn on the device, no NumPy
loop (its first 1024 instances are checked against it instead). It reports the bytes the update must move
(every input read once, every output written once) per second of a call, against the same bytes streamed
by a plain reduction (`sum` of every input: the card's practical read bandwidth, measured in the same
call) and against the card's datasheet peak where it is known.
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


def scene(rng):
    """The benchmark's camera: a 64 x 48 frame of uniform depths drawn from rng, posed at the origin."""
    cam = Camera.from_fov(64, 48)
    pose = geometry.camera_pose_from_base(0.0, 0.0, 0.3, 1.0, 0.2)
    return DepthFrame.create(rng.uniform(0.5, 5.0, (48, 64)).astype(np.float32), pose, cam)


def loop_args(instances, t, frame: DepthFrame, params: MemoryParams):
    """numpy_loop's arguments for the instance arrays (belief, active, points, point_valid, category,
    last_check) of a kernel call: float64 where the loop computes, the params as plain numbers."""
    belief, active, points, point_valid, category, last_check = (np.asarray(x) for x in instances)
    cam, pose = frame.camera, frame.pose
    pd = {k: np.asarray(getattr(params, k)) for k in params.__dataclass_fields__}
    pd = {k: (v if v.ndim else v.item()) for k, v in pd.items()}
    pd["max_depth"], pd["margin_px"] = float(cam.max_depth), persistence.MARGIN_PX
    return (belief.astype(np.float64), active, points.astype(np.float64), point_valid, category, last_check, t,
            np.asarray(frame.depth, np.float64), np.asarray(frame.valid), np.asarray(pose.rot, np.float64),
            np.asarray(pose.trans, np.float64), (float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)), pd)


def check_against_loop(out, ref):
    """Same beliefs and deaths as the loop on the instances it ran, or the comparison means nothing."""
    ref_b, ref_died = ref
    m = len(ref_b)
    np.testing.assert_allclose(np.asarray(out["belief"][:m]), ref_b, rtol=1e-3, atol=1e-5)
    assert np.array_equal(np.asarray(out["died"][:m]), ref_died)


# Datasheet memory bandwidth (bytes/s) by `device_kind`. Sources: NVIDIA H100 Tensor Core GPU datasheet
# (H100 SXM, HBM3: 3.35 TB/s; H100 PCIe, HBM2e: 2 TB/s), NVIDIA H200 datasheet (4.8 TB/s).
PEAK_BANDWIDTH = {"NVIDIA H100 80GB HBM3": 3.35e12, "NVIDIA H100 PCIe": 2.0e12, "NVIDIA H200": 4.8e12}


def device_inputs(key, n, p):
    """The benchmark's scene drawn on the device (as main's NumPy draw, at any size): [n, p, 3] points
    around n centres in front of the camera, 95% valid, beliefs, activity, categories, last checks."""
    k = jax.random.split(key, 7)
    lo, hi = jnp.array([0.5, -3.0, 0.0]), jnp.array([5.0, 3.0, 2.0])
    centres = jax.random.uniform(k[0], (n, 1, 3), minval=lo, maxval=hi)
    points = centres + 0.15 * jax.random.normal(k[1], (n, p, 3))
    return (jax.random.uniform(k[2], (n,), minval=0.2, maxval=1.0), jax.random.uniform(k[3], (n,)) < 0.95,
            points, jax.random.uniform(k[4], (n, p)) < 0.95, jax.random.randint(k[5], (n,), 0, 40),
            jax.random.randint(k[6], (n,), 0, 20))


def nbytes(tree) -> int:
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree))


def bandwidth(a):
    """--bandwidth: bytes an update must move per second, against a streaming read of the same inputs."""
    n, p = a.instances, a.points
    frame, params = scene(np.random.default_rng(0)), MemoryParams()
    inputs = jax.jit(device_inputs, static_argnums=(1, 2))(jax.random.key(0), n, p)
    f = jax.jit(persistence.update)
    out = jax.block_until_ready(f(*inputs, 20, frame, params))
    moved = nbytes(inputs) + nbytes(frame) + nbytes(out)
    t_upd = best_of(lambda: jax.block_until_ready(f(*inputs, 20, frame, params)), repeats=7, number=5)
    stream = jax.jit(lambda xs: [x.astype(jnp.float32).sum() for x in xs])   # every input read once
    jax.block_until_ready(stream(inputs))
    t_read = best_of(lambda: jax.block_until_ready(stream(inputs)), repeats=7, number=5)
    read = nbytes(inputs)
    kind = jax.devices()[0].device_kind
    peak = PEAK_BANDWIDTH.get(kind)
    m = min(n, 1024)                                    # the kernel's answer on a slice, against the loop
    check_against_loop(out, numpy_loop(*loop_args([x[:m] for x in inputs], 20, frame, params)))
    rows = [["persistence.update", f"{t_upd * 1e3:.2f}", f"{moved / 1e9:.2f}", f"{moved / t_upd / 1e9:,.0f}",
             f"{moved / t_upd / peak:.0%}" if peak else "-"],
            ["streaming read of its inputs (sum)", f"{t_read * 1e3:.2f}", f"{read / 1e9:.2f}",
             f"{read / t_read / 1e9:,.0f}", f"{read / t_read / peak:.0%}" if peak else "-"]]
    bar = (f" Bar: >= 50% of the card's memory bandwidth (datasheet {peak / 1e12:.2f} TB/s)." if peak
           else f" Bar: >= 50% of the card's memory bandwidth ({kind}: no datasheet figure here).")
    txt = (f"Persistence update at scale, {n:,} instances x {p} surface points, one 64 x 48 depth frame "
           f"(`python benchmarks/memory.py --bandwidth --instances {n} --points {p}`): bytes the update must "
           f"move (inputs read once, outputs written once) per second.{bar}\n\n"
           + table(["program", "ms / call", "GB moved", "GB/s", "of datasheet peak"], rows)
           + f"\n\nThe update moves its bytes at {moved / t_upd / (read / t_read):.0%} of the streaming read's "
           f"rate; its first {m} instances match the NumPy loop.")
    print(txt)
    if a.record:
        record("Persistence update (memory)", txt)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--instances", type=int, help="default 1024 (10,000,000 with --bandwidth)")
    ap.add_argument("--points", type=int, help="default 512 (64 with --bandwidth)")
    ap.add_argument("--rounds", type=int, default=9, help="interleaved timing rounds (kernel and loop)")
    ap.add_argument("--bandwidth", action="store_true", help="bytes/s at scale on the device, no NumPy loop")
    ap.add_argument("--record", action="store_true", help="write the result into BENCHMARKS.md")
    a = ap.parse_args(argv)
    a.instances = a.instances or (10_000_000 if a.bandwidth else 1024)
    a.points = a.points or (64 if a.bandwidth else 512)
    if a.bandwidth:
        return bandwidth(a)
    n, p = a.instances, a.points
    rng = np.random.default_rng(0)
    frame = scene(rng)
    centres = np.stack([rng.uniform(0.5, 5, n), rng.uniform(-3, 3, n), rng.uniform(0, 2, n)], 1)
    points = (centres[:, None] + rng.normal(0, 0.15, (n, p, 3))).astype(np.float32)
    point_valid = rng.random((n, p)) < 0.95
    belief = rng.uniform(0.2, 1.0, n).astype(np.float32)
    active = rng.random(n) < 0.95
    category = rng.integers(0, 40, n).astype(np.int32)
    last_check = rng.integers(0, 20, n).astype(np.int32)
    instances = (belief, active, points, point_valid, category, last_check)
    params = MemoryParams()
    t = 20

    f = jax.jit(persistence.update)
    args = (*map(jnp.asarray, instances), t, frame, params)
    out = jax.block_until_ready(f(*args))
    np_args = loop_args(instances, t, frame, params)
    check_against_loop(out, numpy_loop(*np_args))
    # Interleaved rounds, each timing both (10 kernel calls, one loop): this machine's speed wanders by
    # up to 2x within minutes, and a ratio of two separately timed bests mixes two machine states.
    t_jax, t_np = np.array([(best_of(lambda: jax.block_until_ready(f(*args)), repeats=1, number=10),
                             best_of(lambda: numpy_loop(*np_args), repeats=1)) for _ in range(a.rounds)]).T
    ratio = np.median(t_np / t_jax)

    rows = [["JAX kernel (jit)", f"{np.median(t_jax) * 1e3:.3f}", f"{t_jax.min() * 1e3:.3f}",
             f"{n / np.median(t_jax):,.0f}"],
            ["per-instance NumPy loop", f"{np.median(t_np) * 1e3:.2f}", f"{t_np.min() * 1e3:.2f}",
             f"{n / np.median(t_np):,.0f}"]]
    txt = (f"Persistence update, {n} instances x {p} surface points, 64 x 48 depth "
           f"(`python benchmarks/memory.py`), {a.rounds} interleaved rounds. Bar: JAX >= 100x the NumPy loop."
           f"\n\n" + table(["implementation", "ms / update (median)", "best", "instances / s (median)"], rows)
           + f"\n\nspeed-up: {ratio:.0f}x, the median of the rounds' ratios (range {(t_np / t_jax).min():.0f}-"
           f"{(t_np / t_jax).max():.0f}x); checked {int(np.asarray(out['checked']).sum())} instances, same "
           f"beliefs and deaths as the loop.")
    print(txt)
    if a.record:
        record("Persistence update (memory)", txt)


if __name__ == "__main__":
    main()
