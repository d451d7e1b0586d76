"""House geometry the task samplers and the metrics share, on the host in NumPy (float64 where the inputs
are): truth instances' footprints and categories, the free grid and geodesic d0, rooms, start cells, and
what the head camera sees. Episodes are sampled from these, so they keep NumPy's dtypes and call order:
the same seed gives the same episodes bit for bit (tests/golden/episodes.npz), on every x86 host: angles come
from `atan2`, not NumPy's arctan2 (see there)."""
from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ... import xla
from ...robot import constants as robot
from ...search import geodesic, query as q
from ...sim import houses, world
from ...sim.houses import House, HouseConfig
from ...types import Camera

SUCCESS_DIST = 1.0        # m: a navigation subtask succeeds within this of a goal's footprint (habitat-lab)
# Furniture whose top holds objects (relocation targets, receptacles).
SURFACES = ("table", "desk", "counter", "shelf", "nightstand", "dresser", "cabinet")


# ------------------------------------------------------------------------------------ house facts

def atan2(y, x) -> np.ndarray:
    """np.arctan2 (same dtype rule: float32 in, float32 out) by the C library's scalar atan2f / atan2, the
    same bits on every host. NumPy takes its AVX-512 loops where the CPU has them, and they differ from the C
    library in the last bit: float32 for 40% of inputs, float64 for 7.8% (100,000-200,000 uniform points, an
    AVX-512 AMD EPYC, NumPy 2.5, 2026-12-25), while its AVX2 and scalar paths equal the C library: a start's
    yaw moved by one ulp between machines, and a closed-loop episode drifted from it."""
    y, x = np.broadcast_arrays(np.asarray(y), np.asarray(x))
    dt = np.result_type(y.dtype, x.dtype, np.float16)
    f = _C_ATAN2F if dt == np.float32 else math.atan2 if dt == np.float64 else None
    if f is None:
        return np.arctan2(y, x)
    return np.array([f(float(b), float(a)) for b, a in zip(y.ravel(), x.ravel())], dt).reshape(y.shape)


def _c_atan2f():
    """The C library's float32 atan2f (ctypes), or NumPy's where no C math library is found."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("m")
    if name is None:
        return lambda b, a: float(np.arctan2(np.float32(b), np.float32(a)))
    f = ctypes.CDLL(name).atan2f
    f.restype, f.argtypes = ctypes.c_float, [ctypes.c_float, ctypes.c_float]
    return f


_C_ATAN2F = _c_atan2f()


def on_host(house: House) -> House:
    """The house with NumPy leaves (the house itself when they all are: the samplers ask thousands of
    times, and a tree map costs more than most of what they compute)."""
    if all(type(x) is np.ndarray for x in jax.tree.leaves(house)):
        return house
    return jax.tree.map(np.asarray, house)


def footprints(house: House, obj_pos=None) -> tuple[np.ndarray, np.ndarray]:
    """xy boxes (lo [F + O, 2], hi [F + O, 2]) of every truth instance; empty slots get an inverted box."""
    h = on_host(house)
    pos = h.obj_pos if obj_pos is None else np.asarray(obj_pos)
    lo = np.concatenate([h.furn_lo[:, :2], pos[:, :2] - h.obj_half[:, :2]])
    hi = np.concatenate([h.furn_hi[:, :2], pos[:, :2] + h.obj_half[:, :2]])
    valid = np.concatenate([h.furn_mask, h.obj_mask])
    return np.where(valid[:, None], lo, np.inf), np.where(valid[:, None], hi, -np.inf)


def box_distance(xy, lo, hi):
    """xy distance from points [..., 2] to boxes [n, 2] -> [..., n] (0 inside)."""
    xy = np.asarray(xy)[..., None, :]
    d = np.maximum(np.maximum(lo - xy, xy - hi), 0.0)
    return np.sqrt((d ** 2).sum(-1))


def truth_categories(house: House) -> np.ndarray:
    """Category per truth instance [F + O] (-1 for an empty slot)."""
    h = on_host(house)
    return np.where(np.concatenate([h.furn_mask, h.obj_mask]),
                    np.concatenate([h.furn_category, h.obj_category]), -1)


def truth_attributes(house: House) -> np.ndarray:
    """Attribute values per truth instance [F + O, len(query.ATTR_KINDS)] (-1: none)."""
    h = on_host(house)
    return np.stack([np.concatenate([getattr(h, f"furn_{k}"), getattr(h, f"obj_{k}")])
                     for k in q.ATTR_KINDS], -1)


def room_of(house, xy) -> np.ndarray:
    """Room index per point [n, 2] (-1 outside every room)."""
    h = on_host(house)
    inside = np.all((np.asarray(xy)[:, None] >= h.room_lo[None]) & (np.asarray(xy)[:, None] <= h.room_hi[None]), -1)
    inside &= h.room_mask[None]
    return np.where(inside.any(-1), np.argmax(inside, -1), -1)


# ------------------------------------------------------------------------------------ grid and d0


def cell_xy(cells, config: HouseConfig) -> np.ndarray:
    """xy [k, 2] of the centres of grid cells [k, 2] (ix, iy)."""
    return np.asarray(config.world_origin) + (cells + 0.5) * config.cell_size


def free_grid(house: House, config: HouseConfig = HouseConfig()) -> np.ndarray:
    """[gx, gy] bool: cells whose centre is clear of every wall, furniture and object footprint by the
    robot radius (the grid d0 is measured on)."""
    return houses.free_space(house, config)


@jax.jit
def _distance_fields(free, src, cell_size):
    return jax.vmap(lambda f, c: geodesic.geodesic_distance(f, c, cell_size, 256)[0])(free, src)


def goal_cells(house: House, goal: np.ndarray, config: HouseConfig = HouseConfig(), obj_pos=None) -> np.ndarray:
    """[gx, gy] bool: the grid cells whose centre lies within SUCCESS_DIST of the xy footprint of a goal
    instance (goal [F + O] bool; none: all False). Each instance is measured on its `_near_window` only
    (the same `box_distance` per cell: the grid is bit for bit the whole grid's; ~100x fewer cells)."""
    shape = config.grid_shape
    out = np.zeros(shape, bool)
    if not np.any(goal):
        return out
    lo, hi = footprints(house, obj_pos)
    centres = _cell_centres(shape, tuple(config.world_origin), config.cell_size).reshape(*shape, 2)
    for g in np.flatnonzero(np.asarray(goal, bool) & np.isfinite(lo[:, 0])):     # empty slots: never near
        w = _near_window(lo[g], hi[g], config)
        out[w] |= box_distance(centres[w], lo[g][None], hi[g][None])[..., 0] <= SUCCESS_DIST
    return out


def _near_window(lo, hi, config: HouseConfig) -> tuple[slice, slice]:
    """The grid window (ix, iy slices) holding every cell whose centre may lie within SUCCESS_DIST of the
    xy box [lo, hi]: its cell range grown by SUCCESS_DIST and 3 cells (a centre outside is more than
    SUCCESS_DIST + 3 cells away on one axis, far past any rounding)."""
    o, cs, shape = config.world_origin, config.cell_size, config.grid_shape
    a = [math.floor((float(lo[k]) - SUCCESS_DIST - o[k]) / cs - 0.5) - 2 for k in range(2)]
    b = [math.ceil((float(hi[k]) + SUCCESS_DIST - o[k]) / cs - 0.5) + 3 for k in range(2)]
    return tuple(slice(min(max(a[k], 0), shape[k]), min(max(b[k], 0), shape[k])) for k in range(2))


@functools.lru_cache(maxsize=4)
def _cell_centres(shape, origin, cell_size) -> np.ndarray:
    """[gx * gy, 2] xy of the grid's cell centres (row-major; the origin in float32)."""
    ii, jj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    return (np.asarray(origin, np.float32) + (np.stack([ii, jj], -1) + 0.5) * cell_size).reshape(-1, 2)


# ------------------------------------------------------------------------------------ view points

@dataclasses.dataclass(frozen=True)
class ViewCamera:
    """The head camera as the host-side view rules and the success rule see it: `forward` (m) ahead of
    the base centre, `height` (m) above the floor, level, an image of width x height_px pixels at 79 deg
    horizontal FOV (`types.Camera.from_fov`'s defaults, as `sim.camera.head_camera`). The defaults are
    the MJCF's mount and the configs' 64 x 48: what ObjectNav and dynamic episodes were sampled with.
    Built from the sim's settings by `of`, so the samplers see what the rendered camera sees."""

    forward: float = float(robot.HEAD_CAMERA_POS[0])
    height: float = float(robot.HEAD_CAMERA_POS[2])
    width: int = 64
    height_px: int = 48

    @classmethod
    def of(cls, world_config: world.WorldConfig = world.WorldConfig(), head=(64, 48)) -> "ViewCamera":
        """The camera of a world (`world.head_camera_pos`: its `head_height`, else the MJCF's) rendering
        head images of head = (width, height) pixels (`EnvConfig.head`)."""
        x, _, z = world.head_camera_pos(world_config)
        return cls(forward=float(x), height=float(z), width=int(head[0]), height_px=int(head[1]))


def floor_near(camera: ViewCamera) -> float:
    """m ahead of the base centre where the floor enters the level camera's view (its image's bottom edge):
    forward + height / tan(vfov / 2), vfov the vertical FOV of width x height_px pixels at 79 deg
    horizontal. Nearer floor is the camera's blind zone: a cell there is seen only from farther away
    (0.90 m for the MJCF's 0.35 m camera, 1.76 m for the 0.88 m mast; docs/tasks.md, "The floor's blind
    zone")."""
    tan_half_v = math.tan(math.radians(79.0) / 2) * camera.height_px / camera.width
    return camera.forward + camera.height / tan_half_v


HEAD = ViewCamera()        # the default camera (the MJCF's 0.35 m, 64 x 48)
VIEW_HEIGHT = HEAD.height  # m: the default camera's height (a view point's, unless a ViewCamera says otherwise)
VIEW_TARGETS = (0.5, 0.75, 1.0)   # heights of an instance's sample points, as fractions of its box's height


def instance_boxes(house: House, obj_pos=None) -> tuple[np.ndarray, np.ndarray]:
    """3-D boxes (lo [F + O, 3], hi [F + O, 3]) of every truth instance: furniture as built, objects
    where they are (`obj_pos` [O, 3], default the house's)."""
    h = on_host(house)
    pos = h.obj_pos if obj_pos is None else np.asarray(obj_pos)
    return (np.concatenate([h.furn_lo, pos - h.obj_half]), np.concatenate([h.furn_hi, pos + h.obj_half]))


def view_targets(lo, hi, xy) -> np.ndarray:
    """Sample points [k, 2 * len(VIEW_TARGETS), 3] of box (lo [3], hi [3]) seen from view points xy [k, 2]:
    at each VIEW_TARGETS fraction of its height (the middle, 3/4 up, the top), its xy centre and its xy
    point nearest the view point (a long sofa half hidden by a low table still shows its near end)."""
    lo, hi, xy = np.asarray(lo), np.asarray(hi), np.asarray(xy, np.float64).reshape(-1, 2)
    z = lo[2] + np.asarray(VIEW_TARGETS) * (hi[2] - lo[2])                     # [P]
    c = np.broadcast_to((lo[:2] + hi[:2]) / 2, xy.shape)
    pts = [np.concatenate([np.repeat(q[:, None], len(z), 1), np.broadcast_to(z[None, :, None], (len(xy), len(z), 1))],
                          -1) for q in (c, np.clip(xy, lo[:2], hi[:2]))]
    return np.concatenate(pts, 1)


def visible_from(house: House, g: int, xy, obj_pos=None, camera: ViewCamera = HEAD) -> np.ndarray:
    """[k] bool: whether truth instance g is visible from view points xy [k, 2] (`viewpoints` has the
    rule): a segment from (x, y, camera.height) to one of its `view_targets` clear of every wall box and
    every furniture box but g's own."""
    h = on_host(house)
    F = h.furn_mask.shape[0]
    lo, hi = instance_boxes(house, obj_pos)
    keep = h.furn_mask & (np.arange(F) != g)
    olo = np.concatenate([h.wall_lo[h.wall_mask], h.furn_lo[keep]])
    ohi = np.concatenate([h.wall_hi[h.wall_mask], h.furn_hi[keep]])
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    p0 = np.concatenate([xy, np.full((len(xy), 1), camera.height)], -1)[:, None, None, :]
    p1 = view_targets(lo[g], hi[g], xy)[:, :, None, :]
    near = _may_cross(olo, ohi, p0, p1)
    hits = _segment_hits_box(p0, p1, olo[near][None, None], ohi[near][None, None])   # [k, targets, boxes]
    return (~hits.any(-1)).any(-1)


def _may_cross(lo, hi, p0, p1) -> np.ndarray:
    """[n] bool: the boxes (lo, hi [n, 3]) not beyond the bounding box of every segment's ends (p0, p1
    [..., 3]) on some axis. A box beyond it (lo > both ends, or hi < both, on one axis) is never hit by
    `_segment_hits_box`, in floating point too: that axis's slab gives t >= 1 or t < 0 (rounding is
    monotonic), so leaving it out changes no result and `visible_from` tests a few boxes, not all."""
    ends = np.concatenate([np.broadcast_to(p0, np.broadcast_shapes(p0.shape, p1.shape)).reshape(-1, 3),
                           np.asarray(p1).reshape(-1, 3)])
    if not len(ends):
        return np.zeros(len(lo), bool)
    return ~((lo > ends.max(0)).any(-1) | (hi < ends.min(0)).any(-1))


def viewpoints(house: House, goal: np.ndarray, config: HouseConfig = HouseConfig(), obj_pos=None,
               free: np.ndarray | None = None, camera: ViewCamera = HEAD, memo: dict | None = None) -> np.ndarray:
    """[gx, gy] bool: the view points of goal instances goal [F + O] (habitat-lab ObjectNav v2): free
    cells (`free`: the house's `free_grid`, computed when None) whose centre lies within SUCCESS_DIST of
    a goal instance's xy footprint AND sees that instance. Sees: the head camera's position there, at
    camera.height and any heading, has a segment to one of the instance's `view_targets` that is clear of
    every wall box and every furniture box but the instance's own (objects never occlude: they are small
    and move; furniture does, as rendered: a support can hide what stands on it). No success through walls.
    `TaskEnv.goal_reached` checks the same rule on the device at the stop pose.
    The union of every goal instance's own view points (`instance_viewpoints`); `memo` (a dict kept for one
    house, config, free grid and camera) holds those per instance and position, for callers that ask for
    the same instances again (the results table's d0, chunk after chunk)."""
    free = free_grid(house, config) if free is None else free
    out = np.zeros(config.grid_shape, bool)
    if not np.any(goal):
        return out
    lo, _ = footprints(house, obj_pos)
    for g in np.flatnonzero(np.asarray(goal, bool) & np.isfinite(lo[:, 0])):
        out.flat[_memo_viewpoints(house, int(g), config, obj_pos, free, camera, memo)] = True
    return out


def _memo_viewpoints(house, g, config, obj_pos, free, camera, memo) -> np.ndarray:
    """`instance_viewpoints` of g, from `memo` when it holds g with the same box (`instance_boxes`, its
    bytes and dtype: an object's moves with obj_pos; furniture never moves)."""
    if memo is None:
        return instance_viewpoints(house, g, config, obj_pos, free, camera)
    lo, hi = instance_boxes(house, obj_pos)
    key = (g, lo.dtype.str, lo[g].tobytes() + hi[g].tobytes())
    if key not in memo:
        memo[key] = instance_viewpoints(house, g, config, obj_pos, free, camera)
    return memo[key]


def _near_free(house, g: int, config: HouseConfig, obj_pos, free) -> np.ndarray:
    """Flat indices (row-major in config.grid_shape, ascending) of the free cells within SUCCESS_DIST of
    truth instance g's xy footprint (`goal_cells` of g alone, and `free`), on g's window only."""
    lo, hi = footprints(house, obj_pos)
    if not np.isfinite(lo[g, 0]):
        return np.zeros(0, np.int64)
    shape = config.grid_shape
    w = _near_window(lo[g], hi[g], config)
    centres = _cell_centres(shape, tuple(config.world_origin), config.cell_size).reshape(*shape, 2)[w]
    ii, jj = np.nonzero((box_distance(centres, lo[g][None], hi[g][None])[..., 0] <= SUCCESS_DIST) & free[w])
    return (ii + w[0].start) * shape[1] + (jj + w[1].start)


def instance_viewpoints(house: House, g: int, config: HouseConfig = HouseConfig(), obj_pos=None,
                        free: np.ndarray | None = None, camera: ViewCamera = HEAD) -> np.ndarray:
    """Flat indices [k] (row-major in config.grid_shape, ascending) of the view points of truth instance
    g alone (`viewpoints` has the rule; an empty slot has none). What it depends on: the walls, the
    furniture, g's own box (an object's at obj_pos[g - F]), config, `free` and `camera`."""
    free = free_grid(house, config) if free is None else free
    idx = _near_free(house, g, config, obj_pos, free)
    xy = _cell_centres(config.grid_shape, tuple(config.world_origin), config.cell_size)[idx]
    return idx[visible_from(house, g, xy, obj_pos, camera)] if len(idx) else idx


def has_viewpoint(house: House, g: int, config: HouseConfig = HouseConfig(), free: np.ndarray | None = None,
                  camera: ViewCamera = HEAD, chunk: int = 32) -> bool:
    """Whether truth instance g (at the house's placement) has a view point: `instance_viewpoints` is not
    empty, found without testing every cell (its cells in grid order, `chunk` at a time, stopping at the
    first that sees g: a cell's test does not depend on the others)."""
    free = free_grid(house, config) if free is None else free
    idx = _near_free(house, g, config, None, free)
    xy = _cell_centres(config.grid_shape, tuple(config.world_origin), config.cell_size)[idx]
    return any(visible_from(house, g, xy[a:a + chunk], None, camera).any() for a in range(0, len(idx), chunk))


def seen_goals(d, ids) -> np.ndarray:
    """Which truth instances `ids` of a sampler's house (`Draw` d) have a view point (`has_viewpoint`): a
    goal no stop can see cannot succeed, so the samplers leave such goals out, as habitat's ObjectNav v2
    dataset keeps only goals with view points (seen by d.camera). Cached per (house, instance) in d.memo for
    one `sample`."""
    free = d.memo.get(("free", d.hi))
    if free is None:
        free = d.memo[("free", d.hi)] = free_grid(d.house, d.config)
    out = []
    for i in np.asarray(ids, int).ravel():
        key = ("seen", d.hi, int(i))
        if key not in d.memo:
            d.memo[key] = has_viewpoint(d.house, int(i), d.config, free=free, camera=d.camera)
        out.append(d.memo[key])
    return np.asarray(out, bool)


def seen_mask(d, mask) -> np.ndarray:
    """mask [F + O] restricted to the instances with a view point (`seen_goals`)."""
    ids = np.flatnonzero(mask)
    out = np.zeros(len(mask), bool)
    out[ids[seen_goals(d, ids)]] = True
    return out


def d0_cells(house: House, goal: np.ndarray, config: HouseConfig = HouseConfig(), obj_pos=None,
             free: np.ndarray | None = None, camera: ViewCamera = HEAD, memo: dict | None = None) -> np.ndarray:
    """[gx, gy] bool: where d0 and d_end are measured to: the goal's `viewpoints` (`memo`: as there); a
    goal seen from none (its subtask cannot succeed) falls back to its free `goal_cells`, so d0 and
    SoftSPL stay finite."""
    free = free_grid(house, config) if free is None else free
    vp = viewpoints(house, goal, config, obj_pos, free, camera, memo)
    return vp if vp.any() else goal_cells(house, goal, config, obj_pos) & free


def start_distances(free: np.ndarray, house: np.ndarray, start_xy: np.ndarray, near: np.ndarray,
                    config: HouseConfig = HouseConfig(), batch: int | None = None) -> np.ndarray:
    """d0 (m) of n subtask starts at once: the geodesic on free[house[k]] ([H, gx, gy], `free_grid` per
    house) from start_xy[k] to the nearest free cell of near[k] ([n, gx, gy], `d0_cells`); 0 if the
    start is such a cell; inf if none is reachable. Returns float64 [n].
    The fields are computed `batch` grids per vmapped call (default: 1 on the CPU; 256 on accelerators,
    where one grid's sweeps are launch-bound: docs/tasks.md)."""
    house, near = np.asarray(house, np.int64), np.asarray(near, bool)
    n = len(house)
    out = np.full(n, np.inf)
    if n == 0:
        return out
    batch = (1 if xla.on_cpu() else 256) if batch is None else int(batch)
    origin = np.asarray(config.world_origin, np.float32)
    src = np.floor((np.asarray(start_xy)[:, :2] - origin) / config.cell_size).astype(np.int32)
    for a in range(0, n, batch):
        idx = np.arange(a, min(a + batch, n))
        pad = np.concatenate([idx, np.repeat(idx[-1:], batch - len(idx))])    # one compiled batch size
        dist = np.asarray(_distance_fields(jnp.asarray(free[house[pad]]), jnp.asarray(src[pad]),
                                           config.cell_size))
        for j, k in enumerate(idx):
            cand = dist[j][near[k] & free[house[k]]]
            out[k] = cand.min() if cand.size else np.inf
    return out


def start_distance(house: House, start_xy, goal: np.ndarray, config: HouseConfig = HouseConfig(),
                   obj_pos=None, free: np.ndarray | None = None, camera: ViewCamera = HEAD) -> float:
    """d0 (m): geodesic from `start_xy` to the nearest view point of a goal instance (goal [F + O] bool;
    `d0_cells`: its `viewpoints`, else its cells within SUCCESS_DIST); 0 if the start already is such a
    cell; inf if none is reachable. One start of `start_distances`."""
    free = free_grid(house, config) if free is None else free
    if not np.any(goal):
        return float("inf")
    near = d0_cells(house, goal, config, obj_pos, free, camera)
    return float(start_distances(free[None], np.zeros(1, int), np.asarray(start_xy)[None], near[None], config)[0])


# ------------------------------------------------------------------------------------ the head camera

HEAD_CAMERA = (HEAD.forward, HEAD.height)   # m: the default camera's forward offset and height
MIN_VIEW_PIXELS = 8        # the memory's min_detection_points: fewer depth pixels and a detection is dropped
VIEW_CELLS = 32            # view cells examined per support (evenly spaced among the free ones)


def _segment_hits_box(p0, p1, lo, hi) -> np.ndarray:
    """Whether segment p0 -> p1 (3,) passes through boxes [n, 3] (slab test, open at the segment's ends)."""
    d = p1 - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - p0) / d, (hi - p0) / d
    tmin = np.where(d == 0, np.where((p0 >= lo) & (p0 <= hi), -np.inf, np.inf), np.minimum(t0, t1))
    tmax = np.where(d == 0, np.where((p0 >= lo) & (p0 <= hi), np.inf, -np.inf), np.maximum(t0, t1))
    enter, leave = tmin.max(-1), tmax.min(-1)
    return (enter < leave) & (leave > 1e-3) & (enter < 1 - 1e-3)


def in_line_of_sight(house, start, o, camera: ViewCamera = HEAD) -> bool:
    """Whether the head camera (`camera`) at base pose `start` (x, y, yaw) sees object slot o: a segment
    from the camera to its centre or to a point 3/4 up its height is clear of every wall, piece of
    furniture and other object box (the object's own box excluded). The MJCF's camera (0.35 m) sits below
    most tops: facing an object on a table is not seeing it, the table's edge or its neighbours often hide
    it (docs/tasks.md, "The head camera")."""
    h = on_host(house)
    c, s = np.cos(start[2]), np.sin(start[2])
    cam = np.array([start[0] + camera.forward * c, start[1] + camera.forward * s, camera.height])
    others = np.flatnonzero(h.obj_mask & (np.arange(h.obj_mask.shape[0]) != o))
    lo = np.concatenate([h.wall_lo[h.wall_mask], h.furn_lo[h.furn_mask], h.obj_pos[others] - h.obj_half[others]])
    hi = np.concatenate([h.wall_hi[h.wall_mask], h.furn_hi[h.furn_mask], h.obj_pos[others] + h.obj_half[others]])
    for f in (0.0, 0.75):
        p = h.obj_pos[o] + np.array([0.0, 0.0, f * h.obj_half[o, 2]])
        if not _segment_hits_box(cam, p, lo, hi).any():
            return True
    return False


@functools.cache
def _head_pixel(width: int = 64, height: int = 48) -> tuple[float, float, float]:
    """(tan-plane size of one pixel, tan of half the vertical FOV, minimum depth in m) of a head camera of
    width x height pixels (DESIGN.md: 79 deg horizontal; the configs' 64 x 48). Built on first use: a JAX
    value made at import would start the backend before `jax.distributed.initialize` (eval/multihost)."""
    cam = Camera.from_fov(width, height)
    return 1.0 / float(cam.fy), float(cam.cy) / float(cam.fy), float(cam.min_depth)


def view_cells(house, f: int, config: HouseConfig = HouseConfig(), free=None) -> np.ndarray:
    """Up to VIEW_CELLS centres [k, 2] of free cells (`free`: the house's `free_grid`, computed when
    None) within SUCCESS_DIST of furniture slot f's footprint (`goal_cells`): where a subtask that asks
    for f ends (evenly spaced in the grid's order)."""
    free = free_grid(house, config) if free is None else free
    goal = np.arange(len(truth_categories(house))) == f
    xy = cell_xy(np.argwhere(goal_cells(house, goal, config) & free), config)
    return xy[np.linspace(0, len(xy) - 1, min(VIEW_CELLS, len(xy))).astype(int)] if len(xy) else xy


def view_pixels(house, xy, o, camera: ViewCamera = HEAD) -> np.ndarray:
    """Head-camera (`camera`) pixels [k] of object slot o from base positions xy [k, 2] facing it (occlusion not
    counted: see `in_line_of_sight`): the width of its footprint across the view times its face nearest
    the camera from its bottom (the support's top: the bottom face lies on it) to its top, each in the
    pinhole's image plane, the height clipped to the frame (close to a tall support the object is above
    it), over a pixel's area; 0 where that face is nearer than the camera's minimum depth (no depth there,
    so the memory gets no points)."""
    h = on_host(house)
    v = h.obj_pos[o, :2] - np.asarray(xy, float)
    dist = np.linalg.norm(v, axis=-1)
    u = np.abs(v / np.maximum(dist, 1e-9)[:, None])
    width = 2 * (u[:, 1] * h.obj_half[o, 0] + u[:, 0] * h.obj_half[o, 1])
    depth = 2 * (u[:, 0] * h.obj_half[o, 0] + u[:, 1] * h.obj_half[o, 1])
    cam = np.maximum(dist - camera.forward, 0.05)                   # the camera is on the line towards o
    near = np.maximum(cam - depth / 2, 0.05)
    pixel, half, min_depth = _head_pixel(camera.width, camera.height_px)
    z = h.obj_pos[o, 2] + np.array([-1.0, 1.0])[:, None] * h.obj_half[o, 2] - camera.height
    lo, hi = (np.clip(z / near, -half, half) for z in z)
    return np.where(near >= min_depth, (width / cam) * (hi - lo) / pixel ** 2, 0.0)


def mappable(house, o: int, config: HouseConfig = HouseConfig(), free=None, camera: ViewCamera = HEAD) -> float:
    """Share of the view cells of object slot o's support (`view_cells`) from which the head camera
    (`camera`), facing o, has it in line of sight with >= MIN_VIEW_PIXELS pixels; 0 without a support or
    cells."""
    h = on_host(house)
    f = int(h.obj_support[o])
    xy = view_cells(house, f, config, free) if f >= 0 else np.zeros((0, 2))
    if not len(xy):
        return 0.0
    v = h.obj_pos[o, :2] - xy
    yaw = atan2(v[:, 1], v[:, 0])
    big = view_pixels(house, xy, o, camera) >= MIN_VIEW_PIXELS
    seen = [b and in_line_of_sight(house, np.array([x, y, a]), o, camera) for (x, y), a, b in zip(xy, yaw, big)]
    return float(np.mean(seen))


# ------------------------------------------------------------------------------------ start cells

def start_far(rng, starts, house, goal, min_dist):
    """A start among `starts` [n, 2] whose straight-line distance to every goal footprint is >= min_dist
    (the first such after a random rotation of the list; the farthest if none)."""
    lo, hi = footprints(house)
    d = box_distance(starts, lo[goal], hi[goal]).min(-1)
    order = rng.permutation(len(starts))
    ok = [i for i in order if d[i] >= min_dist]
    return starts[ok[0]] if ok else starts[int(np.argmax(d))]


def facing_start(rng, starts, house, goal, dmin=1.2, dmax=2.5, see_object: int | None = None,
                 camera: ViewCamera = HEAD):
    """A start (x, y, yaw) among `starts` [n, 2] in the room of a goal instance, dmin..dmax (m) from its
    footprint, facing its centre (the target in the initial view; pick-and-place level 1). With
    `see_object` (an object slot), only starts with the object in the line of sight of `camera`
    (`in_line_of_sight`) and covering >= MIN_VIEW_PIXELS of its pixels (`view_pixels`: in line of sight
    is not in view when its near face is closer than the camera's minimum depth, or a few pixels far
    away). None if no start cell qualifies."""
    lo, hi = footprints(house)
    d = box_distance(starts, lo[goal], hi[goal])                     # [n, goals]
    g = np.flatnonzero(goal)
    centre = (lo[g] + hi[g]) / 2
    room, goal_room = room_of(house, starts), room_of(house, centre)
    ok = [(i, j) for i in range(len(starts)) for j in range(len(g))
          if dmin <= d[i, j] <= dmax and room[i] == goal_room[j] >= 0]

    def pose(i, j):
        c = centre[j] - starts[i]
        return np.array([starts[i][0], starts[i][1], atan2(c[1], c[0])], np.float32)

    if see_object is not None:
        ok = [(i, j) for i, j in ok if in_line_of_sight(house, pose(i, j), see_object, camera)
              and view_pixels(house, starts[i][None], see_object, camera)[0] >= MIN_VIEW_PIXELS]
    if not ok:
        return None
    return pose(*ok[rng.integers(len(ok))])
