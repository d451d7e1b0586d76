"""Plain Python / NumPy reference of the hierarchical scene graph (paper Section SGSM), written loop by
loop from the paper's text: regions as Python sets, one instance at a time, an independent line of
sight (a segment-versus-square clipping test against every occupied cell), union of merge components
by breadth-first search. float64 throughout.

Conventions shared with the kernel (omninav_jax.memory.scene_graph), which fix the slot indices so that
both can be compared exactly: a new region takes the lowest free slot; a merged region keeps its lowest
slot; at most `max_new` new instances are processed per call (never-processed ones first, by index, then
previously unplaced ones, by index); nearest-region ties go to the lowest slot.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

PREDICATES = ("on", "near", "above", "below")


@dataclass
class Graph:
    region_of: list            # per instance slot: region slot or -1
    num_regions: int
    unplaced: set = field(default_factory=set)
    overflow: bool = False
    edges: np.ndarray | None = None

    @property
    def region_valid(self):
        return [any(r == s for r in self.region_of) for s in range(self.num_regions)]


def init(num_instances, num_regions):
    return Graph(region_of=[-1] * num_instances, num_regions=num_regions,
                 edges=np.zeros((num_instances, num_instances, 4), bool))


# --------------------------------------------------------------------------------- line of sight

def _segment_meets_square(p, q, x0, x1, y0, y1):
    """Liang-Barsky: does the segment p -> q meet the closed square [x0, x1] x [y0, y1]?"""
    t0, t1 = 0.0, 1.0
    dx, dy = q[0] - p[0], q[1] - p[1]
    for pk, qk in ((-dx, p[0] - x0), (dx, x1 - p[0]), (-dy, p[1] - y0), (dy, y1 - p[1])):
        if pk == 0:
            if qk < 0:
                return False
        else:
            t = qk / pk
            if pk < 0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return False
    return True


def _overlaps(x0, x1, y0, y1, bmin, bmax):
    return x0 < bmax[0] and x1 > bmin[0] and y0 < bmax[1] and y1 > bmin[1]


def segment_free(p, q, occupied, a_min, a_max, b_min, b_max, origin, cell_size):
    """True iff no occupied cell outside both endpoint boxes' xy footprints meets the xy segment p-q."""
    p = [float(p[0]), float(p[1])]
    q = [float(q[0]), float(q[1])]
    gx, gy = occupied.shape
    for ix in range(gx):
        for iy in range(gy):
            if not occupied[ix, iy]:
                continue
            x0 = float(origin[0]) + ix * cell_size
            y0 = float(origin[1]) + iy * cell_size
            x1, y1 = x0 + cell_size, y0 + cell_size
            if _overlaps(x0, x1, y0, y1, a_min, a_max) or _overlaps(x0, x1, y0, y1, b_min, b_max):
                continue          # the endpoint instances' own geometry
            if _segment_meets_square(p, q, x0, x1, y0, y1):
                return False
    return True


# --------------------------------------------------------------------------------- spatial edges

def g_on(a_min, a_max, b_min, b_max, on_tol):
    cx, cy = (a_min[0] + a_max[0]) / 2, (a_min[1] + a_max[1]) / 2
    centre_in = b_min[0] <= cx <= b_max[0] and b_min[1] <= cy <= b_max[1]
    return abs(a_min[2] - b_max[2]) <= on_tol and centre_in


def g_above(a_min, a_max, b_min, b_max, on_tol):
    overlap = all(a_min[k] <= b_max[k] and a_max[k] >= b_min[k] for k in (0, 1))
    return overlap and a_min[2] - b_max[2] >= -on_tol


def g_near(a_min, a_max, b_min, b_max, near_dist):
    gap2 = 0.0
    for k in range(3):
        g = max(0.0, a_min[k] - b_max[k], b_min[k] - a_max[k])
        gap2 += g * g
    return math.sqrt(gap2) <= near_dist


def spatial_edges(bmin, bmax, valid, on_tol, near_dist):
    n = len(valid)
    bmin = np.asarray(bmin, np.float64)
    bmax = np.asarray(bmax, np.float64)
    e = np.zeros((n, n, 4), bool)
    for a in range(n):
        for b in range(n):
            if a == b or not valid[a] or not valid[b]:
                continue
            e[a, b, 0] = g_on(bmin[a], bmax[a], bmin[b], bmax[b], on_tol)
            e[a, b, 1] = g_near(bmin[a], bmax[a], bmin[b], bmax[b], near_dist)
            e[a, b, 2] = g_above(bmin[a], bmax[a], bmin[b], bmax[b], on_tol)
            e[a, b, 3] = g_above(bmin[b], bmax[b], bmin[a], bmax[a], on_tol)
    return e


# ---------------------------------------------------------------------------------------- update

def update(graph, valid, centroid, bmin, bmax, occupied, *, tau_region, on_tol, near_dist, max_new,
           origin, cell_size, reused=None):
    n = len(valid)
    num_r = graph.num_regions
    cen = np.asarray(centroid, np.float64)
    bmin = np.asarray(bmin, np.float64)
    bmax = np.asarray(bmax, np.float64)
    valid = [bool(v) for v in valid]
    reused = [False] * n if reused is None else [bool(x) for x in reused]
    los_cache = {}

    def los(a, b):
        key = (min(a, b), max(a, b))
        if key not in los_cache:
            los_cache[key] = segment_free(cen[a], cen[b], occupied, bmin[a], bmax[a], bmin[b], bmax[b],
                                          origin, cell_size)
        return los_cache[key]

    region_of = list(graph.region_of)
    unplaced = set(graph.unplaced)
    overflow = graph.overflow

    # (1) "When an instance is removed from Γ_t, it is also removed from its associated region; empty
    # regions are then deleted."
    for i in range(n):
        if not valid[i] or reused[i]:
            region_of[i] = -1
            unplaced.discard(i)
    regions = {}
    for i in range(n):
        if region_of[i] >= 0:
            regions.setdefault(region_of[i], set()).add(i)

    def centroid_of(r):
        return np.mean([cen[j] for j in sorted(regions[r])], axis=0)

    # (2) "When a new instance is added, it is assigned to the nearest region if its centroid is within
    # τ_region of the region centroid and a line segment to at least one member instance is free of
    # intervening occupied geometry. Otherwise, a new region is initialized."
    fresh = [i for i in range(n) if valid[i] and region_of[i] < 0 and i not in unplaced]
    retry = [i for i in range(n) if valid[i] and region_of[i] < 0 and i in unplaced]
    for i in (fresh + retry)[:max_new]:
        best, best_d = None, math.inf
        for r in sorted(regions):
            d = float(np.linalg.norm(cen[i] - centroid_of(r)))
            if d < best_d:
                best, best_d = r, d
        if best is not None and best_d <= tau_region and any(los(i, j) for j in regions[best]):
            regions[best].add(i)
            region_of[i] = best
            unplaced.discard(i)
            continue
        free_slots = [r for r in range(num_r) if r not in regions]
        if free_slots:
            regions[free_slots[0]] = {i}
            region_of[i] = free_slots[0]
            unplaced.discard(i)
        else:
            overflow = True
            unplaced.add(i)

    # (3) "Neighboring regions are merged when their centroid distance is below τ_region and an
    # obstacle-free connection exists between their member instances."
    live = sorted(regions)
    cents = {r: centroid_of(r) for r in live}
    nbrs = {r: set() for r in live}
    for x in live:
        for y in live:
            if x < y and np.linalg.norm(cents[x] - cents[y]) < tau_region and any(
                    los(a, b) for a in regions[x] for b in regions[y]):
                nbrs[x].add(y)
                nbrs[y].add(x)
    seen = set()
    for r in live:
        if r in seen:
            continue
        comp, todo = {r}, deque([r])
        while todo:
            x = todo.popleft()
            for y in nbrs[x]:
                if y not in comp:
                    comp.add(y)
                    todo.append(y)
        seen |= comp
        target = min(comp)
        for s in comp:
            for i in regions[s]:
                region_of[i] = target

    # (4) spatial edges for every ordered pair.
    edges = spatial_edges(bmin, bmax, valid, on_tol, near_dist)
    return Graph(region_of=region_of, num_regions=num_r, unplaced=unplaced, overflow=overflow,
                 edges=edges)
