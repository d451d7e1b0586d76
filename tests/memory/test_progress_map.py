"""The 2D exploration-progress map against its loop-by-loop reference, plus the paper's invariants
(Section 2D_Exploration_map: monotone states, EXPLORED = endpoints of central rays) and region aggregation
(Section ExpProg)."""
import dataclasses
import os
import subprocess
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from omninav_jax import geometry
from omninav_jax.memory import progress_map as pm
from omninav_jax.memory.params import MemoryConfig, MemoryParams
from omninav_jax.types import Camera, DepthFrame
from reference import progress_map as ref

CFG = MemoryConfig(world_origin=(-2.0, -2.0, -0.5), world_extent=(4.0, 4.0, 3.0), cell_size=0.125)
GRID = CFG.grid_shape                                   # (32, 32)
CAM = Camera.from_fov(16, 12)                           # 79°, 0.5–5 m
CAM_FAR = Camera.from_fov(16, 12, max_depth=20.0)       # same static shape: no recompile
PARAMS = MemoryParams()
K = pm.crossing_slots(CFG)
R, N = 4, 6

_integrate = jax.jit(chex.assert_max_traces(lambda m, f, p: pm.integrate(m, f, p, CFG), n=1))
_vintegrate = jax.jit(jax.vmap(lambda m, f, p: pm.integrate(m, f, p, CFG), in_axes=(0, 0, None)))
# The same grid with a budget of one crossing per ray, which random frames exceed (the every-slot
# traversal), and one of 2K, which every frame without overflow fits (packed).
CFG_SLOTS = dataclasses.replace(CFG, ray_crossings=1)
CFG_PACKED = dataclasses.replace(CFG, ray_crossings=2 * K)
_integrate_as = {c: jax.jit(lambda m, f, p, c=c: pm.integrate(m, f, p, c)) for c in (CFG_SLOTS, CFG_PACKED)}
_vintegrate_slots = jax.jit(jax.vmap(lambda m, f, p: pm.integrate(m, f, p, CFG_SLOTS), in_axes=(0, 0, None)))
_packed = jax.jit(pm.packed_crossing_cells, static_argnums=(3, 4))
_segments = jax.jit(chex.assert_max_traces(lambda a, b: pm.segment_cells(a, b, K), n=1))
_frontier = jax.jit(pm.frontier)
_cell_regions = jax.jit(lambda *a: pm.cell_regions(*a, CFG))
_counts = jax.jit(lambda s, r: pm.region_cell_counts(s, r, R))
NSEG = 64


def _frame(depth, x, y, yaw, height=0.6, pitch=0.2, cam=CAM):
    pose = geometry.camera_pose_from_base(jnp.float32(x), jnp.float32(y), jnp.float32(yaw),
                                          jnp.float32(height), jnp.float32(pitch))
    return DepthFrame.create(np.asarray(depth, np.float32), pose, cam)


def _random_depth(rng, cam=CAM, lo=0.3, hi=5.6, bad_frac=0.15):
    """Uniform depths, some below / above the camera's range, plus NaN, 0, inf and negative pixels."""
    depth = rng.uniform(lo, hi, (cam.height, cam.width)).astype(np.float32)
    bad = rng.random(depth.shape) < bad_frac
    depth[bad] = rng.choice(np.array([np.nan, 0.0, np.inf, -1.0, 0.2, 7.0], np.float32), bad.sum())
    return depth


def _random_frame(rng, cam=CAM):
    return _frame(_random_depth(rng, cam), rng.uniform(-2.6, 2.6), rng.uniform(-2.6, 2.6),
                  rng.uniform(-np.pi, np.pi), rng.uniform(0.2, 1.2), rng.uniform(-0.2, 0.5), cam)


def _ref_integrate(m: pm.ProgressMap, raw_depth, frame: DepthFrame, params=PARAMS):
    cam = frame.camera
    valid = ref.valid_mask(raw_depth, float(cam.min_depth), float(cam.max_depth))
    # The reference takes the raw image and its own validity mask, not DepthFrame.create's.
    depth = np.where(valid, np.nan_to_num(raw_depth), 0.0)
    return ref.integrate(np.asarray(m.state), np.asarray(m.height), depth, valid,
                         np.asarray(frame.pose.rot), np.asarray(frame.pose.trans),
                         float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy),
                         float(params.central_fov_deg), float(params.obstacle_min_height),
                         float(params.obstacle_max_height), CFG.world_origin[:2], CFG.cell_size, GRID,
                         explore_range=float(params.explore_range), obstacle_range=float(params.obstacle_range))


def _assert_within(m: pm.ProgressMap, r):
    s = np.asarray(m.state).astype(np.int64)
    h = np.asarray(m.height).astype(np.float64)
    # The reference's exact answer lies inside its own bounds, and the bounds are tight almost everywhere.
    assert np.all(r["state_lo"] <= r["state"]) and np.all(r["state"] <= r["state_hi"])
    assert (r["state_lo"] != r["state_hi"]).mean() < 0.05
    bad = (s < r["state_lo"]) | (s > r["state_hi"])
    assert not bad.any(), f"state outside reference bounds at {np.argwhere(bad)[:5].tolist()}"
    assert np.all(h >= r["height_lo"] - 1e-4) and np.all(h <= r["height_hi"] + 1e-4)
    # Where the bounds agree the kernel equals the exact reference.
    tight = r["state_lo"] == r["state_hi"]
    np.testing.assert_array_equal(s[tight], r["state"][tight])


# --------------------------------------------------------------------------- exact traversal of one ray

def _kernel_sets(g0, g1):
    cells, mask, over = _segments(jnp.asarray(g0, jnp.float32), jnp.asarray(g1, jnp.float32))
    cells, mask = np.asarray(cells), np.asarray(mask)
    return [set(map(tuple, cells[i][mask[i]].tolist())) for i in range(len(g0))], np.asarray(over)


def _pad(segs):
    g0 = np.zeros((NSEG, 2), np.float32)
    g1 = np.zeros((NSEG, 2), np.float32)
    for i, (a, b) in enumerate(segs):
        g0[i], g1[i] = a, b
    return g0, g1


def test_segment_cells_hand_made():
    segs = [
        ((0.5, 0.5), (3.5, 0.5)),        # along +x inside row 0
        ((3.5, 0.5), (0.5, 0.5)),        # along -x
        ((0.5, 0.5), (2.5, 2.5)),        # 45° through the corners (1, 1) and (2, 2): no corner-touch cells
        ((2.5, 2.5), (0.5, 0.5)),        # the same backwards
        ((0.5, 2.5), (2.5, 0.5)),        # the other diagonal
        ((1.0, 0.5), (-1.5, 0.5)),       # starts on a gridline moving -x: cell 1 is only touched
        ((0.25, 0.25), (2.0, 0.75)),     # ends on a gridline: the endpoint cell is floor(g1) = (2, 0)
        ((0.3, 0.3), (0.3, 0.3)),        # zero length
        ((-1.5, -1.5), (-1.5, 1.5)),     # negative cells, along +y
        ((0.2, 0.1), (1.9, 0.9)),        # inside 2 columns, one row
    ]
    expect = [
        {(0, 0), (1, 0), (2, 0), (3, 0)},
        {(0, 0), (1, 0), (2, 0), (3, 0)},
        {(0, 0), (1, 1), (2, 2)},
        {(0, 0), (1, 1), (2, 2)},
        {(0, 2), (1, 1), (2, 0)},
        {(0, 0), (-1, 0), (-2, 0)},
        {(0, 0), (1, 0), (2, 0)},
        {(0, 0)},
        {(-2, -2), (-2, -1), (-2, 0), (-2, 1)},
        {(0, 0), (1, 0)},
    ]
    got, over = _kernel_sets(*_pad(segs))
    for i, (seg, e) in enumerate(zip(segs, expect)):
        assert set(ref.amanatides_woo(*seg)) == e, seg
        assert got[i] == e, (seg, got[i])
    assert not over.any()


@settings(max_examples=20)
@given(seed=st.integers(0, 2**32 - 1))
def test_segment_cells_match_amanatides_woo(seed):
    rng = np.random.default_rng(seed)
    g0 = rng.uniform(-4, 36, (NSEG, 2)).astype(np.float32)
    ang = rng.uniform(-np.pi, np.pi, NSEG)
    length = rng.uniform(0, 7.4 / CFG.cell_size, NSEG)
    # A quarter of the segments start and end on lattice points or gridlines (corner and edge cases).
    snap = rng.random(NSEG) < 0.25
    g1 = (g0 + length[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)).astype(np.float32)
    g0[snap] = np.round(g0[snap] * 2) / 2
    g1[snap] = np.round(g1[snap])
    got, over = _kernel_sets(g0, g1)
    assert not over.any()
    for i in range(NSEG):
        exact = set(ref.amanatides_woo(g0[i], g1[i]))
        surely, maybe = ref.ray_cell_bounds(g0[i].astype(np.float64), g1[i].astype(np.float64), 1e-4)
        assert surely <= got[i] <= maybe | {(int(np.floor(g1[i, 0])), int(np.floor(g1[i, 1])))}, (g0[i], g1[i])
        if surely == maybe - {tuple(np.floor(g1[i]).astype(int))} or surely == maybe:
            assert got[i] == exact


def test_segment_overflow_flag():
    g0 = np.zeros((NSEG, 2), np.float32)
    g1 = np.zeros((NSEG, 2), np.float32)
    g1[0] = (K + 2.5, 0.2)        # K + 2 x-crossings (lines 1 .. K + 2): two more than the slots
    g1[1] = (K + 0.5, 0.2)        # exactly K crossings: they fit
    g1[2] = (-(K + 1.5), -(K + 1.5))
    got, over = _kernel_sets(g0, g1)
    assert over[0] and not over[1] and over[2] and not over[3:].any()
    # Truncated: the cells it marks are still exactly on the ray, endpoint included; only the cell entered
    # at the dropped crossing K + 1 is missing (the one entered at K + 2 is the endpoint cell).
    assert got[0] == set(ref.amanatides_woo(g0[0], g1[0])) - {(K + 1, 0)}
    assert got[1] == set(ref.amanatides_woo(g0[1], g1[1]))


def test_packed_crossings_are_the_crossing_entries_of_segment_cells():
    """Property over random segments (hypothesis), in a subprocess at XLA's default CPU optimisation level:
    the two forms compute each crossing by the same float expressions, and compiled as the library is
    they give the same cells to the bit. At LLVM level 0 (the suite's setting, tests/conftest.py) the
    compiled forms can break an exact lattice-corner tie differently (measured: 5 of 400 seeds, one cell
    off the ray in the packed form), so the property is checked where it is claimed."""
    flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split() if "optimization_level" not in f)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); "
            "from hypothesis import given, settings, strategies as st; "
            "from memory.test_progress_map import _packed_crossings_property as f; "
            "settings(max_examples=40, deadline=None)(given(seed=st.integers(0, 2**32 - 1), "
            "extra=st.integers(0, 40))(f))(); print('ok')")
    r = subprocess.run([sys.executable, "-c", code, os.path.dirname(os.path.dirname(os.path.abspath(__file__)))],
                       env=dict(os.environ, XLA_FLAGS=flags), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]


def _packed_crossings_property(seed, extra):
    rng = np.random.default_rng(seed)
    g0 = rng.uniform(-4, 36, (NSEG, 2)).astype(np.float32)
    ang = rng.uniform(-np.pi, np.pi, NSEG)
    length = rng.uniform(0, 7.4 / CFG.cell_size, NSEG)
    snap = rng.random(NSEG) < 0.25                                   # ends on lattice points / gridlines
    g1 = (g0 + length[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)).astype(np.float32)
    g0[snap] = np.round(g0[snap] * 2) / 2
    g1[snap] = np.round(g1[snap])
    g1[0] = g0[0]                                                    # a point; and an axis-parallel one
    g1[1] = (g0[1, 0] + 9.5, g0[1, 1])
    cells, mask, over = (np.asarray(v) for v in _segments(jnp.asarray(g0), jnp.asarray(g1)))
    assert not over.any()
    counts = np.asarray(pm.crossing_counts(jnp.asarray(g0), jnp.asarray(g1)))
    np.testing.assert_array_equal(counts[:, 0], mask[:, 2:2 + K].sum(1))
    np.testing.assert_array_equal(counts[:, 1], mask[:, 2 + K:].sum(1))
    use = rng.random(NSEG) < 0.8                                     # the others are left out (count 0)
    cnt = np.where(use[:, None], counts, 0).astype(np.int32)
    total = int(cnt.sum())
    gx, gy, ok = (np.asarray(v) for v in _packed(jnp.asarray(g0), jnp.asarray(g1), jnp.asarray(cnt), total + extra, K))
    got = np.stack([gx, gy], -1)
    assert ok.shape == (total + extra,) and ok[:total].all() and not ok[total:].any()
    # segment after segment: its x crossings, then its y crossings, each in slot order
    want = np.concatenate([np.concatenate([cells[i, 2:2 + cnt[i, 0]], cells[i, 2 + K:2 + K + cnt[i, 1]]])
                           for i in range(NSEG)])
    np.testing.assert_array_equal(got[:total], want)


# --------------------------------------------------------------------------- integrate vs the reference

@settings(max_examples=15)
@given(seed=st.integers(0, 2**32 - 1))
def test_integrate_matches_reference(seed):
    rng = np.random.default_rng(seed)
    m = pm.init(CFG)
    params = PARAMS if seed % 2 else PARAMS.replace(explore_range=jnp.float32(2.0), obstacle_range=jnp.float32(1.5))
    for _ in range(2):                        # two frames: the second starts from a non-empty map
        depth = _random_depth(rng)
        frame = _frame(depth, rng.uniform(-2.6, 2.6), rng.uniform(-2.6, 2.6), rng.uniform(-np.pi, np.pi),
                       rng.uniform(0.2, 1.2), rng.uniform(-0.2, 0.5))
        r = _ref_integrate(m, depth, frame, params)
        m = _integrate(m, frame, params)
        _assert_within(m, r)
        assert not bool(m.overflow)
        m = pm.ProgressMap(state=jnp.asarray(r["state"], jnp.int8), height=jnp.asarray(r["height"], jnp.float32),
                           overflow=m.overflow)


def test_integrate_hand_made():
    """Camera at the centre of cell (16, 16) looking along +x, level, all pixels 1 m deep."""
    depth = np.full((CAM.height, CAM.width), 1.0, np.float32)
    frame = _frame(depth, 0.0625, 0.0625, 0.0, height=0.5, pitch=0.0)
    m = _integrate(pm.init(CFG), frame, PARAMS)
    s = np.asarray(m.state)
    # The central column pair (azimuth ±2.5°) ends at x = 1.0625 m -> cells ix = 24, iy 15..16.
    assert s[24, 16] == pm.EXPLORED
    assert np.all(s[16:24, 16] >= pm.OBSERVED)
    # Nothing behind the camera; the camera's own cell is covered.
    assert np.all(s[:16] == pm.UNKNOWN) and s[16, 16] >= pm.OBSERVED
    # Endpoints are at z = 0.5 ± 5.5 / fy ≈ 0.5 ± 0.57 m: all inside the default band [0.1, 1.5], so the
    # endpoint cells are occupied; cell (24, 16) holds all rows of both central columns: the top row wins.
    occ = np.asarray(pm.occupied(m, PARAMS))
    assert occ[24, 16] and not occ[20, 16]
    assert np.asarray(m.height)[24, 16] == pytest.approx(0.5 + 5.5 / float(CAM.fy), abs=1e-5)
    r = _ref_integrate(pm.init(CFG), depth, frame)
    _assert_within(m, r)


def test_off_grid_rays_do_not_wrap_or_clip():
    """Camera in cell (1, 16) looking along -x: rays leave the grid after two columns."""
    depth = np.full((CAM.height, CAM.width), 2.0, np.float32)
    frame = _frame(depth, -2 + 0.1875, 0.0625, np.pi, height=0.5, pitch=0.0)
    s = np.asarray(_integrate(pm.init(CFG), frame, PARAMS).state)
    assert np.all(s[2:] == pm.UNKNOWN)                  # no clipping onto column 0 beyond, no wrap to 31
    assert np.all(s[:2, 16] >= pm.OBSERVED) and not (s == pm.EXPLORED).any()


@given(seed=st.integers(0, 2**32 - 1))
def test_frames_entirely_off_grid_change_nothing(seed):
    rng = np.random.default_rng(seed)
    base = _integrate(pm.init(CFG), _random_frame(rng), PARAMS)
    side = rng.integers(4)
    outward = [np.pi, 0.0, -np.pi / 2, np.pi / 2][side]     # -x, +x, -y, +y edge
    t = rng.uniform(-3, 3)
    off = 2.0 + rng.uniform(0.05, 1.0)
    x, y = [(-off, t), (off, t), (t, -off), (t, off)][side]
    # |yaw offset| <= 20° and pitch in [-0.2, 0.4]: every ray's horizontal direction is < 71° from outward.
    frame = _frame(_random_depth(rng), x, y, outward + rng.uniform(-0.35, 0.35), rng.uniform(0.2, 1.2),
                   rng.uniform(-0.2, 0.4))
    m = _integrate(base, frame, PARAMS)
    np.testing.assert_array_equal(np.asarray(m.state), np.asarray(base.state))
    np.testing.assert_array_equal(np.asarray(m.height), np.asarray(base.height))


def test_long_rays_set_overflow_and_mark_only_cells_on_rays():
    """Rays of 12–17 m exceed the 7.5 m traversal bound: crossings past the slots are dropped."""
    depth = np.full((CAM_FAR.height, CAM_FAR.width), 12.0, np.float32)
    frame = _frame(depth, -12.0, 0.0, 0.0, height=0.5, pitch=0.0, cam=CAM_FAR)
    m = _integrate(pm.init(CFG), frame, PARAMS)
    assert bool(m.overflow)
    r = _ref_integrate(pm.init(CFG), depth, frame)
    s = np.asarray(m.state)
    assert np.all(s <= r["state_hi"])
    # The central endpoints (x = 0 m) are still EXPLORED, but the rays' in-grid stretch x in [-2, 0) m lies
    # past their first 61 x-crossings (7.6 m): there only cells entered through y-crossings get marked.
    assert (s == pm.EXPLORED).sum() == (r["state"] == pm.EXPLORED).sum() > 0
    missed = (r["state"] == pm.OBSERVED) & (s == pm.UNKNOWN)
    assert missed.sum() > (s == pm.OBSERVED).sum()
    # Overflow is sticky.
    assert bool(_integrate(m, _frame(np.full((12, 16), 1.0), 0.0, 0.0, 0.0), PARAMS).overflow)


# --------------------------------------------------------------------------- invariants

@settings(max_examples=25)
@given(seed=st.integers(0, 2**32 - 1))
def test_states_never_decrease_and_integration_is_order_free(seed):
    rng = np.random.default_rng(seed)
    fa, fb = _random_frame(rng), _random_frame(rng)
    m0 = _integrate(pm.init(CFG), _random_frame(rng), PARAMS)
    ma = _integrate(m0, fa, PARAMS)
    mab = _integrate(ma, fb, PARAMS)
    mba = _integrate(_integrate(m0, fb, PARAMS), fa, PARAMS)
    for prev, nxt in ((m0, ma), (ma, mab)):
        assert np.all(np.asarray(nxt.state) >= np.asarray(prev.state))
        assert np.all(np.asarray(nxt.height) >= np.asarray(prev.height))
    np.testing.assert_array_equal(np.asarray(mab.state), np.asarray(mba.state))
    np.testing.assert_array_equal(np.asarray(mab.height), np.asarray(mba.height))
    # Integrating the same frame again changes nothing.
    np.testing.assert_array_equal(np.asarray(_integrate(ma, fa, PARAMS).state), np.asarray(ma.state))


@given(seed=st.integers(0, 2**32 - 1))
def test_all_invalid_frame_changes_nothing(seed):
    rng = np.random.default_rng(seed)
    m0 = _integrate(pm.init(CFG), _random_frame(rng), PARAMS)
    bad = rng.choice(np.array([np.nan, 0.0, np.inf, -np.inf, -2.0, 0.49, 5.01, 100.0], np.float32), (12, 16))
    frame = _frame(bad, rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi))
    assert not np.asarray(frame.valid).any()
    m1 = _integrate(m0, frame, PARAMS)
    np.testing.assert_array_equal(np.asarray(m1.state), np.asarray(m0.state))
    np.testing.assert_array_equal(np.asarray(m1.height), np.asarray(m0.height))
    assert bool(m1.overflow) == bool(m0.overflow)


@given(seed=st.integers(0, 2**32 - 1), fov=st.sampled_from([10.0, 50.0, 79.0, 120.0]),
       reach=st.sampled_from([np.inf, 3.0, 1.0]))
def test_explored_cells_are_central_endpoint_cells(seed, fov, reach):
    rng = np.random.default_rng(seed)
    params = MemoryParams(central_fov_deg=jnp.float32(fov), explore_range=jnp.float32(reach))
    frame = _random_frame(rng)
    m = _integrate(pm.init(CFG), frame, params)
    pts = np.asarray(geometry.transform(frame.pose, geometry.backproject(CAM, frame.depth)))
    az = np.degrees(np.arctan2(np.arange(CAM.width) + 0.5 - float(CAM.cx), float(CAM.fx)))
    central = (np.asarray(frame.valid) & (np.abs(az) <= fov / 2)[None, :]
               & (np.asarray(frame.depth) <= np.float32(reach)))
    ends = np.floor((pts[..., :2] - np.array(CFG.world_origin[:2], np.float32)) / CFG.cell_size).astype(int)
    expect = {tuple(c) for c in ends[central] if 0 <= c[0] < GRID[0] and 0 <= c[1] < GRID[1]}
    got = set(map(tuple, np.argwhere(np.asarray(m.state) == pm.EXPLORED).tolist()))
    assert got == expect
    if fov == 10.0:      # only the two centre columns (±2.5°) are central
        assert len(expect) <= 2 * CAM.height


@settings(max_examples=15)
@given(seed=st.integers(0, 2**32 - 1), reach=st.sampled_from([3.0, 1.5, 0.5]))
def test_obstacle_range_marks_only_near_band_endpoints(seed, reach):
    """With obstacle_range r the occupied cells are those of in-band endpoints at depth <= r, a subset of
    the cells without a range; coverage (state) does not depend on r."""
    rng = np.random.default_rng(seed)
    frame = _random_frame(rng)
    near = _integrate(pm.init(CFG), frame, PARAMS.replace(obstacle_range=jnp.float32(reach)))
    every = _integrate(pm.init(CFG), frame, PARAMS)
    np.testing.assert_array_equal(np.asarray(near.state), np.asarray(every.state))
    occ_near, occ_all = (np.asarray(pm.occupied(m, PARAMS)) for m in (near, every))
    assert not (occ_near & ~occ_all).any()
    pts = np.asarray(geometry.transform(frame.pose, geometry.backproject(CAM, frame.depth)))
    band = (np.asarray(frame.valid) & (pts[..., 2] >= float(PARAMS.obstacle_min_height))
            & (pts[..., 2] <= float(PARAMS.obstacle_max_height)) & (np.asarray(frame.depth) <= np.float32(reach)))
    ends = np.floor((pts[..., :2] - np.array(CFG.world_origin[:2], np.float32)) / CFG.cell_size).astype(int)
    expect = {tuple(c) for c in ends[band] if 0 <= c[0] < GRID[0] and 0 <= c[1] < GRID[1]}
    assert set(map(tuple, np.argwhere(occ_near).tolist())) == expect


@settings(max_examples=10)
@given(seed=st.integers(0, 2**32 - 1))
def test_packed_and_every_slot_traversals_make_the_same_map(seed):
    rng = np.random.default_rng(seed)
    m = pm.init(CFG)
    for _ in range(3):
        frame = _random_frame(rng, CAM_FAR if rng.random() < 0.3 else CAM)      # far: rays overflow
        a = _integrate(m, frame, PARAMS)
        for c in (CFG_SLOTS, CFG_PACKED):
            b = _integrate_as[c](m, frame, PARAMS)
            np.testing.assert_array_equal(np.asarray(b.state), np.asarray(a.state))
            np.testing.assert_array_equal(np.asarray(b.height), np.asarray(a.height))
            assert bool(b.overflow) == bool(a.overflow)
        m = a


def _mean_crossings(frame):
    """Gridline crossings per valid ray of a frame, as `integrate` counts them for its budget."""
    pts = geometry.transform(frame.pose, geometry.backproject(frame.camera, frame.depth))
    o = jnp.asarray(CFG.world_origin[:2], jnp.float32)
    g1 = (pts[..., :2] - o) / CFG.cell_size
    n = pm.crossing_counts(jnp.broadcast_to((frame.pose.trans[:2] - o) / CFG.cell_size, g1.shape), g1)
    return float(jnp.sum(jnp.where(frame.valid[..., None], n, 0)) / jnp.sum(frame.valid))


def test_batched_frames_take_their_own_traversal():
    """A batch of a frame within the crossing budget and one beyond it: each row gets the map it gets
    alone, and the one the every-slot traversal makes."""
    near = _frame(np.full((12, 16), 0.7), 0.1, 0.2, 0.3)
    far = _frame(np.full((12, 16), 4.6), -0.4, 0.3, 2.0, pitch=0.0)
    assert _mean_crossings(near) < CFG.ray_crossings < _mean_crossings(far)
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)
    maps = stack([pm.init(CFG)] * 2)
    out, slots = _vintegrate(maps, stack([near, far]), PARAMS), _vintegrate_slots(maps, stack([near, far]), PARAMS)
    for b, f in enumerate((near, far)):
        one = _integrate(pm.init(CFG), f, PARAMS)
        for got in (out, slots):
            np.testing.assert_array_equal(np.asarray(got.state[b]), np.asarray(one.state))
            np.testing.assert_array_equal(np.asarray(got.height[b]), np.asarray(one.height))
    assert (np.asarray(out.state[1]) >= pm.OBSERVED).sum() > (np.asarray(out.state[0]) >= pm.OBSERVED).sum()


def test_vmap_over_maps_and_frames():
    rng = np.random.default_rng(7)
    maps = [_integrate(pm.init(CFG), _random_frame(rng), PARAMS) for _ in range(2)]
    frames = [_random_frame(rng) for _ in range(2)]
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)
    out = _vintegrate(stack(maps), stack(frames), PARAMS)
    assert out.state.shape == (2,) + GRID
    for b in range(2):
        one = _integrate(maps[b], frames[b], PARAMS)
        np.testing.assert_array_equal(np.asarray(out.state[b]), np.asarray(one.state))
        np.testing.assert_array_equal(np.asarray(out.height[b]), np.asarray(one.height))
    assert not np.array_equal(np.asarray(out.state[0]), np.asarray(out.state[1]))


# --------------------------------------------------------------------------- frontier

def _map(state, occupied=()):
    h = np.full(GRID, pm.HEIGHT_NONE, np.float32)
    for c in occupied:
        h[c] = 0.4
    return pm.ProgressMap(state=jnp.asarray(state, jnp.int8), height=jnp.asarray(h), overflow=jnp.zeros((), bool))


def test_frontier_hand_made():
    s = np.zeros(GRID, np.int8)
    s[5, 5] = pm.EXPLORED
    for c in [(5, 6), (4, 5), (6, 5), (6, 6), (10, 10)]:
        s[c] = pm.OBSERVED                 # (6, 5) occupied; (6, 6) only diagonal; (10, 10) isolated
    s[5, 4] = pm.EXPLORED                  # an EXPLORED neighbour is not a frontier itself
    s[0, 0], s[0, 1], s[31, 31] = pm.EXPLORED, pm.OBSERVED, pm.OBSERVED   # border cells
    m = _map(s, occupied=[(6, 5)])
    got = set(map(tuple, np.argwhere(np.asarray(_frontier(m, PARAMS))).tolist()))
    assert got == {(5, 6), (4, 5), (0, 1)}
    trav = s >= pm.OBSERVED
    trav[6, 5] = False
    np.testing.assert_array_equal(np.asarray(pm.traversable(m, PARAMS)), trav)


@given(seed=st.integers(0, 2**32 - 1))
def test_frontier_matches_reference(seed):
    rng = np.random.default_rng(seed)
    s = rng.choice(3, GRID, p=[0.4, 0.4, 0.2]).astype(np.int8)
    h = np.where(rng.random(GRID) < 0.2, rng.uniform(0.1, 1.5, GRID), pm.HEIGHT_NONE).astype(np.float32)
    m = pm.ProgressMap(state=jnp.asarray(s), height=jnp.asarray(h), overflow=jnp.zeros((), bool))
    expect = ref.frontier(s, h)
    assert expect.any()
    np.testing.assert_array_equal(np.asarray(_frontier(m, PARAMS)), expect)


# --------------------------------------------------------------------------- cell regions and counts

def _regions_hand_made():
    cen = np.array([[-1, -1, 0.5], [1, 1, 0.5], [0, 0, 0.5], [1.5, -1.5, 0.5]], np.float32)
    rvalid = np.array([True, True, False, True])
    bmin = np.array([[-0.3, -0.3, 0], [0.2, 0.2, 0], [-0.2, -1.2, 0], [-1.8, 1.2, 0], [-1.0, -0.5, 0],
                     [-1.9, -1.9, 0]], np.float32)
    bmax = np.array([[0.3, 0.3, 1], [0.6, 0.6, 1], [0.2, -0.8, 1], [-1.2, 1.8, 1], [-0.75, -0.25, 1],
                     [-1.6, -1.6, 1]], np.float32)
    ireg = np.array([0, 1, 2, -1, 3, 1], np.int32)          # inst 2 -> invalid region, inst 3 -> none
    ivalid = np.array([True, True, True, True, True, False])  # inst 5 invalid
    return cen, rvalid, bmin, bmax, ireg, ivalid


def test_cell_regions_hand_made():
    args = _regions_hand_made()
    got = np.asarray(_cell_regions(*map(jnp.asarray, args), PARAMS))
    cell = lambda x, y: tuple(np.floor((np.array([x, y]) + 2) / CFG.cell_size).astype(int))
    assert got[cell(0.01, 0.01)] == 0          # inside inst 0's footprint: region 0 though region 1 is nearer
    assert got[cell(-0.29, 0.29)] == 0
    assert got[cell(0.3, 0.3)] == 1            # both footprints: region 1's centroid is nearer
    assert got[cell(0.45, 0.05)] == 1          # no footprint: nearest centroid (1.09 m) within r_max
    assert got[cell(-1.93, 1.93)] == -1        # every valid centroid is beyond r_max = 2.5 m
    assert got[cell(-1.7, -1.7)] == 0          # inst 5 (invalid, region 1) ignored: nearest centroid
    assert not (got == 2).any()                # inst 2 belongs to the invalid region 2
    # Inst 4 (region 3, near region 0's centroid) spans x [-1.0, -0.75], y [-0.5, -0.25], on gridlines:
    # the cells of columns 8, 9 and rows 12, 13 intersect it; the cells around only touch it.
    assert np.all(got[8:10, 12:14] == 3)
    assert np.all(got[7, 11:15] == 0) and np.all(got[10, 11:15] == 0)
    assert got[8, 11] == 0 and got[8, 14] == 0
    ex = ref.cell_regions(*args, float(PARAMS.r_max), CFG.world_origin[:2], CFG.cell_size, GRID)
    np.testing.assert_array_equal(got, ex)


@given(seed=st.integers(0, 2**32 - 1))
def test_cell_regions_and_counts_match_reference(seed):
    rng = np.random.default_rng(seed)
    cen = rng.uniform(-2.5, 2.5, (R, 3)).astype(np.float32)
    rvalid = rng.random(R) < 0.7
    lo = rng.uniform(-2.2, 2.0, (N, 3)).astype(np.float32)
    bmax = (lo + rng.uniform(0.02, 0.8, (N, 3))).astype(np.float32)
    ireg = rng.integers(-1, R, N).astype(np.int32)
    ivalid = rng.random(N) < 0.8
    args = (cen, rvalid, lo, bmax, ireg, ivalid)
    params = MemoryParams(r_max=float(rng.uniform(0.5, 3.0)))
    got = np.asarray(_cell_regions(*map(jnp.asarray, args), params))
    np.testing.assert_array_equal(got, ref.cell_regions(*args, float(params.r_max), CFG.world_origin[:2],
                                                        CFG.cell_size, GRID))
    state = rng.choice(3, GRID).astype(np.int8)
    n_e, n_o = _counts(jnp.asarray(state), jnp.asarray(got, jnp.int32))
    e_e, e_o = ref.region_cell_counts(state, got, R)
    np.testing.assert_array_equal(np.asarray(n_e), e_e)
    np.testing.assert_array_equal(np.asarray(n_o), e_o)
    assert np.asarray(n_e).sum() + np.asarray(n_o).sum() == ((state > 0) & (got >= 0)).sum()


@pytest.mark.parametrize("unroll", [1, 3, 8])
def test_cell_regions_batched_equals_reference_row_by_row(unroll):
    """Batched, the footprint and nearest-centroid loops run to the batch's largest count of usable
    instances and valid regions (xla.batch_span), `unroll` iterations a trip (8 is the accelerators'
    default, 3 divides neither count); each row still gets the reference's map, rows with few or no valid
    regions or instances included."""
    rng = np.random.default_rng(3)
    rows = []
    for n_region, n_inst in ((R, N), (1, 2), (0, N), (R - 1, 0)):           # valid regions, instances
        cen = rng.uniform(-1.5, 1.5, (R, 3)).astype(np.float32)
        lo = rng.uniform(-2.2, 2.0, (N, 3)).astype(np.float32)
        hi = (lo + rng.uniform(0.02, 0.8, (N, 3))).astype(np.float32)
        rows.append((cen, np.arange(R) < n_region, lo, hi, rng.integers(0, R, N).astype(np.int32),
                     np.arange(N) < n_inst))
    stacked = [jnp.asarray(np.stack(col)) for col in zip(*rows)]
    got = np.asarray(jax.jit(jax.vmap(lambda *a: pm.cell_regions(*a, PARAMS, CFG, unroll)))(*stacked))
    for i, args in enumerate(rows):
        np.testing.assert_array_equal(got[i], ref.cell_regions(*args, float(PARAMS.r_max), CFG.world_origin[:2],
                                                               CFG.cell_size, GRID))
    assert (got[2] == -1).all() and all((got[i] >= 0).any() for i in (0, 1, 3))


@pytest.mark.parametrize("side", [32, 256])
def test_region_cell_counts_on_small_and_large_grids(side):
    """Both forms of the count (one packed scatter below 2^16 cells, two above) against the reference."""
    rng = np.random.default_rng(side)
    state = rng.choice(3, (side, side)).astype(np.int8)
    region = rng.integers(-1, R + 1, (side, side)).astype(np.int32)          # -1 and R: dropped
    n_e, n_o = jax.jit(lambda s, r: pm.region_cell_counts(s, r, R))(jnp.asarray(state), jnp.asarray(region))
    e_e, e_o = ref.region_cell_counts(state, region, R)
    np.testing.assert_array_equal(np.asarray(n_e), e_e)
    np.testing.assert_array_equal(np.asarray(n_o), e_o)
