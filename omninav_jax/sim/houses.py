"""Procedural houses: seeded NumPy generation of rooms, walls with doorways, furniture and small objects.

A house is, by `HouseConfig.layout`, a lattice of up to 3 x 3 rectangular rooms (3-5 m a side; "lattice",
the default) joined by doorways along a random spanning tree of the lattice (plus a few extra doors), or a
corridor plan (`house_plan`; "corridor", `HouseConfig.corridor()`): 1-3 hallways with up to 20 rooms of
1-2 cells beside them, MP3D-like in size (docs/houses.md). Either is furnished by the room-type tables of `house_rules`
(written by hand, separate from the agent's co-occurrence prior; see there), with noise: random counts,
attribute draws per category, and ~10% of small objects put in a room / on furniture where the rules
would not put them.

Everything is an axis-aligned box or a yaw-free primitive, so that one template MJCF with a fixed pool of
geoms can show any house by writing geom sizes, positions and colours (walls, floors, furniture: boxes;
small objects: box / sphere / capsule / ellipsoid, the mocap bodies; a geom's type is static in MJX, so
object slots are typed by kind, `HouseConfig.object_slots`). Output: a `House` pytree of padded NumPy
arrays with static capacities from `HouseConfig`, and a `house_contents.HouseDescription` for reports.

`generate` runs the stages on one generator: `house_layout.Layout` (rooms, walls, doorways and each room's
free-space grid), `house_contents.Contents` (furniture, then objects), then the arrays here (`_assemble`);
footprints and grid cells are `house_grid`'s.

Validity is built in, not filtered after the fact: every floor-standing piece is accepted only if, on the
0.1 m grid inflated by the robot radius, the room's doorways stay connected and every piece in the room
keeps a free approach cell within `approach_dist`; doorways have keep-out zones. The tests check the
result on the whole-house grid independently.

Attribute ids (`*_colour`, `*_material`, `*_shape`, `*_size`) index the per-kind tuples of
`text/lexicon.py` (COLOURS, MATERIALS, SHAPES, SIZES), not the flat attribute vector.
"""
from __future__ import annotations

import dataclasses

import jax
import numpy as np
from flax import struct
from jaxtyping import Bool, Float, Int
from scipy import ndimage

from ..text import vocabulary
from . import house_grid as grid
from . import house_rules as rules
from .house_contents import Contents, HouseDescription
from . import house_plan
from .house_layout import ANCHOR, LATTICES, Layout

Arr = np.ndarray | jax.Array
ROOM_TYPES = rules.ROOM_TYPES
LAYOUTS = ("lattice", "corridor")
GEOMS = rules.GEOMS


@dataclasses.dataclass(frozen=True)
class HouseConfig:
    """Static capacities and generation constants (hashable: fine as a jit static argument).

    robot_radius: clearance inflated around walls / furniture on the grid. The Go2 base is 0.70 x 0.31 m;
      0.35 m (its half length) lets it pass a 1 m door lengthwise and is the start clearance.
    approach_dist: every piece of furniture / object keeps a reachable free cell this close (ObjectNav
      success is 1 m; the arm reaches ~0.6 m past the base edge).
    layout: "lattice" (up to 9 rooms, the default: every existing config) or "corridor" (3-20 rooms,
      corridors included; `corridor()` is its preset). room_size is a lattice cell's side in both (a corridor
      house's room is 1-2 cells), corridor_width a corridor's side across. max_walls / max_doors must hold
      the largest plan the layout can draw for max_rooms (checked here; `corridor()` sizes them).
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

    layout: str = "lattice"           # "lattice" (up to 3 x 3 rooms) or "corridor" (`house_plan`)
    corridor_width: tuple[float, float] = (1.4, 2.0)     # m, a corridor's side across (layout "corridor")

    def __post_init__(self):
        for f in ("min_rooms", "max_rooms", "max_walls", "max_doors", "max_furniture", "tries"):
            v = getattr(self, f)
            if not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"HouseConfig.{f} must be a positive int, got {v!r}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"HouseConfig.layout must be one of {'|'.join(LAYOUTS)}, got {self.layout!r}")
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
        if not (self.door_width + 2 * ANCHOR + 2 * self.wall_thickness <= lo <= hi):
            raise ValueError(f"HouseConfig.room_size {self.room_size} must be ordered with lo >= "
                             f"{self.door_width + 2 * ANCHOR + 2 * self.wall_thickness:.2f} (door + margins)")
        if min(self.wall_thickness, self.wall_height, self.cell_size, self.robot_radius) <= 0:
            raise ValueError("HouseConfig wall_thickness, wall_height, cell_size, robot_radius must be > 0")
        if not (0 <= self.out_of_place <= 1 and 0 <= self.extra_door_prob <= 1 and self.colour_noise >= 0):
            raise ValueError("HouseConfig probabilities must be in [0, 1] and colour_noise >= 0")
        need = self._lattice_needs() if self.layout == "lattice" else self._corridor_needs()
        need |= {"max_furniture": self.max_rooms * max(rules.required_furniture(t) for t in ROOM_TYPES),
                 "max_objects": self.max_rooms * max(rules.required_objects(t) for t in ROOM_TYPES)}
        for f, n in need.items():
            if getattr(self, f) < n:
                name = "sum(object_slots)" if f == "max_objects" else f
                raise ValueError(f"HouseConfig.{name} = {getattr(self, f)} is too small for {self.max_rooms} "
                                 f"{self.layout} rooms: the rules need at least {n}")

    def _lattice_needs(self) -> dict:
        """Checks of the lattice layout; the wall / door capacities its largest lattice needs."""
        if self.min_rooms < 2 or self.max_rooms > 9 or self.min_rooms > self.max_rooms:
            raise ValueError(f"HouseConfig needs 2 <= min_rooms <= max_rooms <= 9 (a 3 x 3 lattice), got "
                             f"{self.min_rooms}..{self.max_rooms}")
        side = 3 * self.room_size[1] + self.wall_thickness + 2.0      # the widest lattice, centred with 1 m jitter
        if side > min(self.world_extent):
            raise ValueError(f"HouseConfig: a 3 x {self.room_size[1]} m house does not fit the world box "
                             f"{self.world_extent}")
        c, r = self.lattice_max
        return {"max_walls": c * (r + 1) + r * (c + 1) + c * (r - 1) + r * (c - 1),
                "max_doors": c * (r - 1) + r * (c - 1)}

    def _corridor_needs(self) -> dict:
        """Checks of the corridor layout; the wall / door capacities its largest plans need."""
        lo, hi = house_plan.MIN_ROOMS, house_plan.MAX_ROOMS
        if not lo <= self.min_rooms <= self.max_rooms <= hi:
            raise ValueError(f"HouseConfig needs {lo} <= min_rooms <= max_rooms <= {hi} for corridor houses, "
                             f"got {self.min_rooms}..{self.max_rooms}")
        cw = max(self.door_width + self.wall_thickness,
                 ANCHOR + self.wall_thickness / 2 + self.robot_radius + self.cell_size)
        if not cw <= self.corridor_width[0] <= self.corridor_width[1]:
            raise ValueError(f"HouseConfig.corridor_width {self.corridor_width} must be ordered with lo >= "
                             f"{cw:.2f} (a door, and a doorway's anchor clear of the walls)")
        b = house_plan.bounds(self.min_rooms, self.max_rooms, self.room_size[1], self.corridor_width[1])
        size = np.asarray(b["extent"]) + self.wall_thickness + 1.0      # centred with 1 m jitter
        if (size > np.asarray(self.world_extent)).any():
            raise ValueError(f"HouseConfig: corridor houses up to {size[0]:.1f} x {size[1]:.1f} m do not fit "
                             f"the world box {self.world_extent} (HouseConfig.corridor()'s preset does)")
        return {"max_walls": b["max_walls"], "max_doors": b["max_doors"]}

    @classmethod
    def corridor(cls, **changes) -> HouseConfig:
        """The corridor-house preset `CORRIDOR` with `changes`; max_walls / max_doors, unless changed, are
        what the plans of min_rooms..max_rooms need (`house_plan.bounds`)."""
        kw = CORRIDOR | changes
        if house_plan.MIN_ROOMS <= kw["min_rooms"] <= kw["max_rooms"] <= house_plan.MAX_ROOMS:   # else: an error
            b = house_plan.bounds(kw["min_rooms"], kw["max_rooms"], max(kw["room_size"]),
                                  max(kw.get("corridor_width", cls.corridor_width)))
            kw.setdefault("max_walls", b["max_walls"])
            kw.setdefault("max_doors", b["max_doors"])
        return cls(**kw)

    @property
    def max_objects(self) -> int:
        return int(sum(self.object_slots))

    @property
    def object_layout(self) -> np.ndarray:
        """[max_objects] geom kind (index into GEOMS) of every object slot: the same for every house."""
        return np.repeat(np.arange(len(GEOMS), dtype=np.int32), self.object_slots)

    @property
    def lattice_max(self) -> tuple[int, int]:
        """(cols, rows) of the largest lattice a house of max_rooms rooms may use."""
        k = min(k for k in LATTICES if k >= self.max_rooms)
        return max(LATTICES[k], key=lambda cr: cr[0] * cr[1])

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(nx, ny) cells of the whole-house grid: the world box at cell_size."""
        return tuple(int(np.ceil(e / self.cell_size)) for e in self.world_extent)


# Corridor houses (`HouseConfig.corridor()`): 8-15 rooms (corridors included) of 2.8-4 m cells, some two
# cells, few extra doors (0.1: with more, small bedrooms lose their bed to the doorways' keep-out zones), in
# a 30 x 30 m world box centred on the origin (the agent's MemoryConfig must cover the same box: world_origin
# (-15, -15, z0), world_extent (30, 30, h)); furniture / object capacities above the most that 400 houses
# asked for (experiments/houses.py; docs/houses.md).
CORRIDOR = dict(layout="corridor", min_rooms=8, max_rooms=15, room_size=(2.8, 4.0), extra_door_prob=0.1,
                max_furniture=96, object_slots=(72, 8, 48, 32), world_origin=(-15.0, -15.0),
                world_extent=(30.0, 30.0))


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


# ---------------------------------------------------------------------------------------------- grid

def _footprints(house: House, objects: bool, furniture: bool = True):
    m = np.asarray(house.wall_mask)
    boxes = [(np.asarray(house.wall_lo)[m, :2], np.asarray(house.wall_hi)[m, :2])]
    if furniture:
        m = np.asarray(house.furn_mask)
        boxes.append((np.asarray(house.furn_lo)[m, :2], np.asarray(house.furn_hi)[m, :2]))
    if objects:
        m = np.asarray(house.obj_mask)
        c, h = np.asarray(house.obj_pos)[m, :2], np.asarray(house.obj_half)[m, :2]
        boxes.append((c - h, c + h))
    return np.concatenate([b[0] for b in boxes]), np.concatenate([b[1] for b in boxes])


def occupancy_grid(house: House, cell_size: float = 0.1, origin=(-10.0, -10.0), shape=(200, 200),
                   inflate: float = 0.0, objects: bool = True, furniture: bool = True) -> np.ndarray:
    """Bool [nx, ny] grid (indexed [ix, iy] like `geometry.world_to_cell`): True where a cell's centre
    lies within `inflate` of a wall, (if `furniture`) furniture or (if `objects`) small-object footprint.
    Unbatched house."""
    if np.ndim(house.wall_mask) != 1:
        raise ValueError("occupancy_grid takes one house; index a batch first")
    occ = np.zeros(shape, bool)
    for lo, hi in zip(*_footprints(house, objects, furniture)):
        grid.stamp(occ, 0, 0, lo, hi, inflate, cell_size, origin)
    return occ


def free_space(house: House, config: HouseConfig = HouseConfig()) -> np.ndarray:
    """Bool `config.grid_shape` grid: the cells the robot may stand on, robot_radius clear of every wall,
    piece of furniture and object (`occupancy_grid` inverted). Unbatched house."""
    return ~occupancy_grid(house, config.cell_size, config.world_origin, config.grid_shape, config.robot_radius)


def sample_start(house: House, rng: np.random.Generator, config: HouseConfig = HouseConfig()):
    """(x, y, yaw) at a random free cell with `robot_radius` clearance in the doorway-connected free space."""
    comp = _start_space(house, config)
    if not comp.any():
        raise ValueError("house has no free cell with the robot's clearance")
    ij = np.argwhere(comp)[rng.integers(int(comp.sum()))]
    xy = np.asarray(config.world_origin) + (ij + 0.5) * config.cell_size
    return np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)], np.float32)


def _start_space(house, config):
    """The component of `free_space` through the first doorway, which the generator keeps connected to
    every room and every piece's approach cells (no doorway: the largest component)."""
    free = free_space(house, config)
    lab, _ = ndimage.label(free, grid.FOUR)
    if np.asarray(house.door_mask).any():
        key = lab[tuple(grid.cell(np.asarray(house.door_center)[0], config.world_origin, config.cell_size))]
    else:
        key = np.bincount(lab[lab > 0]).argmax() if (lab > 0).any() else 0
    return (lab == key) if key > 0 else np.zeros_like(free)


def geom_size(house: House) -> np.ndarray:
    """MuJoCo `size` of each object geom [..., O, 3] from its half-extents: box (hx, hy, hz); sphere
    (r, 0, 0); capsule along z (r, hz - r, 0); ellipsoid (hx, hy, hz)."""
    h, g = np.asarray(house.obj_half), np.asarray(house.obj_geom)[..., None]
    sphere = np.concatenate([h[..., :1], np.zeros_like(h[..., 1:])], -1)
    capsule = np.stack([h[..., 0], h[..., 2] - h[..., 0], np.zeros_like(h[..., 0])], -1)
    return np.where(g == GEOMS.index("sphere"), sphere, np.where(g == GEOMS.index("capsule"), capsule, h))


# ---------------------------------------------------------------------------------------------- generation

def _pad(rows, cap, width=None, dtype=np.float32, fill=0, at=None):
    """[cap] (or [cap, width]) of `fill` with `rows` written at rows 0..n-1 (or at the rows `at`)."""
    shape = (cap,) if width is None else (cap, width)
    out = np.full(shape, fill, dtype)
    if rows:
        out[np.arange(len(rows)) if at is None else at] = np.asarray(rows, dtype)
    return out


def _mask(n, cap):
    """[cap] bool: the first n slots used."""
    return np.arange(cap) < n


def _assemble(layout: Layout, contents: Contents, config: HouseConfig) -> House:
    """The House arrays of a layout and its contents: padded to the capacities, masked, with the "near"
    relations; the wall / floor colours and then the start pose are drawn from the generator here."""
    c = config
    W, R, D, F, O = c.max_walls, c.max_rooms, c.max_doors, c.max_furniture, c.max_objects
    furn, objs = contents.furn, contents.objs
    wall_rgb, floor_rgb = layout.colours()
    fl = _pad([f["lo"] for f in furn], F, 3)
    fh = _pad([f["hi"] for f in furn], F, 3)
    froom = _pad([f["room"] for f in furn], F, None, np.int32, -1)
    fsup = _pad([f["support"] for f in furn], F, None, np.int32, -1)
    fm = _mask(len(furn), F)
    slots = np.array([o["slot"] for o in objs], np.int64)

    def opad(key, width=None, dtype=np.float32, fill=0, fn=lambda v: v):
        return _pad([fn(o[key]) for o in objs], O, width, dtype, fill, slots)

    op, oh = opad("pos", 3), opad("half", 3)
    oroom, osup = opad("room", None, np.int32, -1), opad("support", None, np.int32, -1)
    om = np.zeros(O, bool)
    om[slots] = True
    same = froom[:, None] == froom[None, :]
    furn_near = (grid.gap(fl[:, None, :2], fh[:, None, :2], fl[None, :, :2], fh[None, :, :2]) <= c.near_dist)
    furn_near &= same
    furn_near &= fm[:, None] & fm[None, :] & ~np.eye(F, dtype=bool)
    furn_near &= (fsup[:, None] != np.arange(F)[None]) & (fsup[None, :] != np.arange(F)[:, None])
    obj_near = (grid.gap((op - oh)[:, None, :2], (op + oh)[:, None, :2], fl[None, :, :2], fh[None, :, :2])
                <= c.near_dist) & (oroom[:, None] == froom[None, :])
    obj_near &= om[:, None] & fm[None, :] & (osup[:, None] != np.arange(F)[None])
    cat = vocabulary.category_id
    house = House(
        wall_lo=_pad([w[0] for w in layout.walls], W, 3), wall_hi=_pad([w[1] for w in layout.walls], W, 3),
        wall_rgb=np.tile(wall_rgb.astype(np.float32), (W, 1)), wall_mask=_mask(len(layout.walls), W),
        room_lo=_pad([r.lo for r in layout.rooms], R, 2), room_hi=_pad([r.hi for r in layout.rooms], R, 2),
        room_type=_pad([ROOM_TYPES.index(r.type) for r in layout.rooms], R, None, np.int32, -1),
        room_floor_rgb=_pad(floor_rgb, R, 3), room_mask=_mask(len(layout.rooms), R),
        door_center=_pad([d[0] for d in layout.doors], D, 2),
        door_axis=_pad([d[1] for d in layout.doors], D, None, np.int32, -1),
        door_rooms=_pad([d[2] for d in layout.doors], D, 2, np.int32, -1), door_mask=_mask(len(layout.doors), D),
        furn_lo=fl, furn_hi=fh,
        furn_category=_pad([cat(f["category"]) for f in furn], F, None, np.int32, -1),
        furn_colour=_pad([f["colour"] for f in furn], F, None, np.int32, -1),
        furn_rgb=_pad([f["rgb"] for f in furn], F, 3),
        furn_material=_pad([f["material"] for f in furn], F, None, np.int32, -1),
        furn_shape=_pad([f["shape"] for f in furn], F, None, np.int32, -1),
        furn_size=_pad([f["size"] for f in furn], F, None, np.int32, -1),
        furn_room=froom, furn_support=fsup, furn_near=furn_near, furn_mask=fm,
        obj_pos=op, obj_half=oh, obj_geom=c.object_layout,
        obj_category=opad("category", None, np.int32, -1, cat),
        obj_colour=opad("colour", None, np.int32, -1), obj_rgb=opad("rgb", 3),
        obj_material=opad("material", None, np.int32, -1), obj_shape=opad("shape", None, np.int32, -1),
        obj_size=opad("size", None, np.int32, -1),
        obj_support=osup, obj_room=oroom, obj_near=obj_near, obj_mask=om,
        start=np.zeros(3, np.float32), overflow=np.bool_(contents.overflow))
    return house.replace(start=layout.start())


def generate(seed: int, config: HouseConfig = HouseConfig()) -> tuple[House, HouseDescription]:
    """One house from `np.random.default_rng(seed)`: same seed and config, same arrays. One generator,
    drawn in a fixed order: the layout, the furniture, the objects, the colours, the start."""
    rng = np.random.default_rng(seed)
    layout = Layout(rng, config)
    contents = Contents(rng, config, layout)
    contents.furnish()
    contents.populate()
    house = _assemble(layout, contents, config)
    return house, contents.describe(house, seed)


def generate_batch(seeds, config: HouseConfig = HouseConfig()) -> tuple[House, list[HouseDescription]]:
    """Houses for `seeds`, stacked along a leading batch axis (equal to per-seed `generate`)."""
    out = [generate(int(s), config) for s in seeds]
    if not out:
        raise ValueError("generate_batch needs at least one seed")
    return jax.tree.map(lambda *x: np.stack(x), *[h for h, _ in out]), [d for _, d in out]
