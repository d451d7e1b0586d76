"""2D exploration-progress map (paper Section 2D_Exploration_map) and its region aggregation (Section ExpProg).

Every grid cell is UNKNOWN (no valid depth ray has covered it), OBSERVED (traversed by at least one valid
ray) or EXPLORED (contains the endpoint of a valid ray inside the central horizontal field of view, paper:
50°). Per frame, valid depth pixels are back-projected, moved to the world frame with the camera pose and
rasterised in (x, y): the segment from the camera centre to the endpoint promotes every cell it passes
through to at least OBSERVED; a central ray's endpoint cell becomes EXPLORED. States only go up (max).

Grid: cell (ix, iy) covers world x in [x0 + ix c, x0 + (ix + 1) c), y likewise, with (x0, y0) =
`config.world_origin[:2]`, c = `config.cell_size` (m) and shape `config.grid_shape` (`geometry.world_to_cell`).
Cells outside the grid are dropped: no wrap-around, nothing is clipped onto the border.

Traversal is exact, not sampled. In cell units the ray is p(t) = g0 + t (g1 − g0), t ∈ [0, 1]. The cells it
passes through (meets in their interior) are those of the open intervals between consecutive breakpoints
t ∈ {0, 1} ∪ {x-gridline crossings} ∪ {y-gridline crossings} (the cells of their midpoints). We get the same
set without a per-ray sort: the cell entered at each crossing is the start cell moved by the number of
x- and of y-crossings at or before it (`segment_cells`). A ray through an exact grid corner steps
diagonally and does not mark the two cells it only touches at a point; the endpoint's own cell
(`geometry.world_to_cell`) is always marked. Each axis has a static number of crossing slots,
floor(max_range / c) + 1, from a static bound `max_range` on the ray's horizontal length; a longer valid ray
keeps only its cells up to its first dropped crossing (plus its endpoint cell: nothing off the ray is ever
marked) and sets the map's sticky `overflow` flag (DESIGN: capacity overflow is reported, never silent).
A frame's rays mostly cross far fewer gridlines than the slots allow: when a frame's crossings fit a budget
of `MemoryConfig.ray_crossings` per ray, they are packed into that budget instead (`packed_crossing_cells`,
the same cells from the same float expressions); other frames use every slot.

The height layer keeps, per cell, the highest endpoint z (m, world frame) among valid endpoints inside the
obstacle band [obstacle_min_height, obstacle_max_height]; HEIGHT_NONE marks "no such endpoint".
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from .. import geometry
from ..types import DepthFrame
from ..xla import batch_span, cpu_fusion_barrier, fori_unrolled, sparse_cond
from .params import MemoryConfig, MemoryParams

UNKNOWN, OBSERVED, EXPLORED = 0, 1, 2

# "No obstacle-band endpoint seen" in the height layer. Finite (no inf reaches arithmetic or plots) and far
# below any sensible band: world z can be negative (the default world box starts at z = -0.5 m).
HEIGHT_NONE = -1000.0

# Static bound (m) on a ray's horizontal length. The DESIGN head camera (79° horizontal FOV, 4:3, 5 m max
# depth) has rays of at most 5 m * |(tan 39.5°, 0.75 tan 39.5°, 1)| ≈ 7.2 m at the image corners.
DEFAULT_MAX_RANGE = 7.5


@struct.dataclass
class ProgressMap:
    """state  int8 [gx, gy]: UNKNOWN / OBSERVED / EXPLORED.
    height float32 [gx, gy]: highest obstacle-band endpoint z (m), HEIGHT_NONE where none was seen.
    overflow bool []: some valid ray was longer than the traversal's static bound (see module docstring)."""

    state: Int[Array, "gx gy"]
    height: Float[Array, "gx gy"]
    overflow: Bool[Array, ""]


def init(config: MemoryConfig) -> ProgressMap:
    """All cells UNKNOWN, no heights, no overflow."""
    shape = config.grid_shape
    return ProgressMap(state=jnp.zeros(shape, jnp.int8), height=jnp.full(shape, HEIGHT_NONE, jnp.float32),
                       overflow=jnp.zeros((), bool))


def crossing_slots(config: MemoryConfig, max_range: float = DEFAULT_MAX_RANGE) -> int:
    """Gridline crossings per axis a ray of horizontal length <= max_range can have (static)."""
    if not max_range > 0:
        raise ValueError(f"max_range must be positive, got {max_range}")
    return int(math.floor(max_range / config.cell_size)) + 1


def _dfloor(v, s):
    """Index of the cell a coordinate v lies in just after v when moving with sign s (floor unless s < 0)."""
    return jnp.where(s < 0, jnp.ceil(v) - 1.0, jnp.floor(v))


def _first_line(g0, s):
    """The first gridline ahead of g0 on each axis in the direction s."""
    return jnp.where(s < 0, jnp.ceil(g0) - 1.0, jnp.floor(g0) + 1.0)


def _count_crossings_le(first, s, g0, d, n_valid, num_slots: int, v):
    """How many of one axis' crossing parameters t_k = (first + s k - g0) / d, k < n_valid, are <= v, per
    query v [..., q]: the same count as a searchsorted of v in the sorted t_k (side right), without one.
    t_k is increasing in k (exact lines, monotone rounding), so the analytic inverse k ~ (v d + g0 - first) s
    is off by at most one; two corrections each way, on t_k recomputed by the very expression that made the
    crossings (`segment_cells`), make the count exact for the stored floats."""
    dd = jnp.where(d == 0, 1.0, d)[..., None]
    first, s, g0 = first[..., None], s[..., None], g0[..., None]
    n = n_valid[..., None]

    def t_at(k):                                    # k int [..., q] -> t_k, float, the crossings' formula
        return (first + s * k.astype(first.dtype) - g0) / dd

    fin = jnp.isfinite(v)
    est = jnp.floor((jnp.where(fin, v, 0.0) * dd + g0 - first) * s) + 1.0
    c = jnp.clip(est, 0, n).astype(jnp.int32)
    for _ in range(2):
        c = jnp.where((c < n) & (t_at(c) <= v), c + 1, c)
        c = jnp.where((c > 0) & (t_at(c - 1) > v), c - 1, c)
    # v = +inf (a padding slot): every slot counts, the padding's +inf ones too, as searchsorted gives it
    return jnp.where(fin, c, num_slots).astype(jnp.int32)


def segment_cells(g0: Float[Array, "... 2"], g1: Float[Array, "... 2"], num_slots: int):
    """Cells whose interior the segments g0 -> g1 meet, for points in cell units (cell (i, j) = [i, i+1) x [j, j+1)).

    Returns (cells int32 [..., 2 num_slots + 2, 2], mask bool [..., 2 num_slots + 2], overflow bool [...]):
    entry 0 is the start cell, entry 1 the endpoint cell floor(g1), then one entry per x-gridline crossing
    and one per y-gridline crossing (num_slots each, masked where the segment has fewer). Cells are not
    bounds-checked.

    Each crossing's entry is the cell the ray enters there: along the crossed axis one step on from the start
    cell per crossing so far; along the other axis one step per crossing of that axis at a parameter t <= this
    one (the count of those t values <= this one, exact on the very same floats: `_count_crossings_le`). Both axes thus read one ordering of the
    breakpoints, so the cells always form a connected staircase: an exact corner crossing (equal t) is one
    diagonal step, and float rounding near a corner can at worst swap the order of two nearly simultaneous
    crossings (marking the corner cell the ray grazes), never skip the cell beyond.

    `overflow` is set where an axis has more crossings than slots. Such a ray keeps only the entries before
    its first dropped crossing, plus the endpoint cell: what it marks is still exactly on the ray."""
    d = g1 - g0
    s = jnp.sign(d)
    m = jnp.arange(num_slots + 1, dtype=g0.dtype)
    start = _dfloor(g0, s)

    first = [_first_line(g0, s)[..., a] for a in (0, 1)]

    def crossings(a):
        line = first[a][..., None] + s[..., a, None] * m                                          # [..., K+1]
        # Strictly between the two ends, decided on the inputs: a line through the endpoint is not crossed.
        ok = (s[..., a, None] != 0) & (s[..., a, None] * (g1[..., a, None] - line) > 0)
        t = (line - g0[..., a, None]) / jnp.where(d[..., a] == 0, 1.0, d[..., a])[..., None]
        # Invalid slots hold +inf, so each row stays sorted (crossings are a prefix of the slots).
        return jnp.where(ok, t, jnp.inf), ok

    tx, okx = crossings(0)
    ty, oky = crossings(1)
    tx, okx, ty, oky = cpu_fusion_barrier((tx, okx, ty, oky))      # see xla.cpu_fusion_barrier
    over_x, over_y = okx[..., -1], oky[..., -1]
    # Parameter of the first crossing that has no slot; entries at or after it are dropped.
    t_cut = jnp.minimum(jnp.where(over_x, tx[..., -1], jnp.inf), jnp.where(over_y, ty[..., -1], jnp.inf))
    tx, okx, ty, oky = tx[..., :-1], okx[..., :-1], ty[..., :-1], oky[..., :-1]
    # each axis' crossing lines (first line ahead, direction, start, delta, number of valid slots)
    lines = [(first[a], s[..., a], g0[..., a], d[..., a], jnp.sum(ok, -1)) for a, ok in ((0, okx), (1, oky))]
    steps = jnp.arange(1, num_slots + 1, dtype=jnp.int32)
    st = start.astype(jnp.int32)
    si = s.astype(jnp.int32)
    # x-entry i: i + 1 steps in x, and one y step per y-crossing at t <= tx[i]; y-entries likewise.
    cx = jnp.stack([st[..., 0, None] + si[..., 0, None] * steps,
                    st[..., 1, None] + si[..., 1, None] * _count_crossings_le(*lines[1], num_slots, tx)], -1)
    cy = jnp.stack([st[..., 0, None] + si[..., 0, None] * _count_crossings_le(*lines[0], num_slots, ty),
                    st[..., 1, None] + si[..., 1, None] * steps], -1)
    okx = okx & (tx < t_cut[..., None])
    oky = oky & (ty < t_cut[..., None])
    cells = jnp.concatenate([st[..., None, :], jnp.floor(g1).astype(jnp.int32)[..., None, :], cx, cy], -2)
    ones = jnp.ones(g0.shape[:-1] + (2,), bool)
    return cells, jnp.concatenate([ones, okx, oky], -1), over_x | over_y


def crossing_counts(g0: Float[Array, "... 2"], g1: Float[Array, "... 2"]) -> Int[Array, "... 2"]:
    """Gridline crossings of the segments g0 -> g1 (cell units) per axis: the integers strictly between
    the ends, ceil / floor of the ends, exact. These are `segment_cells`' valid crossing entries, counted
    without making them: its slot test s (g1 − line) > 0 on the lines ahead of g0 holds for exactly these."""
    s = jnp.sign(g1 - g0)
    first = _first_line(g0, s)
    n = jnp.where(s > 0, jnp.ceil(g1) - first, jnp.where(s < 0, first - jnp.floor(g1), 0.0))
    return jnp.maximum(n, 0.0).astype(jnp.int32)


def packed_crossing_cells(g0: Float[Array, "r 2"], g1: Float[Array, "r 2"], counts: Int[Array, "r 2"],
                          budget: int, num_slots: int):
    """The crossing entries of `segment_cells` for r segments, packed: segment after segment, its x
    crossings then its y crossings, `budget` entries in all, instead of 2 num_slots per segment.

    counts [r, 2]: the crossings to take per segment and axis (`crossing_counts`; 0 leaves a segment out);
    each must be <= num_slots (no overflow) and their sum <= budget for the result to be complete. Returns
    (cell x int32 [budget], cell y int32 [budget], mask bool [budget]): entry by entry the cell
    `segment_cells` gives that crossing, from the same float expressions, so the cells are the same to the
    bit. (x and y apart: XLA's CPU backend is slow on a trailing axis of size 2.)"""
    c = jnp.sum(counts, -1)
    off = jnp.cumsum(c) - c
    e = jnp.arange(budget, dtype=jnp.int32)
    # the segment of every entry: how many segments start at or before it, less one
    seg = jnp.cumsum(jnp.zeros(budget, jnp.int32).at[off].add(1, mode="drop")) - 1
    seg = jnp.clip(seg, 0, c.shape[0] - 1)
    # Per entry, only its segment's ends, counts and offset are gathered (one vector each: XLA's CPU backend
    # is slow on gathers of records and on trailing axes of size 2); the rest is recomputed from them by
    # the expressions of `segment_cells`, so every value is the same float.
    cols = cpu_fusion_barrier((g0[:, 0], g0[:, 1], g1[:, 0], g1[:, 1], counts[:, 0], counts[:, 1], off, seg))
    seg = cols[-1]
    g0x, g0y, g1x, g1y, nx, ny, o = cpu_fusion_barrier(tuple(v[seg] for v in cols[:-1]))
    j = e - o
    on_y = j >= nx
    k = jnp.where(on_y, j - nx, j)
    # the crossed axis a and the other one b, per entry
    a0, a1 = jnp.where(on_y, g0y, g0x), jnp.where(on_y, g1y, g1x)
    b0, b1 = jnp.where(on_y, g0x, g0y), jnp.where(on_y, g1x, g1y)
    da, db = a1 - a0, b1 - b0
    sa, sb = jnp.sign(da), jnp.sign(db)
    t = (_first_line(a0, sa) + sa * k.astype(g0.dtype) - a0) / jnp.where(da == 0, 1.0, da)
    nb = _count_crossings_le(_first_line(b0, sb), sb, b0, db, jnp.where(on_y, nx, ny), num_slots, t[:, None])[:, 0]
    cell_a = _dfloor(a0, sa).astype(jnp.int32) + sa.astype(jnp.int32) * (k + 1)
    cell_b = _dfloor(b0, sb).astype(jnp.int32) + sb.astype(jnp.int32) * nb
    return jnp.where(on_y, cell_b, cell_a), jnp.where(on_y, cell_a, cell_b), e < jnp.sum(c)


def _mark(ncell, shape, ix, iy, ok):
    """Scatter-set of True at the in-grid cells (ix, iy) where `ok` (as one flat bool grid)."""
    ok = ok & (ix >= 0) & (ix < shape[0]) & (iy >= 0) & (iy < shape[1])
    lin = cpu_fusion_barrier(jnp.where(ok, ix * shape[1] + iy, ncell))
    return _scatter_true(ncell, lin)


def _scatter_true(ncell, lin):
    """Flat bool grid [ncell], True at the indices `lin` (any shape; indices >= ncell are dropped, so none
    wraps or clips). Every write to a cell writes the same value, so repeats need no ordering. Written as
    an int32 scatter: XLA's GPU scatter of bytes is a compare-and-swap loop on the enclosing word, slow
    where many rays repeat a cell (benchmarks/batched_forms.py; docs/implementation.md)."""
    return jnp.zeros(ncell, jnp.int32).at[lin.ravel()].set(1, mode="drop") > 0


@jax.named_scope("progress_map")
def integrate(pm: ProgressMap, frame: DepthFrame, params: MemoryParams, config: MemoryConfig,
              max_range: float = DEFAULT_MAX_RANGE) -> ProgressMap:
    """Rasterise one posed depth frame into the map (pure; jit with `config`, `max_range` static; vmap-able).

    frame.depth [h, w] (m, camera z), frame.valid [h, w] (only valid pixels count; `DepthFrame.create`
    masks NaN / inf / <= 0 / out-of-range depths; a pixel whose world point or camera centre is not finite,
    or lies more than 2^22 cells from the grid's corner, counts as invalid too); pose camera-to-world. A pixel is central when
    |azimuth of its column| <= central_fov_deg / 2 (`geometry.pixel_azimuth`; default 50°, the paper's);
    its endpoint becomes EXPLORED when also depth <= params.explore_range (default inf). An endpoint in the
    obstacle band raises its cell's height when depth <= params.obstacle_range (default 3 m).
    max_range (m, static, default 7.5): bound on a ray's horizontal length for exact traversal; rays
    longer than it are truncated and set `overflow` (module docstring).

    Two ways to the same cells: a frame whose valid rays cross at most `config.ray_crossings` gridlines per
    ray on average (and none more than the static slots) packs its crossings into that budget
    (`packed_crossing_cells`); any other frame takes every ray's 2 num_slots entries (`segment_cells`).
    Batched, the second way runs only on the frames that need it (`xla.sparse_cond`)."""
    cam = frame.camera
    pts = geometry.transform(frame.pose, geometry.backproject(cam, frame.depth))            # [h, w, 3]
    origin = jnp.asarray(config.world_origin[:2], jnp.float32)
    shape = config.grid_shape
    g0 = (frame.pose.trans[:2] - origin) / config.cell_size
    g1 = (pts[..., :2] - origin) / config.cell_size
    g0 = jnp.broadcast_to(g0, g1.shape)
    end = geometry.world_to_cell(pts[..., :2], origin, config.cell_size)                   # = floor(g1)
    # A ray whose ends are not finite (a NaN pose, or a hand-made frame's NaN depth marked valid) or lie
    # beyond 2^22 cells of the grid's corner (where float32 cell arithmetic and the int32 cell counts stop
    # being exact) marks nothing.
    near = lambda g: jnp.all(jnp.isfinite(g) & (jnp.abs(g) < 2.0 ** 22), -1)
    valid = frame.valid & near(g1) & near(g0)
    central = jnp.abs(geometry.pixel_azimuth(cam)) <= jnp.deg2rad(params.central_fov_deg) / 2   # [w]
    explored = (valid & central[None, :] & (frame.depth <= params.explore_range)
                & geometry.cells_in_bounds(end, shape))
    ncell = shape[0] * shape[1]
    slots = crossing_slots(config, max_range)
    counts = jnp.where(valid[..., None], crossing_counts(g0, g1), 0)                       # [h, w, 2]
    over = jnp.any(counts > slots, -1)
    budget = valid.size * config.ray_crossings
    exact = jnp.any(over) | (jnp.sum(counts) > budget)

    def every_slot(o):
        g0, g1, valid = o
        cells, mask, _ = segment_cells(g0, g1, slots)                                        # [h, w, E, 2]
        return _mark(ncell, shape, cells[..., 0], cells[..., 1], mask & valid[..., None])

    def packed(o):
        g0, g1, valid, counts, end = o
        st = _dfloor(g0, jnp.sign(g1 - g0)).astype(jnp.int32)            # the start cell (segment_cells' entry 0)
        ends = jnp.stack([st, end], -2)                                                       # [h, w, 2, 2]
        cx, cy, mask = packed_crossing_cells(g0.reshape(-1, 2), g1.reshape(-1, 2), counts.reshape(-1, 2),
                                             budget, slots)
        # two scatters, not one over a concatenation of their indices (slower on XLA's CPU;
        # docs/implementation.md)
        return _mark(ncell, shape, ends[..., 0], ends[..., 1], valid[..., None]) | _mark(ncell, shape, cx, cy, mask)

    seen = sparse_cond(exact, lambda o: every_slot(o[:3]), packed, (g0, g1, valid, counts, end))
    lin_end = end[..., 0] * shape[1] + end[..., 1]
    hit = _scatter_true(ncell, jnp.where(explored, lin_end, ncell))
    upd = jnp.where(hit, EXPLORED, jnp.where(seen, OBSERVED, UNKNOWN)).astype(jnp.int8).reshape(shape)
    state = jnp.maximum(pm.state, upd)

    z = pts[..., 2]
    band = (valid & (z >= params.obstacle_min_height) & (z <= params.obstacle_max_height)
            & (frame.depth <= params.obstacle_range) & geometry.cells_in_bounds(end, shape))
    hupd = (jnp.full(shape[0] * shape[1], HEIGHT_NONE, jnp.float32)
            .at[jnp.where(band, lin_end, 0).ravel()].max(jnp.where(band, z, HEIGHT_NONE).ravel()))
    height = jnp.maximum(pm.height, hupd.reshape(shape))
    overflow = pm.overflow | jnp.any(over & valid)
    return ProgressMap(state=state, height=height, overflow=overflow)


def occupied(pm: ProgressMap, params: MemoryParams) -> Bool[Array, "gx gy"]:
    """Cells where an obstacle-band endpoint was seen (band of the integrating calls; `params` unused)."""
    del params
    return pm.height > HEIGHT_NONE


def traversable(pm: ProgressMap, params: MemoryParams) -> Bool[Array, "gx gy"]:
    """Covered by some ray (OBSERVED or EXPLORED) and not occupied."""
    return (pm.state >= OBSERVED) & ~occupied(pm, params)


def frontier(pm: ProgressMap, params: MemoryParams) -> Bool[Array, "gx gy"]:
    """Frontier cells (paper Section EE: "traversable cells lying on the boundary between Explored and
    Observed areas"). Our reading: a traversable cell that is OBSERVED (not yet EXPLORED) and has at least
    one EXPLORED 4-neighbour. Grid border: a cell off the grid is neither EXPLORED nor UNKNOWN, so a
    border cell is a frontier only through its on-grid neighbours (the same convention as
    `search.grid.frontier_cells`). Reachability is the frontier selector's job (geodesic distance), not
    this mask's. pm.state [gx, gy] -> bool [gx, gy]."""
    ex = jnp.pad(pm.state == EXPLORED, 1)
    nb = ex[:-2, 1:-1] | ex[2:, 1:-1] | ex[1:-1, :-2] | ex[1:-1, 2:]
    return traversable(pm, params) & (pm.state == OBSERVED) & nb


def cell_axes(config: MemoryConfig) -> tuple[Float[Array, "gx"], Float[Array, "gy"]]:
    """World x of every grid row's cell centres and world y of every column's (m): the grid is separable,
    so a per-cell quantity of x and y alone can be built from these (gx + gy values, not gx * gy * 2)."""
    gx, gy = config.grid_shape
    ox, oy = config.world_origin[:2]
    return ((jnp.arange(gx, dtype=jnp.float32) + 0.5) * config.cell_size + jnp.float32(ox),
            (jnp.arange(gy, dtype=jnp.float32) + 0.5) * config.cell_size + jnp.float32(oy))


def cell_regions(region_centroid: Float[Array, "r 3"], region_valid: Bool[Array, "r"],
                 inst_bbox_min: Float[Array, "n 3"], inst_bbox_max: Float[Array, "n 3"],
                 inst_region: Int[Array, "n"], inst_valid: Bool[Array, "n"],
                 params: MemoryParams, config: MemoryConfig, unroll: int | None = None) -> Int[Array, "gx gy"]:
    """Region of every grid cell, int32 [gx, gy], -1 for background (paper Section ExpProg).

    region_centroid [R, 3] (m, world; only x, y used), region_valid [R]; instance boxes inst_bbox_min /
    inst_bbox_max [N, 3] (m, world, axis-aligned; only x, y used), inst_region [N] (region index, -1 none),
    inst_valid [N]; params.r_max (m, default 2.5).

    1. A cell whose square intersects the xy footprint (axis-aligned box, open overlap: touching edges do
       not count) of a valid instance belonging to a valid region gets that region ("grid cells
       intersecting the occupied footprint of any instance γ ∈ Γ_r"); if instances of several regions
       intersect it, the region whose centroid is nearest the cell centre (xy) wins.
    2. Otherwise the nearest valid region centroid (xy distance from the cell centre) within r_max (m, <=).
    3. Otherwise -1. Ties go to the lowest region index.
    A footprint is rasterised within a window of config.max_footprint_cells cells per axis (default 40,
    4 m at 0.1 m cells): cells of a larger box beyond that window are not marked by step 1.
    unroll: loop iterations per trip (default `xla.loop_unroll()`; the result does not depend on it)."""
    num_r = region_centroid.shape[0]
    gx, gy = config.grid_shape
    k = min(config.max_footprint_cells, gx, gy)
    cs = config.cell_size
    origin = jnp.asarray(config.world_origin[:2], jnp.float32)
    rid = jnp.clip(inst_region, 0, num_r - 1)
    usable = inst_valid & (inst_region >= 0) & (inst_region < num_r) & region_valid[rid]
    # Cells whose square meets the open footprint: indices [floor(lo / c), ceil(hi / c)) per axis.
    g_lo = jnp.floor((inst_bbox_min[:, :2] - origin) / cs).astype(jnp.int32)
    g_hi = jnp.ceil((inst_bbox_max[:, :2] - origin) / cs).astype(jnp.int32)
    usable = usable & jnp.all(inst_bbox_max[:, :2] > inst_bbox_min[:, :2], -1)
    shape = jnp.asarray([gx, gy], jnp.int32)
    corner = jnp.clip(g_lo, 0, shape - k)                 # a k x k window holding (the start of) the footprint
    win = jnp.arange(k, dtype=jnp.int32)
    rc = region_centroid[:, :2]

    # Step 1 instance by instance, each on its own k x k window of the grid (no scatter): a cell keeps the
    # lexicographically smallest (centroid distance, region) over the instances whose footprint meets it.
    # Only usable instances can mark a cell, and the result is a minimum (order-free): the loop visits
    # those alone, to the batch's largest count (`xla.batch_span`; the rest of a row's slots are unusable).
    visit = jnp.argsort(~usable, stable=True).astype(jnp.int32)
    _, n_use = batch_span(jnp.int32(0), jnp.sum(usable, dtype=jnp.int32))

    def footprint(i, carry):
        best_d, best_r = carry
        n = visit[jnp.minimum(i, visit.shape[0] - 1)]
        ci, cj = corner[n, 0], corner[n, 1]
        ii, jj = ci + win[:, None], cj + win[None, :]                              # [k, k] cell indices
        hit = ((ii >= g_lo[n, 0]) & (ii < g_hi[n, 0]) & (jj >= g_lo[n, 1]) & (jj < g_hi[n, 1]) & usable[n]
               & (i < n_use))                                     # past the count: a no-op (fori_unrolled)
        # Cell centres from indices; x and y kept apart (XLA on CPU is slow on trailing axes of size 2).
        cx = origin[0] + (ii.astype(jnp.float32) + 0.5) * cs - rc[rid[n], 0]
        cy = origin[1] + (jj.astype(jnp.float32) + 0.5) * cs - rc[rid[n], 1]
        d = jnp.sqrt(cx * cx + cy * cy)
        wd = jax.lax.dynamic_slice(best_d, (ci, cj), (k, k))
        wr = jax.lax.dynamic_slice(best_r, (ci, cj), (k, k))
        take = hit & ((d < wd) | ((d == wd) & (rid[n] < wr)))
        return (jax.lax.dynamic_update_slice(best_d, jnp.where(take, d, wd), (ci, cj)),
                jax.lax.dynamic_update_slice(best_r, jnp.where(take, rid[n], wr), (ci, cj)))

    init = (jnp.full((gx, gy), jnp.inf, jnp.float32), jnp.full((gx, gy), num_r, jnp.int32))
    _, r_fp = fori_unrolled(n_use, footprint, init, unroll)

    xs, ys = cell_axes(config)
    xs, ys = xs[:, None], ys[None, :]                    # broadcast to [gx, gy] where used

    # Step 2 over the valid regions only, in ascending index order (few of the R slots are in use; a grid
    # pass per slot would be most of this function: docs/implementation.md). Batched, the loop runs the
    # batch's largest count (`batch_span`: one trip count, so the grids are updated in place rather than
    # selected whole every iteration); past its own count a row meets invalid regions, which change nothing.
    order = jnp.argsort(~region_valid, stable=True).astype(jnp.int32)
    _, count = batch_span(jnp.int32(0), jnp.sum(region_valid, dtype=jnp.int32))

    def nearest(i, carry):
        best_d, best_r = carry
        r = order[jnp.minimum(i, num_r - 1)]
        d = jnp.sqrt((xs - rc[r, 0]) ** 2 + (ys - rc[r, 1]) ** 2)
        # strict: ties keep the lower r; past the count a no-op (fori_unrolled)
        better = region_valid[r] & (d <= params.r_max) & (d < best_d) & (i < count)
        return jnp.where(better, d, best_d), jnp.where(better, r, best_r)

    _, r_nn = fori_unrolled(count, nearest, init, unroll)
    out = jnp.where(r_fp < num_r, r_fp, jnp.where(r_nn < num_r, r_nn, -1))
    return out.astype(jnp.int32)


def region_cell_counts(state: Int[Array, "gx gy"], cell_region: Int[Array, "gx gy"], num_regions: int):
    """(N_Explored^r, N_Observed^r), int32 [num_regions] each: cells of region r in state EXPLORED, and in
    state OBSERVED (exactly, i.e. not EXPLORED), as in Eq. expl_prog η_r = N_E / (N_E + N_O). Background
    (-1) and out-of-range region ids are dropped."""
    seg = cell_region.ravel()
    st = state.ravel()
    # segment_sum drops ids outside [0, num_regions): background (-1) cells add to no bin
    e, o = (st == EXPLORED).astype(jnp.int32), (st == OBSERVED).astype(jnp.int32)
    if st.size < 1 << 16:
        # One scatter instead of two: Explored in the low 16 bits, Observed above (no count reaches 2^16).
        both = jax.ops.segment_sum(e + (o << 16), seg, num_regions)
        return both & 0xFFFF, both >> 16
    return jax.ops.segment_sum(e, seg, num_regions), jax.ops.segment_sum(o, seg, num_regions)
