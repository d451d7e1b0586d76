"""Motion of the manipulation skill (`agent.manipulate`): the holonomic base's go-to-pose controller, the
arm's IK for a grasp / place point (three approaches; pre and lift poses), the grasp point by FK and the
chassis footprint on the occupancy grid. Pure functions of arrays, jit- and vmap-able.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..interact import analytic_ik, base_pose, ik, self_collision
from ..interact.robot import ArmChain, ee_pose
from ..robot import constants
from ..robot.constants import BUMPER_HALF, BUMPER_POS

if TYPE_CHECKING:
    from .manipulate import ManipConfig

EE_TO_GRASP = constants.EE_TO_GRASP     # m: the grasp point behind the "ee" site along the approach axis


def wrap_angle(a):
    """Angle a wrapped to [−π, π] by atan2 (`nav.wrap` is the modulo form: it rounds differently, so the
    two are not interchangeable without changing results)."""
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def pose_gap(a: Float[Array, "3"], b: Float[Array, "3"]):
    """(planar distance, |heading difference| wrapped to [0, π]) between poses [x, y, θ]."""
    return jnp.sqrt(jnp.sum((a[:2] - b[:2]) ** 2)), jnp.abs(wrap_angle(a[2] - b[2]))


def goto_pose(base: Float[Array, "3"], goal: Float[Array, "3"], config: ManipConfig):
    """Go-to-pose controller for the holonomic base: (vx, vy, wz) in the base frame and `arrived`.

    Far from the goal (> near): turn toward it, and once the heading is within turn_gate drive forward
    while steering. Near: translate holonomically toward it while turning to the final heading. Speeds
    are proportional to the error and clipped to v_max / w_max. Arrived within pos_tol and yaw_tol."""
    d = goal[:2] - base[:2]
    dist = jnp.sqrt(jnp.sum(d * d) + 1e-12)
    c, s = jnp.cos(base[2]), jnp.sin(base[2])
    d_base = jnp.stack([c * d[0] + s * d[1], -s * d[0] + c * d[1]])       # goal offset in the base frame
    e_path = wrap_angle(jnp.arctan2(d[1], d[0]) - base[2])
    e_fin = wrap_angle(goal[2] - base[2])
    far = dist > config.near
    # far: forward speed fades with the heading error (cos, floored at 0), zero beyond the gate
    fwd = jnp.clip(config.k_lin * dist, 0.0, config.v_max) * jnp.maximum(jnp.cos(e_path), 0.0)
    fwd = jnp.where(jnp.abs(e_path) > config.turn_gate, 0.0, fwd)
    v_far = jnp.stack([fwd, 0.0])
    w_far = config.k_ang * e_path
    v_near = config.k_lin * d_base
    n = jnp.sqrt(jnp.sum(v_near * v_near) + 1e-12)
    v_near = v_near * jnp.minimum(1.0, config.v_max / n)
    w_near = config.k_ang * e_fin
    v = jnp.where(far, v_far, v_near)
    w = jnp.clip(jnp.where(far, w_far, w_near), -config.w_max, config.w_max)
    arrived = (dist <= config.pos_tol) & (jnp.abs(e_fin) <= config.yaw_tol)
    v = jnp.where(arrived, 0.0, v)
    w = jnp.where(arrived, 0.0, w)
    ok = jnp.all(jnp.isfinite(base)) & jnp.all(jnp.isfinite(goal))
    return jnp.where(ok, v[0], 0.0), jnp.where(ok, v[1], 0.0), jnp.where(ok, w, 0.0), ok & arrived


def approach_rotations(p_base: Float[Array, "3"], chain: ArmChain) -> Float[Array, "3 3 3"]:
    """EE rotations (columns: x = approach, y = finger axis, z) in the base frame for the three
    approaches to p: top-down, 45° down toward p, horizontal toward p (directions taken from the arm's
    mount, in the plane); the finger axis is horizontal and across the approach."""
    mount = chain.offset_pos[0]
    u = p_base[:2] - mount[:2]
    nu = jnp.sqrt(jnp.sum(u * u))
    u = jnp.where(nu > 1e-6, u / jnp.maximum(nu, 1e-6), jnp.array([1.0, 0.0]))
    u3 = jnp.array([u[0], u[1], 0.0])
    side = jnp.array([-u[1], u[0], 0.0])                     # horizontal, across the approach
    ez = jnp.array([0.0, 0.0, 1.0])
    rots = []
    for a in (-ez, (u3 - ez) / jnp.sqrt(2.0), u3):
        rots.append(jnp.stack([a, side, jnp.cross(a, side)], -1))
    return jnp.stack(rots)


def solve_arm(chain: ArmChain, base: Float[Array, "3"], target: Float[Array, "3"], q_now: Float[Array, "6"], key,
              config: ManipConfig):
    """IK for the grasp / place point `target` (world) from base pose `base`: the point between the
    fingers at the target, one of the three approaches (`approach_rotations`, first valid in order); the
    pre pose `pre_dist` back along the same approach and the lift pose `lift_height` straight up with the
    same orientation, both near the grasp joints. `config.ik_method`: closed form (every branch; the one
    nearest q_now) or DLS (`ik_seeds` restarts, the least error).
    Valid: within ik_pos_tol / ik_rot_tol, inside the joint limits, no self-collision
    (`self_collision.self_collision_distance` ≥ 0). Returns (ok, q_pre [6], q_goal [6], q_lift [6], pos_err,
    approach index); a pre / lift pose without a valid solution falls back to the grasp joints."""
    p = base_pose.to_base_frame(base, target)
    rots = approach_rotations(p, chain)                                   # [3, 3, 3]
    n_o = 3
    a = rots[:, :, 0]                                                     # approach axes [3, 3]
    ee_goal = p[None] + EE_TO_GRASP * a                                   # EE site goal per approach

    def valid(q, pe, re_):
        clear = jax.vmap(lambda x: self_collision.self_collision_distance(chain, x))(q)
        return (pe <= config.ik_pos_tol) & (re_ <= config.ik_rot_tol) & ik.within_limits(chain, q) & \
            (clear >= 0.0)

    def branches(pg, rg):
        """Every closed-form branch of each goal, flattened goal-major: (q [m K, 6], pos err, rot err)."""
        qb, _ = analytic_ik.branches(chain, pg, rg, symmetric=True)        # [m, K, 6]
        pe, re_ = ik.pose_errors(chain, qb, pg[:, None], rg[:, None], True)
        return qb.reshape(-1, 6), pe.reshape(-1), re_.reshape(-1), qb.shape[1]

    if config.ik_method == "closed_form":
        q, pe, re_, k = branches(ee_goal, rots)
        ok = valid(q, pe, re_)
        d = jnp.sum((q - q_now) ** 2, -1)
        # first valid approach in preference order, nearest the measured joints within it
        rank = jnp.where(ok, (jnp.arange(n_o * k) // k) + d / (1.0 + d), jnp.inf)
        i = jnp.argmin(rank)
        o = i // k
    else:
        n_s = config.ik_seeds
        pg = jnp.repeat(ee_goal, n_s, 0)                                  # [3 S, 3], orientation-major
        rg = jnp.repeat(rots, n_s, 0)
        ks = jnp.tile(jnp.arange(n_s), n_o)
        q_turn = ik.seed_configs(chain, key, pg, jnp.int32(0))
        q_rand = ik.seed_configs(chain, key, pg, jnp.int32(1))
        q0 = jnp.where((ks == 0)[:, None], q_turn, jnp.where((ks == 1)[:, None], q_now[None], q_rand))
        q0 = jnp.clip(q0, chain.lower, chain.upper)
        args = (config.ik_iters, config.ik_damping, config.ik_rot_weight, 1.0, True)
        q, pe, re_ = ik.solve_ik(chain, pg, rg, q0, *args)
        ok = valid(q, pe, re_)
        # first valid approach in preference order, least error within it
        rank = jnp.where(ok, (jnp.arange(n_o * n_s) // n_s) + pe, jnp.inf)
        i = jnp.argmin(rank)
        o = i // n_s
    ok_g = ok[i]
    pre_goal = ee_goal[o] - config.pre_dist * a[o]
    lift_goal = ee_goal[o] + jnp.array([0.0, 0.0, config.lift_height])
    goals, goal_rots = jnp.stack([pre_goal, lift_goal]), jnp.stack([rots[o], rots[o]])
    if config.ik_method == "closed_form":
        qb, peb, reb, k = branches(goals, goal_rots)
        okb = valid(qb, peb, reb).reshape(2, k)
        qb = qb.reshape(2, k, 6)
        # per goal, the valid branch nearest the grasp joints
        j = jnp.argmin(jnp.where(okb, jnp.sum((qb - q[i]) ** 2, -1), jnp.inf), -1)
        qp, ok_p = qb[jnp.arange(2), j], jnp.any(okb, -1)
    else:
        qp, pep, rep = ik.solve_ik(chain, goals, goal_rots, jnp.stack([q[i], q[i]]), *args)
        ok_p = valid(qp, pep, rep)
    q_pre = jnp.where(ok_p[0], qp[0], q[i])              # no pre pose: approach straight
    q_lift = jnp.where(ok_p[1], qp[1], q[i])
    ok_all = ok_g & jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(base))
    q_goal = jnp.where(ok_all, q[i], q_now)
    q_pre = jnp.where(ok_all, q_pre, q_now)
    q_lift = jnp.where(ok_all, q_lift, q_now)
    return ok_all, q_pre, q_goal, q_lift, jnp.where(jnp.isfinite(pe[i]), pe[i], jnp.inf), o.astype(jnp.int32)


def grasp_point(chain: ArmChain, base: Float[Array, "3"], q: Float[Array, "6"]) -> Float[Array, "3"]:
    """World position of the point between the fingers for measured joints q (FK in the base frame)."""
    p, r = ee_pose(chain, q)
    g = p - EE_TO_GRASP * r[:, 0]
    c, s = jnp.cos(base[2]), jnp.sin(base[2])
    return jnp.stack([base[0] + c * g[0] - s * g[1], base[1] + s * g[0] + c * g[1], g[2]])


def footprint_hits(pose: Float[Array, "3"], occupied: Bool[Array, "nx ny"], origin: Float[Array, "2"], cell_size,
                   margin: float = 0.03) -> Int[Array, ""]:
    """Occupied cells under the chassis at base pose (x, y, θ): the bumper box
    (robot/constants.py: x −0.385…0.33, y ±0.162 m) grown by `margin`, sampled on a 8 x 4 lattice; cells
    outside the grid count as occupied (unknown)."""
    cx, cy = BUMPER_POS[0], BUMPER_POS[1]
    hx, hy = BUMPER_HALF[0] + margin, BUMPER_HALF[1] + margin
    u = jnp.linspace(-1.0, 1.0, 8)
    v = jnp.linspace(-1.0, 1.0, 4)
    px = (cx + hx * u)[:, None] + 0.0 * v[None, :]
    py = (cy + hy * v)[None, :] + 0.0 * u[:, None]
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    wx = pose[0] + c * px - s * py
    wy = pose[1] + s * px + c * py
    cs = jnp.asarray(cell_size, jnp.float32)
    i = jnp.floor((wx - origin[0]) / cs).astype(jnp.int32)
    j = jnp.floor((wy - origin[1]) / cs).astype(jnp.int32)
    nx, ny = occupied.shape
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    occ = occupied[jnp.clip(i, 0, nx - 1), jnp.clip(j, 0, ny - 1)]
    return jnp.sum(~inside | occ)
