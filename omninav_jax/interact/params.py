"""Parameters of the interaction factor.

`InteractConfig` holds static sizes (particles, iterations, the OK-Robot obstacle window): changing one
recompiles. `InteractParams` holds float/bool leaves (float32 arrays from the start, so sweeps never
retrace): energy weights, PSO coefficients, recovery budgets and the ablation switches, so one compiled
program vmaps over OmniNav, its ablations and OK-Robot*.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from ..types import f32_field as _f32, bool_field as _bool
from flax import struct
from jaxtyping import Array, Bool, Float


@dataclasses.dataclass(frozen=True)
class InteractConfig:
    """Static sizes (hashable: a jit static argument).

    particles: PSO swarm size, both stages. iters_coarse / iters_fine: PSO iterations per stage.
    polish_steps: Adam steps of the gradient polish (0 disables it statically).
    okrobot_avoid: half-width (cells) of OK-Robot's obstacle window: ceil((0.3 − 0.2) / 0.1) = 1 in its
      path planner (0.3 m avoid distance, 0.2 m occupancy inflation, 0.1 m cells)."""

    particles: int = 64
    iters_coarse: int = 40
    iters_fine: int = 20
    polish_steps: int = 20
    okrobot_avoid: int = 1

    def __post_init__(self):
        for f in ("particles", "iters_coarse", "iters_fine", "okrobot_avoid"):
            if int(getattr(self, f)) <= 0:
                raise ValueError(f"InteractConfig.{f} must be positive, got {getattr(self, f)!r}")
        if self.polish_steps < 0:
            raise ValueError("InteractConfig.polish_steps must be >= 0")


@struct.dataclass
class InteractParams:
    """Every number of the interaction factor. The paper gives none of these values except N_IK = 20
    (in `reachability.ShellConfig`); each default below is our documented choice.

    Energy (Eqs. base_objective … chassis):
      w_align, w_reach, w_collision   w_a, w_r, w_c; normalised to sum 1 inside the energy. Reachability
                   dominates (0.5): an unreachable endpoint fails the task; clearance 0.3; facing 0.2.
      lambda_shell λ_shell: 1.0, obstacles intruding the shell weigh like a target just outside it.
      r_b          chassis radius (m): half the diagonal of the Go2's 0.715 x 0.324 m footprint, 0.39.
      delta_safe   δ_safe (m): 0.10, about one cell of the 0.1 m occupancy grid.
    Stage bounds of the two-stage PSO, around the target (coarse) and the coarse best (fine):
      coarse_radius (m), fine_radius (m), fine_yaw (rad); the coarse yaw range is the whole circle.
    PSO coefficients: inertia, cognitive, social = 0.7298, 1.49618, 1.49618 (Clerc–Kennedy constriction,
      the standard stable setting); vmax_frac: velocity clamp as a fraction of the box width.
    polish_lr: Adam step of the gradient polish; the polished pose is kept only if its energy is lower.
    reach_tol: J_target at or below this counts as reachable (the `reachable` flag). 0.01: d_out ≤ 1.1,
      within ~5% of the outer semi-axes (~3 cm), the fit's own resolution; a target on a table has
      table points inside the shell, so the optimum trades J_shell against a slightly positive J_target.
    Recovery (Section "Robust Hierarchical Closed-Loop Recovery"):
      manip_retries, reach_retries, task_retries: budgets per level (2, 2, 1) before escalating.
      base_alignment: False = "w/o base alignment" (endpoint by OK-Robot's heuristic instead of PSO).
      recovery: False = no closed loop (one try, any failure terminates): "w/o hierarchical recovery",
        and with base_alignment False, OK-Robot*.
    OK-Robot endpoint heuristic (OK-Robot `path_planner.get_end_xy`, Liu et al. 2024):
      okrobot_ideal (m): the too-close penalty ramps below 0.4 m; okrobot_w_close, okrobot_w_obs: 8, 8.
    """

    w_align: Float[Array, ""] = _f32(0.2)
    w_reach: Float[Array, ""] = _f32(0.5)
    w_collision: Float[Array, ""] = _f32(0.3)
    lambda_shell: Float[Array, ""] = _f32(1.0)
    r_b: Float[Array, ""] = _f32(0.39)
    delta_safe: Float[Array, ""] = _f32(0.10)
    coarse_radius: Float[Array, ""] = _f32(1.2)
    fine_radius: Float[Array, ""] = _f32(0.2)
    fine_yaw: Float[Array, ""] = _f32(0.5)
    inertia: Float[Array, ""] = _f32(0.7298)
    cognitive: Float[Array, ""] = _f32(1.49618)
    social: Float[Array, ""] = _f32(1.49618)
    vmax_frac: Float[Array, ""] = _f32(0.5)
    polish_lr: Float[Array, ""] = _f32(0.01)
    reach_tol: Float[Array, ""] = _f32(1e-2)
    manip_retries: Float[Array, ""] = _f32(2.0)
    reach_retries: Float[Array, ""] = _f32(2.0)
    task_retries: Float[Array, ""] = _f32(1.0)
    base_alignment: Bool[Array, ""] = _bool(True)
    recovery: Bool[Array, ""] = _bool(True)
    okrobot_ideal: Float[Array, ""] = _f32(0.4)
    okrobot_w_close: Float[Array, ""] = _f32(8.0)
    okrobot_w_obs: Float[Array, ""] = _f32(8.0)

    def check(self) -> "InteractParams":
        """Raise a clear error for values outside their domain (on concrete, unbatched params)."""
        v = {k: np.asarray(getattr(self, k)) for k in self.__dataclass_fields__}
        def need(cond, msg):
            if not np.all(cond):
                raise ValueError(f"InteractParams: {msg}")
        for k in ("w_align", "w_reach", "w_collision", "lambda_shell", "r_b", "delta_safe"):
            need(v[k] >= 0, f"{k} must be >= 0")
        need(v["w_align"] + v["w_reach"] + v["w_collision"] > 0, "the weights must not all be 0")
        for k in ("inertia", "cognitive", "social", "polish_lr", "okrobot_w_close", "okrobot_w_obs"):
            need(v[k] >= 0, f"{k} must be >= 0")
        for k in ("coarse_radius", "fine_radius", "fine_yaw", "vmax_frac", "reach_tol", "okrobot_ideal"):
            need(v[k] > 0, f"{k} must be > 0")
        for k in ("manip_retries", "reach_retries", "task_retries"):
            need((v[k] >= 0) & (v[k] == np.round(v[k])), f"{k} must be a whole number >= 0")
        return self
