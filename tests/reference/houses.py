"""Plain NumPy / Python references for house checks: a whole-grid rasteriser and a breadth-first search,
written independently of `omninav_jax.sim.houses` (no windows, no scipy)."""
from collections import deque

import numpy as np


def footprints(house, objects=True, furniture=True):
    """Masked xy rectangles (lo [n, 2], hi [n, 2]) of walls and (optionally) furniture and objects."""
    los, his = [], []
    parts = [(house.wall_lo, house.wall_hi, house.wall_mask)]
    if furniture:
        parts.append((house.furn_lo, house.furn_hi, house.furn_mask))
    for lo, hi, m in parts:
        m = np.asarray(m)
        los.append(np.asarray(lo)[m, :2])
        his.append(np.asarray(hi)[m, :2])
    if objects:
        m = np.asarray(house.obj_mask)
        c, h = np.asarray(house.obj_pos)[m, :2], np.asarray(house.obj_half)[m, :2]
        los.append(c - h)
        his.append(c + h)
    return np.concatenate(los), np.concatenate(his)


def cell_centres(origin, cell, shape):
    x = origin[0] + (np.arange(shape[0]) + 0.5) * cell
    y = origin[1] + (np.arange(shape[1]) + 0.5) * cell
    return np.meshgrid(x, y, indexing="ij")


def occupancy(house, origin, cell, shape, inflate, objects=True, furniture=True):
    """True where a cell centre is within `inflate` of any footprint (every box against every cell)."""
    cx, cy = cell_centres(origin, cell, shape)
    occ = np.zeros(shape, bool)
    for lo, hi in zip(*footprints(house, objects, furniture)):
        dx = np.maximum(np.maximum(lo[0] - cx, cx - hi[0]), 0.0)
        dy = np.maximum(np.maximum(lo[1] - cy, cy - hi[1]), 0.0)
        occ |= dx * dx + dy * dy <= inflate * inflate + 1e-12
    return occ


def bfs(free, start):
    """Cells 4-connected to `start` through free cells (an empty set if the start is not free)."""
    seen = np.zeros(free.shape, bool)
    if not free[start]:
        return seen
    seen[start] = True
    q = deque([start])
    while q:
        i, j = q.popleft()
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                q.append((a, b))
    return seen


def rect_gap(alo, ahi, blo, bhi):
    d = np.maximum(np.maximum(np.asarray(blo) - ahi, np.asarray(alo) - bhi), 0.0)
    return float(np.sqrt((d ** 2).sum()))
