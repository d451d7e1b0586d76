"""The manipulation skill's base endpoint (paper Section MR, "Reachability-aware Base Alignment"): OmniNav's
`refine` (the energy J of Eq. base_pose_distribution minimised by the two-stage PSO over poses whose chassis
footprint is free, against the shell shrunk by `ManipConfig.shell_margin`) and `endpoint`, which also
computes OK-Robot's heuristic and picks the method's pose by `base_pose.select_endpoint` (a value switch, so
one program runs every method).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..interact import base_pose
from ..interact.params import InteractParams
from ..interact.shell import Shell
from .skill_motion import footprint_hits, wrap_angle

if TYPE_CHECKING:
    from .manipulate import ManipConfig

# m: obstacle points lower than this are floor, not obstacles (a false detection on the floor, a rug): the
# chassis drives over them (its collision box, robot/constants BUMPER_*, spans 0.02-0.38 m), while walls
# and furniture rise above it. The occupancy grid has its own band (memory.progress_map,
# obstacle_min_height); this is the points' rule.
FLOOR_CLEARANCE = 0.03


def obstacle_points_ok(obstacle_pts: Float[Array, "p 3"], obstacle_mask: Bool[Array, "p"]) -> Bool[Array, "p"]:
    """The obstacle points the endpoint search uses: masked in, usable (`base_pose.usable_points`) and at
    least FLOOR_CLEARANCE above the floor (z, world m)."""
    p = jnp.asarray(obstacle_pts, jnp.float32)
    return jnp.asarray(obstacle_mask) & base_pose.usable_points(p) & (p[:, 2] >= FLOOR_CLEARANCE)


def planning_shell(shell: Shell, config: ManipConfig) -> Shell:
    """The shell with its outer semi-axes scaled by (1 − shell_margin) (see ManipConfig.shell_margin)."""
    return shell.replace(E_out=shell.E_out / (1.0 - config.shell_margin) ** 2)


def refine(key, target, obstacle_pts, obstacle_mask, occupied, origin, cell_size, shell: Shell,
           params: InteractParams, config: ManipConfig) -> base_pose.BasePoseResult:
    """x* = argmin J(x) (Eq. base_pose_distribution, `base_pose.energy` unchanged) over base poses whose
    chassis footprint is free on the occupancy grid, by the two-stage PSO of `base_pose.optimize`. Obstacle
    points below FLOOR_CLEARANCE are left out (`obstacle_points_ok`).

    Why the constraint: J_collision (Eq. chassis) is a mean of softplus terms, which stays O(1) even with
    the base centre inside a table (docs/parameters.md), while the paper requires collision safety of the
    endpoint. A pose with footprint hits costs `footprint_penalty` per hit, so the swarm stays in the free
    space. Unusable input (`base_pose.input_ok`: a non-finite target or shell, a coordinate beyond
    `base_pose.MAX_COORD`) gives `base_pose.optimize`'s defined result: the zero pose, energy +inf,
    valid_input and reachable False."""
    target = jnp.asarray(target, jnp.float32)
    finite = base_pose.input_ok(target, shell)
    t = jnp.where(finite, target, 0.0)
    obs = jnp.asarray(obstacle_pts, jnp.float32)
    ok_o = obstacle_points_ok(obs, obstacle_mask)
    obs = jnp.where(ok_o[:, None], obs, 0.0)
    sh = planning_shell(shell, config)
    ic = config.interact

    def f(X):                                   # J over the swarm (base_pose.swarm_energy) + the penalty
        hits = jax.vmap(lambda x: footprint_hits(x, occupied, origin, cell_size))(X)
        return base_pose.swarm_energy(X, t, obs, ok_o, sh, params) + config.footprint_penalty * hits
    k1, k2 = jax.random.split(key)
    r = params.coarse_radius
    lo1 = jnp.stack([t[0] - r, t[1] - r, -jnp.pi])
    hi1 = jnp.stack([t[0] + r, t[1] + r, jnp.pi])
    x1, _ = base_pose.pso(k1, f, lo1, hi1, ic.particles, ic.iters_coarse, params)
    spread = jnp.stack([params.fine_radius, params.fine_radius, params.fine_yaw])
    x2, _ = base_pose.pso(k2, f, x1 - spread, x1 + spread, ic.particles, ic.iters_fine, params, init=x1)
    pose = x2.at[2].set(wrap_angle(x2[2]))
    terms = base_pose.energy_terms(pose, t, obs, ok_o, sh, params)
    finite = finite & jnp.isfinite(terms["total"])
    terms = {k: jnp.where(finite, v, jnp.inf) for k, v in terms.items()}
    clear = footprint_hits(pose, occupied, origin, cell_size) == 0
    return base_pose.BasePoseResult(
        pose=jnp.where(finite, pose, 0.0), energy=terms["total"], terms=terms,
        reachable=finite & clear & (terms["target"] <= params.reach_tol), has_obstacles=jnp.any(ok_o),
        clear=finite & clear, valid_input=finite)


def endpoint(key, target, obstacle_pts, obstacle_mask, occupied, navigable, origin, cell_size, shell: Shell,
             params: InteractParams, config: ManipConfig):
    """Both endpoint searches (`refine`, OmniNav; `base_pose.okrobot_endpoint`, OK-Robot's heuristic) and
    the method's choice by `base_pose.select_endpoint`. Returns (pose [3], found, result, feasible):
    found: a pose exists (finite target; OK-Robot: a navigable cell); feasible: it is expected to reach
    (OmniNav: reachable on the planning shell with a free footprint; OK-Robot: found)."""
    t = jnp.where(jnp.isfinite(target), target, 0.0)
    refined = refine(key, target, obstacle_pts, obstacle_mask, occupied, origin, cell_size, shell, params, config)
    heur, found = base_pose.okrobot_endpoint(occupied, navigable, origin, cell_size, t[:2], params, config.interact)
    pose = base_pose.select_endpoint(params, refined, heur)
    ok = jnp.where(params.base_alignment, refined.valid_input, found) & jnp.all(jnp.isfinite(target))
    feasible = ok & jnp.where(params.base_alignment, refined.reachable, found)
    return jnp.where(ok, pose, 0.0), ok, refined, feasible
