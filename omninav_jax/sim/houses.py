"""Procedural houses: seeded NumPy generation of rooms, walls with doorways, furniture and small objects.

A house is a lattice of up to 3 x 3 rectangular rooms (3-5 m a side) joined by doorways along a random
spanning tree of the lattice (plus a few extra doors), furnished by the room-type tables of `house_rules`
(written by hand, separate from the agent's co-occurrence prior; see there), with noise: random counts,
attribute draws per category, and ~10% of small objects put in a room / on furniture where the rules
would not put them.

Everything is an axis-aligned box or a yaw-free primitive, so that one template MJCF with a fixed pool of
geoms can show any house by writing geom sizes, positions and colours (walls, floors, furniture: boxes;
small objects: box / sphere / capsule / ellipsoid, the mocap bodies; a geom's type is static in MJX, so
object slots are typed by kind, `HouseConfig.object_slots`). Output: a `House` pytree of padded NumPy
arrays with static capacities from `HouseConfig`, and a `HouseDescription` for reports.

Validity is built in, not filtered after the fact: every floor-standing piece is accepted only if, on the
0.1 m grid inflated by the robot radius, the room's doorways stay connected and every piece in the room
keeps a free approach cell within `approach_dist`; doorways have keep-out zones. The tests check the
result on the whole-house grid independently.

Attribute ids (`*_colour`, `*_material`, `*_shape`, `*_size`) index the per-kind tuples of
`text/lexicon.py` (COLOURS, MATERIALS, SHAPES, SIZES), not the flat attribute vector.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import jax
import numpy as np
from flax import struct
from jaxtyping import Bool, Float, Int
from scipy import ndimage

from ..text import lexicon, vocabulary
from . import house_rules as rules

Arr = np.ndarray | jax.Array
ROOM_TYPES = rules.ROOM_TYPES
GEOMS = rules.GEOMS
_ANCHOR = 0.6      # m from a door's wall line into each room: the point every room path must reach
_KEEP_OUT = 1.1    # m: nothing stands within a door's width x this depth on either side of a doorway
_FOUR = ndimage.generate_binary_structure(2, 1)       # 4-connected cells, as the BFS in the tests
_LATTICES = {4: ((2, 2), (3, 2), (2, 3)), 6: ((3, 2), (2, 3), (3, 3)), 9: ((3, 3),)}


@dataclasses.dataclass(frozen=True)
class HouseConfig:
    """Static capacities and generation constants (hashable: fine as a jit static argument).

    robot_radius: clearance inflated around walls / furniture on the grid. The Go2 base is 0.70 x 0.31 m;
      0.35 m (its half length) lets it pass a 1 m door lengthwise and is the start clearance.
    approach_dist: every piece of furniture / object keeps a reachable free cell this close (ObjectNav
      success is 1 m; the arm reaches ~0.6 m past the base edge).
    """

    min_rooms: int = 3
    max_rooms: int = 8
    max_walls: int = 40
    max_doors: int = 12
    max_furniture: int = 48
    # Object slots per geom kind of GEOMS (box, sphere, capsule, ellipsoid): a geom's type is static in an
    # MJX model, so each slot has a fixed kind and the template's pool follows `object_layout`.
    object_slots: tuple[int, int, int, int] = (36, 4, 24, 16)
    room_size: tuple[float, float] = (3.0, 5.0)
    wall_thickness: float = 0.1
    wall_height: float = 2.5
    door_width: float = 1.0
    extra_door_prob: float = 0.3
    robot_radius: float = 0.35
    approach_dist: float = 0.8
    near_dist: float = 0.5            # MemoryParams.near_dist: footprint gap of a "near" relation
    out_of_place: float = 0.1
    colour_noise: float = 0.03
    cell_size: float = 0.1
    world_origin: tuple[float, float] = (-10.0, -10.0)
    world_extent: tuple[float, float] = (20.0, 20.0)
    tries: int = 40                   # candidate positions per piece before it is dropped

    def __post_init__(self):
        for f in ("min_rooms", "max_rooms", "max_walls", "max_doors", "max_furniture", "tries"):
            v = getattr(self, f)
            if not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"HouseConfig.{f} must be a positive int, got {v!r}")
        if self.min_rooms < 2 or self.max_rooms > 9 or self.min_rooms > self.max_rooms:
            raise ValueError(f"HouseConfig needs 2 <= min_rooms <= max_rooms <= 9 (a 3 x 3 lattice), got "
                             f"{self.min_rooms}..{self.max_rooms}")
        if (len(self.object_slots) != len(GEOMS)
                or not all(isinstance(v, (int, np.integer)) and v >= 0 for v in self.object_slots)):
            raise ValueError(f"HouseConfig.object_slots must be {len(GEOMS)} ints >= 0 (one per {GEOMS}), "
                             f"got {self.object_slots!r}")
        for name, kind in rules.OBJECTS.items():
            if not any(self.object_slots[GEOMS.index(g)] > 0 for g, _ in kind.forms):
                raise ValueError(f"HouseConfig.object_slots {self.object_slots} leave no geom kind for {name!r}")
        lo, hi = self.room_size
        if self.door_width < max(0.9, 2 * self.robot_radius + 0.2):
            raise ValueError(f"HouseConfig.door_width {self.door_width} m is too narrow for the robot "
                             f"(need >= max(0.9, 2 robot_radius + 0.2))")
        if not (self.door_width + 2 * _ANCHOR + 2 * self.wall_thickness <= lo <= hi):
            raise ValueError(f"HouseConfig.room_size {self.room_size} must be ordered with lo >= "
                             f"{self.door_width + 2 * _ANCHOR + 2 * self.wall_thickness:.2f} (door + margins)")
        if min(self.wall_thickness, self.wall_height, self.cell_size, self.robot_radius) <= 0:
            raise ValueError("HouseConfig wall_thickness, wall_height, cell_size, robot_radius must be > 0")
        if not (0 <= self.out_of_place <= 1 and 0 <= self.extra_door_prob <= 1 and self.colour_noise >= 0):
            raise ValueError("HouseConfig probabilities must be in [0, 1] and colour_noise >= 0")
        side = 3 * hi + self.wall_thickness + 2.0      # the widest lattice, centred with 1 m jitter
        if side > min(self.world_extent):
            raise ValueError(f"HouseConfig: a 3 x {hi} m house does not fit the world box {self.world_extent}")
        c, r = self.lattice_max
        need = {"max_walls": c * (r + 1) + r * (c + 1) + c * (r - 1) + r * (c - 1),
                "max_doors": c * (r - 1) + r * (c - 1),
                "max_furniture": self.max_rooms * max(rules.required_furniture(t) for t in ROOM_TYPES),
                "max_objects": self.max_rooms * max(rules.required_objects(t) for t in ROOM_TYPES)}
        for f, n in need.items():
            if getattr(self, f) < n:
                name = "sum(object_slots)" if f == "max_objects" else f
                raise ValueError(f"HouseConfig.{name} = {getattr(self, f)} is too small for {self.max_rooms} "
                                 f"rooms: the rules need at least {n}")

    @property
    def max_objects(self) -> int:
        return int(sum(self.object_slots))

    @property
    def object_layout(self) -> np.ndarray:
        """[max_objects] geom kind (index into GEOMS) of every object slot: the same for every house."""
        return np.repeat(np.arange(len(GEOMS), dtype=np.int32), self.object_slots)

    @property
    def lattice_max(self) -> tuple[int, int]:
        k = min(k for k in _LATTICES if k >= self.max_rooms)
        return max(_LATTICES[k], key=lambda cr: cr[0] * cr[1])


@struct.dataclass
class House:
    """One house (or a batch, with leading axes `*b`): padded arrays, `*_mask` marks the used slots.

    Walls / furniture are boxes [lo, hi] in world metres (z from 0). Rooms are interior rectangles (inside
    the wall faces). Objects have a centre and half-extents of their bounding box; `obj_geom` indexes
    GEOMS (see `geom_size`) and equals `config.object_layout` in every house: slots are typed by geom
    kind, each kind's used slots first. `*_support` is the furniture slot a thing stands on (-1: floor).
    `obj_near[o, f]` / `furn_near[f, g]`: footprint gap <= near_dist, same room, not the support.
    `start` = (x, y, yaw) of a free cell with robot_radius clearance. `overflow`: the rules asked for more
    pieces than a capacity holds and some were left out (never written past a capacity)."""

    wall_lo: Float[Arr, "*b w 3"]
    wall_hi: Float[Arr, "*b w 3"]
    wall_rgb: Float[Arr, "*b w 3"]
    wall_mask: Bool[Arr, "*b w"]
    room_lo: Float[Arr, "*b r 2"]
    room_hi: Float[Arr, "*b r 2"]
    room_type: Int[Arr, "*b r"]
    room_floor_rgb: Float[Arr, "*b r 3"]
    room_mask: Bool[Arr, "*b r"]
    door_center: Float[Arr, "*b d 2"]
    door_axis: Int[Arr, "*b d"]          # 0: the door's wall runs along y (door crossed along x), 1: along x
    door_rooms: Int[Arr, "*b d 2"]
    door_mask: Bool[Arr, "*b d"]
    furn_lo: Float[Arr, "*b f 3"]
    furn_hi: Float[Arr, "*b f 3"]
    furn_category: Int[Arr, "*b f"]
    furn_colour: Int[Arr, "*b f"]
    furn_rgb: Float[Arr, "*b f 3"]
    furn_material: Int[Arr, "*b f"]
    furn_shape: Int[Arr, "*b f"]
    furn_size: Int[Arr, "*b f"]
    furn_room: Int[Arr, "*b f"]
    furn_support: Int[Arr, "*b f"]
    furn_near: Bool[Arr, "*b f f"]
    furn_mask: Bool[Arr, "*b f"]
    obj_pos: Float[Arr, "*b o 3"]
    obj_half: Float[Arr, "*b o 3"]
    obj_geom: Int[Arr, "*b o"]
    obj_category: Int[Arr, "*b o"]
    obj_colour: Int[Arr, "*b o"]
    obj_rgb: Float[Arr, "*b o 3"]
    obj_material: Int[Arr, "*b o"]
    obj_shape: Int[Arr, "*b o"]
    obj_size: Int[Arr, "*b o"]
    obj_support: Int[Arr, "*b o"]
    obj_room: Int[Arr, "*b o"]
    obj_near: Bool[Arr, "*b o f"]
    obj_mask: Bool[Arr, "*b o"]
    start: Float[Arr, "*b 3"]
    overflow: Bool[Arr, "*b"]


@dataclasses.dataclass
class HouseDescription:
    """Python-side account of one house for reports. Keys "r3" / "f3" / "o3" name room / furniture /
    object slot 3 of the arrays; relations are (subject key, "on" | "near", furniture key)."""

    seed: int
    rooms: list[str]
    room_types: list[str]
    furniture: list[str]                 # by furniture slot
    objects: dict[int, str]              # by object slot (slots are typed, so not contiguous)
    furniture_room: list[int]
    object_room: dict[int, int]
    relations: list[tuple[str, str, str]]
    dropped: int                     # pieces that found no valid spot (not a capacity overflow)

    def name(self, key: str) -> str:
        table = {"r": self.rooms, "f": self.furniture, "o": self.objects}[key[0]]
        return table[int(key[1:])]

    def lines(self) -> list[str]:
        out = [f"house seed {self.seed}: {len(self.rooms)} rooms, {len(self.furniture)} furniture, "
               f"{len(self.objects)} objects"]
        for r, room in enumerate(self.rooms):
            pieces = [self.furniture[i] for i, k in enumerate(self.furniture_room) if k == r]
            out.append(f"{room}: " + ", ".join(pieces))
        out += [f"  the {self.name(s)} ({s}) is {p} the {self.name(t)} ({t})" for s, p, t in self.relations]
        return out


# ---------------------------------------------------------------------------------------------- grid

def _window(i0, j0, shape, lo, hi, inflate, cs, origin):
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


@functools.lru_cache(maxsize=64)
def _centre_table(o, cs, n):
    return o + (np.arange(n) + 0.5) * cs


def _centres(o, cs, n):
    """Cell-centre coordinates o + (i + 0.5) cs for i < n (cached; grown in powers of two)."""
    return _centre_table(o, cs, max(256, 1 << (n - 1).bit_length()))


def _stamp(grid, i0, j0, lo, hi, inflate, cs, origin):
    w = _window(i0, j0, grid.shape, lo, hi, inflate, cs, origin)
    if w is not None:
        grid[w[0], w[1]] |= w[2]


def _footprints(house: House, objects: bool):
    m = np.asarray(house.wall_mask)
    boxes = [(np.asarray(house.wall_lo)[m, :2], np.asarray(house.wall_hi)[m, :2])]
    m = np.asarray(house.furn_mask)
    boxes.append((np.asarray(house.furn_lo)[m, :2], np.asarray(house.furn_hi)[m, :2]))
    if objects:
        m = np.asarray(house.obj_mask)
        c, h = np.asarray(house.obj_pos)[m, :2], np.asarray(house.obj_half)[m, :2]
        boxes.append((c - h, c + h))
    return np.concatenate([b[0] for b in boxes]), np.concatenate([b[1] for b in boxes])


def occupancy_grid(house: House, cell_size: float = 0.1, origin=(-10.0, -10.0), shape=(200, 200),
                   inflate: float = 0.0, objects: bool = True) -> np.ndarray:
    """Bool [nx, ny] grid (indexed [ix, iy] like `geometry.world_to_cell`): True where a cell's centre
    lies within `inflate` of a wall, furniture or (if `objects`) small-object footprint. Unbatched house."""
    if np.ndim(house.wall_mask) != 1:
        raise ValueError("occupancy_grid takes one house; index a batch first")
    grid = np.zeros(shape, bool)
    for lo, hi in zip(*_footprints(house, objects)):
        _stamp(grid, 0, 0, lo, hi, inflate, cell_size, origin)
    return grid


def sample_start(house: House, rng: np.random.Generator, config: HouseConfig = HouseConfig()):
    """(x, y, yaw) at a random free cell with `robot_radius` clearance in the doorway-connected free space."""
    _, comp = _start_space(house, config)
    if not comp.any():
        raise ValueError("house has no free cell with the robot's clearance")
    ij = np.argwhere(comp)[rng.integers(int(comp.sum()))]
    xy = np.asarray(config.world_origin) + (ij + 0.5) * config.cell_size
    return np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)], np.float32)


def _shape(config):
    return tuple(int(np.ceil(e / config.cell_size)) for e in config.world_extent)


def _start_space(house, config):
    """Free cells (robot_radius clearance) and the component through the first doorway, which the
    generator keeps connected to every room and every piece's approach cells."""
    free = ~occupancy_grid(house, config.cell_size, config.world_origin, _shape(config), config.robot_radius)
    lab, _ = ndimage.label(free, _FOUR)
    if np.asarray(house.door_mask).any():
        key = lab[tuple(_cell(np.asarray(house.door_center)[0], config))]
    else:
        key = np.bincount(lab[lab > 0]).argmax() if (lab > 0).any() else 0
    return free, (lab == key) if key > 0 else np.zeros_like(free)


def _cell(xy, config):
    return np.floor((np.asarray(xy) - np.asarray(config.world_origin)) / config.cell_size).astype(int)


def geom_size(house: House) -> np.ndarray:
    """MuJoCo `size` of each object geom [..., O, 3] from its half-extents: box (hx, hy, hz); sphere
    (r, 0, 0); capsule along z (r, hz - r, 0); ellipsoid (hx, hy, hz)."""
    h, g = np.asarray(house.obj_half), np.asarray(house.obj_geom)[..., None]
    sphere = np.concatenate([h[..., :1], np.zeros_like(h[..., 1:])], -1)
    capsule = np.stack([h[..., 0], h[..., 2] - h[..., 0], np.zeros_like(h[..., 0])], -1)
    return np.where(g == GEOMS.index("sphere"), sphere, np.where(g == GEOMS.index("capsule"), capsule, h))


# ---------------------------------------------------------------------------------------------- generation

def _gap(alo, ahi, blo, bhi):
    """Euclidean gap between axis-aligned rectangles (broadcasting), 0 when they touch or overlap."""
    d = np.maximum(np.maximum(blo - ahi, alo - bhi), 0.0)
    return np.sqrt((d ** 2).sum(-1))


def _overlaps(lo, hi, rects, margin=0.0):
    return any((lo[0] < h[0] + margin) and (l[0] < hi[0] + margin) and (lo[1] < h[1] + margin)
               and (l[1] < hi[1] + margin) for l, h in rects)


class _Room:
    def __init__(self, idx, rtype, lo, hi, config):
        self.idx, self.type, self.lo, self.hi = idx, rtype, np.asarray(lo), np.asarray(hi)
        cs, o = config.cell_size, config.world_origin
        # Window of global cells whose centres are inside the interior; outside counts as blocked, so a
        # path found here is a path on the whole-house grid.
        self.i0, self.j0 = (int(np.ceil((self.lo[k] - o[k]) / cs - 0.5)) for k in range(2))
        i1, j1 = (int(np.floor((self.hi[k] - o[k]) / cs - 0.5)) for k in range(2))
        self.blocked = np.zeros((i1 - self.i0 + 1, j1 - self.j0 + 1), bool)
        self.anchors: list[tuple[int, int]] = []
        self.bands: list = []        # approach bands (`_Builder._band`) of footprints that need one
        self.floor: list[tuple[np.ndarray, np.ndarray]] = []      # floor-standing footprints
        self.furniture: list[int] = []
        self.comp = None


class _Builder:
    def __init__(self, seed, config: HouseConfig):
        self.seed, self.c, self.rng = int(seed), config, np.random.default_rng(seed)
        self.walls, self.doors, self.keep_out, self.rooms = [], [], [], []
        self.furn, self.objs, self.dropped, self.overflow = [], [], 0, False
        self.free_slots = list(config.object_slots)     # per geom kind
        self.tops: dict[int, list] = {}        # furniture slot -> footprints standing on its top

    # ---- layout
    def layout(self):
        c, rng = self.c, self.rng
        n = int(rng.integers(c.min_rooms, c.max_rooms + 1))
        opts = _LATTICES[min(k for k in _LATTICES if k >= n)]
        cols, rows = opts[rng.integers(len(opts))]
        cells, tree = [(int(rng.integers(cols)), int(rng.integers(rows)))], []
        while len(cells) < n:              # random polyomino; its growth edges are the door tree
            a = cells[rng.integers(len(cells))]
            d = [(1, 0), (-1, 0), (0, 1), (0, -1)][rng.integers(4)]
            b = (a[0] + d[0], a[1] + d[1])
            if 0 <= b[0] < cols and 0 <= b[1] < rows and b not in cells:
                cells.append(b)
                tree.append((a, b))
        w = rng.uniform(*c.room_size, cols)
        h = rng.uniform(*c.room_size, rows)
        used_c = sorted({x for x, _ in cells})
        used_r = sorted({y for _, y in cells})
        X = np.concatenate([[0.0], np.cumsum(w)])
        Y = np.concatenate([[0.0], np.cumsum(h)])
        shift = -np.array([(X[used_c[0]] + X[used_c[-1] + 1]) / 2, (Y[used_r[0]] + Y[used_r[-1] + 1]) / 2])
        shift += np.asarray(c.world_origin) + np.asarray(c.world_extent) / 2 + rng.uniform(-0.5, 0.5, 2)
        X, Y = X + shift[0], Y + shift[1]
        types = self._room_types(n)
        # The smallest cell becomes the (first) bathroom, a cheap nod to real floor plans.
        order = sorted(range(n), key=lambda k: w[cells[k][0]] * h[cells[k][1]])
        if "bathroom" in types:
            b = types.index("bathroom")
            types[b], types[order[0]] = types[order[0]], types[b]
        t2 = c.wall_thickness / 2
        for k, (i, j) in enumerate(cells):
            self.rooms.append(_Room(k, types[k], (X[i] + t2, Y[j] + t2), (X[i + 1] - t2, Y[j + 1] - t2), c))
        index = {cell: k for k, cell in enumerate(cells)}
        adj = sorted({tuple(sorted((a, b))) for a in cells for b in cells
                      if abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1})
        tree = {tuple(sorted(e)) for e in tree}
        doors = {e for e in adj if e in tree or rng.random() < c.extra_door_prob}
        # Lattice edges: vertical ones (x = X[i], y in [Y[j], Y[j+1]]) separate cells (i-1, j) and (i, j).
        for axis in (0, 1):
            for i in range(cols + 1 if axis == 0 else cols):
                for j in range(rows if axis == 0 else rows + 1):
                    a = (i - 1, j) if axis == 0 else (i, j - 1)
                    b = (i, j)
                    if a not in index and b not in index:
                        continue
                    e = tuple(sorted((a, b)))
                    self._edge(axis, X, Y, i, j, index[a] if e in doors else None,
                               index[b] if e in doors else None)
        for room in self.rooms:          # the walls' inflation is part of every room's free space
            for lo, hi in self.walls:
                if (lo[:2] > room.hi + c.robot_radius).any() or (hi[:2] < room.lo - c.robot_radius).any():
                    continue
                _stamp(room.blocked, room.i0, room.j0, lo[:2], hi[:2], c.robot_radius, c.cell_size,
                       c.world_origin)

    def _room_types(self, n):
        rng = self.rng
        core = list(rules.CORE_ROOMS)
        if n < len(core):
            rest = core[1:]
            core = [core[0]] + [rest[k] for k in sorted(rng.choice(len(rest), n - 1, replace=False))]
        extra = list(rules.EXTRA_ROOMS)
        p = np.array([rules.EXTRA_ROOMS[t] for t in extra])
        types = core + [extra[k] for k in rng.choice(len(extra), max(n - len(core), 0), p=p / p.sum())]
        return [types[k] for k in rng.permutation(n)]

    def _edge(self, axis, X, Y, i, j, ra, rb):
        c = self.c
        t2, dw = c.wall_thickness / 2, c.door_width
        if axis == 0:
            line, s0, s1 = X[i], Y[j], Y[j + 1]
        else:
            line, s0, s1 = Y[j], X[i], X[i + 1]
        spans = [(s0 - t2, s1 + t2)]
        if ra is not None:
            m = dw / 2 + _ANCHOR
            mid = self.rng.uniform(s0 + m, s1 - m)
            spans = [(s0 - t2, mid - dw / 2), (mid + dw / 2, s1 + t2)]
            centre = (line, mid) if axis == 0 else (mid, line)
            self.doors.append((centre, axis, (ra, rb)))
            lo = np.array([line - _KEEP_OUT, mid - dw / 2])
            hi = np.array([line + _KEEP_OUT, mid + dw / 2])
            self.keep_out.append((lo, hi) if axis == 0 else (lo[::-1], hi[::-1]))
            for r, sign in ((ra, -1), (rb, 1)):
                p = np.array([line + sign * _ANCHOR, mid])
                p = p if axis == 0 else p[::-1]
                room = self.rooms[r]
                ij = _cell(p, c)
                self.rooms[r].anchors.append((ij[0] - room.i0, ij[1] - room.j0))
        for a, b in spans:
            lo = [line - t2, a, 0.0] if axis == 0 else [a, line - t2, 0.0]
            hi = [line + t2, b, c.wall_height] if axis == 0 else [b, line + t2, c.wall_height]
            self.walls.append((np.array(lo), np.array(hi)))

    # ---- checks
    def _room_ok(self, room, extra=None, target=None):
        """Would the room stay valid with `extra` (a floor footprint) added and `target` needing approach?"""
        c = self.c
        blocked = room.blocked.copy()
        if extra is not None:
            _stamp(blocked, room.i0, room.j0, *extra, c.robot_radius, c.cell_size, c.world_origin)
        lab, _ = ndimage.label(~blocked, _FOUR)
        keys = {lab[a] for a in room.anchors}
        if len(keys) != 1 or 0 in keys:
            return False
        comp = lab == keys.pop()
        bands = room.bands + ([self._band(room, *target)] if target is not None else [])
        return all(b is not None and (comp[b[0], b[1]] & b[2]).any() for b in bands)

    def _band(self, room, lo, hi):
        """Cells of the room window within approach_dist of a footprint (cached per target)."""
        c = self.c
        return _window(room.i0, room.j0, room.blocked.shape, lo, hi, c.approach_dist, c.cell_size,
                       c.world_origin)

    def _target(self, room, lo, hi):
        room.bands.append(self._band(room, lo, hi))

    def _inside(self, room, lo, hi):
        return (lo >= room.lo + 0.01).all() and (hi <= room.hi - 0.01).all()

    def _floor_ok(self, room, lo, hi):
        return (self._inside(room, lo, hi) and not _overlaps(lo, hi, room.floor, 0.01)
                and not _overlaps(lo, hi, self.keep_out) and self._room_ok(room, (lo, hi), (lo, hi)))

    def _add_floor(self, room, lo, hi):
        c = self.c
        _stamp(room.blocked, room.i0, room.j0, lo, hi, c.robot_radius, c.cell_size, c.world_origin)
        room.floor.append((lo, hi))
        self._target(room, lo, hi)

    # ---- attributes
    def _look(self, look: rules.Look):
        r = self.rng.random(5)
        colour = look.colours[int(r[0] * len(look.colours))]
        material = look.materials[int(r[1] * len(look.materials))]
        noise = self.c.colour_noise * (2 * r[2:] - 1)
        rgb = np.clip(np.asarray(rules.SRGB[colour]) + noise, 0, 1)
        return lexicon.COLOURS.index(colour), lexicon.MATERIALS.index(material), rgb

    def _scale(self, ranges):
        """Dimensions from one scale u (plus +-0.15 per-axis jitter) and the size class it gives."""
        r = self.rng.random(len(ranges) + 1)
        u = float(r[0])
        dims = [a + min(max(u + 0.3 * (float(t) - 0.5), 0.0), 1.0) * (b - a) for (a, b), t in zip(ranges, r[1:])]
        return np.array(dims), min(int(u * 3), 2)

    # ---- furniture
    def furnish(self):
        for room in self.rooms:
            for rule in rules.ROOM_FURNITURE[room.type]:
                if self.rng.random() >= rule.p:
                    continue
                for _ in range(int(self.rng.integers(rule.lo, rule.hi + 1))):
                    if len(self.furn) >= self.c.max_furniture:
                        self.overflow = True
                        break
                    self._place_furniture(room, rule)

    def _place_furniture(self, room, rule):
        kind = rules.FURNITURE[rule.category]
        where, _, ref = rule.where.partition(":")
        refs = [f for f in room.furniture if self.furn[f]["category"] == ref]
        if ref and not refs:
            return
        rng = self.rng
        for _ in range(self.c.tries):
            (w, d, h), size = self._scale((kind.w, kind.d, kind.h))
            z0, support = 0.0, -1
            if where == "wall":
                side = int(rng.integers(4))          # back against the -x, +x, -y, +y wall
                ext = np.array([d, w]) if side < 2 else np.array([w, d])
                ax = side // 2                       # axis perpendicular to the wall
                lo = np.empty(2)
                lo[ax] = room.lo[ax] + 0.02 if side % 2 == 0 else room.hi[ax] - 0.02 - ext[ax]
                lo[1 - ax] = rng.uniform(room.lo[1 - ax], room.hi[1 - ax] - ext[1 - ax])
            elif where == "center":
                ext = np.array([w, d]) if rng.random() < 0.5 else np.array([d, w])
                m = 2 * self.c.robot_radius + 0.15
                if (room.hi - room.lo - 2 * m < ext).any():
                    continue
                lo = rng.uniform(room.lo + m, room.hi - m - ext)
            elif where == "near":
                t = self.furn[refs[rng.integers(len(refs))]]
                lo, ext = self._beside(t["lo"][:2], t["hi"][:2], w, d, rng.uniform(0.05, 0.2))
            else:                                    # "on"
                sup = refs[rng.integers(len(refs))]
                t = self.furn[sup]
                tl, th = t["lo"][:2], t["hi"][:2]
                ax = int(np.argmax(th - tl))
                ext = np.empty(2)
                ext[ax], ext[1 - ax] = w, d
                if (ext > th - tl - 0.02).any():
                    continue
                lo = tl + 0.01 + rng.random(2) * (th - tl - ext - 0.02)
                z0, support = t["hi"][2], sup
            hi = lo + ext
            if support >= 0:
                top = self.tops.setdefault(support, [])
                if _overlaps(lo, hi, top, 0.01) or not self._room_ok(room, target=(lo, hi)):
                    continue
                top.append((lo, hi))
                self._target(room, lo, hi)
            else:
                if not self._floor_ok(room, lo, hi):
                    continue
                self._add_floor(room, lo, hi)
            colour, material, rgb = self._look(kind.look)
            shape = ("tall" if h >= 1.5 else "square" if max(ext) / min(ext) <= 1.25 else "rectangular")
            self.furn.append(dict(category=rule.category, lo=np.array([lo[0], lo[1], z0]),
                                  hi=np.array([hi[0], hi[1], z0 + h]), colour=colour, material=material,
                                  rgb=rgb, shape=lexicon.SHAPES.index(shape), size=size, room=room.idx,
                                  support=support))
            room.furniture.append(len(self.furn) - 1)
            return
        self.dropped += 1

    def _beside(self, tlo, thi, w, d, gap):
        """A (w x d) footprint touching a random side of [tlo, thi] at `gap`, w along that side."""
        rng = self.rng
        side = int(rng.integers(4))
        ax = side // 2
        ext = np.empty(2)
        ext[ax], ext[1 - ax] = d, w
        lo = np.empty(2)
        lo[ax] = tlo[ax] - gap - ext[ax] if side % 2 == 0 else thi[ax] + gap
        c = rng.uniform(tlo[1 - ax], thi[1 - ax])
        lo[1 - ax] = c - ext[1 - ax] / 2
        return lo, ext

    # ---- objects
    def populate(self):
        rng, c = self.rng, self.c
        requests = []
        for room in self.rooms:
            for put in rules.ROOM_OBJECTS[room.type]:
                for _ in range(int(rng.integers(put.lo, put.hi + 1))):
                    if rng.random() < c.out_of_place and len(self.rooms) > 1:
                        other = [r for r in self.rooms if r.idx != room.idx]
                        requests.append((put.category, other[rng.integers(len(other))].idx, None))
                    else:
                        requests.append((put.category, room.idx, put.on))
        # Random order, so that if a slot kind runs out the objects left out are a uniform subset.
        # Floor objects first (they change the free space), then objects on furniture.
        floor, rest = [], []
        for k in rng.permutation(len(requests)):
            cat, r, on = requests[k]
            if on is not None and "floor" in on and rng.random() < 1 / len(on):
                floor.append((cat, r, ("floor",)))
            else:
                rest.append((cat, r, on))
        for cat, r, on in floor + rest:
            room = self.rooms[r]
            if on is None:                            # out of place: any surface of that room
                on = tuple(sorted({self.furn[f]["category"] for f in room.furniture
                                   if rules.FURNITURE[self.furn[f]["category"]].surface})) or ("floor",)
            elif on != ("floor",):
                on = tuple(s for s in on if s != "floor")
            self._place_object(cat, room, on)

    def _place_object(self, cat, room, on):
        rng, kind = self.rng, rules.OBJECTS[cat]
        to_floor = on == ("floor",)
        sups = [f for f in room.furniture if self.furn[f]["category"] in on
                and rules.FURNITURE[self.furn[f]["category"]].surface]
        if (to_floor and not room.floor) or (not to_floor and not sups):
            self.dropped += 1
            return
        forms = [f for f in kind.forms if self.free_slots[GEOMS.index(f[0])] > 0]
        if not forms:
            self.overflow = True
            return
        geom, shape = forms[rng.integers(len(forms))]
        for _ in range(self.c.tries):
            half, size = self._scale(kind.half)
            if geom == "sphere":
                half[:] = half[0]
            elif geom == "capsule":
                half[1] = half[0]
                half[2] = max(half[2], half[0] + 0.005)
            if to_floor:
                t = room.floor[rng.integers(len(room.floor))]
                lo, ext = self._beside(t[0], t[1], 2 * half[0], 2 * half[1], rng.uniform(0.02, 0.15))
                half[:2] = ext / 2
                hi = lo + ext
                if not self._floor_ok(room, lo, hi):
                    continue
                self._add_floor(room, lo, hi)
                room.comp = None
                z, support = 0.0, -1
            else:
                support = sups[rng.integers(len(sups))]
                f = self.furn[support]
                tl, th = f["lo"][:2], f["hi"][:2]
                if (2 * half[:2] > th - tl - 0.02).any():
                    continue
                lo = tl + 0.01 + rng.random(2) * (th - tl - 2 * half[:2] - 0.02)
                hi = lo + 2 * half[:2]
                top = self.tops.setdefault(support, [])
                if _overlaps(lo, hi, top, 0.01) or not self._approach(room, lo, hi):
                    continue
                top.append((lo, hi))
                self._target(room, lo, hi)           # later floor objects must keep it reachable
                z = f["hi"][2]
            colour, material, rgb = self._look(kind.look)
            pos = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, z + half[2]])
            g = GEOMS.index(geom)
            slot = sum(self.c.object_slots[:g]) + self.c.object_slots[g] - self.free_slots[g]
            self.free_slots[g] -= 1
            self.objs.append(dict(category=cat, pos=pos, slot=slot,
                                  half=half.copy(), colour=colour, material=material,
                                  rgb=rgb, shape=lexicon.SHAPES.index(shape), size=size, room=room.idx,
                                  support=support))
            return
        self.dropped += 1

    def _comp(self, room):
        """The room's free cells connected to its doorways (cached until a floor object is added)."""
        if room.comp is None:
            lab, _ = ndimage.label(~room.blocked, _FOUR)
            room.comp = lab == lab[room.anchors[0]]
        return room.comp

    def _approach(self, room, lo, hi):
        self._comp(room)
        b = self._band(room, lo, hi)
        return b is not None and bool((room.comp[b[0], b[1]] & b[2]).any())

    # ---- output
    def build(self) -> tuple[House, HouseDescription]:
        c = self.c
        W, R, D, F, O = c.max_walls, c.max_rooms, c.max_doors, c.max_furniture, c.max_objects

        def pad(rows, cap, width=None, dtype=np.float32, fill=0, at=None):
            shape = (cap,) if width is None else (cap, width)
            out = np.full(shape, fill, dtype)
            if rows:
                out[np.arange(len(rows)) if at is None else at] = np.asarray(rows, dtype)
            return out

        def mask(n, cap):
            return np.arange(cap) < n

        wall_rgb = np.clip(np.asarray(rules.SRGB[("white", "beige", "grey")[self.rng.integers(3)]])
                           + self.rng.uniform(-c.colour_noise, c.colour_noise, 3), 0, 1)
        floor_rgb = [np.clip(np.asarray(rules.SRGB[("brown", "beige", "grey", "white")[self.rng.integers(4)]])
                             + self.rng.uniform(-c.colour_noise, c.colour_noise, 3), 0, 1) for _ in self.rooms]
        fl = pad([f["lo"] for f in self.furn], F, 3)
        fh = pad([f["hi"] for f in self.furn], F, 3)
        froom = pad([f["room"] for f in self.furn], F, None, np.int32, -1)
        fsup = pad([f["support"] for f in self.furn], F, None, np.int32, -1)
        fm = mask(len(self.furn), F)
        slots = np.array([o["slot"] for o in self.objs], np.int64)

        def opad(key, width=None, dtype=np.float32, fill=0, fn=lambda v: v):
            return pad([fn(o[key]) for o in self.objs], O, width, dtype, fill, slots)

        op, oh = opad("pos", 3), opad("half", 3)
        oroom, osup = opad("room", None, np.int32, -1), opad("support", None, np.int32, -1)
        om = np.zeros(O, bool)
        om[slots] = True
        same = froom[:, None] == froom[None, :]
        furn_near = (_gap(fl[:, None, :2], fh[:, None, :2], fl[None, :, :2], fh[None, :, :2]) <= c.near_dist)
        furn_near &= same
        furn_near &= fm[:, None] & fm[None, :] & ~np.eye(F, dtype=bool)
        furn_near &= (fsup[:, None] != np.arange(F)[None]) & (fsup[None, :] != np.arange(F)[:, None])
        obj_near = (_gap((op - oh)[:, None, :2], (op + oh)[:, None, :2], fl[None, :, :2], fh[None, :, :2])
                    <= c.near_dist) & (oroom[:, None] == froom[None, :])
        obj_near &= om[:, None] & fm[None, :] & (osup[:, None] != np.arange(F)[None])
        cat = vocabulary.category_id
        house = House(
            wall_lo=pad([w[0] for w in self.walls], W, 3), wall_hi=pad([w[1] for w in self.walls], W, 3),
            wall_rgb=np.tile(wall_rgb.astype(np.float32), (W, 1)), wall_mask=mask(len(self.walls), W),
            room_lo=pad([r.lo for r in self.rooms], R, 2), room_hi=pad([r.hi for r in self.rooms], R, 2),
            room_type=pad([ROOM_TYPES.index(r.type) for r in self.rooms], R, None, np.int32, -1),
            room_floor_rgb=pad(floor_rgb, R, 3), room_mask=mask(len(self.rooms), R),
            door_center=pad([d[0] for d in self.doors], D, 2),
            door_axis=pad([d[1] for d in self.doors], D, None, np.int32, -1),
            door_rooms=pad([d[2] for d in self.doors], D, 2, np.int32, -1), door_mask=mask(len(self.doors), D),
            furn_lo=fl, furn_hi=fh,
            furn_category=pad([cat(f["category"]) for f in self.furn], F, None, np.int32, -1),
            furn_colour=pad([f["colour"] for f in self.furn], F, None, np.int32, -1),
            furn_rgb=pad([f["rgb"] for f in self.furn], F, 3),
            furn_material=pad([f["material"] for f in self.furn], F, None, np.int32, -1),
            furn_shape=pad([f["shape"] for f in self.furn], F, None, np.int32, -1),
            furn_size=pad([f["size"] for f in self.furn], F, None, np.int32, -1),
            furn_room=froom, furn_support=fsup, furn_near=furn_near, furn_mask=fm,
            obj_pos=op, obj_half=oh, obj_geom=c.object_layout,
            obj_category=opad("category", None, np.int32, -1, cat),
            obj_colour=opad("colour", None, np.int32, -1), obj_rgb=opad("rgb", 3),
            obj_material=opad("material", None, np.int32, -1), obj_shape=opad("shape", None, np.int32, -1),
            obj_size=opad("size", None, np.int32, -1),
            obj_support=osup, obj_room=oroom, obj_near=obj_near, obj_mask=om,
            start=np.zeros(3, np.float32), overflow=np.bool_(self.overflow))
        house = house.replace(start=self._start())
        return house, self._describe(house)

    def _start(self):
        """A start pose: a uniform room, then a uniform cell of its doorway-connected free space (a part
        of the whole-house one, see `_Room`), without a full-grid pass."""
        c, rng = self.c, self.rng
        room = self.rooms[rng.integers(len(self.rooms))]
        comp = self._comp(room)
        ij = np.argwhere(comp)[rng.integers(int(comp.sum()))] + (room.i0, room.j0)
        xy = np.asarray(c.world_origin) + (ij + 0.5) * c.cell_size
        return np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)], np.float32)

    def _describe(self, house):
        counts: dict[str, int] = {}
        names = []
        for r in self.rooms:
            counts[r.type] = counts.get(r.type, 0) + 1
            names.append(r.type.replace("_", " ") + (f" {counts[r.type]}" if counts[r.type] > 1 else ""))
        # Number repeated room types from 1 once a second one appears.
        for t, n in counts.items():
            if n > 1:
                first = next(k for k, r in enumerate(self.rooms) if r.type == t)
                names[first] += " 1"

        def phrase(d):
            words = lexicon.COLOURS[d["colour"]], lexicon.MATERIALS[d["material"]], d["category"].replace("_", " ")
            return " ".join(words)

        rel = []
        for i, f in enumerate(self.furn):
            if f["support"] >= 0:
                rel.append((f"f{i}", "on", f"f{f['support']}"))
        rel += [(f"f{i}", "near", f"f{j}") for i, j in np.argwhere(np.asarray(house.furn_near))]
        for o in self.objs:
            if o["support"] >= 0:
                rel.append((f"o{o['slot']}", "on", f"f{o['support']}"))
        rel += [(f"o{i}", "near", f"f{j}") for i, j in np.argwhere(np.asarray(house.obj_near))]
        return HouseDescription(seed=self.seed, rooms=names, room_types=[r.type for r in self.rooms],
                                furniture=[phrase(f) for f in self.furn],
                                objects={o["slot"]: phrase(o) for o in self.objs},
                                furniture_room=[f["room"] for f in self.furn],
                                object_room={o["slot"]: o["room"] for o in self.objs}, relations=rel,
                                dropped=self.dropped)


def generate(seed: int, config: HouseConfig = HouseConfig()) -> tuple[House, HouseDescription]:
    """One house from `np.random.default_rng(seed)`: same seed and config, same arrays."""
    b = _Builder(seed, config)
    b.layout()
    b.furnish()
    b.populate()
    return b.build()


def generate_batch(seeds, config: HouseConfig = HouseConfig()) -> tuple[House, list[HouseDescription]]:
    """Houses for `seeds`, stacked along a leading batch axis (equal to per-seed `generate`)."""
    out = [generate(int(s), config) for s in seeds]
    if not out:
        raise ValueError("generate_batch needs at least one seed")
    return jax.tree.map(lambda *x: np.stack(x), *[h for h, _ in out]), [d for _, d in out]
