"""Closed-form IK of the arm: every joint configuration that puts the end effector at a pose, in one pass.

The X5 is a yaw joint, three parallel pitch joints (a planar 3R, like a UR arm), then two wrist joints
whose axes are perpendicular to each other and to the pitch axis. For such an arm the pose decouples
(Pieper's argument for three parallel axes, as in the UR closed form):

1. joint 6's origin o6 = p − R6·ee_pos and its axis x6 = R6·a6 follow from the EE pose (R6 = R·ee_rotᵀ);
2. along the pitch axis n(q1), every link offset of joints 2-5 is a constant c_y, and the last offset adds
   a·(n·x6): n(q1)·(o6 − o1 − a·x6) = c_y, one equation A cos q1 + B sin q1 = C (two branches);
3. n·x6 = α cos q5 + β sin q5 (two branches); with x6 and n, link 5's frame is fixed (a triad);
4. joint 4's origin follows, and joints 2-3 are a planar two-link problem (law of cosines, two branches);
5. q4 and q6 are the remaining rotations about known axes.

2 × 2 × 2 = 8 branches (16 with the gripper's half-turn twin). Each is checked by the chain's FK: a
branch whose equations have no real solution, or that the chain's structure does not satisfy, shows as a
large FK error. Elementwise over any batch shape (`unrolled`), so XLA fuses it into one loop.
"""
from __future__ import annotations

import itertools

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import robot
from . import unrolled as U


# |x6 × n| below which the wrist counts as singular. Above it the triad's float32 error is ~1e-7 / 1e-3 =
# 1e-4 rad; below it the fallback is off the pitch plane by < 1e-3 rad (< 0.1 mm at the wrist's 6-8 cm
# offsets); either way FK checks the result. _Q6_SING: the two members of the singular continuum tried,
# q6 = ±1.2, chosen to leave a member within the joint limits for most singular poses (docs/parameters.md).
_SINGULAR = 1e-3
_Q6_SING = 1.2


def _rot(axis, th):
    return U.axis_angle(axis, jnp.cos(th), jnp.sin(th))


def _rot_t(axis, th):
    return U.axis_angle(axis, jnp.cos(th), -jnp.sin(th))


def _cos_sin_eq(a, b, c, branch):
    """θ with a cos θ + b sin θ = c: atan2(b, a) ± acos(c / ‖(a, b)‖); ok where |c| ≤ ‖(a, b)‖."""
    h = jnp.sqrt(a * a + b * b)
    x = c / jnp.maximum(h, 1e-12)
    th = jnp.arctan2(b, a) + branch * jnp.arccos(jnp.clip(x, -1.0, 1.0))
    return jnp.arctan2(jnp.sin(th), jnp.cos(th)), jnp.abs(x) <= 1.0 + 1e-6


def _planar_angle(axis, g, h):
    """θ with R(axis, θ) g ∥ h, for g, h in the plane ⟂ axis (their axis components removed)."""
    gp = U.vsub(g, U.scale(U.dot(axis, g), axis))
    hp = U.vsub(h, U.scale(U.dot(axis, h), axis))
    return jnp.arctan2(U.dot(axis, U.cross(gp, hp)), U.dot(gp, hp))


def _solve(c, p, r6, s1, s5, s3):
    """The branches given by the signs s1, s5, s3 of the three acos (arrays along the branch axis, the
    last of every entry) for goal position p and link-6 rotation r6: (q list, ok). One straight-line
    program for all branches (the branch axis is a batch axis), which keeps the compile small."""
    op, orr, ax = c["off_p"], c["off_r"], c["axis"]
    o6 = U.vsub(p, U.matvec(r6, c["ee_p"]))
    x6 = U.matvec(r6, ax[5])
    # 2. q1 from n(q1)·w = c_y, n = off_r0 R(a0, q1) k0
    w = U.matvec(U.transpose(orr[0]), U.vsub(U.vsub(o6, op[0]), U.scale(c["a"], x6)))
    k0, a0 = c["k0"], ax[0]
    A = U.sub(U.dot(k0, w), U.mul(U.dot(a0, k0), U.dot(a0, w)))
    B = U.dot(U.cross(a0, k0), w)
    C = U.sub(c["c_y"], U.mul(U.dot(a0, k0), U.dot(a0, w)))
    q1, ok1 = _cos_sin_eq(A, B, C, s1)
    rot1 = U.matmul(orr[0], _rot(a0, q1))
    f1 = U.matmul(rot1, orr[1])                     # link 1's frame before joint 2's rotation
    n = U.matvec(f1, ax[1])
    o2 = U.vadd(op[0], U.matvec(rot1, op[1]))
    # 3. q5 from n·x6 = α cos q5 + β sin q5; then link 5's frame from (x6, n) ~ (v6, m5)
    q5, ok5 = _cos_sin_eq(c["alpha"], c["beta"], U.dot(n, x6), s5)
    m5 = U.matvec(_rot_t(ax[4], q5), c["m4p"])      # n in link 5's frame
    # At the wrist singularity (x6 ∥ n: cos q5 = 0) the pitch joints and joint 6 turn about the same axis
    # and the triad is undefined; the two s5 branches coincide there, so they take two members of the
    # continuum instead, q6 = ±_Q6_SING (rot5 = r6 R(a6, q6)ᵀ off_r5ᵀ).
    sing = U.norm(U.cross(x6, n)) < _SINGULAR
    tri = U.matmul(_triad(x6, n), U.transpose(_triad(c["v6"], m5)))
    at6 = U.matmul(U.matmul(r6, _rot_t(ax[5], s5 * _Q6_SING)), U.transpose(orr[5]))
    rot5 = [[jnp.where(sing, at6[i][j], tri[i][j]) for j in range(3)] for i in range(3)]
    rot4 = U.matmul(U.matmul(rot5, _rot_t(ax[4], q5)), U.transpose(orr[4]))
    q6 = U.angle_about(ax[5], U.matmul(U.transpose(U.matmul(rot5, orr[5])), r6))
    # 4. joint origins back from joint 6, then the planar two-link problem of joints 2-3
    o5 = U.vsub(o6, U.matvec(rot5, op[5]))
    o4 = U.vsub(o5, U.matvec(rot4, op[4]))
    h = U.matvec(U.transpose(f1), U.vsub(o4, o2))
    u, v, a2, u2 = op[2], op[3], ax[2], c["u2"]
    A3 = U.sub(U.dot(u2, v), U.mul(U.dot(u2, a2), U.dot(a2, v)))
    B3 = U.dot(u2, U.cross(a2, v))
    C3 = U.sub(U.mul(0.5, U.sub(U.dot(h, h), c["uv2"])), U.mul(U.dot(u2, a2), U.dot(a2, v)))
    q3, ok3 = _cos_sin_eq(A3, B3, C3, s3)
    r3 = _rot(a2, q3)
    g = U.vadd(u, U.matvec(orr[2], U.matvec(r3, v)))
    q2 = _planar_angle(ax[1], g, h)
    # 5. q4: the rotation left about its axis
    rot3 = U.matmul(U.matmul(U.matmul(f1, _rot(ax[1], q2)), orr[2]), r3)
    q4 = U.angle_about(ax[3], U.matmul(U.transpose(U.matmul(rot3, orr[3])), rot4))
    return [q1, q2, q3, q4, q5, q6], ok1 & ok5 & ok3


def _triad(u, v):
    """The rotation whose columns are u, the unit part of v ⟂ u, and their cross product."""
    e2 = U.vsub(v, U.scale(U.dot(u, v), u))
    e2 = U.scale(1.0 / U.norm(e2), e2)
    return U.hstack_cols(u, e2, U.cross(u, e2))


def constants(chain: robot.ArmChain) -> dict:
    """What the closed form needs from the chain, from its offsets and axes and its FK at q = 0."""
    c = dict(off_p=U.const(chain.offset_pos), off_r=U.const(chain.offset_rot), axis=U.const(chain.axis),
             ee_p=U.const(chain.ee_pos), ee_r=U.const(chain.ee_rot))
    ax, orr, op = c["axis"], c["off_r"], c["off_p"]
    pos0, rot0, axes0, _, _ = robot.fk_lists(chain, [jnp.float32(0.0)] * 6)
    n0 = axes0[1]
    c["k0"] = U.matvec(orr[1], ax[1])
    c["c_y"] = U.dot(n0, U.vsub(pos0[5], pos0[1]))                   # n·(o5 − o2), q-invariant
    m4p = U.matvec(U.transpose(orr[4]), U.matvec(U.transpose(rot0[4]), n0))   # n in link 4's frame, after off_r4
    c["m4p"] = m4p
    c["v6"] = U.matvec(orr[5], ax[5])                                 # joint 6's axis in link 5's frame
    c["alpha"] = U.dot(m4p, c["v6"])
    c["beta"] = U.dot(m4p, U.cross(ax[4], c["v6"]))
    c["a"] = U.dot(op[5], c["v6"])
    c["uv2"] = U.add(U.dot(op[2], op[2]), U.dot(op[3], op[3]))
    c["u2"] = U.matvec(U.transpose(orr[2]), op[2])
    return c


def branches(chain: robot.ArmChain, p_goal: Float[Array, "... 3"], r_goal: Float[Array, "... 3 3"],
             symmetric: bool = False):
    """All closed-form solutions: q [..., K, 6] and `solvable` [..., K] (the branch's equations have a real
    solution), K = 8, or 16 with `symmetric` (the goal's half turn about the approach axis after the 8 of
    the goal). Joint limits, accuracy and collisions are the caller's checks (by FK)."""
    p_goal, r_goal = jnp.asarray(p_goal), jnp.asarray(r_goal)
    c = constants(chain)
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=3)), np.float32)       # [8, 3]: s1, s5, s3
    twin = np.repeat([False, True] if symmetric else [False], 8)                          # [K]
    signs = np.tile(signs, (len(twin) // 8, 1))
    p = [p_goal[..., None, a] for a in range(3)]                                          # branch axis last
    flip = np.where(twin, -1.0, 1.0).astype(np.float32)        # the half turn negates columns 1 and 2 of r
    r6 = U.matmul([[r_goal[..., None, a, 0], r_goal[..., None, a, 1] * flip, r_goal[..., None, a, 2] * flip]
                   for a in range(3)], U.transpose(c["ee_r"]))
    q, ok = _solve(c, p, r6, *(jnp.asarray(signs[:, i]) for i in range(3)))
    return jnp.stack(q, -1), ok
