"""The houses' cell grid and their footprints: axis-aligned xy rectangles [lo, hi] (m), stamped onto cells
with an inflation radius, and the rectangle gap / overlap tests that pieces are placed by.

Cell (i, j) of a grid whose corner is `origin` has its centre at origin + ((i, j) + 0.5) · cs and is
indexed [ix, iy] like `geometry.world_to_cell`. A window of the grid (a room's cells) is addressed by its
global corner cell (i0, j0); centres always come from global indices, so a window and the whole grid
agree bit for bit. NumPy, host side: the generator calls these thousands of times per house.
"""
from __future__ import annotations

import functools
import math

import numpy as np
from scipy import ndimage

FOUR = ndimage.generate_binary_structure(2, 1)       # 4-connected cells, as the BFS in the tests


def cell(xy, origin, cs) -> np.ndarray:
    """Integer cell (ix, iy) [..., 2] containing xy: floor((xy − origin) / cs)."""
    return np.floor((np.asarray(xy) - np.asarray(origin)) / cs).astype(int)


@functools.lru_cache(maxsize=64)
def _centre_table(o, cs, n):
    return o + (np.arange(n) + 0.5) * cs


def _centres(o, cs, n):
    """Cell-centre coordinates o + (i + 0.5) cs for i < n (cached; grown in powers of two)."""
    return _centre_table(o, cs, max(256, 1 << (n - 1).bit_length()))


def window(i0, j0, shape, lo, hi, inflate, cs, origin):
    """(rows, cols, mask): the part of a grid window (whose cell [0, 0] is global cell (i0, j0)) with
    cell centres within `inflate` of the rectangle [lo, hi] (xy), or None. Cell centres come from global
    indices, so a window and the whole grid agree bit for bit."""
    lx, ly, hx, hy, ox, oy = float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]), origin[0], origin[1]
    ia = max(math.floor((lx - inflate - ox) / cs - 0.5), i0)
    ib = min(math.ceil((hx + inflate - ox) / cs - 0.5), i0 + shape[0] - 1)
    ja = max(math.floor((ly - inflate - oy) / cs - 0.5), j0)
    jb = min(math.ceil((hy + inflate - oy) / cs - 0.5), j0 + shape[1] - 1)
    if ia > ib or ja > jb:
        return None
    cx = _centres(ox, cs, ib + 1)[ia:ib + 1]
    cy = _centres(oy, cs, jb + 1)[ja:jb + 1]
    dx = np.maximum(np.maximum(lx - cx, cx - hx), 0.0)
    dy = np.maximum(np.maximum(ly - cy, cy - hy), 0.0)
    return (slice(ia - i0, ib - i0 + 1), slice(ja - j0, jb - j0 + 1),
            np.add.outer(dx * dx, dy * dy) <= inflate * inflate + 1e-12)


def stamp(grid, i0, j0, lo, hi, inflate, cs, origin) -> None:
    """Mark (in place) the cells of `grid` (a window at global cell (i0, j0)) within `inflate` of [lo, hi]."""
    w = window(i0, j0, grid.shape, lo, hi, inflate, cs, origin)
    if w is not None:
        grid[w[0], w[1]] |= w[2]


def gap(alo, ahi, blo, bhi):
    """Euclidean gap between axis-aligned rectangles (broadcasting), 0 when they touch or overlap."""
    d = np.maximum(np.maximum(blo - ahi, alo - bhi), 0.0)
    return np.sqrt((d ** 2).sum(-1))


def overlaps(lo, hi, rects, margin=0.0) -> bool:
    """Whether [lo, hi] overlaps any rectangle (l, h) of `rects` grown by `margin` (margin 0: touching does not)."""
    return any((lo[0] < h[0] + margin) and (l[0] < hi[0] + margin) and (lo[1] < h[1] + margin)
               and (l[1] < hi[1] + margin) for l, h in rects)
