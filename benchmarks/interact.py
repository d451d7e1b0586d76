"""Interaction factor, side by side in one run:

1. Base-pose PSO (JAX) vs pyswarms GlobalBestPSO on the same energy (a NumPy implementation over the
   swarm, checked equal to the JAX one), the same particle count, iterations, coefficients and bounds.
2. Shell IK (JAX DLS) vs pytorch-kinematics PseudoInverseIK on the same IK problems (random
   collision-free arm configurations' EE poses), success measured the same way for both.
3. The whole reachability-shell build at N_IK = 20 (cold: with compilation; warm: compiled).

    python benchmarks/interact.py [--record]
    python benchmarks/interact.py --batch-only [--record]   # batched optimiser throughput, any device
"""
from __future__ import annotations

import argparse
import concurrent.futures
import multiprocessing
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

from omninav_jax.interact import base_pose as bp  # noqa: E402
from omninav_jax.interact.params import InteractConfig, InteractParams  # noqa: E402
from omninav_jax.interact.shell import Shell  # noqa: E402

# The shell builder and the robot need MuJoCo; imported where used, so `--batch-only` runs on a machine
# (the GPU image) that has JAX but not MuJoCo.
R = collision = store = robot = None


def _need_mujoco():
    global R, collision, store, robot
    from omninav_jax.interact import reachability as R_, robot as robot_
    from omninav_jax.interact import self_collision as collision_, shell_store as store_
    R, collision, store, robot = R_, collision_, store_, robot_


# --- 1. PSO ---------------------------------------------------------------------------------------

def scene(rng, n_obs=256):
    """A mug on a table (top at 0.7 m, four legs) plus a wall: world points, all valid."""
    tx, ty = np.linspace(1.0, 1.6, 9), np.linspace(-0.6, 0.6, 17)
    top = np.stack(np.meshgrid(tx, ty, indexing="ij"), -1).reshape(-1, 2)
    obs = [np.c_[top, np.full(len(top), 0.7)]]
    obs.append(np.array([[x, y, z] for x in (1.0, 1.6) for y in (-0.6, 0.6) for z in np.linspace(0, 0.7, 8)]))
    wall = np.c_[rng.uniform(-1.0, 2.0, 200), np.full(200, 1.3), rng.uniform(0, 1.5, 200)]
    obs = np.concatenate(obs + [wall])[:n_obs]
    return np.array([1.1, 0.0, 0.78]), obs


def numpy_energy(X, target, obs, shell, p):
    """Eq. base_objective for a swarm X [n, 3], vectorised NumPy (float64): the same equations as the
    JAX kernel, written independently of it."""
    c, s = np.cos(X[:, 2])[:, None], np.sin(X[:, 2])[:, None]
    def to_base(P):                                              # [m, 3] -> [n, m, 3]
        dx, dy = P[None, :, 0] - X[:, 0:1], P[None, :, 1] - X[:, 1:2]
        return np.stack([c * dx + s * dy, -s * dx + c * dy, np.broadcast_to(P[None, :, 2], dx.shape)], -1)
    def ell(P, cc, E):
        v = P - cc
        return np.einsum("...i,ij,...j->...", v, E, v)
    co, Eo, ci, Ei = (np.asarray(getattr(shell, k), np.float64) for k in ("c_out", "E_out", "c_in", "E_in"))
    d = target[None, :2] - X[:, :2]
    n = np.linalg.norm(d, axis=-1)
    j_align = np.where(n > 0, 1 - (c[:, 0] * d[:, 0] + s[:, 0] * d[:, 1]) / np.where(n > 0, n, 1), 0.0)
    t = to_base(target[None])[:, 0]
    j_target = np.maximum(ell(t, co, Eo) - 1, 0) ** 2 + np.maximum(1 - ell(t, ci, Ei), 0) ** 2
    o = to_base(obs)
    j_shell = np.mean(np.maximum(1 - ell(o, co, Eo), 0) / (1 + np.exp(-(ell(o, ci, Ei) - 1))), axis=1)
    z = (p["r_b"] + p["delta_safe"]) - np.linalg.norm(o[..., :2], axis=-1)
    j_coll = np.mean(np.maximum(z, 0) + np.log1p(np.exp(-np.abs(z))), axis=1)
    w = p["w_align"] + p["w_reach"] + p["w_collision"]
    return (p["w_align"] * j_align + p["w_reach"] * (j_target + p["lambda_shell"] * j_shell)
            + p["w_collision"] * j_coll) / w


def bench_pso(shell, params, n_particles=64, iters=60, seeds=10, batch=256):
    import pyswarms as ps

    rng = np.random.default_rng(0)
    target, obs = scene(rng)
    pd = {k: float(np.asarray(getattr(params, k))) for k in
          ("w_align", "w_reach", "w_collision", "lambda_shell", "r_b", "delta_safe")}
    t_j, o_j = jnp.asarray(target, jnp.float32), jnp.asarray(obs, jnp.float32)
    valid = jnp.ones(len(obs), bool)
    f = lambda X: bp.swarm_energy(X, t_j, o_j, valid, shell, params)
    X = np.c_[rng.uniform(0, 2, (n_particles, 2)) - [0, 1], rng.uniform(-np.pi, np.pi, n_particles)]
    np.testing.assert_allclose(np.asarray(f(jnp.asarray(X, jnp.float32))), numpy_energy(X, target, obs, shell, pd),
                               rtol=1e-4, atol=1e-5)
    r = float(params.coarse_radius)
    lo = np.array([target[0] - r, target[1] - r, -np.pi])
    hi = np.array([target[0] + r, target[1] + r, np.pi])
    w, c1, c2 = (float(np.asarray(getattr(params, k))) for k in ("inertia", "cognitive", "social"))
    # pyswarms clamps every dimension with one (min, max) pair; give ours the same limit.
    vmax = float(params.vmax_frac) * float(np.min(hi - lo))
    params_same = params.replace(vmax_frac=jnp.float32(vmax) / jnp.asarray(hi - lo, jnp.float32))
    one = jax.jit(lambda k: bp.pso(k, f, jnp.asarray(lo, jnp.float32), jnp.asarray(hi, jnp.float32), n_particles,
                                   iters, params_same))
    jax.block_until_ready(one(jax.random.PRNGKey(0)))
    e_ours = [float(one(jax.random.PRNGKey(s))[1]) for s in range(seeds)]
    t_ours = best_of(lambda: jax.block_until_ready(one(jax.random.PRNGKey(1))), repeats=5, number=5)

    # Batched: `batch` targets at once (the same energy, shifted scenes), per-target time.
    shifts = np.c_[rng.uniform(-3, 3, (batch, 2)), np.zeros(batch)]
    many = jax.jit(jax.vmap(lambda k, sft: bp.pso(
        k, lambda X: bp.swarm_energy(X, t_j + sft, o_j + sft, valid, shell, params),
        jnp.asarray(lo, jnp.float32) + sft, jnp.asarray(hi, jnp.float32) + sft, n_particles, iters, params_same)))
    keys = jax.random.split(jax.random.PRNGKey(2), batch)
    sh = jnp.asarray(shifts, jnp.float32)
    jax.block_until_ready(many(keys, sh))
    t_many = best_of(lambda: jax.block_until_ready(many(keys, sh)), repeats=3) / batch

    # The full two-stage optimiser (+ polish), one call: what the agent runs.
    full = jax.jit(lambda k: bp.optimize(k, t_j, o_j, valid, shell, params, InteractConfig(particles=n_particles)))
    jax.block_until_ready(full(jax.random.PRNGKey(0)))
    t_full = best_of(lambda: jax.block_until_ready(full(jax.random.PRNGKey(3))), repeats=5, number=3)
    e_full = [float(full(jax.random.PRNGKey(s)).energy) for s in range(seeds)]

    e_ps, times = [], []
    for s in range(seeds):
        np.random.seed(s)
        opt = ps.single.GlobalBestPSO(n_particles=n_particles, dimensions=3, options={"c1": c1, "c2": c2, "w": w},
                                      bounds=(lo, hi), bh_strategy="nearest", velocity_clamp=(-vmax, vmax))
        t0 = time.perf_counter()
        cost, _ = opt.optimize(lambda X: numpy_energy(X, target, obs, shell, pd), iters=iters, verbose=False)
        times.append(time.perf_counter() - t0)
        e_ps.append(cost)
    t_ps = min(times)
    rows = [["JAX PSO, 1 call (jit)", f"{t_ours * 1e3:.2f}", f"{np.mean(e_ours):.5f} ± {np.std(e_ours):.5f}", "1.0"],
            [f"JAX PSO, batch of {batch} (per target)", f"{t_many * 1e3:.3f}", "—", f"{t_many / t_ours:.2f}"],
            ["JAX two-stage + polish, 1 call", f"{t_full * 1e3:.2f}",
             f"{np.mean(e_full):.5f} ± {np.std(e_full):.5f}", f"{t_full / t_ours:.2f}"],
            ["pyswarms GlobalBestPSO + NumPy energy", f"{t_ps * 1e3:.1f}", f"{np.mean(e_ps):.5f} ± {np.std(e_ps):.5f}",
             f"{t_ps / t_ours:.1f}"]]
    txt = (f"Base-pose PSO, {n_particles} particles x {iters} iterations, {len(obs)} obstacle points, same energy "
           f"(NumPy version checked equal), coefficients w={w:.4f}, c1={c1:.5f}, c2={c2:.5f}, bounds and velocity clamp; final "
           f"energy over {seeds} seeds. Bar: >= 100x pyswarms at equal or lower energy (paper: 2.85 s per call).\n\n"
           + table(["implementation", "ms / call", "final J (mean ± sd)", "time / JAX call"], rows)
           + f"\n\nspeed-up per call: {t_ps / t_ours:.0f}x; batched per target: {t_ps / t_many:.0f}x.")
    return txt


# --- 2. IK ----------------------------------------------------------------------------------------

def ik_problems(chain, n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(np.asarray(chain.lower), np.asarray(chain.upper), (4 * n, 6)).astype(np.float32)
    clear = np.asarray(jax.jit(jax.vmap(lambda x: collision.self_collision_distance(chain, x)))(jnp.asarray(q)))
    q = q[clear > 0][:n]
    p, r = jax.vmap(lambda x: robot.ee_pose(chain, x))(jnp.asarray(q))
    return np.asarray(p), np.asarray(r)


def check(chain, q, p, r):
    """Success as the shell counts it: within joint limits, ≤ 1 mm and ≤ 0.01 rad, by our FK."""
    pp, rr = jax.vmap(lambda x: robot.ee_pose(chain, x))(jnp.asarray(q, jnp.float32))
    pe = np.linalg.norm(np.asarray(pp) - p, axis=-1)
    c = (np.einsum("nij,nij->n", np.asarray(rr), r) - 1) / 2
    re_ = np.arccos(np.clip(c, -1, 1))
    lim = np.all((q >= np.asarray(chain.lower) - 1e-5) & (q <= np.asarray(chain.upper) + 1e-5), axis=-1)
    return (pe <= 1e-3) & (re_ <= 0.01) & lim


def _pk_solve(urdf, lower, upper, T, retries, device="cpu"):
    """pytorch-kinematics PseudoInverseIK on the goals T [n, 4, 4] on torch `device`; returns (seconds,
    solutions, iterations)."""
    import pytorch_kinematics as pk
    import torch

    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    ch = pk.build_serial_chain_from_urdf(urdf, "ee").to(dtype=torch.float32, device=device)
    lim = torch.as_tensor(np.stack([lower, upper], 1), dtype=torch.float32, device=device)
    torch.manual_seed(0)                       # its retry configurations are drawn at construction
    ik = pk.PseudoInverseIK(ch, num_retries=retries, joint_limits=lim, max_iterations=50,
                            early_stopping_any_converged=True, pos_tolerance=1e-3, rot_tolerance=0.01)
    goal = pk.Transform3d(matrix=torch.as_tensor(T, device=device), device=device)
    ik.solve(goal)                             # warm-up, as ours is compiled before timing
    sync()
    t0 = time.perf_counter()
    res = ik.solve(goal)
    sync()
    return time.perf_counter() - t0, res.solutions.cpu().numpy(), int(res.iterations)


def bench_ik(chain, n=1000, retries=10, our_restarts=80, our_iters=30, chunk=1024, torch_devices=("cpu",)):
    p, r = ik_problems(chain, n)

    def ours(run_ik, restarts):
        """Restarts run only on still-unsolved problems; once they are fewer than a chunk, each is copied
        over the chunk so that one call tries many seeds of it at once (as PseudoInverseIK's retries).
        A problem gets at most `restarts` seeds in all."""
        solved = np.zeros(n, bool)
        tries = np.zeros(n, np.int64)
        sol = np.zeros((n, 6), np.float32)
        rounds = 0
        for k in range(restarts):
            todo = np.nonzero(~solved & (tries < restarts))[0]
            if len(todo) == 0:
                break
            rounds += 1
            if len(todo) < chunk:
                todo = np.repeat(todo, min(chunk // len(todo), restarts - tries[todo].max()))
            np.add.at(tries, todo, 1)
            for s in range(0, len(todo), chunk):
                ii = todo[s:s + chunk]
                m = len(ii)
                pad = np.concatenate([ii, np.full(chunk - m, ii[0])])
                q, ok = run_ik(p[pad], r[pad], np.int32(k), np.int32(s))
                q, ok = np.asarray(q)[:m], np.asarray(ok)[:m]
                sol[ii[ok]] = q[ok]
                solved[ii[ok]] = True
        return sol, solved, rounds

    rows, t_ours = [], None
    plat = jax.devices()[0].platform
    for method in ("closed_form", "dls"):
        cfg = R.ShellConfig(chunk=chunk, ik_iters=our_iters, symmetric_gripper=False, ik_method=method)
        run_ik = R.chunk_programs(chain, cfg)[0]
        ours(run_ik, our_restarts)
        t0 = time.perf_counter()
        sol, _, rounds = ours(run_ik, our_restarts)
        t = time.perf_counter() - t0
        t_ours = t if t_ours is None else t_ours          # the first row, the closed form, is the reference
        name = (f"JAX closed form (ours, {plat}), {rounds} round(s)" if method == "closed_form" else
                f"JAX DLS (ours, {plat}), {our_iters} iterations, {rounds} rounds")
        rows.append([name, f"{t:.4f}", f"{n / t:,.0f}", f"{check(chain, sol, p, r).mean():.1%}",
                     "1.0x" if t == t_ours else f"{t / t_ours:.0f}x slower"])

    T = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = r, p
    # In a fresh process: after JAX has run here, its CPU thread pool slows torch ~10x on 2 cores.
    ctx = multiprocessing.get_context("spawn")
    pk_iters = "-"                                      # no PseudoInverseIK row without torch devices
    for dev in torch_devices:
        with concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as ex:
            t_pk, sols, pk_iters = ex.submit(_pk_solve, robot.urdf_text(robot.load_model()), np.asarray(chain.lower),
                                             np.asarray(chain.upper), T, retries, dev).result()
        ok_pk = np.zeros(n, bool)
        for k in range(retries):
            ok_pk |= check(chain, sols[:, k], p, r)
        rows.append([f"pytorch-kinematics PseudoInverseIK (torch {dev})", f"{t_pk:.3f}", f"{n / t_pk:,.0f}",
                     f"{ok_pk.mean():.1%}", f"{t_pk / t_ours:.0f}x slower"])
    txt = (f"Shell IK, {n} reachable EE poses (random collision-free X5 configurations). Ours, closed form "
           f"(`analytic_ik`): restart k takes the k-th of the 8 branches within the joint limits; DLS: {our_iters} iterations per restart "
           f"(seed 0 aims joint 1, later seeds uniform). Both: up to {our_restarts} restarts per problem on the "
           f"still-unsolved ones, copied over a {chunk}-problem call once fewer remain. PseudoInverseIK: 50 iterations, "
           f"{retries} retries in parallel, joint limits, its default early stop (it stopped after {pk_iters} iterations). "
           f"Success for all: a returned solution within the joint limits and 1 mm / 0.01 rad by the same FK. "
           f"Bar: >= 100x at the same success.\n\n"
           + table(["solver", "s", "problems / s", "success", "relative"], rows))
    return txt


# --- 3. The shell build ---------------------------------------------------------------------------

def bench_shell():  # noqa: D401
    cfg = R.ShellConfig()
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        _, info, path = store.build_shell(cfg, Path(d) / "a")
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        shell, info, path = store.build_shell(cfg, Path(d) / "b")
        warm = time.perf_counter() - t0
    txt = (f"Reachability shell build, N_IK = {cfg.n_ik}, {len(cfg.grid())} grid positions ({cfg.grid_step} m), "
           f"{info['problems']:,} IK hypotheses, "
           + (f"{cfg.seeds} restarts (the k-th closed-form branch within the limits)" if cfg.ik_method == "closed_form"
              else f"{cfg.seeds} DLS restarts x {cfg.ik_iters} iterations")
           + f", ψ_th = {cfg.psi_th}. "
           f"Bar: < 10 s on this CPU (paper: 1125.40 s).\n\n"
           + table(["", "s"], [["cold (compiles included)", f"{cold:.2f}"], ["warm (compiled)", f"{warm:.2f}"],
                                ["of which IK + collision (warm)", f"{info['ik_seconds']:.2f}"]])
           + f"\n\n|W| = {info['n_w']}, shell fit precision {info['precision']:.3f}, recall {info['recall']:.3f}; "
           f"hypotheses solved after each restart: {info['solved_per_round']}.")
    return txt, shell


def bench_batch(sizes=(1024, 4096, 16384), n_particles=64):
    """Throughput of the full two-stage optimiser (+ polish) vmapped over targets, each with its own
    256-point obstacle set: what the batched closed loop runs. Any device."""
    rng = np.random.default_rng(0)
    target, obs = scene(rng)
    shell = Shell(c_out=jnp.array([0.1, 0.0, 0.5]), E_out=jnp.diag(jnp.array([1 / 0.6**2, 1 / 0.6**2, 1 / 0.5**2])),
                  c_in=jnp.array([0.0, 0.0, 0.35]), E_in=jnp.diag(jnp.array([1 / 0.3**2, 1 / 0.3**2, 1 / 0.35**2])))
    params, cfg = InteractParams(), InteractConfig(particles=n_particles)
    f = jax.jit(lambda k, t, o, m: bp.optimize_batch(k, t, o, m, shell, params, cfg))
    rows = []
    for b in sizes:
        sh = np.c_[rng.uniform(-3, 3, (b, 2)), np.zeros(b)].astype(np.float32)
        t = jnp.asarray(target[None] + sh, jnp.float32)
        o = jnp.asarray(obs[None] + sh[:, None], jnp.float32)
        m = jnp.ones(o.shape[:2], bool)
        k = jax.random.split(jax.random.PRNGKey(0), b)
        out = f(k, t, o, m)
        jax.block_until_ready(out)
        dt = best_of(lambda: jax.block_until_ready(f(k, t, o, m)), repeats=3)
        ok = float(np.mean(np.asarray(out.reachable)))
        rows.append([b, f"{dt * 1e3:.1f}", f"{b / dt:,.0f}", f"{ok:.1%}"])
    dev = jax.devices()[0]
    return (f"Batched base-pose optimisation (two-stage PSO {n_particles} particles x "
            f"({cfg.iters_coarse} + {cfg.iters_fine}) iterations + {cfg.polish_steps} Adam steps, 256 obstacle points "
            f"per target) on {dev.device_kind}. DESIGN bar: >= 10^4 solves/s batched on one H100.\n\n"
            + table(["batch", "ms / batch", "solves / s", "reachable"], rows))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--record", action="store_true", help="write the result into BENCHMARKS.md")
    ap.add_argument("--batch-only", action="store_true", help="only the batched optimiser (runs without MuJoCo)")
    ap.add_argument("--torch-devices", default="cpu", help="devices PseudoInverseIK runs on, e.g. cpu,cuda")
    a = ap.parse_args(argv)
    if a.batch_only:
        txt = bench_batch()
        print(txt)
        if a.record:
            record("Batched base-pose optimisation (interact, accelerator)", txt)
        return
    _need_mujoco()
    load = os.getloadavg()[0]
    shell_txt, shell = bench_shell()
    chain = robot.chain_for()
    pso_txt = bench_pso(shell, InteractParams())
    ik_txt = bench_ik(chain, torch_devices=tuple(a.torch_devices.split(",")))
    load_txt = f"Load average at the start: {load:.2f} ({os.cpu_count()} cores, shared)."
    for t in (pso_txt, ik_txt, shell_txt, load_txt):
        print(t, "\n")
    if a.record:
        # CPU sections keep their historical names; an accelerator's run gets its own sections.
        on = "" if jax.devices()[0].platform == "cpu" else f", {jax.devices()[0].platform}"
        record(f"Base-pose PSO (interact{on})", pso_txt + "\n\n" + load_txt)
        record(f"Shell IK (interact{on})", ik_txt + "\n\n" + load_txt)
        record(f"Reachability shell build (interact{on})", shell_txt + "\n\n" + load_txt)


if __name__ == "__main__":
    main()
