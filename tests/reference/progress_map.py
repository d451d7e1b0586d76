"""Plain NumPy / Python reference of the 2D exploration-progress map (paper Section 2D_Exploration_map),
written loop by loop: per pixel, per ray, per cell.

Crossed cells come from an independent method: the classic Amanatides–Woo grid walk, run in exact rational
arithmetic (`fractions.Fraction` of the float64 coordinates), so ties are decided exactly: a ray through a
grid corner steps diagonally and does not visit the two cells it only touches at a point. (Dense sampling of
the segment, e.g. 1e4 points per ray, is no substitute: it misses cells the ray only clips at a corner, by
less than the sampling step.)

The kernel computes in float32 and the reference in float64 from the same inputs, so cells that a ray
passes within `eps` (cell units) of without clearly entering, or clearly enters by less than that, can go
either way. `integrate` therefore also returns lower and upper bounds: `state_lo` counts only rays that meet
a cell's square shrunk by eps (and endpoints more than eps inside it), `state_hi` every ray that meets the
square grown by eps; likewise for heights, with endpoints within `eps_z` of the band's edges. A correct
kernel lies between the bounds; the exact answer `state` lies between them too.
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

UNKNOWN, OBSERVED, EXPLORED = 0, 1, 2
HEIGHT_NONE = -1000.0


def valid_mask(depth, min_depth, max_depth):
    """A pixel is valid when its depth is finite, positive and within [min_depth, max_depth]."""
    out = np.zeros(depth.shape, bool)
    for idx, d in np.ndenumerate(depth):
        out[idx] = bool(math.isfinite(d) and d > 0 and min_depth <= d <= max_depth)
    return out


def _sign(v) -> int:
    return (v > 0) - (v < 0)


def _dfloor(v, s) -> int:
    """Cell index just after coordinate v when moving with sign s."""
    return math.ceil(v) - 1 if s < 0 else math.floor(v)


def amanatides_woo(g0, g1) -> list[tuple[int, int]]:
    """Cells (unbounded grid, unit cells) whose interior the segment g0 -> g1 (cell units) meets, in visiting
    order, plus the endpoint cell floor(g1). Exact: rational arithmetic on the float inputs."""
    p0 = [Fraction(float(v)) for v in g0]
    p1 = [Fraction(float(v)) for v in g1]
    d = [p1[a] - p0[a] for a in range(2)]
    s = [_sign(d[a]) for a in range(2)]
    cell = [_dfloor(p0[a], s[a]) for a in range(2)]
    # Next gridline ahead on each axis, and the parameter t at which the ray reaches it.
    line = [cell[a] + 1 if s[a] > 0 else cell[a] if s[a] < 0 else None for a in range(2)]
    cells = [tuple(cell)]

    def t_next(a):
        if s[a] == 0:
            return None
        # A line is crossed only if it lies strictly before the endpoint.
        if not s[a] * (p1[a] - line[a]) > 0:
            return None
        return (line[a] - p0[a]) / d[a]

    while True:
        tx, ty = t_next(0), t_next(1)
        if tx is None and ty is None:
            break
        t = min(v for v in (tx, ty) if v is not None)
        for a, ta in ((0, tx), (1, ty)):
            if ta is not None and ta == t:      # both at once at an exact corner: a diagonal step
                cell[a] += s[a]
                line[a] += s[a]
        cells.append(tuple(cell))
    end = (math.floor(p1[0]), math.floor(p1[1]))
    if end not in cells:
        cells.append(end)
    return cells


def segment_meets_box(g0, g1, lo, hi) -> bool:
    """Liang–Barsky: does the closed segment g0 -> g1 meet the closed box [lo, hi] (2D, lo < hi)?"""
    t0, t1 = 0.0, 1.0
    for a in range(2):
        d = g1[a] - g0[a]
        if d == 0.0:
            if not (lo[a] <= g0[a] <= hi[a]):
                return False
            continue
        ta, tb = (lo[a] - g0[a]) / d, (hi[a] - g0[a]) / d
        if ta > tb:
            ta, tb = tb, ta
        t0, t1 = max(t0, ta), min(t1, tb)
        if t0 > t1:
            return False
    return True


def ray_cell_bounds(g0, g1, eps):
    """(surely, maybe): cells the segment meets by more than eps / within eps (cell units), candidates
    being the Amanatides–Woo cells and their 8-neighbours (a cell within eps < 1 of the ray touches one)."""
    cand = set()
    for (i, j) in amanatides_woo(g0, g1):
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                cand.add((i + di, j + dj))
    surely, maybe = set(), set()
    for (i, j) in cand:
        if segment_meets_box(g0, g1, (i + eps, j + eps), (i + 1 - eps, j + 1 - eps)):
            surely.add((i, j))
        if segment_meets_box(g0, g1, (i - eps, j - eps), (i + 1 + eps, j + 1 + eps)):
            maybe.add((i, j))
    return surely, maybe


def point_cell_bounds(p, eps):
    """(sure cell or None, maybe cells) of a point in cell units."""
    sure = (math.floor(p[0]), math.floor(p[1]))
    if not all(math.floor(p[a] - eps) == math.floor(p[a] + eps) for a in range(2)):
        sure = None
    maybe = {(math.floor(p[0] + dx), math.floor(p[1] + dy)) for dx in (-eps, eps) for dy in (-eps, eps)}
    return sure, maybe


def integrate(state, height, depth, valid, rot, trans, fx, fy, cx, cy, central_fov_deg, zmin, zmax,
              origin_xy, cell_size, grid_shape, eps=1e-4, eps_z=1e-4, explore_range=math.inf,
              obstacle_range=math.inf):
    """One frame into copies of (state [gx, gy] int, height [gx, gy] float). Returns a dict with the exact
    `state`, `height` and the bounds `state_lo`, `state_hi`, `height_lo`, `height_hi` (see module doc).

    depth [h, w] (camera z, m), valid [h, w]; rot [3, 3], trans [3] camera-to-world; cell_size in m."""
    gx, gy = grid_shape
    st = np.array(state, np.int64)
    out = {k: st.copy() for k in ("state", "state_lo", "state_hi")}
    hg = np.array(height, np.float64)
    out.update({k: hg.copy() for k in ("height", "height_lo", "height_hi")})
    rot = np.asarray(rot, np.float64)
    trans = np.asarray(trans, np.float64)
    ox, oy = float(origin_xy[0]), float(origin_xy[1])
    half_fov = math.radians(float(central_fov_deg)) / 2.0
    g0 = ((trans[0] - ox) / cell_size, (trans[1] - oy) / cell_size)

    def inside(c):
        return 0 <= c[0] < gx and 0 <= c[1] < gy

    def raise_state(key, c, v):
        if inside(c):
            out[key][c] = max(out[key][c], v)

    def raise_height(key, c, z):
        if inside(c):
            out[key][c] = max(out[key][c], z)

    h, w = depth.shape
    for i in range(h):
        for j in range(w):
            if not valid[i, j]:
                continue
            z_cam = float(depth[i, j])
            u, v = j + 0.5, i + 0.5
            p_cam = np.array([(u - cx) / fx * z_cam, (v - cy) / fy * z_cam, z_cam])
            p = rot @ p_cam + trans
            g1 = ((p[0] - ox) / cell_size, (p[1] - oy) / cell_size)
            central = abs(math.atan2(u - cx, fx)) <= half_fov

            for c in amanatides_woo(g0, g1):
                raise_state("state", c, OBSERVED)
            surely, maybe = ray_cell_bounds(g0, g1, eps)
            for c in surely:
                raise_state("state_lo", c, OBSERVED)
            for c in maybe:
                raise_state("state_hi", c, OBSERVED)

            end = (math.floor(g1[0]), math.floor(g1[1]))
            end_sure, end_maybe = point_cell_bounds(g1, eps)
            if central and z_cam <= explore_range:      # a central ray's endpoint, near enough
                raise_state("state", end, EXPLORED)
                if end_sure is not None:
                    raise_state("state_lo", end_sure, EXPLORED)
                for c in end_maybe:
                    raise_state("state_hi", c, EXPLORED)

            zw = float(p[2])
            if z_cam > obstacle_range:                   # too far to mark an obstacle
                continue
            if zmin <= zw <= zmax:
                raise_height("height", end, zw)
            if zmin + eps_z <= zw <= zmax - eps_z and end_sure is not None:
                raise_height("height_lo", end_sure, zw)
            if zmin - eps_z <= zw <= zmax + eps_z:
                for c in end_maybe:
                    raise_height("height_hi", c, zw)
    return out


def frontier(state, height):
    """Traversable (covered, no obstacle-band endpoint) OBSERVED cells with an EXPLORED 4-neighbour."""
    gx, gy = state.shape
    out = np.zeros((gx, gy), bool)
    for i in range(gx):
        for j in range(gy):
            if state[i, j] != OBSERVED or height[i, j] > HEIGHT_NONE:
                continue
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                a, b = i + di, j + dj
                if 0 <= a < gx and 0 <= b < gy and state[a, b] == EXPLORED:
                    out[i, j] = True
    return out


def cell_regions(region_centroid, region_valid, inst_bbox_min, inst_bbox_max, inst_region, inst_valid,
                 r_max, origin_xy, cell_size, grid_shape):
    """Region per cell: footprint-intersecting instances' regions first (nearest centroid), else the nearest
    valid centroid within r_max, else -1; ties to the lowest region index."""
    gx, gy = grid_shape
    num_r = len(region_centroid)
    out = np.full((gx, gy), -1, np.int64)
    for i in range(gx):
        for j in range(gy):
            cxy = (origin_xy[0] + (i + 0.5) * cell_size, origin_xy[1] + (j + 0.5) * cell_size)
            x0, y0 = cxy[0] - cell_size / 2, cxy[1] - cell_size / 2
            x1, y1 = cxy[0] + cell_size / 2, cxy[1] + cell_size / 2

            def dist(r):
                return math.hypot(cxy[0] - region_centroid[r][0], cxy[1] - region_centroid[r][1])

            hit_regions = set()
            for n in range(len(inst_region)):
                r = int(inst_region[n])
                if not inst_valid[n] or r < 0 or r >= num_r or not region_valid[r]:
                    continue
                if (x0 < inst_bbox_max[n][0] and x1 > inst_bbox_min[n][0]
                        and y0 < inst_bbox_max[n][1] and y1 > inst_bbox_min[n][1]):
                    hit_regions.add(r)
            best, best_d = -1, math.inf
            if hit_regions:
                for r in sorted(hit_regions):
                    if dist(r) < best_d:
                        best, best_d = r, dist(r)
            else:
                for r in range(num_r):
                    if region_valid[r] and dist(r) <= r_max and dist(r) < best_d:
                        best, best_d = r, dist(r)
            out[i, j] = best
    return out


def region_cell_counts(state, cell_region, num_regions):
    n_e = np.zeros(num_regions, np.int64)
    n_o = np.zeros(num_regions, np.int64)
    for (i, j), r in np.ndenumerate(cell_region):
        if 0 <= r < num_regions:
            if state[i, j] == EXPLORED:
                n_e[r] += 1
            elif state[i, j] == OBSERVED:
                n_o[r] += 1
    return n_e, n_o
