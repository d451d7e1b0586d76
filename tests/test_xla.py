"""`xla.cpu_fusion_barrier`: values pass through unchanged (jit, vmap, grad), and on the CPU backend the
compiled program has two fusions where it would have one. `xla.sparse_cond`: every row gets its branch
(against a row-by-row reference), the true branch runs only on the rows that take it, and a sharded batch
keeps each row on its device. `xla.batch_span`: the union range over the batch, one loop. `xla.batch_empty`:
a zero-size carry enters a batched loop batched, so the loop's body is batched once. The unrolled
loops equal the plain ones; benchmarks/loops.py reads trip counts from compiled HLO."""
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omninav_jax.xla import batch_empty, batch_span, cpu_fusion_barrier, fori_unrolled, sparse_cond, while_unrolled
from stand_ins import cpu_devices_env


def test_values_pass_through_jit_vmap_and_grad():
    x = jnp.arange(6.0).reshape(2, 3)
    f = jax.jit(jax.vmap(lambda r: cpu_fusion_barrier((r * 2.0, r.astype(jnp.int32)))))
    a, b = f(x)
    np.testing.assert_array_equal(np.asarray(a), 2 * np.arange(6.0).reshape(2, 3))
    np.testing.assert_array_equal(np.asarray(b), np.arange(6).reshape(2, 3))
    g = jax.grad(lambda r: jnp.sum(cpu_fusion_barrier(r * r)))(x)
    np.testing.assert_array_equal(np.asarray(g), 2 * np.asarray(x))


def test_the_cpu_program_splits_the_fusion_there():
    assert jax.default_backend() == "cpu"

    def fusions(f):
        hlo = jax.jit(f).lower(jnp.ones(4)).compile().as_text()
        return sum(line.startswith("%fused_computation") for line in hlo.splitlines())   # definitions

    assert fusions(lambda r: (r + 1.0) * 2.0) == 1
    assert fusions(lambda r: cpu_fusion_barrier(r + 1.0) * 2.0) == 2


# --- sparse_cond -----------------------------------------------------------------------------------

def _true(o):
    return {"a": o["x"] * 2.0 + jnp.sum(o["y"]), "k": o["k"] + 1}


def _false(o):
    return {"a": o["x"] - 1.0, "k": o["k"]}


def _reference(pred, x, y, k):
    """Row by row, straight from the definition of a conditional."""
    a = np.where(pred[:, None], x * 2.0 + y.sum(1, keepdims=True), x - 1.0)
    return a, np.where(pred, k + 1, k)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=9), st.sampled_from([None, 1, 2, 3, 8]), st.integers(0, 2**31 - 1))
def test_sparse_cond_gives_every_row_its_branch(pred, chunk, seed):
    rng = np.random.default_rng(seed)
    b = len(pred)
    pred = np.asarray(pred)
    x, y = rng.normal(size=(b, 3)).astype(np.float32), rng.normal(size=(b, 4)).astype(np.float32)
    k = rng.integers(0, 9, b).astype(np.int32)
    f = jax.jit(jax.vmap(lambda p, x, y, k: sparse_cond(p, _true, _false, {"x": x, "y": y, "k": k}, chunk)))
    out = f(pred, x, y, k)
    a, kk = _reference(pred, x, y, k)
    np.testing.assert_allclose(np.asarray(out["a"]), a, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(out["k"]), kk)
    assert out["k"].dtype == jnp.int32
    # unbatched: the plain conditional; nested vmap: rows of rows; an unbatched operand is broadcast
    one = sparse_cond(jnp.bool_(pred[0]), _true, _false, {"x": x[0], "y": y[0], "k": k[0]})
    np.testing.assert_allclose(np.asarray(one["a"]), a[0], rtol=1e-6, atol=1e-6)
    if b % 2 == 0:
        row = lambda p, x, y, k: sparse_cond(p, _true, _false, {"x": x, "y": y, "k": k}, chunk)
        g = jax.jit(jax.vmap(jax.vmap(row)))
        o2 = g(*(v.reshape((2, b // 2) + v.shape[1:]) for v in (pred, x, y, k)))
        np.testing.assert_allclose(np.asarray(o2["a"]).reshape(b, 3), a, rtol=1e-6, atol=1e-6)
    h = jax.vmap(lambda p, x, k: sparse_cond(p, _true, _false, {"x": x, "y": y[0], "k": k}, chunk))(pred, x, k)
    np.testing.assert_allclose(np.asarray(h["a"]), _reference(pred, x, np.broadcast_to(y[0], y.shape), k)[0],
                               rtol=1e-6, atol=1e-6)
    c = jax.vmap(lambda p: sparse_cond(p, _true, _false, {"x": x[0], "y": y[0], "k": k[0]}, chunk))(pred)
    same = lambda v: np.broadcast_to(v[0], v.shape)
    np.testing.assert_allclose(np.asarray(c["a"]), _reference(pred, same(x), same(y), k)[0], rtol=1e-6, atol=1e-6)


def test_sparse_cond_runs_the_true_branch_only_on_rows_that_take_it():
    seen = []

    def costly(o):
        jax.debug.callback(lambda v: seen.append(np.asarray(v).size), o["k"])
        return _true(o)

    f = jax.jit(jax.vmap(lambda p, x, y, k: sparse_cond(p, costly, _false, {"x": x, "y": y, "k": k}, 2)))
    x, y, k = jnp.ones((10, 3)), jnp.ones((10, 4)), jnp.arange(10, dtype=jnp.int32)
    for rows in ([], [4], [0, 3, 9], list(range(10))):
        seen.clear()
        pred = np.isin(np.arange(10), rows)
        out = f(pred, x, y, k)
        jax.block_until_ready(out)
        jax.effects_barrier()
        # passes of 2 rows while any remain: ceil(n / 2) passes, never all 10 rows for a few
        assert sum(seen) == 2 * (-(-len(rows) // 2)), (rows, seen)
        np.testing.assert_array_equal(np.asarray(out["k"]), np.where(pred, np.arange(10) + 1, np.arange(10)))


def test_sparse_cond_rejects_branches_of_different_types():
    bad = lambda o: {"a": o["x"], "k": o["k"].astype(jnp.float32)}
    with pytest.raises(TypeError, match="output types"):
        jax.vmap(lambda p, x, y, k: sparse_cond(p, _true, bad, {"x": x, "y": y, "k": k}))(
            jnp.array([True, False]), jnp.ones((2, 3)), jnp.ones((2, 4)), jnp.zeros(2, jnp.int32))


SHARDED = r"""
import json, re
import jax, jax.numpy as jnp, numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
from omninav_jax.xla import sparse_cond
tf = lambda o: {"a": o["x"] @ o["w"], "b": jnp.sum(o["y"])}
ff = lambda o: {"a": o["x"][:3], "b": jnp.float32(0)}
rng = np.random.default_rng(0)
x, y = (jnp.asarray(rng.normal(size=(16, n)), jnp.float32) for n in (8, 5))
w, p = jnp.asarray(rng.normal(size=(8, 3)), jnp.float32), jnp.asarray(rng.random(16) < 0.3)
mesh = Mesh(jax.devices(), ("batch",))
sh, rep = NamedSharding(mesh, P("batch")), NamedSharding(mesh, P())
fn = jax.jit(jax.vmap(lambda p, x, y, w: sparse_cond(p, tf, ff, {"x": x, "y": y, "w": w}), in_axes=(0, 0, 0, None)),
             in_shardings=(sh, sh, sh, rep), out_shardings=sh)
out = fn(p, x, y, w)
ref = jax.vmap(lambda p, x, y: jax.lax.cond(p, tf, ff, {"x": x, "y": y, "w": w}))(p, x, y)
hlo = fn.lower(p, x, y, w).compile().as_text()
print(json.dumps({"devices": jax.device_count(), "err": max(float(jnp.max(jnp.abs(a - b))) for a, b in
                  zip(jax.tree.leaves(out), jax.tree.leaves(ref))),
                  "collectives": sorted(set(re.findall(r"all-gather|all-to-all|collective-permute", hlo)))}))
"""


def test_sparse_cond_keeps_rows_on_their_device_when_the_batch_is_sharded():
    env = cpu_devices_env(4)
    r = subprocess.run([sys.executable, "-c", SHARDED], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["devices"] == 4 and res["err"] == 0.0
    # no row's operands are gathered from another device (only the loop bound is all-reduced)
    assert res["collectives"] == [], res


# --- batch_span ------------------------------------------------------------------------------------

@settings(max_examples=20)
@given(st.lists(st.tuples(st.integers(0, 9), st.integers(0, 9)), min_size=1, max_size=6))
def test_batch_span_is_the_union_range_and_keeps_each_rows_loop_result(ranges):
    lo = jnp.asarray([min(a, b) for a, b in ranges], jnp.int32)
    hi = jnp.asarray([max(a, b) for a, b in ranges], jnp.int32)
    a, b = jax.jit(jax.vmap(batch_span))(lo, hi)
    assert np.all(np.asarray(a) == int(lo.min())) and np.all(np.asarray(b) == int(hi.max()))
    assert tuple(map(int, batch_span(lo[0], hi[0]))) == (int(lo[0]), int(hi[0]))       # unbatched: as given
    # nested vmap: the union over both axes
    a2, b2 = jax.vmap(jax.vmap(batch_span))(jnp.stack([lo, lo + 3]), jnp.stack([hi, hi + 3]))
    assert np.all(np.asarray(a2) == int(lo.min())) and np.all(np.asarray(b2) == int(hi.max()) + 3)

    # a loop over the union range whose steps outside a row's own range leave it unchanged
    def row_sum(l, h):
        s, e = batch_span(l, h)
        return jax.lax.fori_loop(s, e + 1, lambda i, acc: acc + jnp.where((i >= l) & (i <= h), i * i, 0), 0)

    got = jax.jit(jax.vmap(row_sum))(lo, hi)
    want = [sum(i * i for i in range(int(l), int(h) + 1)) for l, h in zip(lo, hi)]
    assert np.asarray(got).tolist() == want


def test_a_loop_over_a_batch_span_keeps_an_unbatched_trip_count():
    """The point of batch_span: batched, the loop's bounds stay unbatched, so its predicate is a scalar
    (a loop over per-row bounds would carry a batched predicate and select its carry every iteration)."""
    def row(l, h, x):
        s, e = batch_span(l, h)
        return jax.lax.fori_loop(s, e, lambda i, v: v.at[i].add(1.0), x)

    jaxpr = jax.make_jaxpr(jax.vmap(row))(jnp.zeros(3, jnp.int32), jnp.full(3, 2, jnp.int32), jnp.zeros((3, 4)))
    loops = [e for e in jaxpr.eqns if e.primitive.name == "while"]
    assert len(loops) == 1
    assert loops[0].params["cond_jaxpr"].out_avals[0].shape == ()


# --- batch_empty -----------------------------------------------------------------------------------

def _scan_carry_shapes(with_batch_empty: bool):
    """The batched scan's operand shapes (constants and carry) when a row's carry is (a zero-size leaf `jnp.where` made,
    an unbatched constant, a batched value), and how many times vmap batched the scan's body."""
    def body(c, _):
        empty, const, x = c
        return (empty + x[:0], const, x + 1.0), None

    def row(fresh, x):
        empty = jnp.where(fresh, jnp.zeros(0), jnp.ones(0))       # zero-size: comes out unbatched
        carry = (empty, jnp.float32(2.0), x)
        carry = batch_empty(carry) if with_batch_empty else carry
        return jax.lax.scan(body, carry, None, length=3)[0]

    from jax._src.interpreters import batching
    passes = []
    orig = batching.batch_jaxpr_axes
    batching.batch_jaxpr_axes = lambda *a, **k: (passes.append(1), orig(*a, **k))[1]
    try:
        jaxpr = jax.make_jaxpr(jax.vmap(row))(jnp.ones(4, bool), jnp.zeros((4, 3)))
    finally:
        batching.batch_jaxpr_axes = orig
    scan = [e for e in jaxpr.eqns if e.primitive.name == "scan"][0]
    return [tuple(v.aval.shape) for v in scan.invars], len(passes), jaxpr


def test_batch_empty_batches_only_zero_size_leaves_and_the_body_once():
    shapes, passes, _ = _scan_carry_shapes(False)
    assert passes == 2                  # the body's output batched the zero-size carry: a 2nd pass
    shapes, passes, jaxpr = _scan_carry_shapes(True)
    # one pass; the scan as before: the zero-size carry batched, the constant (a scan constant) unbatched
    assert sorted(shapes) == [(), (4, 0), (4, 3)] and passes == 1
    out = jax.core.eval_jaxpr(jaxpr.jaxpr, jaxpr.consts, jnp.ones(4, bool), jnp.zeros((4, 3)))
    np.testing.assert_array_equal(np.asarray(out[2]), np.full((4, 3), 3.0))
    assert out[0].shape == (4, 0) and np.asarray(out[1]).tolist() == [2.0] * 4
    # unbatched, and under nested vmaps
    assert [x.shape for x in batch_empty((jnp.zeros(0), jnp.ones(2)))] == [(0,), (2,)]
    nested = jax.vmap(jax.vmap(lambda f: batch_empty(jnp.where(f, jnp.zeros((0, 2)), 1.0))))(jnp.ones((2, 3), bool))
    assert nested.shape == (2, 3, 0, 2)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.integers(1, 60), min_size=1, max_size=6), st.sampled_from([2, 3, 8]))
def test_unrolled_loops_equal_the_plain_loops_batched(starts, unroll):
    """Collatz walks (trip counts differ per row and are not multiples of `unroll`) and a sum over a
    traced count: unrolled and vmapped, each row gets the plain loop's values, bit for bit."""
    x0 = jnp.asarray(starts, jnp.int32)
    cond = lambda s: (s[0] != 1) & (s[1] < 40)
    body = lambda s: (jnp.where(s[0] % 2 == 0, s[0] // 2, 3 * s[0] + 1), s[1] + 1)
    walk = lambda u: jax.jit(jax.vmap(lambda x: while_unrolled(cond, body, (x, jnp.int32(0)), u)))(x0)
    np.testing.assert_array_equal(np.asarray(walk(unroll)[1]), np.asarray(walk(1)[1]))
    np.testing.assert_array_equal(np.asarray(walk(unroll)[0]), np.asarray(walk(1)[0]))

    # fori_unrolled: the body's own guard makes i >= n a no-op, as the contract asks
    def total(n, u):
        return fori_unrolled(n, lambda i, c: c + jnp.where(i < n, jnp.sin(i * 0.3 + c), 0.0), jnp.float32(0), u)
    got = jax.jit(jax.vmap(lambda n: total(n, unroll)))(x0)
    want = np.float32(0) * np.ones(len(starts), np.float32)
    for r, n in enumerate(starts):
        c = np.float32(0)
        for i in range(n):
            c = np.float32(c + np.sin(np.float32(i * 0.3) + c, dtype=np.float32))
        want[r] = c
    np.testing.assert_array_equal(np.asarray(got), np.asarray(jax.jit(jax.vmap(lambda n: total(n, 1)))(x0)))
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5)


def test_loop_listing_tells_known_trip_counts_from_read_ones():
    """benchmarks/loops.py's HLO reading: a fori_loop of static bounds has a known trip count, one of a
    traced bound is read each trip, and the loop is charged to its named scope."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from loops import while_loops

    @jax.named_scope("waypoint")
    def f(n, x):
        x = jax.lax.fori_loop(0, 7, lambda i, c: c * 1.5 + i, x)
        return jax.lax.fori_loop(0, n, lambda i, c: jnp.sin(c) + i, x)

    loops = while_loops(jax.jit(f).lower(jnp.int32(3), jnp.ones(4)).compile().as_text())
    assert sorted(n or 0 for _, _, n in loops) == [0, 7]
    assert {stage for stage, _, _ in loops} == {"waypoint"}
