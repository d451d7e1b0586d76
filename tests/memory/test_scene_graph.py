"""Scene graph (paper Section SGSM): kernel vs the loop-by-loop reference, invariants, hand cases."""
import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from omninav_jax.memory import scene_graph as sg
from omninav_jax.memory.params import MemoryConfig, MemoryParams
from reference import scene_graph as ref

CFG = MemoryConfig(max_instances=8, max_regions=4, max_new_per_frame=4, world_origin=(-2.0, -2.0, -0.5),
                   world_extent=(4.0, 4.0, 3.0), cell_size=0.125)
N, R, K = CFG.max_instances, CFG.max_regions, CFG.max_new_per_frame
GX, GY = CFG.grid_shape
ORIGIN = CFG.world_origin[:2]
CS = CFG.cell_size
SEEDS = st.integers(0, 2**32 - 1)


# Module-level jitted callables with fixed shapes: each compiles once for the whole module.
def _update(graph, valid, centroid, bmin, bmax, occ, params, reused):
    return sg.update(graph, valid, centroid, bmin, bmax, occ, params, CFG, inst_reused=reused)


UPDATE = jax.jit(chex.assert_max_traces(_update, n=1))
EDGES = jax.jit(sg.spatial_edges)
N_SEG = 48
SEGMENTS = jax.jit(jax.vmap(functools.partial(sg.segment_free, config=CFG),
                            in_axes=(0, 0, None, 0, 0, 0, 0)))
UPDATE_BATCH = jax.jit(jax.vmap(functools.partial(sg.update, config=CFG),
                                in_axes=(0, 0, 0, 0, 0, 0, None)))
CENTROIDS = jax.jit(sg.region_centroids)


def params(tau=2.0, on_tol=0.05, near_dist=0.5):
    return MemoryParams(tau_region=float(tau), on_tol=float(on_tol), near_dist=float(near_dist))


# ------------------------------------------------------------------------------------ scene helpers

def footprint(bmin, bmax):
    """Cells overlapping a box's xy footprint with positive area (the instance's own occupancy)."""
    occ = np.zeros((GX, GY), bool)
    lo = np.floor((np.asarray(bmin[:2], np.float64) - ORIGIN) / CS).astype(int)
    hi = np.ceil((np.asarray(bmax[:2], np.float64) - ORIGIN) / CS).astype(int)
    lo, hi = np.clip(lo, 0, [GX, GY]), np.clip(hi, 0, [GX, GY])
    occ[lo[0]:hi[0], lo[1]:hi[1]] = True
    return occ


def random_walls(rng):
    occ = np.zeros((GX, GY), bool)
    for _ in range(rng.integers(0, 4)):
        line = rng.integers(4, GX - 4)
        lo, hi = sorted(rng.integers(0, GX + 1, 2))
        seg = np.zeros(GX, bool)
        seg[lo:hi] = True
        if rng.random() < 0.5:                      # a door
            d = rng.integers(0, GX - 3)
            seg[d:d + 3] = False
        if rng.random() < 0.5:
            occ[line, :] |= seg
        else:
            occ[:, line] |= seg
    return occ | (rng.random((GX, GY)) < 0.02)


def random_box(rng, boxes):
    """A random instance: (centroid, bmin, bmax), float32. 30%: stacked on an existing box."""
    if boxes and rng.random() < 0.3:
        bmn, bmx = boxes[rng.integers(len(boxes))]
        half = rng.uniform(0.04, 0.15, 3)
        c = (bmn[:2] + bmx[:2]) / 2 + rng.uniform(-0.7, 0.7, 2) * (bmx[:2] - bmn[:2]) / 2
        zmin = bmx[2] + rng.uniform(-0.08, 0.08)
    else:
        half = np.r_[rng.uniform(0.05, 0.35, 2), rng.uniform(0.05, 0.4)]
        c = rng.uniform(-1.8, 1.8, 2)
        zmin = rng.uniform(-0.2, 1.0)
    bmin = np.r_[c - half[:2], zmin]
    bmax = np.r_[c + half[:2], zmin + 2 * half[2]]
    centroid = (bmin + bmax) / 2 + rng.uniform(-0.3, 0.3, 3) * half
    return centroid.astype(np.float32), bmin.astype(np.float32), bmax.astype(np.float32)


def scene_sequence(rng, calls):
    """Frames of a changing scene: instances appear, disappear, drift, and slots get recycled."""
    walls = random_walls(rng)
    alive = np.zeros(N, bool)
    cen = np.zeros((N, 3), np.float32)
    bmin = np.zeros((N, 3), np.float32)
    bmax = np.zeros((N, 3), np.float32)
    frames = []
    for _ in range(calls):
        reused = np.zeros(N, bool)
        for i in range(N):
            if alive[i]:
                u = rng.random()
                if u < 0.15:
                    alive[i] = False
                    continue
                if u < 0.22:
                    reused[i] = True
                else:                               # geometry refined: small drift
                    dv = rng.normal(0, 0.05, 3).astype(np.float32)
                    cen[i] += dv; bmin[i] += dv; bmax[i] += dv
                    continue
            elif rng.random() >= 0.5:
                continue
            boxes = [(bmin[j], bmax[j]) for j in range(N) if alive[j] and j != i]
            cen[i], bmin[i], bmax[i] = random_box(rng, boxes)
            alive[i] = True
        occ = walls.copy()
        for i in np.flatnonzero(alive):
            occ |= footprint(bmin[i], bmax[i])
        frames.append(dict(valid=alive.copy(), centroid=cen.copy(), bmin=bmin.copy(), bmax=bmax.copy(),
                           occ=occ, reused=reused & alive))
    return frames


def kernel_call(g, f, p):
    return UPDATE(g, f["valid"], f["centroid"], f["bmin"], f["bmax"], f["occ"], p, f["reused"])


def ref_call(g, f, tau, on_tol, near_dist):
    return ref.update(g, f["valid"], f["centroid"], f["bmin"], f["bmax"], f["occ"], tau_region=tau,
                      on_tol=on_tol, near_dist=near_dist, max_new=K, origin=ORIGIN, cell_size=CS,
                      reused=f["reused"])


def assert_same(kg, rg):
    np.testing.assert_array_equal(np.asarray(kg.region_of), np.asarray(rg.region_of))
    np.testing.assert_array_equal(np.asarray(kg.region_valid), np.asarray(rg.region_valid))
    assert bool(kg.overflow) == rg.overflow
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(kg.unplaced)), sorted(rg.unplaced))
    np.testing.assert_array_equal(np.asarray(kg.edges), rg.edges)


def assert_edge_invariants(e, valid):
    e = np.asarray(e)
    on, near, above, below = (e[..., k] for k in range(4))
    np.testing.assert_array_equal(below, above.T)          # below is the transpose of above
    assert not np.any(on & ~above)                         # on => above
    np.testing.assert_array_equal(near, near.T)
    assert not np.any(e[np.arange(N), np.arange(N)])       # no self-relations
    assert not np.any(e[~valid]) and not np.any(e[:, ~valid])


def assert_graph_invariants(g, valid):
    region_of = np.asarray(g.region_of)
    region_valid = np.asarray(g.region_valid)
    unplaced = np.asarray(g.unplaced)
    assert np.all(region_of[~valid] == -1)                 # membership only for valid instances
    assert np.all((region_of >= -1) & (region_of < R))
    members = [set(np.flatnonzero(region_of == r)) for r in range(R)]
    np.testing.assert_array_equal(region_valid, [len(m) > 0 for m in members])  # no empty region
    assert not np.any(unplaced & ~valid) and not np.any(unplaced & (region_of >= 0))
    assert bool(g.overflow) or not unplaced.any()          # unplaced only under overflow
    assert_edge_invariants(g.edges, valid)


# ---------------------------------------------------------------------------------------- basics

def test_init_shapes():
    g = sg.init(CFG)
    assert g.region_of.shape == (N,) and g.region_of.dtype == jnp.int32 and np.all(g.region_of == -1)
    assert g.region_valid.shape == (R,) and not g.region_valid.any()
    assert g.edges.shape == (N, N, 4) and g.edges.dtype == jnp.bool_ and not g.edges.any()
    assert g.overflow.shape == () and not g.overflow
    assert sg.PREDICATES == ("on", "near", "above", "below")


def test_region_centroids_mean_of_members():
    g = sg.init(CFG).replace(region_of=jnp.array([0, 0, 2, 0, -1, -1, -1, -1], jnp.int32),
                             region_valid=jnp.array([True, False, True, False]))
    cen = np.zeros((N, 3), np.float32)
    cen[0], cen[1], cen[2], cen[3] = [0, 0, 0], [1, 0, 0.5], [3, -1, 2], [10, 10, 10]
    valid = np.array([1, 1, 1, 0, 0, 0, 0, 0], bool)     # slot 3 is stale: not a member
    c, n = CENTROIDS(g, cen, valid)
    np.testing.assert_allclose(np.asarray(c[0]), [0.5, 0, 0.25], atol=1e-6)
    np.testing.assert_allclose(np.asarray(c[2]), [3, -1, 2], atol=1e-6)
    np.testing.assert_array_equal(np.asarray(n), [2, 0, 1, 0])
    np.testing.assert_array_equal(np.asarray(c[1]), [0, 0, 0])


# ----------------------------------------------------------------------------------- line of sight

def _seg_batch(p, q, amin, amax, bmin, bmax):
    pad = lambda x: np.asarray(np.broadcast_to(np.asarray(x, np.float32), (N_SEG, 2)))
    return pad(p), pad(q), pad(amin), pad(amax), pad(bmin), pad(bmax)


def seg_free(p, q, occ, amin=(9, 9), amax=(9, 9), bmin=(9, 9), bmax=(9, 9)):
    """One segment through the batched jitted kernel (row 0 of a broadcast batch)."""
    P, Q, A0, A1, B0, B1 = _seg_batch(p, q, amin, amax, bmin, bmax)
    return bool(SEGMENTS(P, Q, occ, A0, A1, B0, B1)[0])


def test_segment_free_hand_cases():
    occ = np.zeros((GX, GY), bool)
    assert seg_free((-1.5, -1.5), (1.5, 1.2), occ)
    occ[16, :] = True                                       # a wall at x in [0, 0.125)
    assert not seg_free((-1.0, 0.3), (1.0, -0.2), occ)
    assert seg_free((-1.0, 0.3), (-0.1, -0.2), occ)        # stops short of the wall
    assert seg_free((0.5, -1.9), (0.6, 1.9), occ)          # parallel to it
    # Endpoints outside the grid: only the part inside can be blocked.
    assert not seg_free((-3.0, 0.0), (3.0, 0.1), occ)
    assert seg_free((-3.0, -3.0), (3.0, -2.5), occ)
    occ[16, 10:13] = False                                 # a door at y in [-0.75, -0.375)
    assert seg_free((-1.0, -0.6), (1.0, -0.5), occ)
    assert not seg_free((-1.0, -0.6), (1.0, 0.5), occ)


def test_segment_free_corner_clip():
    """A segment clipping a cell's corner over ~1 cm is blocked (sampling at cs/2 would miss it)."""
    occ = np.zeros((GX, GY), bool)
    occ[16, 16] = True                                      # world [0, 0.125]^2
    assert not seg_free((-0.5, 0.51), (0.51, -0.5), occ)   # x + y = 0.01 cuts the corner at (0, 0)
    assert seg_free((-0.5, 0.49), (0.49, -0.5), occ)       # x + y = -0.01 passes by


def test_segment_free_excludes_endpoint_footprints():
    """The endpoint instances' own cells (including cells straddling the box edge) are not obstacles;
    a third instance's cells are."""
    a0, a1 = np.array([-1.06, -0.09]), np.array([-0.81, 0.11])    # straddles cell borders
    b0, b1 = np.array([0.8, -0.09]), np.array([1.05, 0.11])
    occ = footprint(a0, a1) | footprint(b0, b1)
    p, q = (a0 + a1) / 2, (b0 + b1) / 2
    assert seg_free(p, q, occ, a0, a1, b0, b1)
    assert not seg_free(p, q, occ)                          # without exclusion the instances block
    occ2 = occ | footprint(np.array([-0.1, -0.1]), np.array([0.1, 0.1]))
    assert not seg_free(p, q, occ2, a0, a1, b0, b1)         # an object in between blocks


@given(SEEDS)
def test_segment_free_matches_reference(seed):
    rng = np.random.default_rng(seed)
    occ = random_walls(rng) | (rng.random((GX, GY)) < 0.05)
    p = rng.uniform(-2.3, 2.3, (N_SEG, 2)).astype(np.float32)
    q = np.where(rng.random((N_SEG, 1)) < 0.5, p + rng.normal(0, 0.5, (N_SEG, 2)),
                 rng.uniform(-2.3, 2.3, (N_SEG, 2))).astype(np.float32)
    ha, hb = rng.uniform(0.02, 0.3, (2, N_SEG, 2)).astype(np.float32)
    got = np.asarray(SEGMENTS(p, q, occ, p - ha, p + ha, q - hb, q + hb))
    want = [ref.segment_free(p[s], q[s], occ, p[s] - ha[s], p[s] + ha[s], q[s] - hb[s], q[s] + hb[s],
                             ORIGIN, CS) for s in range(N_SEG)]
    np.testing.assert_array_equal(got, want)


N_PF = 16                                              # 120 pairs: two chunks of the valid-pairs loop
PAIRS_FULL = jax.jit(lambda c, lo, hi, occ: sg.pairwise_free(c, lo, hi, occ, CFG))
PAIRS_VALID = jax.jit(lambda c, lo, hi, occ, v: sg.pairwise_free(c, lo, hi, occ, CFG, v))


@given(SEEDS, st.sampled_from([0.0, 0.1, 0.5, 0.9, 1.0]))
def test_pairwise_free_of_valid_pairs(seed, p_valid):
    """Every pair against the reference segment test; with a valid mask, the valid pairs the same and the
    others False (diagonal True), whatever their number (0, 1, ..., all 16)."""
    assert N_PF * (N_PF - 1) // 2 > sg._PAIR_CHUNK
    rng = np.random.default_rng(seed)
    occ = random_walls(rng) | (rng.random((GX, GY)) < 0.05)
    c = rng.uniform(-2.3, 2.3, (N_PF, 3)).astype(np.float32)
    h = rng.uniform(0.02, 0.3, (N_PF, 3)).astype(np.float32)
    valid = rng.random(N_PF) < p_valid
    full = np.asarray(PAIRS_FULL(c, c - h, c + h, occ))
    part = np.asarray(PAIRS_VALID(c, c - h, c + h, occ, valid))
    for a in range(N_PF):
        for b in range(a + 1, N_PF):
            want = ref.segment_free(c[a, :2], c[b, :2], occ, (c - h)[a, :2], (c + h)[a, :2], (c - h)[b, :2],
                                    (c + h)[b, :2], ORIGIN, CS)
            assert full[a, b] == full[b, a] == want
            assert part[a, b] == part[b, a] == (want and valid[a] and valid[b])
    assert np.all(np.diag(full)) and np.all(np.diag(part))


# ----------------------------------------------------------------------------------- spatial edges

def test_spatial_edges_examples():
    bmin = np.full((N, 3), 50.0, np.float32)
    bmax = np.full((N, 3), 51.0, np.float32)
    valid = np.zeros(N, bool)

    def box(i, lo, hi):
        bmin[i], bmax[i], valid[i] = lo, hi, True

    box(0, [0, 0, 0], [1, 1, 0.75])                        # table
    box(1, [0.4, 0.4, 0.77], [0.5, 0.5, 0.9])              # mug on it (2 cm gap < on_tol)
    box(2, [0.9, 0.9, 0.74], [1.3, 1.3, 0.8])              # centre (1.1, 1.1) off the table: not on
    box(3, [1.3, 0, 0], [1.6, 0.3, 0.5])                   # 0.3 m beside the table: near
    box(4, [1.4, 1.4, 0], [1.6, 1.6, 0.5])                 # xy gap (0.4, 0.4): 0.57 m > 0.5, not near
    box(5, [0.2, 0.2, 2.0], [0.4, 0.4, 2.2])               # lamp high above the table
    box(6, [0.0, 0.0, 0.8], [0.3, 0.3, 0.9])               # invalid below
    valid[6] = False
    e = np.asarray(EDGES(bmin, bmax, valid, params()))
    on, near, above, below = (e[..., k] for k in range(4))
    assert on[1, 0] and above[1, 0] and below[0, 1] and near[1, 0] and near[0, 1]
    assert not on[0, 1] and not above[0, 1]
    assert not on[2, 0] and above[2, 0] and near[2, 0]     # overlaps the corner, 1 cm below top
    assert near[3, 0] and not above[3, 0] and not below[3, 0]
    assert not near[4, 0] and not near[0, 4]
    assert above[5, 0] and above[5, 1] and not on[5, 0] and not near[5, 0]
    assert below[0, 5] and below[1, 5]
    assert not e[6].any() and not e[:, 6].any()
    assert_edge_invariants(e, valid)


def random_boxes(rng):
    boxes, cen, bmin, bmax = [], [], [], []
    for _ in range(N):
        c, lo, hi = random_box(rng, boxes)
        boxes.append((lo, hi)); cen.append(c); bmin.append(lo); bmax.append(hi)
    return np.array(cen), np.array(bmin), np.array(bmax), rng.random(N) < 0.8


@given(SEEDS, st.floats(0.0, 0.12), st.floats(0.0, 1.0))
def test_spatial_edges_matches_reference_and_invariants(seed, on_tol, near_dist):
    rng = np.random.default_rng(seed)
    _, bmin, bmax, valid = random_boxes(rng)
    p = params(on_tol=on_tol, near_dist=near_dist)
    got = np.asarray(EDGES(bmin, bmax, valid, p))
    np.testing.assert_array_equal(got, ref.spatial_edges(bmin, bmax, valid, np.float32(on_tol),
                                                         np.float32(near_dist)))
    assert_edge_invariants(got, valid)


# ------------------------------------------------------------------------------------------ update

@given(SEEDS, st.floats(0.6, 2.0), st.floats(0.02, 0.1), st.floats(0.2, 0.8))
def test_update_matches_reference(seed, tau, on_tol, near_dist):
    rng = np.random.default_rng(seed)
    p = params(tau, on_tol, near_dist)
    tau, on_tol, near_dist = (float(np.float32(x)) for x in (tau, on_tol, near_dist))
    kg, rg = sg.init(CFG), ref.init(N, R)
    for f in scene_sequence(rng, 5):
        kg, rg = kernel_call(kg, f, p), ref_call(rg, f, tau, on_tol, near_dist)
        assert_same(kg, rg)
        assert_graph_invariants(kg, f["valid"])


@given(SEEDS, st.floats(0.6, 2.0))
def test_update_invariants(seed, tau):
    """Per call: removed instances leave; the processed new instances (first K by priority) get a region
    or are unplaced with overflow set; the others wait untouched; placed instances keep a region and
    regions only ever merge (never split, never overwritten); the graph's invariants hold."""
    rng = np.random.default_rng(seed)
    p = params(tau)
    g = sg.init(CFG)
    for f in scene_sequence(rng, 6):
        prev_of, prev_unplaced = np.asarray(g.region_of), np.asarray(g.unplaced)
        valid, reused = f["valid"], f["reused"]
        g = kernel_call(g, f, p)
        region_of, unplaced = np.asarray(g.region_of), np.asarray(g.unplaced)
        assert_graph_invariants(g, valid)
        kept = valid & ~reused & (prev_of >= 0)
        pending = valid & ~kept
        fresh = [i for i in range(N) if pending[i] and not (prev_unplaced[i] and not reused[i])]
        retry = [i for i in range(N) if pending[i] and prev_unplaced[i] and not reused[i]]
        processed = (fresh + retry)[:K]
        for i in processed:
            assert region_of[i] >= 0 or (unplaced[i] and bool(g.overflow))
        for i in set(np.flatnonzero(pending)) - set(processed):
            assert region_of[i] == -1 and unplaced[i] == (i in retry)
        assert np.all(region_of[kept] >= 0) and np.all(region_of[kept] <= prev_of[kept])
        for a in np.flatnonzero(kept):
            for b in np.flatnonzero(kept):
                if prev_of[a] == prev_of[b]:
                    assert region_of[a] == region_of[b]
    # With the scene frozen, after enough calls every valid instance has a region or overflow is set.
    for _ in range(N // K + 1):
        f = dict(f, reused=np.zeros(N, bool))
        g = kernel_call(g, f, p)
    region_of = np.asarray(g.region_of)
    assert np.all(region_of[f["valid"]] >= 0) or bool(g.overflow)


def _two_objects(ax, ay, bx, by):
    cen = np.zeros((N, 3), np.float32)
    cen[0], cen[1] = [ax, ay, 0.2], [bx, by, 0.2]
    h = np.array([0.1, 0.1, 0.2], np.float32)
    return cen, cen - h, cen + h


@given(st.floats(-0.6, -0.3), st.floats(-1.0, 1.0), st.floats(0.3, 0.6), st.floats(-1.0, 1.0),
       st.booleans())
def test_wall_separates_close_objects(ax, ay, bx, by, wall):
    """Two objects within τ_region share a region unless a wall stands between them: inserted in one
    call, in two calls, or brought together after starting apart (the merge rule)."""
    assume(np.hypot(bx - ax, by - ay) < 0.95)
    p = params(tau=1.0)
    cen, bmin, bmax = _two_objects(ax, ay, bx, by)
    occ = footprint(bmin[0], bmax[0]) | footprint(bmin[1], bmax[1])
    if wall:
        occ[15:17, :] = True                                 # x in [-0.125, 0.125), whole y range
    no = np.zeros(N, bool)
    both = no.copy(); both[:2] = True
    first = no.copy(); first[0] = True

    def expect(g):
        r = np.asarray(g.region_of)
        assert r[0] >= 0 and r[1] >= 0
        assert (r[0] != r[1]) if wall else (r[0] == r[1])
        assert int(np.asarray(g.region_valid).sum()) == (2 if wall else 1)

    expect(UPDATE(sg.init(CFG), both, cen, bmin, bmax, occ, p, no))               # one call
    g = UPDATE(sg.init(CFG), first, cen, bmin, bmax, occ, p, no)                  # two calls
    expect(UPDATE(g, both, cen, bmin, bmax, occ, p, no))
    far_c, far_lo, far_hi = _two_objects(ax, ay, bx + 1.2, by)                    # apart, then moved
    far_occ = footprint(far_lo[0], far_hi[0]) | footprint(far_lo[1], far_hi[1])
    far_occ[15:17, :] |= wall
    g = UPDATE(sg.init(CFG), both, far_c, far_lo, far_hi, far_occ, p, no)
    assert np.asarray(g.region_of)[0] != np.asarray(g.region_of)[1]
    expect(UPDATE(g, both, cen, bmin, bmax, occ, p, no))


def test_merge_is_transitive_and_keeps_smallest_slot():
    p = params(tau=1.0)
    no = np.zeros(N, bool)
    valid = no.copy(); valid[:4] = True
    cen = np.zeros((N, 3), np.float32)
    cen[0] = [-1.8, 1.8, 0]                                  # a far region in slot 0
    cen[1:4, 0], cen[1:4, 1] = [-1.2, 0.0, 1.2], -1.5         # 1.2 m apart: three regions
    h = np.float32(0.05)
    occ = np.zeros((GX, GY), bool)
    g = UPDATE(sg.init(CFG), valid, cen, cen - h, cen + h, occ, p, no)
    np.testing.assert_array_equal(np.asarray(g.region_of)[:4], [0, 1, 2, 3])
    cen[1:4, 0] = [-0.9, 0.0, 0.9]                          # 1-2 and 2-3 within τ, 1-3 not
    g = UPDATE(g, valid, cen, cen - h, cen + h, occ, p, no)
    np.testing.assert_array_equal(np.asarray(g.region_of)[:4], [0, 1, 1, 1])
    np.testing.assert_array_equal(np.asarray(g.region_valid), [True, True, False, False])
    c, n = CENTROIDS(g, cen, valid)
    np.testing.assert_allclose(np.asarray(c[1]), [0.0, -1.5, 0.0], atol=1e-6)
    np.testing.assert_array_equal(np.asarray(n), [1, 3, 0, 0])


def test_removal_and_empty_regions():
    p = params(tau=1.0)
    no = np.zeros(N, bool)
    valid = no.copy(); valid[:3] = True
    cen = np.zeros((N, 3), np.float32)
    cen[0], cen[1], cen[2] = [-1.5, 0, 0], [-1.2, 0, 0], [1.5, 0, 0]
    occ = np.zeros((GX, GY), bool)
    g = UPDATE(sg.init(CFG), valid, cen, cen - 0.05, cen + 0.05, occ, p, no)
    np.testing.assert_array_equal(np.asarray(g.region_of)[:3], [0, 0, 1])
    assert np.asarray(g.edges)[0, 1, sg.NEAR]
    valid[[1, 2]] = False
    g = UPDATE(g, valid, cen, cen - 0.05, cen + 0.05, occ, p, no)
    np.testing.assert_array_equal(np.asarray(g.region_of)[:3], [0, -1, -1])
    np.testing.assert_array_equal(np.asarray(g.region_valid), [True, False, False, False])
    assert not np.asarray(g.edges)[1].any() and not np.asarray(g.edges)[:, 1].any()


def test_new_instances_wait_beyond_max_new_per_frame():
    """Six new instances in one call: the first K = 4 by index are inserted, the rest next call."""
    p = params(tau=2.0)
    no = np.zeros(N, bool)
    valid = no.copy(); valid[:6] = True
    cen = np.zeros((N, 3), np.float32)
    cen[:6, 0] = np.linspace(-0.5, 0.5, 6)
    occ = np.zeros((GX, GY), bool)
    g = UPDATE(sg.init(CFG), valid, cen, cen - 0.02, cen + 0.02, occ, p, no)
    np.testing.assert_array_equal(np.asarray(g.region_of)[:6], [0, 0, 0, 0, -1, -1])
    assert not bool(g.overflow) and not np.asarray(g.unplaced).any()
    g = UPDATE(g, valid, cen, cen - 0.02, cen + 0.02, occ, p, no)
    np.testing.assert_array_equal(np.asarray(g.region_of)[:6], [0] * 6)


def test_overflow_sticks_and_never_overwrites():
    p = params(tau=0.5)
    no = np.zeros(N, bool)
    valid = np.ones(N, bool)
    xs, ys = np.meshgrid([-1.5, -0.5, 0.5, 1.5], [-1.0, 1.0], indexing="xy")
    cen = np.zeros((N, 3), np.float32)
    cen[:, 0], cen[:, 1] = xs.ravel(), ys.ravel()           # 8 points >= 1 m apart: 8 regions needed
    lo, hi = cen - 0.05, cen + 0.05
    occ = np.zeros((GX, GY), bool)
    g = UPDATE(sg.init(CFG), valid, cen, lo, hi, occ, p, no)
    np.testing.assert_array_equal(np.asarray(g.region_of), [0, 1, 2, 3, -1, -1, -1, -1])
    assert not bool(g.overflow)
    g = UPDATE(g, valid, cen, lo, hi, occ, p, no)
    np.testing.assert_array_equal(np.asarray(g.region_of), [0, 1, 2, 3, -1, -1, -1, -1])
    assert bool(g.overflow)
    np.testing.assert_array_equal(np.asarray(g.unplaced), [0, 0, 0, 0, 1, 1, 1, 1])
    # Instance 0 leaves (slot 0 frees); slot 1 is recycled for a new object next to instance 2 (joins
    # region 2, so region 1 frees too). Fresh instance 1 goes first, then unplaced 4, 5, 6; 7 waits.
    valid[0] = False
    cen[1] = cen[2] + [0.2, 0.0, 0.0]
    lo, hi = cen - 0.05, cen + 0.05
    reused = no.copy(); reused[1] = True
    g = UPDATE(g, valid, cen, lo, hi, occ, p, reused)
    np.testing.assert_array_equal(np.asarray(g.region_of), [-1, 2, 2, 3, 0, 1, -1, -1])
    np.testing.assert_array_equal(np.asarray(g.unplaced), [0, 0, 0, 0, 0, 0, 1, 1])
    assert bool(g.overflow)                                  # sticky
    np.testing.assert_array_equal(np.asarray(g.region_valid), [True] * 4)


def test_reused_none_is_no_reuse_and_vmap_matches_single():
    rng = np.random.default_rng(7)
    scenes = [scene_sequence(rng, 3) for _ in range(2)]
    p = params(1.2)
    gs = [sg.init(CFG), sg.init(CFG)]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *gs)
    for t in range(3):
        fs = [dict(s[t], reused=np.zeros(N, bool)) for s in scenes]
        stack = lambda k: np.stack([f[k] for f in fs])
        batch = UPDATE_BATCH(batch, stack("valid"), stack("centroid"), stack("bmin"), stack("bmax"),
                             stack("occ"), p)
        gs = [kernel_call(g, f, p) for g, f in zip(gs, fs)]
        for b in range(2):
            single = jax.tree.map(lambda x: x[b], batch)
            jax.tree.map(np.testing.assert_array_equal, single, gs[b])
    assert any(np.asarray(g.region_valid).any() for g in gs)
