"""How XLA compiles and batches our kernels: float32 dot products on every backend, a backend-specific
fusion barrier, a conditional whose costly branch stays sparse under vmap, a loop range that stays one
range under vmap, and loops with a traced trip count unrolled on accelerators."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

# On NVIDIA GPUs since Ampere JAX computes a float32 dot product in TF32 unless told otherwise (inputs
# rounded to a 10-bit mantissa, ~5e-4 relative), which moves results (docs/implementation.md, docs/store.md).
# Every dot product of ours states full float32.
F32 = jax.lax.Precision.HIGHEST


def matmul(a, b):
    """`a @ b` in float32 on every backend."""
    return jnp.matmul(a, b, precision=F32)


def einsum(spec: str, *operands):
    """`jnp.einsum` in float32 on every backend."""
    return jnp.einsum(spec, *operands, precision=F32)


def f32_dots(fn):
    """`fn` traced with float32 as the default dot-product precision: for code we call but do not write
    (MJX's physics, kinematics and ray casting), whose dot products state no precision. The setting is
    read when a dot product is traced, so it holds inside `fn` wherever `fn` is jitted or vmapped."""
    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision("highest"):
            return fn(*args, **kwargs)
    return wrapped


def on_cpu() -> bool:
    """The default backend is the CPU (read when traced: kernels choose a CPU or an accelerator form)."""
    return jax.default_backend() == "cpu"


def cpu_fusion_barrier(x):
    """`x` materialised on the CPU backend (an optimization barrier), unchanged elsewhere.

    XLA's CPU backend fuses an elementwise producer into the index computation of a gather or scatter, or
    into a later reduction over slots, and such fused loops run unvectorised (e.g. the persistence
    projection before its depth gather, the progress map's ray traversal: docs/implementation.md). On
    accelerators the fusion is cheap and the barrier would only add memory traffic and footprint, so it is
    left out (decided when traced)."""
    return jax.lax.optimization_barrier(x) if on_cpu() else x


def sparse_cond(pred, true_fn, false_fn, operands, chunk: int | None = None):
    """`lax.cond(pred, true_fn, false_fn, operands)` whose true branch, under `vmap`, runs only on the rows
    whose predicate holds.

    Batched, `lax.cond` becomes a select: both branches run on every row. For a branch that is costly and
    rarely taken (an IK solve or a PSO when a skill starts; the progress map's every-slot traversal of a
    frame beyond its packed budget), that is nearly all of a batched step's work.
    Here the batched rule runs `false_fn` on every row, then `true_fn` on the rows whose predicate holds,
    `chunk` of them at a time (a while loop, as long as any remain), and writes their results in. Each row
    gets the result of its own branch, as under `lax.cond`. The rows are split into
    `jax.local_device_count()` contiguous groups (the rollout shards its batch in such blocks), each
    compacted on its own, so no row's operands move between devices.

    pred: bool scalar; operands: a pytree of arrays; true_fn / false_fn: operands -> pytrees of one shape
    and dtype (`lax.cond` checks that, batched or not). Every traced value must reach the branches
    through `operands`: they may close over Python values and static configs only (closing over a traced
    array is an error when traced under vmap or scan).
    chunk: rows per pass (static; default 1 on the CPU, where a row's work is already serial; 32 on
    accelerators, unmeasured there)."""
    @custom_vmap
    def f(pred, operands):
        return jax.lax.cond(pred, true_fn, false_fn, operands)

    @f.def_vmap
    def rule(axis_size, in_batched, pred, operands):
        jnp = jax.numpy
        pred_b, ops_b = in_batched
        pred = pred if pred_b else jnp.broadcast_to(pred, (axis_size,))
        axes = (jax.tree.map(lambda b: 0 if b else None, ops_b),)         # unbatched operands stay unbatched
        out = jax.vmap(false_fn, in_axes=axes, axis_size=axis_size)(operands)
        g = jax.local_device_count()
        g = g if axis_size % g == 0 else 1
        m = axis_size // g
        k = min(chunk if chunk is not None else (1 if on_cpu() else 32), m)
        grp = lambda x: x.reshape((g, m) + x.shape[1:])
        ops_g = jax.tree.map(lambda x, b: grp(x) if b else x, operands, ops_b)
        out_g, pred_g = jax.tree.map(grp, out), pred.reshape(g, m)
        # each group's rows whose predicate holds first, in ascending order, then k entries of padding
        order = jnp.concatenate([jnp.argsort(~pred_g, axis=1, stable=True).astype(jnp.int32),
                                 jnp.full((g, k), m, jnp.int32)], axis=1)
        n = jnp.sum(pred_g, axis=1, dtype=jnp.int32)
        branch = jax.vmap(jax.vmap(true_fn, in_axes=axes, axis_size=k), in_axes=axes, axis_size=g)

        def body(carry):
            i, out_g = carry
            rows = jax.lax.dynamic_slice_in_dim(order, i, k, axis=1)                       # [g, k]
            take = (i + jnp.arange(k))[None, :] < n[:, None]
            at = jnp.where(take, rows, 0)
            sub = jax.tree.map(lambda x, b: jax.vmap(lambda xg, r: xg[r])(x, at) if b else x, ops_g, ops_b)
            res = branch(sub)                                                                 # [g, k, ...]
            # padding goes to distinct out-of-range rows (dropped), so every index is unique: the write-back
            # is a plain store, not an atomic one (on GPUs a bool leaf's scatter is otherwise a CAS loop)
            to = jnp.where(take, rows, m + jnp.arange(k, dtype=jnp.int32))
            put = lambda og, t, rg: og.at[t].set(rg, mode="drop", unique_indices=True)
            out_g = jax.tree.map(lambda o, r: jax.vmap(put)(o, to, r), out_g, res)
            return i + k, out_g

        _, out_g = jax.lax.while_loop(lambda c: c[0] < jnp.max(n), body, (jnp.int32(0), out_g))
        out = jax.tree.map(lambda x: x.reshape((axis_size,) + x.shape[2:]), out_g)
        return out, jax.tree.map(lambda _: True, out)

    return f(pred, operands)


def batch_empty(tree):
    """`tree` with, under `vmap`, every zero-size leaf batched (unbatched, `tree` as it is).

    `jnp.where` and other jnp functions return a zero-size result without looking at their operands, so
    it comes out unbatched however they are batched. As a loop's initial carry such a leaf is unbatched
    while the body's output is batched, and `vmap`'s rule for `scan` / `while_loop` then batches the whole
    body a second time (its fixpoint over which carries are batched): for the rollout's step, a fifth of
    the trace (MJX's Data has zero-size fields). A zero-size leaf holds no values, so batching it changes
    no result."""
    leaves, treedef = jax.tree.flatten(tree)

    @custom_vmap
    def f(xs):
        return xs

    @f.def_vmap
    def rule(axis_size, in_batched, xs):
        grow = [not b and x.size == 0 for x, b in zip(xs, in_batched[0])]
        out = [jax.numpy.broadcast_to(x, (axis_size,) + x.shape) if g else x for x, g in zip(xs, grow)]
        # f again: an outer vmap batches them over its axis too
        return f(out), [b or g for b, g in zip(in_batched[0], grow)]

    return jax.tree.unflatten(treedef, f(leaves))


def batch_span(lo, hi):
    """A loop range [lo, hi] (int scalars) that stays one range under `vmap`: unbatched it is (lo, hi);
    batched, the smallest range holding every row's, (min lo, max hi) over the batch, unbatched.

    A `fori_loop` whose bounds differ per row becomes, batched, a while loop that selects its whole carry
    every iteration (rows past their own end keep their values); with one range it stays a plain loop
    that updates its carry in place. For a loop whose iterations outside a row's own range leave that
    row unchanged (the geodesic sweeps over rows holding no traversable cell), the union range gives every
    row its own result. Nested vmaps take the union over every batched axis. On a sharded batch the min /
    max are one all-reduce of two integers."""
    @custom_vmap
    def f(lo, hi):
        return lo, hi

    @f.def_vmap
    def rule(axis_size, in_batched, lo, hi):
        lo_b, hi_b = in_batched
        lo = jax.numpy.min(lo) if lo_b else lo
        hi = jax.numpy.max(hi) if hi_b else hi
        return f(lo, hi), (False, False)        # f again: an outer vmap takes the union over its axis too

    return f(lo, hi)


def loop_unroll() -> int:
    """Iterations per trip of a loop with a traced trip count (`while_unrolled`, `fori_unrolled`): 1 on the
    CPU, 8 on accelerators. There a while loop's host reads its predicate back after every trip, which
    costs more than a short body (docs/implementation.md); eight iterations a trip read it an eighth as
    often."""
    return 1 if on_cpu() else 8


def while_unrolled(cond, body, init, unroll: int | None = None):
    """`lax.while_loop(cond, body, init)`, `unroll` (default `loop_unroll()`) iterations per trip, each
    applied only while `cond` holds: the same result, bit for bit (a state past its end is kept)."""
    u = loop_unroll() if unroll is None else unroll
    if u == 1:
        return jax.lax.while_loop(cond, body, init)

    def trip(s):
        for _ in range(u):
            go = cond(s)
            s = jax.tree.map(lambda a, b: jax.numpy.where(go, a, b), body(s), s)
        return s

    return jax.lax.while_loop(cond, trip, init)


def fori_unrolled(upper, body, init, unroll: int | None = None):
    """`lax.fori_loop(0, upper, body, init)` with `unroll` (default `loop_unroll()`) iterations per trip:
    the trip count is ceil(upper / unroll) and `body` runs for i up to that times unroll, so it must leave
    the carry unchanged for i >= upper (its guard is the caller's: cheaper there than a select of the
    whole carry). Same result, bit for bit, under that condition."""
    u = loop_unroll() if unroll is None else unroll
    if u == 1:
        return jax.lax.fori_loop(0, upper, body, init)

    def trip(j, carry):
        for k in range(u):
            carry = body(j * u + k, carry)
        return carry

    return jax.lax.fori_loop(0, (upper + u - 1) // u, trip, init)
