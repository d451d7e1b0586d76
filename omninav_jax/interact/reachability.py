"""Offline reachability shell (paper Section MR, Eqs. point_reachability, high_reachability,
outer_ellipsoid, inner_ellipsoid, reachability_shell).

Build: end-effector positions p on a grid in the base frame; N_IK = 20 orientations each (`orientation_set`);
batched IK, closed-form (`closed_form_ik`, every branch) or damped least squares (`solve_ik`) from several
seeds, with joint limits and a self-collision
check of the arm against itself, the base and the floor (`self_collision_distance`); ψ(p) = N_valid / N_IK;
W = {ψ ≥ ψ_th}; a dual-ellipsoid shell fitted to W (`fit_shell`). Saved as a plain npz (no pickle)
keyed by a hash of the MJCF text and the build settings.

`omninav shell build [--out DIR]` is `main(argv)`.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import os
import sys
import time
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Bool, Float

from ..xla import einsum, matmul
from . import analytic_ik, robot
from . import unrolled as U

FORMAT_VERSION = 2


# The shell and Eqs. outer_ellipsoid, inner_ellipsoid, reachability_shell live in `shell` (no MuJoCo,
# so the online kernels never import the simulator); re-exported here.
from .shell import Shell, d_in, d_out, ellipsoid_distance, in_shell  # noqa: E402,F401


# --- Build settings -------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ShellConfig:
    """Everything that defines a shell build; all of it is hashed into the file's key.

    grid_*: the sampled box in the base frame (m) and its step. The box covers the arm's reach from its
      mount (0.05, 0, 0.33) (X5 links sum to ~0.8 m) and stops at the floor. 8 cm: 7,000 positions,
      4,600 within the reach bound, 92,000 hypotheses at N_IK = 20 (the paper gives no grid).
    n_ik: N_IK, orientation hypotheses per position (paper: 20).
    ik_method: "closed_form" (`analytic_ik`: restart k takes the k-th of the 8 / 16 closed-form branches
      within the joint limits, in branch order; with `seeds` at least the number of such branches a
      hypothesis fails only when none is collision-free) or
      "dls" (damped least squares from seeds, for arms without the closed form's structure).
    seeds: IK restarts per hypothesis; restart k only runs on hypotheses still unsolved.
    ik_iters: DLS iterations per restart: 12, since on the grid's hypotheses 93% of what 30 iterations
      solve is solved within 10 (DLS converges quadratically near a solution); restarts buy more. damping: λ of the DLS step (m). rot_weight: metres per radian
      in the task-space error. max_step: joint step clamp (rad). Tuned on random reachable poses.
    symmetric_gripper: an orientation hypothesis also counts as solved by its half turn about the
      approach axis (the parallel gripper grasps the same either way up).
    pos_tol / rot_tol: a hypothesis is solved at ≤ 1 mm and ≤ 0.01 rad (the issue's IK bar).
    collision_margin: clearance (m) required between non-adjacent capsules, the base and the floor.
    psi_th: ψ_th of Eq. high_reachability (the paper gives no value). 0.1: at least 2 of 20 approach
      directions. The X5's wrist (joints 4-6 limited to about ±1.6 rad) admits at most ~5 of the 20
      directions anywhere (measured max ψ = 0.25 on the 8 cm grid, one point 0.5), so a higher
      threshold leaves a scattered W that no pair of ellipsoids fits (precision 0.2 at ψ_th = 0.25).
    fit_steps / fit_sharpness: Adam steps and the logistic sharpness of the soft shell in the fit.
    chunk: IK problems per compiled call (a static size; the last chunk is padded).
    """

    grid_lo: tuple[float, float, float] = (-0.70, -0.80, 0.0)
    grid_hi: tuple[float, float, float] = (0.90, 0.80, 1.25)
    grid_step: float = 0.08
    n_ik: int = 20
    ik_method: str = "closed_form"
    seeds: int = 3
    ik_iters: int = 12
    damping: float = 0.005
    rot_weight: float = 0.3
    max_step: float = 1.0
    symmetric_gripper: bool = True
    pos_tol: float = 1e-3
    rot_tol: float = 0.01
    collision_margin: float = 0.0
    psi_th: float = 0.1
    fit_steps: int = 300
    fit_sharpness: float = 100.0
    chunk: int = 8192
    seed: int = 0

    def __post_init__(self):
        if len(self.grid_lo) != 3 or len(self.grid_hi) != 3 or any(h <= l for l, h in zip(self.grid_lo, self.grid_hi)):
            raise ValueError("ShellConfig: grid_hi must exceed grid_lo in x, y, z")
        for f in ("n_ik", "seeds", "ik_iters", "fit_steps", "chunk"):
            if int(getattr(self, f)) <= 0:
                raise ValueError(f"ShellConfig.{f} must be positive")
        if self.grid_step <= 0 or self.pos_tol <= 0 or self.rot_tol <= 0 or self.damping < 0:
            raise ValueError("ShellConfig: grid_step, pos_tol, rot_tol must be > 0 and damping >= 0")
        if self.ik_method not in ("closed_form", "dls"):
            raise ValueError(f"ShellConfig.ik_method must be 'closed_form' or 'dls', not {self.ik_method!r}")
        if not 0.0 < self.psi_th <= 1.0:
            raise ValueError("ShellConfig.psi_th must be in (0, 1]")

    def grid(self) -> np.ndarray:
        axes = [np.arange(l, h + 1e-9, self.grid_step) for l, h in zip(self.grid_lo, self.grid_hi)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)

    def key(self, model_path=None) -> str:
        h = hashlib.sha256()
        h.update(Path(model_path or robot.MODEL_PATH).read_bytes())
        h.update(json.dumps(dataclasses.asdict(self), sort_keys=True).encode())
        h.update(str(FORMAT_VERSION).encode())
        return h.hexdigest()


DEFAULT_CONFIG = ShellConfig()


# --- Orientation hypotheses -------------------------------------------------------------------------

def orientation_set(n: int) -> np.ndarray:
    """N end-effector rotations [n, 3, 3]: approach directions (the EE's x axis, along which the gripper
    points) on a Fibonacci sphere, which is near-uniform over S²; the roll about the approach is fixed by
    keeping the finger axis (EE y) horizontal — a grasp of an upright object does not need other rolls.
    Deterministic, so the shell is reproducible."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5 ** 0.5) * i
    r = np.sqrt(1.0 - z * z)
    a = np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
    up = np.array([0.0, 0.0, 1.0])
    y = np.cross(up, a)
    ny = np.linalg.norm(y, axis=-1, keepdims=True)
    y = np.where(ny > 1e-6, y / np.maximum(ny, 1e-12), np.array([0.0, 1.0, 0.0]))
    zc = np.cross(a, y)
    return np.stack([a, y, zc], -1).astype(np.float32)          # columns: x = approach, y, z


# --- IK ---------------------------------------------------------------------------------------------

def _spd_solve(a, b):
    """Solve a x = b for a small symmetric positive-definite a (nested lists of same-shaped arrays) by an
    unrolled Cholesky factorisation: elementwise over the batch, which XLA fuses (faster on CPU than a
    batched LAPACK solve; a + λ²I is SPD for λ > 0). Returns x as a list."""
    n = len(b)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = a[j][j] - sum(L[j][k] * L[j][k] for k in range(j))
        L[j][j] = jnp.sqrt(jnp.maximum(d, 1e-20))
        for i in range(j + 1, n):
            L[i][j] = (a[i][j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return x


_FLIP = np.diag([1.0, -1.0, -1.0]).astype(np.float32)     # 180° about the approach (EE x) axis


def _rot_err(r_goal, r, symmetric):
    """Geodesic angle between r_goal and r (nested lists); `symmetric`: the smaller one to r_goal and to
    its half turn about the approach axis (r_goal·diag(1, −1, −1))."""
    t0 = U.trace_ab_t(r_goal, r, (0,))
    t12 = U.trace_ab_t(r_goal, r, (1, 2))
    tr = jnp.where(symmetric, t0 + jnp.abs(t12), t0 + t12)
    return jnp.arccos(jnp.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def _ik_lists(chain, p_goal, r_goal, qs, iters, damping, rot_weight, max_step, symmetric):
    """DLS IK on per-joint arrays (lists of same-shaped arrays, `unrolled`); returns (qs, pos_err, rot_err)."""
    lo, hi = U.const(chain.lower), U.const(chain.upper)

    def step(_, qs):
        pos, _, axes, p, r = robot.fk_lists(chain, list(qs))
        jp = [U.cross(axes[i], U.vsub(p, pos[i + 1])) for i in range(6)]       # column i: a_i × (p − o_i)
        e_p = U.vsub(p_goal, p)
        # 0.5 Σ_k r_k × r*_k = sin(θ)·axis (r_k the columns): a smooth rotation error whose DLS step
        # turns r toward r*. A parallel gripper is symmetric under a half turn about its approach axis
        # (r*·diag(1, −1, −1)): aim at the nearer twin, the one with the larger tr(r* rᵀ).
        sign = jnp.where(symmetric & (U.trace_ab_t(r_goal, r, (1, 2)) < 0.0), -1.0, 1.0)
        c = [U.cross(U.col(r, k), U.col(r_goal, k)) for k in range(3)]
        e_r = [0.5 * (c[0][i] + sign * (c[1][i] + c[2][i])) for i in range(3)]
        J = [[jp[i][a] for i in range(6)] for a in range(3)] + \
            [[rot_weight * axes[i][a] for i in range(6)] for a in range(3)]     # rows of the 6x6 Jacobian
        e = e_p + [rot_weight * x for x in e_r]
        A = [[None] * 6 for _ in range(6)]
        for a in range(6):
            for b in range(a, 6):
                A[a][b] = A[b][a] = U.add(U.dot(J[a], J[b]), damping ** 2 if a == b else 0.0)
        x = _spd_solve(A, e)
        dq = [U.dot([J[a][i] for a in range(6)], x) for i in range(6)]
        m = functools.reduce(jnp.maximum, [jnp.abs(d) for d in dq])
        k = jnp.minimum(1.0, max_step / (m + 1e-12))
        return tuple(jnp.clip(qs[i] + dq[i] * k, lo[i], hi[i]) for i in range(6))

    qs = jax.lax.fori_loop(0, iters, step, tuple(qs))
    _, _, _, p, r = robot.fk_lists(chain, list(qs))
    pe = jnp.sqrt(U.dot(U.vsub(p, p_goal), U.vsub(p, p_goal)))
    return qs, pe, _rot_err(r_goal, r, symmetric)


def solve_ik(chain: robot.ArmChain, p_goal: Float[Array, "n 3"], r_goal: Float[Array, "n 3 3"],
             q0: Float[Array, "n 6"], iters: int, damping=0.005, rot_weight=0.3, max_step=1.0, symmetric=False):
    """Batched damped least squares (Jᵀ(JJᵀ + λ²I)⁻¹e) with joint-limit projection and a step clamp.
    Returns (q, pos_err, rot_err) per problem. `symmetric`: the goal rotation and its half turn about
    the approach axis are equivalent (a parallel gripper). `iters` is static; the rest may be traced.
    Leading axes of the inputs are batch axes (one problem: p_goal [3], r_goal [3, 3], q0 [6])."""
    p_goal, r_goal, q0 = jnp.asarray(p_goal), jnp.asarray(r_goal), jnp.asarray(q0)
    pg = [p_goal[..., a] for a in range(3)]
    rg = [[r_goal[..., a, b] for b in range(3)] for a in range(3)]
    qs, pe, re_ = _ik_lists(chain, pg, rg, [q0[..., i] for i in range(6)], iters, damping, rot_weight, max_step,
                            jnp.asarray(symmetric))
    return jnp.stack(qs, -1), pe, re_


def pose_errors(chain: robot.ArmChain, q: Float[Array, "... 6"], p_goal: Float[Array, "... 3"],
                r_goal: Float[Array, "... 3 3"], symmetric=False):
    """(position error, rotation error) of configurations q against EE goals by FK, as `solve_ik`
    reports them; the goals broadcast against q's batch shape."""
    p, r = robot.fk_lists(chain, [q[..., i] for i in range(6)])[3:]
    p_goal, r_goal = jnp.asarray(p_goal), jnp.asarray(r_goal)
    pg = [p_goal[..., a] for a in range(3)]
    rg = [[r_goal[..., a, b] for b in range(3)] for a in range(3)]
    d = U.vsub(p, pg)
    return jnp.sqrt(U.dot(d, d)), _rot_err(rg, r, jnp.asarray(symmetric))


def closed_form_ik(chain: robot.ArmChain, p_goal: Float[Array, "... 3"], r_goal: Float[Array, "... 3 3"], k,
                   symmetric=False):
    """The k-th (from 0) closed-form branch (`analytic_ik.branches`) that has a real solution within the
    joint limits, in branch order, with its position and rotation errors by FK (as `solve_ik`; a
    degenerate branch, at a wrist singularity, shows there). Where fewer than k + 1 branches qualify,
    the errors are inf. k may be traced."""
    qb, solvable = analytic_ik.branches(chain, p_goal, r_goal, symmetric)                 # [..., K, 6]
    ok = solvable & within_limits(chain, qb)
    hit = ok & (jnp.cumsum(ok, -1) == k + 1)
    q = jnp.sum(jnp.where(hit[..., None], qb, 0.0), -2)
    pe, re_ = pose_errors(chain, q, p_goal, r_goal, symmetric)
    found = jnp.any(hit, -1)
    return q, jnp.where(found, pe, jnp.inf), jnp.where(found, re_, jnp.inf)


def within_limits(chain: robot.ArmChain, q: Float[Array, "... 6"]) -> Bool[Array, "..."]:
    return jnp.all((q >= chain.lower - 1e-6) & (q <= chain.upper + 1e-6), -1)


def seed_configs(chain: robot.ArmChain, key, p_goal: Float[Array, "n 3"], k: Array) -> Float[Array, "n 6"]:
    """IK seed k: restart 0 turns joint 1 toward the goal (the arm's only yaw joint) with the other joints
    mid-range; later restarts are uniform within the limits."""
    n = p_goal.shape[0]
    u = jax.random.uniform(key, (n, 6))
    rand = chain.lower + u * (chain.upper - chain.lower)
    mount = chain.offset_pos[0]
    yaw = jnp.arctan2(p_goal[:, 1] - mount[1], p_goal[:, 0] - mount[0])
    mid = jnp.broadcast_to(0.5 * (chain.lower + chain.upper), (n, 6))
    first = mid.at[:, 0].set(jnp.clip(yaw, chain.lower[0], chain.upper[0]))
    return jnp.where(k == 0, first, rand)


# --- Self-collision -----------------------------------------------------------------------------------

def segment_distance(a0, a1, b0, b1):
    """Distance between segments [a0, a1] and [b0, b1] (closest points with clamping, Ericson,
    Real-Time Collision Detection §5.1.9); a zero-length segment is a point."""
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a, e, f = matmul(d1, d1), matmul(d2, d2), matmul(d2, r)
    c, b = matmul(d1, r), matmul(d1, d2)
    eps = 1e-12
    a_s, e_s = jnp.maximum(a, eps), jnp.maximum(e, eps)
    # Ericson's a e - b^2 and b f - c e through the cross product n = d1 x d2 (the same values:
    # |n|^2 and ((n x d2) . r)): in float32 the dot-product forms cancel for nearly parallel segments
    # (relative error ~eps / sin^2 of their angle, measured: 18 um off for touching segments 0.6 deg
    # apart), the cross-product forms lose only ~eps / sin.
    n = jnp.cross(d1, d2)
    denom = matmul(n, n)
    s_gen = jnp.where(denom > eps, jnp.clip(matmul(jnp.cross(n, d2), r) / jnp.maximum(denom, eps), 0.0, 1.0), 0.0)
    t_gen = (b * s_gen + f) / e_s
    s_gen = jnp.where(t_gen < 0.0, jnp.clip(-c / a_s, 0.0, 1.0),
                      jnp.where(t_gen > 1.0, jnp.clip((b - c) / a_s, 0.0, 1.0), s_gen))
    t_gen = jnp.clip(t_gen, 0.0, 1.0)
    # Degenerate cases: a is a point (s = 0), e is a point (t = 0).
    s = jnp.where(a <= eps, 0.0, jnp.where(e <= eps, jnp.clip(-c / a_s, 0.0, 1.0), s_gen))
    t = jnp.where(a <= eps, jnp.where(e <= eps, 0.0, jnp.clip(f / e_s, 0.0, 1.0)),
                  jnp.where(e <= eps, 0.0, t_gen))
    return jnp.linalg.norm((a0 + s * d1) - (b0 + t * d2))


def _point_box_distance(p, c, rot, half):
    """Distance from a point to a box (0 inside)."""
    local = matmul(rot.T, p - c)
    return jnp.linalg.norm(jnp.maximum(jnp.abs(local) - half, 0.0))


def collision_pairs(chain: robot.ArmChain):
    """Capsule pairs to check: links at least two joints apart (adjacent links touch at their joint),
    except within the wrist (links 4-6: three joints within a 10 cm housing, whose capsules
    touch in every configuration, as MoveIt's setup assistant would find); link 0 (base and arm mount)
    against links ≥ 2; base boxes against links ≥ 2. Static."""
    links = chain.cap_link
    wrist = lambda l: l >= 4
    pairs = [(i, j) for i in range(len(links)) for j in range(i + 1, len(links))
             if abs(links[i] - links[j]) >= 2 and max(links[i], links[j]) >= 2
             and not (wrist(links[i]) and wrist(links[j]))]
    box_caps = [i for i, l in enumerate(links) if l >= 2]
    return np.array(pairs, np.int32).reshape(-1, 2), np.array(box_caps, np.int32)


def self_collision_distance(chain: robot.ArmChain, q: Float[Array, "6"], n_box_samples: int = 8) -> Float[Array, ""]:
    """Smallest signed clearance (m) of the arm: capsule–capsule (exact segment distance), capsule–base box
    (the capsule's axis sampled at `n_box_samples` points), and the moving links against the floor z = 0.
    Negative = in collision."""
    pos, rot, _, _, _ = robot.fk(chain, q)
    li = np.asarray(chain.cap_link)
    a = pos[li] + einsum("cij,cj->ci", rot[li], chain.cap_a)
    b = pos[li] + einsum("cij,cj->ci", rot[li], chain.cap_b)
    r = chain.cap_r
    pairs, box_caps = collision_pairs(chain)
    i, j = pairs[:, 0], pairs[:, 1]
    dcc = jax.vmap(segment_distance)(a[i], b[i], a[j], b[j])
    cc = jnp.min(dcc - r[i] - r[j])
    s = jnp.linspace(0.0, 1.0, n_box_samples)
    pts = a[box_caps, None, :] + s[None, :, None] * (b[box_caps] - a[box_caps])[:, None, :]    # [c, s, 3]
    dbox = jax.vmap(lambda c, R, h: jax.vmap(jax.vmap(lambda p: _point_box_distance(p, c, R, h)))(pts))(
        chain.box_pos, chain.box_rot, chain.box_half)                                            # [k, c, s]
    cb = jnp.min(jnp.min(dbox, axis=(0, 2)) - r[box_caps])
    moving = np.nonzero(li >= 1)[0]
    floor = jnp.min(jnp.minimum(a[moving, 2], b[moving, 2]) - r[moving])
    return jnp.minimum(jnp.minimum(cc, cb), floor)


def _shell_ik(chain, p_goal, r_goal, q0, k, cfg: ShellConfig):
    """Restart k of the build's IK: the k-th closed-form branch, or DLS from the seed q0."""
    if cfg.ik_method == "closed_form":
        return closed_form_ik(chain, p_goal, r_goal, k, cfg.symmetric_gripper)
    return solve_ik(chain, p_goal, r_goal, q0, cfg.ik_iters, cfg.damping, cfg.rot_weight, cfg.max_step,
                    cfg.symmetric_gripper)


def check_hypotheses(chain, p_goal, r_goal, q0, cfg: ShellConfig, k=0):
    """IK (restart k) + validity for a batch: (q, valid, pos_err, rot_err, clearance)."""
    q, pe, re_ = _shell_ik(chain, p_goal, r_goal, q0, k, cfg)
    clear = jax.vmap(lambda x: self_collision_distance(chain, x))(q)
    valid = kinematic_ok(chain, q, pe, re_, cfg) & (clear >= cfg.collision_margin)
    return q, valid, pe, re_, clear


def kinematic_ok(chain, q, pe, re_, cfg: ShellConfig):
    return (pe <= cfg.pos_tol) & (re_ <= cfg.rot_tol) & within_limits(chain, q)


def may_reach(chain: robot.ArmChain, points: np.ndarray, rots: np.ndarray, symmetric: bool = False) -> np.ndarray:
    """[G, R] bool: False where no joint configuration can put the EE at (points[g], rots[r]) (NumPy).

    Joint 6's origin o6 = p − R·ee_rotᵀ·ee_pos is fixed by the EE pose, and must lie within
    Σ‖offset_pos[2:]‖ of joint 2 (triangle inequality). Joint 2 sweeps a circle of radius ‖o2_xy‖ about
    joint 1's vertical axis at height p1_z + o2_z; (ρ − r)_+ under-estimates the distance to that circle.
    So the test never rejects a reachable pose (`symmetric`: either half-turn twin of R will do)."""
    p1, o2 = np.asarray(chain.offset_pos[0]), np.asarray(chain.offset_pos[1])
    centre = p1 + np.array([0.0, 0.0, o2[2]])
    rad_xy = float(np.linalg.norm(o2[:2]))
    reach6 = float(np.sum(np.linalg.norm(np.asarray(chain.offset_pos[2:]), axis=-1)))
    tool = np.asarray(chain.ee_rot).T @ np.asarray(chain.ee_pos)
    keep = np.zeros((len(points), len(rots)), bool)
    for rr in ([rots, rots @ _FLIP] if symmetric else [rots]):
        o6 = np.asarray(points)[:, None, :] - (rr @ tool)[None]                          # [G, R, 3]
        dxy = np.maximum(np.linalg.norm(o6[..., :2] - centre[:2], axis=-1) - rad_xy, 0.0)
        keep |= np.hypot(dxy, o6[..., 2] - centre[2]) <= reach6 + 1e-6
    return keep


def reachability_scores(cfg: ShellConfig, chain: robot.ArmChain | None = None, points: np.ndarray | None = None,
                        progress=None) -> dict:
    """ψ(p) (Eq. point_reachability) for every grid point. Returns points [G, 3], psi [G], n_valid [G],
    and timing / problem counts. Hypotheses that `may_reach` rejects count as failed without IK."""
    chain = chain if chain is not None else chain_for()
    pts = cfg.grid() if points is None else np.asarray(points, np.float32)
    rots = orientation_set(cfg.n_ik)
    keep = may_reach(chain, pts, rots, cfg.symmetric_gripper)                        # [G, n_ik]
    candidate = keep.any(axis=1)
    g, n_ik = len(pts), cfg.n_ik
    prob_pos, prob_rot = np.nonzero(keep)
    solved = np.zeros(len(prob_pos), bool)
    run_ik, run_clear = _compiled(chain, cfg)
    t0 = time.perf_counter()
    n_solved_per_round = []
    for k in range(cfg.seeds):
        todo = np.nonzero(~solved)[0]
        if len(todo) == 0:
            break
        q_all = np.zeros((len(todo), 6), np.float32)
        conv = np.zeros(len(todo), bool)
        for s in range(0, len(todo), cfg.chunk):
            idx = todo[s:s + cfg.chunk]
            idx_p = np.concatenate([idx, np.full(cfg.chunk - len(idx), idx[0])])
            q, ok = run_ik(pts[prob_pos[idx_p]], rots[prob_rot[idx_p]], np.int32(k), np.int32(s))
            q_all[s:s + len(idx)] = np.asarray(q)[:len(idx)]
            conv[s:s + len(idx)] = np.asarray(ok)[:len(idx)]
            if progress is not None:
                progress(k, s + len(idx), len(todo))
        # Self-collision only where IK converged (most hypotheses of the grid do not).
        ci = np.nonzero(conv)[0]
        free = np.zeros(len(ci), bool)
        for s in range(0, len(ci), cfg.chunk):
            idx = ci[s:s + cfg.chunk]
            qp = np.concatenate([q_all[idx], np.zeros((cfg.chunk - len(idx), 6), np.float32)])
            free[s:s + len(idx)] = np.asarray(run_clear(qp))[:len(idx)]
        solved[todo[ci[free]]] = True
        n_solved_per_round.append(int(solved.sum()))
    elapsed = time.perf_counter() - t0
    n_valid = np.zeros(g, np.int32)
    np.add.at(n_valid, prob_pos, solved.astype(np.int32))
    return dict(points=pts, psi=(n_valid / n_ik).astype(np.float32), n_valid=n_valid, candidate=candidate,
                problems=int(len(prob_pos)), solved_per_round=n_solved_per_round, ik_seconds=elapsed)


_COMPILED: dict = {}


def _compiled(chain, cfg: ShellConfig):
    """The chunk-sized IK program and collision program, compiled once per (chain, settings). The IK
    program draws restart k's seeds for the chunk at offset s from PRNGKey(cfg.seed) folded with (k, s),
    inside the program (no host-side key arithmetic between calls)."""
    k = (id(chain), cfg)
    if k not in _COMPILED:
        @jax.jit
        def run_ik(pg, rg, k_seed, offset):
            key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), k_seed), offset)
            q0 = seed_configs(chain, key, pg, k_seed)
            q, pe, re_ = _shell_ik(chain, pg, rg, q0, k_seed, cfg)
            return q, kinematic_ok(chain, q, pe, re_, cfg)

        @jax.jit
        def run_clear(q):
            return jax.vmap(lambda x: self_collision_distance(chain, x))(q) >= cfg.collision_margin

        _COMPILED[k] = (chain, run_ik, run_clear)      # holding the chain keeps its id unique
    return _COMPILED[k][1:]


# --- Dual-ellipsoid fit -------------------------------------------------------------------------------

def _spd(l_flat):
    """A symmetric positive-definite 3x3 from 6 free numbers (Cholesky factor with softplus diagonal)."""
    L = jnp.zeros((3, 3)).at[jnp.tril_indices(3)].set(l_flat)
    d = jax.nn.softplus(jnp.diag(L)) + 1e-3
    L = L.at[jnp.diag_indices(3)].set(d)
    return matmul(L, L.T)


def _inv_softplus(x):
    return np.log(np.expm1(np.maximum(x, 1e-6)))


def _chol_params(E):
    L = np.linalg.cholesky(E)
    L[np.diag_indices(3)] = _inv_softplus(np.diag(L) - 1e-3)
    return L[np.tril_indices(3)]


def _moment_ellipsoid(x: np.ndarray):
    """Centre and shape of the ellipsoid whose uniform distribution has x's mean and covariance:
    cov = A / 5 for {v | vᵀ A⁻¹ v ≤ 1} in 3D, so E = (5 cov)⁻¹."""
    c = x.mean(0)
    cov = np.cov(x.T) + 1e-4 * np.eye(3)
    return c, np.linalg.inv(5.0 * cov)


def _fit_loss(th, P, Y, w_pos, w_neg, k):
    do = ellipsoid_distance(P, th["c_out"], _spd(th["l_out"]))
    di = ellipsoid_distance(P, th["c_in"], _spd(th["l_in"]))
    log_m = jax.nn.log_sigmoid(k * (1.0 - do)) + jax.nn.log_sigmoid(k * (di - 1.0))
    log_1m = jnp.log(-jnp.expm1(jnp.minimum(log_m, -1e-6)))
    return -jnp.mean(w_pos * Y * log_m + w_neg * (1 - Y) * log_1m)


@functools.partial(jax.jit, static_argnames=("steps",))
def _fit_run(theta, P, Y, w_pos, w_neg, sharpness, steps):
    opt = optax.adam(0.01)

    def body(carry, t):
        th, st = carry
        # Anneal the logistic sharpness from 5 to `sharpness` (geometric): wide gradients first, a
        # near-hard boundary at the end (a soft one biases the boundary toward the minority class).
        k = 5.0 * (sharpness / 5.0) ** (t / max(steps - 1, 1))
        l, g = jax.value_and_grad(_fit_loss)(th, P, Y, w_pos, w_neg, k)
        u, st = opt.update(g, st, th)
        return (optax.apply_updates(th, u), st), l

    (th, _), ls = jax.lax.scan(body, (theta, opt.init(theta)), jnp.arange(steps, dtype=jnp.float32))
    return Shell(c_out=th["c_out"], E_out=_spd(th["l_out"]), c_in=th["c_in"], E_in=_spd(th["l_in"])), ls[-1]


def fit_shell(points: np.ndarray, in_w: np.ndarray, steps: int = 300, sharpness: float = 100.0) -> tuple[Shell, dict]:
    """Fit (c_out, E_out, c_in, E_in) so that H matches W on the samples.

    Soft membership m(p) = σ(k(1 − d_out)) σ(k(d_in − 1)) (k annealed 5 → sharpness); class-balanced
    binary cross-entropy against p ∈ W, minimised with Adam from a moment initialisation (outer: W's
    moments; inner: the moments of the non-W samples inside the initial outer ellipsoid, i.e. the
    near-base hole, at half size). Returns the shell and its precision |H∩W|/|H| and recall |H∩W|/|W|
    on the samples."""
    pts = np.asarray(points, np.float64)
    y = np.asarray(in_w, bool)
    if y.sum() < 4:
        raise ValueError(f"fit_shell: W has {int(y.sum())} samples; need at least 4 to fit an ellipsoid")
    c_o, E_o = _moment_ellipsoid(pts[y])
    v = pts - c_o
    inside0 = np.einsum("ni,ij,nj->n", v, E_o, v) <= 1.0
    hole = inside0 & ~y
    if hole.sum() >= 4:
        c_i, E_i = _moment_ellipsoid(pts[hole])
        E_i = E_i * 4.0                                  # start small: half the semi-axes
    else:
        c_i, E_i = c_o.copy(), E_o * 25.0                # a small ball at W's centre
    # (Starting the inner ellipsoid also at the hole's full size or at a small central ball ends at the
    # same fit on our arm's W, so one start is kept.)
    theta = dict(c_out=c_o.astype(np.float32), l_out=_chol_params(E_o).astype(np.float32),
                 c_in=c_i.astype(np.float32), l_in=_chol_params(E_i).astype(np.float32))
    w_pos = 0.5 / max(y.mean(), 1e-6)
    w_neg = 0.5 / max(1 - y.mean(), 1e-6)
    shell, loss = _fit_run(theta, pts.astype(np.float32), y.astype(np.float32), np.float32(w_pos), np.float32(w_neg),
                           np.float32(sharpness), steps)
    return shell, shell_metrics(shell, points, y) | {"fit_loss": float(loss)}


def shell_metrics(shell: Shell, points, in_w) -> dict:
    h = np.asarray(in_shell(shell, jnp.asarray(points, jnp.float32)))
    y = np.asarray(in_w, bool)
    tp = int((h & y).sum())
    return dict(precision=tp / max(int(h.sum()), 1), recall=tp / max(int(y.sum()), 1),
                n_shell=int(h.sum()), n_w=int(y.sum()))


# --- Build, save, load --------------------------------------------------------------------------------

def default_cache_dir() -> Path:
    return Path(os.environ.get("OMNINAV_CACHE", Path.home() / ".cache" / "omninav_jax")) / "shells"


def shell_path(cfg: ShellConfig, out_dir=None, model_path=None) -> Path:
    return Path(out_dir or default_cache_dir()) / f"shell-{cfg.key(model_path)[:16]}.npz"


_CHAINS: dict = {}


def chain_for(model_path=None) -> robot.ArmChain:
    """The arm chain of a model file, cached by the file's hash (so compiled programs are reused)."""
    h = robot.model_hash(model_path)
    if h not in _CHAINS:
        _CHAINS[h] = robot.ArmChain.from_model(robot.load_model(model_path))
    return _CHAINS[h]


def build_shell(cfg: ShellConfig = ShellConfig(), out_dir=None, model_path=None, progress=None) -> tuple[Shell, dict, Path]:
    """Sample ψ on the grid, threshold into W, fit the shell, save it. Returns (shell, info, path)."""
    t0 = time.perf_counter()
    chain = chain_for(model_path)
    sc = reachability_scores(cfg, chain, progress=progress)
    in_w = sc["psi"] >= cfg.psi_th                           # Eq. high_reachability
    shell, met = fit_shell(sc["points"], in_w, cfg.fit_steps, cfg.fit_sharpness)
    info = dict(met, problems=sc["problems"], ik_seconds=sc["ik_seconds"], solved_per_round=sc["solved_per_round"],
                build_seconds=time.perf_counter() - t0)
    path = shell_path(cfg, out_dir, model_path)
    save_shell(path, shell, sc["points"], sc["psi"], cfg, info, model_path)
    return shell, info, path


def save_shell(path, shell: Shell, points, psi, cfg: ShellConfig, info: dict, model_path=None) -> None:
    """npz without pickled objects; written to a temporary file, then renamed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(format_version=FORMAT_VERSION, key=cfg.key(model_path), model_sha256=robot.model_hash(model_path),
                config=dataclasses.asdict(cfg), info={k: v for k, v in info.items()})
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, c_out=np.asarray(shell.c_out), E_out=np.asarray(shell.E_out), c_in=np.asarray(shell.c_in),
             E_in=np.asarray(shell.E_in), points=np.asarray(points, np.float32), psi=np.asarray(psi, np.float32),
             meta=np.array(json.dumps(meta)))
    os.replace(tmp, path)


class ShellFileError(ValueError):
    """A shell file that is missing, truncated, malformed, or not a shell of this model."""


_SHAPES = dict(c_out=(3,), E_out=(3, 3), c_in=(3,), E_in=(3, 3))


def load_shell(path, expect_key: str | None = None) -> tuple[Shell, dict]:
    """Read a shell file written by `save_shell`. Raises ShellFileError naming the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise ShellFileError(f"{path}: no such shell file")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise ShellFileError(f"{path}: not a readable shell file (truncated or corrupt): {e}") from None
    for k, shp in list(_SHAPES.items()) + [("meta", ())]:
        if k not in data:
            raise ShellFileError(f"{path}: field '{k}' missing")
        if data[k].shape != shp:
            raise ShellFileError(f"{path}: field '{k}' has shape {data[k].shape}, expected {shp}")
    try:
        meta = json.loads(str(data["meta"]))
    except json.JSONDecodeError as e:
        raise ShellFileError(f"{path}: field 'meta' is not JSON: {e}") from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise ShellFileError(f"{path}: field 'meta.format_version' is {meta.get('format_version')}, expected {FORMAT_VERSION}")
    if expect_key is not None and meta.get("key") != expect_key:
        raise ShellFileError(f"{path}: field 'meta.key' does not match this model and settings")
    for k in _SHAPES:
        if not np.all(np.isfinite(data[k])):
            raise ShellFileError(f"{path}: field '{k}' has non-finite values")
    for k in ("E_out", "E_in"):
        e = data[k]
        if not np.allclose(e, e.T, atol=1e-5) or np.linalg.eigvalsh(0.5 * (e + e.T)).min() <= 0:
            raise ShellFileError(f"{path}: field '{k}' is not symmetric positive definite")
    shell = Shell(**{k: jnp.asarray(data[k], jnp.float32) for k in _SHAPES})
    extra = dict(meta=meta, points=data.get("points"), psi=data.get("psi"))
    return shell, extra


def get_shell(cfg: ShellConfig = ShellConfig(), cache_dir=None, model_path=None, progress=None) -> Shell:
    """The shell for this model and settings: loaded from the cache, or built and cached."""
    path = shell_path(cfg, cache_dir, model_path)
    if path.is_file():
        return load_shell(path, expect_key=cfg.key(model_path))[0]
    return build_shell(cfg, cache_dir, model_path, progress)[0]


def plot_shell(path_png, points, psi, shell: Shell, psi_th: float) -> None:
    """XY and XZ projections of the samples (W coloured by ψ) with the shell's cross-sections through the
    outer centre, as in the paper's figure."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts, psi = np.asarray(points), np.asarray(psi)
    w = psi >= psi_th
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
    c = np.asarray(shell.c_out)
    for ax, (i, j), name in zip(axs, [(0, 1), (0, 2)], ["XY", "XZ"]):
        k = 3 - i - j
        sl = np.abs(pts[:, k] - c[k]) <= 0.5 * 0.051 + np.abs(pts[:, k] - c[k]).min()
        ax.scatter(pts[~w & sl, i], pts[~w & sl, j], s=4, c="0.85", label="ψ < ψ_th")
        sc = ax.scatter(pts[w & sl, i], pts[w & sl, j], s=8, c=psi[w & sl], cmap="viridis", vmin=0, vmax=1,
                        label="W")
        g = np.linspace(pts[:, i].min(), pts[:, i].max(), 200)
        hgrid = np.linspace(pts[:, j].min(), pts[:, j].max(), 200)
        A, B = np.meshgrid(g, hgrid)
        q = np.zeros(A.shape + (3,))
        q[..., i], q[..., j], q[..., k] = A, B, c[k]
        ax.contour(A, B, np.asarray(d_out(shell, jnp.asarray(q, jnp.float32))), levels=[1.0], colors="r")
        ax.contour(A, B, np.asarray(d_in(shell, jnp.asarray(q, jnp.float32))), levels=[1.0], colors="b",
                   linestyles="--")
        ax.set_title(f"{name} slice through c_out (red: outer, blue: inner)")
        ax.set_xlabel("xyz"[i] + " (m)"); ax.set_ylabel("xyz"[j] + " (m)"); ax.set_aspect("equal")
    fig.colorbar(sc, ax=axs, label="ψ(p)")
    fig.savefig(path_png, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    """`omninav shell build [--out DIR] [--grid-step M] [--no-plot]`: build (or rebuild) the shell."""
    ap = argparse.ArgumentParser(prog="omninav shell", description="Offline reachability shell.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="sample IK reachability, fit the dual-ellipsoid shell, save it")
    b.add_argument("--out", default=None, help=f"folder for the shell file (default {default_cache_dir()})")
    b.add_argument("--grid-step", type=float, default=None,
                   help=f"grid resolution in metres (default {DEFAULT_CONFIG.grid_step})")
    b.add_argument("--no-plot", action="store_true")
    a = ap.parse_args(argv)
    cfg = DEFAULT_CONFIG if a.grid_step is None else dataclasses.replace(DEFAULT_CONFIG, grid_step=a.grid_step)
    state = {"t": time.perf_counter()}

    def progress(round_k, done, total):
        width = 30
        fill = int(width * done / max(total, 1))
        sys.stderr.write(f"\rIK restart {round_k + 1}/{cfg.seeds} [{'#' * fill}{'.' * (width - fill)}] "
                         f"{done}/{total} problems  {time.perf_counter() - state['t']:.1f}s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    shell, info, path = build_shell(cfg, a.out, progress=progress)
    print(f"shell: {path}")
    print(f"  {info['problems']} IK problems in {info['ik_seconds']:.2f} s; build {info['build_seconds']:.2f} s")
    print(f"  |W| = {info['n_w']} of {len(cfg.grid())} samples; fit precision {info['precision']:.3f}, "
          f"recall {info['recall']:.3f}")
    if not a.no_plot:
        _, extra = load_shell(path)
        png = path.with_suffix(".png")
        plot_shell(png, extra["points"], extra["psi"], shell, cfg.psi_th)
        print(f"  plot: {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
