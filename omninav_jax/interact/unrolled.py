"""3-vector and 3x3 algebra on nested lists of same-shaped arrays, for the arm's kinematics hot loops.

A vector is a list of 3 entries, a matrix a list of 3 rows; an entry is an array of any (common) batch
shape, a traced scalar, or a Python float. Batched, every operation is elementwise over the batch, so
XLA fuses a whole IK iteration into one loop; [B, 3, 3] matmuls and reductions over trailing axes of 3
are slow on its CPU backend. Python-float constants (a concrete chain's offsets and axes) are simplified
at trace time: products with an exact 0 vanish and products with 1 are skipped, so the many zero entries
of axis-aligned joint axes and offsets cost nothing.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def const(x):
    """Concrete arrays as nested lists of Python floats (simplified at trace time); traced ones as nested
    lists of traced scalars."""
    try:
        a = np.asarray(x)
    except jax.errors.TracerArrayConversionError:          # traced: index it entry by entry
        return [const(x[i]) for i in range(x.shape[0])] if x.ndim else x
    return a.tolist() if a.ndim else float(a)


def _is(a, v) -> bool:
    return isinstance(a, float) and a == v


def mul(a, b):
    if _is(a, 0.0) or _is(b, 0.0):
        return 0.0
    if _is(a, 1.0):
        return b
    if _is(b, 1.0):
        return a
    if _is(a, -1.0):
        return -b
    if _is(b, -1.0):
        return -a
    return a * b


def add(*xs):
    terms = [x for x in xs if not _is(x, 0.0)]
    if not terms:
        return 0.0
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def sub(a, b):
    return add(a, mul(-1.0, b))


def dot(u, v):
    return add(*(mul(a, b) for a, b in zip(u, v)))


def vadd(u, v):
    return [add(a, b) for a, b in zip(u, v)]


def vsub(u, v):
    return [sub(a, b) for a, b in zip(u, v)]


def scale(s, v):
    return [mul(s, a) for a in v]


def cross(u, v):
    return [sub(mul(u[1], v[2]), mul(u[2], v[1])), sub(mul(u[2], v[0]), mul(u[0], v[2])),
            sub(mul(u[0], v[1]), mul(u[1], v[0]))]


def col(m, j):
    return [m[0][j], m[1][j], m[2][j]]


def matvec(m, v):
    return [dot(row, v) for row in m]


def matmul(a, b):
    cols = [col(b, j) for j in range(3)]
    return [[dot(row, c) for c in cols] for row in a]


IDENTITY = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def axis_angle(axis, c, s):
    """Rodrigues' rotation I + s K + (1 − c) K² about the unit `axis`, given c = cos θ and s = sin θ."""
    x, y, z = axis
    k = [[0.0, mul(-1.0, z), y], [z, 0.0, mul(-1.0, x)], [mul(-1.0, y), x, 0.0]]
    k2 = matmul(k, k)
    t = 1.0 - c
    return [[add(IDENTITY[i][j], mul(s, k[i][j]), mul(t, k2[i][j])) for j in range(3)] for i in range(3)]


def trace_ab_t(a, b, cols=(0, 1, 2)):
    """tr(a bᵀ) = Σ_ij a_ij b_ij; with `cols`, the part of those columns j only."""
    return add(*(mul(a[i][j], b[i][j]) for i in range(3) for j in cols))


def transpose(m):
    return [[m[j][i] for j in range(3)] for i in range(3)]


def norm(v):
    return jnp.sqrt(jnp.maximum(dot(v, v), 1e-30))


def hstack_cols(c0, c1, c2):
    """The matrix with columns c0, c1, c2."""
    return [[c0[i], c1[i], c2[i]] for i in range(3)]


def angle_about(axis, q):
    """The angle θ of a rotation q = R(axis, θ) about a known unit axis: cos θ = (tr q − 1)/2 and
    sin θ = ½ axis · vee(q − qᵀ)."""
    s = mul(0.5, dot(axis, [sub(q[2][1], q[1][2]), sub(q[0][2], q[2][0]), sub(q[1][0], q[0][1])]))
    c = mul(0.5, sub(add(q[0][0], q[1][1], q[2][2]), 1.0))
    return jnp.arctan2(s, c)
