"""ψ(p), the point reachability of the arm (paper Section MR, Eq. point_reachability): of N_IK = 20
end-effector orientations at a position p in the base frame, the fraction that some joint configuration
reaches within the joint limits and without self-collision.

`reachability_scores` samples ψ on a grid (`ShellConfig.grid`): the orientations are `orientation_set`;
hypotheses that `may_reach` rules out count as failed without IK; the others get batched IK, closed form
(`ik.closed_form_ik`, one branch per restart) or damped least squares (`ik.solve_ik`) from `ik.seed_configs`,
and the converged ones the self-collision check (`self_collision.self_collision_distance`). W = {ψ ≥ ψ_th}
(Eq. high_reachability) and the shell fitted to it are `shell_fit`; the build and its file `shell_store`.
"""
from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from . import ik, robot, self_collision


@dataclasses.dataclass(frozen=True)
class ShellConfig:
    """Everything that defines a shell build; all of it is hashed into the file's key (`shell_store.shell_key`).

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
      solve is solved within 10 (DLS converges quadratically near a solution); restarts buy more.
    damping: λ of the DLS step (m). rot_weight: metres per radian in the task-space error. max_step: joint
      step clamp (rad). Tuned on random reachable poses.
    symmetric_gripper: an orientation hypothesis also counts as solved by its half turn about the
      approach axis (the parallel gripper grasps the same either way up).
    pos_tol / rot_tol: a hypothesis is solved at ≤ 1 mm and ≤ 0.01 rad (the issue's IK bar).
    collision_margin: clearance (m) required between non-adjacent capsules, the base and the floor.
    psi_th: ψ_th of Eq. high_reachability (the paper gives no value). 0.1: at least 2 of 20 approach
      directions. The X5's wrist (joints 4-6 limited to about ±1.6 rad) admits few of the 20 directions
      anywhere, so a higher threshold leaves a scattered W that no pair of ellipsoids fits
      (docs/parameters.md).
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
        """[G, 3] float32 sample positions p: the box grid_lo..grid_hi at grid_step, x-major."""
        axes = [np.arange(l, h + 1e-9, self.grid_step) for l, h in zip(self.grid_lo, self.grid_hi)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)


# --- Orientation hypotheses ----------------------------------------------------------------------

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


# --- ψ on the grid -----------------------------------------------------------------------------------

def _shell_ik(chain, p_goal, r_goal, q0, k, cfg: ShellConfig):
    """Restart k of the build's IK: the k-th closed-form branch, or DLS from the seed q0."""
    if cfg.ik_method == "closed_form":
        return ik.closed_form_ik(chain, p_goal, r_goal, k, cfg.symmetric_gripper)
    return ik.solve_ik(chain, p_goal, r_goal, q0, cfg.ik_iters, cfg.damping, cfg.rot_weight, cfg.max_step,
                       cfg.symmetric_gripper)


def check_hypotheses(chain, p_goal, r_goal, q0, cfg: ShellConfig, k=0):
    """IK (restart k) + validity for a batch: (q, valid, pos_err, rot_err, clearance)."""
    q, pe, re_ = _shell_ik(chain, p_goal, r_goal, q0, k, cfg)
    clear = jax.vmap(lambda x: self_collision.self_collision_distance(chain, x))(q)
    valid = kinematic_ok(chain, q, pe, re_, cfg) & (clear >= cfg.collision_margin)
    return q, valid, pe, re_, clear


def kinematic_ok(chain, q, pe, re_, cfg: ShellConfig):
    """[...] IK solved: within pos_tol / rot_tol of the goal and inside the joint limits (no collision check)."""
    return (pe <= cfg.pos_tol) & (re_ <= cfg.rot_tol) & ik.within_limits(chain, q)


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
    for rr in ([rots, rots @ ik.HALF_TURN] if symmetric else [rots]):
        o6 = np.asarray(points)[:, None, :] - (rr @ tool)[None]                          # [G, R, 3]
        dxy = np.maximum(np.linalg.norm(o6[..., :2] - centre[:2], axis=-1) - rad_xy, 0.0)
        keep |= np.hypot(dxy, o6[..., 2] - centre[2]) <= reach6 + 1e-6
    return keep


def reachability_scores(cfg: ShellConfig, chain: robot.ArmChain | None = None, points: np.ndarray | None = None,
                        progress=None) -> dict:
    """ψ(p) (Eq. point_reachability) for every grid point. Returns points [G, 3], psi [G], n_valid [G],
    and timing / problem counts. Hypotheses that `may_reach` rejects count as failed without IK."""
    chain = chain if chain is not None else robot.chain_for()
    pts = cfg.grid() if points is None else np.asarray(points, np.float32)
    rots = orientation_set(cfg.n_ik)
    keep = may_reach(chain, pts, rots, cfg.symmetric_gripper)                        # [G, n_ik]
    candidate = keep.any(axis=1)
    g, n_ik = len(pts), cfg.n_ik
    prob_pos, prob_rot = np.nonzero(keep)
    solved = np.zeros(len(prob_pos), bool)
    run_ik, run_clear = chunk_programs(chain, cfg)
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


def chunk_programs(chain, cfg: ShellConfig):
    """The chunk-sized IK program and collision program, compiled once per (chain, settings). The IK
    program draws restart k's seeds for the chunk at offset s from PRNGKey(cfg.seed) folded with (k, s),
    inside the program (no host-side key arithmetic between calls)."""
    k = (id(chain), cfg)
    if k not in _COMPILED:
        @jax.jit
        def run_ik(pg, rg, k_seed, offset):
            key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), k_seed), offset)
            q0 = ik.seed_configs(chain, key, pg, k_seed)
            q, pe, re_ = _shell_ik(chain, pg, rg, q0, k_seed, cfg)
            return q, kinematic_ok(chain, q, pe, re_, cfg)

        @jax.jit
        def run_clear(q):
            return jax.vmap(lambda x: self_collision.self_collision_distance(chain, x))(q) >= cfg.collision_margin

        _COMPILED[k] = (chain, run_ik, run_clear)      # holding the chain keeps its id unique
    return _COMPILED[k][1:]
