"""The geodesic's sweeps as one GPU kernel per grid (Pallas on Triton): `geodesic` loop form "kernel".

The XLA forms of the sweep (`geodesic._rows`) launch a few kernels per grid row, thousands a control
step, and on a GPU those launches dominate the step (docs/implementation.md). Here one program per grid
runs the whole computation — every sweep of every pass until converged — with the grid in GPU memory:
a row (column) is relaxed from its predecessor exactly as in `_rows`, then a block barrier makes it
visible to the threads relaxing the next one. Each grid stops at its own fixed point (no batch-wide
trip count), and only the rows / columns spanning its traversable cells are swept.

Results are bit for bit those of the "span" form (the same relaxations in the same order; min is exact
and each candidate is one float32 addition). On the CPU the kernel runs in Pallas' interpreter: exact
but slow, for tests only.

Layout: the grid is embedded in a P+2 square (P the next power of two of its sides, a Triton
requirement on block shapes) with a border of non-traversable cells, so the three neighbours of row i
are the slices [0, P), [1, P+1), [2, P+2) of row i-1. Pallas-Triton lowers a scalar select of two
constants and a bool -> int conversion to a bool, so the start state is computed outside and the loop
test is kept in int arithmetic (docs/implementation.md has the jax versions).
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plt   # imported with the package: importing Pallas
                                                    # later makes jit retrace what it already traced

_SQRT2 = np.float32(math.sqrt(2.0))
_INF = np.float32(np.inf)


def _kernel(t_ref, d0_ref, bounds_ref, d_ref, n_ref, *, P, max_passes, tol, interpret):
    """t_ref int8 [P+2, P+2] (1: traversable, source included); d0_ref = d_ref (aliased) float32
    [P+2, P+2] in cells; bounds_ref int32 [5]: r_lo, r_hi, c_lo, c_hi (grid indices) and the start
    `idle` (-1, or 3 for an off-grid source). Writes n_ref = (passes, idle at exit)."""
    del d0_ref                                            # aliased to d_ref
    barrier = (lambda: None) if interpret else plt.debug_barrier   # the interpreter runs a line at once
    mid, lo_, hi_ = pl.ds(1, P), pl.ds(0, P), pl.ds(2, P)

    def sweep(axis, step, lo, hi, ch):
        """Relax lines (rows if axis 0, else columns) lo+1..hi (step +1) or hi-1..lo (step -1), each from
        the line before it in sweep order; returns ch with 1 where a cell improved by more than tol."""
        at = (lambda ref, i, s: ref[i, s]) if axis == 0 else (lambda ref, i, s: ref[s, i])

        def body(k, ch):
            i = (k if step > 0 else lo + hi - k) + 1        # ref index of the line relaxed
            j = i - step                                     # of the line it is relaxed from
            tc, tcl, tcr = at(t_ref, i, mid) > 0, at(t_ref, i, lo_) > 0, at(t_ref, i, hi_) > 0
            tp, tpl, tpr = at(t_ref, j, mid) > 0, at(t_ref, j, lo_) > 0, at(t_ref, j, hi_) > 0
            straight = tc & tp
            a = jnp.where(straight, jnp.float32(1.0), _INF)
            b = jnp.where(straight & tpl & tcl, _SQRT2, _INF)   # diagonal: no corner cutting
            c = jnp.where(straight & tpr & tcr, _SQRT2, _INF)
            old = at(d_ref, i, mid)
            cand = jnp.minimum(at(d_ref, j, mid) + a, jnp.minimum(at(d_ref, j, lo_) + b, at(d_ref, j, hi_) + c))
            better = cand < old - tol
            if axis == 0:
                d_ref[i, mid] = jnp.where(better, cand, old)
            else:
                d_ref[mid, i] = jnp.where(better, cand, old)
            barrier()                                        # the next line reads this one's neighbours
            return jnp.where(better, 1, ch)

        return jax.lax.fori_loop(lo + 1, hi + 1, body, ch)

    r_lo, r_hi, c_lo, c_hi = bounds_ref[0], bounds_ref[1], bounds_ref[2], bounds_ref[3]
    plan = [(0, +1, r_lo, r_hi), (0, -1, r_lo, r_hi), (1, +1, c_lo, c_hi), (1, -1, c_lo, c_hi)]
    none = jnp.zeros((P,), jnp.int32)

    def cycle(s):                      # down, up, right, left; `idle` as in geodesic.geodesic_distance
        idle, n = s
        for axis, step, lo, hi in plan:
            hi_on = jnp.where(idle < 3, hi, lo)              # an empty range once three sweeps were idle
            ch = jnp.max(sweep(axis, step, lo, hi_on, none))
            idle = jnp.where(ch > 0, 0, idle + 1)
        return idle, n + 1

    idle, n = jax.lax.while_loop(lambda s: jnp.minimum(3 - s[0], max_passes - s[1]) > 0, cycle,
                                 (bounds_ref[4], jnp.int32(0)))
    n_ref[0] = n
    n_ref[1] = idle


def sweeps(occ, is_src, bounds, max_passes: int, tol: float, interpret: bool):
    """Distance field (cells) of one grid by the kernel. occ / is_src bool [h, w]; bounds int32 [5] as
    `_kernel`'s. Returns (dist float32 [h, w], converged bool [], passes int32 [])."""
    h, w = occ.shape
    P = int(pl.next_power_of_2(max(h, w)))
    t = jnp.zeros((P + 2, P + 2), jnp.int8).at[1:h + 1, 1:w + 1].set(occ.astype(jnp.int8))
    d0 = jnp.full((P + 2, P + 2), _INF).at[1:h + 1, 1:w + 1].set(jnp.where(is_src, 0.0, _INF))
    kern = functools.partial(_kernel, P=P, max_passes=max_passes, tol=tol, interpret=interpret)
    d, out = pl.pallas_call(kern, out_shape=(jax.ShapeDtypeStruct(d0.shape, jnp.float32),
                                             jax.ShapeDtypeStruct((2,), jnp.int32)),
                            input_output_aliases={1: 0}, interpret=interpret)(t, d0, bounds)
    return d[1:h + 1, 1:w + 1], out[1] >= 3, out[0]
