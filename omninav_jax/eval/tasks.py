"""Episodes of the paper's four tasks in our houses (DESIGN.md, "Experiments"), sampled on the host.

An `Episode` is a pytree of fixed shapes, so every task runs through one compiled rollout:

  house        index into the env's house bank
  start        (x, y, yaw) of the base
  task, level  OBJECTNAV | INSTANCENAV | DYNAMIC | PICKPLACE; pick-and-place level 1..3 (0 otherwise)
  num_subtasks 1 (ObjectNav, InstanceNav), 4 (dynamic), 2 (pick-and-place: pick A, place on B)
  query        QueryGraph per subtask [S] (padding subtasks repeat the last real one)
  goal         [S, F + O] the ground-truth instances that count as success (truth order: furniture
               slots, then object slots, as `sim.perception.Truth`)
  schedule     scene events (`sim.events.Schedule`): the dynamic task relocates the 4th target after
               subtask 1 (whose target is the furniture the 4th stands on, so it can be
               seen before it moves); pick-and-place level 3 moves the target when the robot comes close.

Success of a navigation subtask (habitat-lab ObjectNav): the agent stops with its base centre within
`SUCCESS_DIST` (1.0 m) of the xy footprint of a goal instance. d0, the geodesic distance SPL divides by,
is computed after the rollout from where each subtask started (`start_distance`), on the true occupancy
grid inflated by the robot radius, to the nearest free cell within SUCCESS_DIST of a goal footprint.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from .. import xla
from ..robot import constants as robot
from ..types import Camera
from ..search import geodesic, query as q
from ..sim import events, houses
from ..sim.houses import House, HouseConfig
from ..text import lexicon, vocabulary

OBJECTNAV, INSTANCENAV, DYNAMIC, PICKPLACE = range(4)
TASKS = {"objectnav": OBJECTNAV, "instancenav": INSTANCENAV, "dynamic": DYNAMIC, "pickplace": PICKPLACE}
MAX_SUBTASKS = 4
SUCCESS_DIST = 1.0
# ObjectNav goal categories (DESIGN.md; HM3D's six, as far as our houses have them).
OBJECTNAV_GOALS = ("chair", "bed", "plant", "toilet", "tv", "sofa")
# Furniture whose top holds objects (relocation targets, receptacles).
SURFACES = ("table", "desk", "counter", "shelf", "nightstand", "dresser", "cabinet")


@struct.dataclass
class Episode:
    house: Int[Array, ""]
    start: Float[Array, "3"]
    task: Int[Array, ""]
    level: Int[Array, ""]
    num_subtasks: Int[Array, ""]
    query: q.QueryGraph                 # leaves [S, ...]
    goal: Bool[Array, "s n"]
    schedule: events.Schedule


# ------------------------------------------------------------------------------------ house facts

def _np(house: House) -> House:
    return jax.tree.map(np.asarray, house)


def footprints(house: House, obj_pos=None) -> tuple[np.ndarray, np.ndarray]:
    """xy boxes (lo [F + O, 2], hi [F + O, 2]) of every truth instance; empty slots get an inverted box."""
    h = _np(house)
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
    h = _np(house)
    return np.where(np.concatenate([h.furn_mask, h.obj_mask]),
                    np.concatenate([h.furn_category, h.obj_category]), -1)


def truth_attributes(house: House) -> np.ndarray:
    h = _np(house)
    return np.stack([np.concatenate([getattr(h, f"furn_{k}"), getattr(h, f"obj_{k}")])
                     for k in q.ATTR_KINDS], -1)


# ------------------------------------------------------------------------------------ geodesic d0

def free_grid(house: House, config: HouseConfig = HouseConfig()) -> np.ndarray:
    """[gx, gy] bool: the cells d0 is measured on (`houses.free_space`: robot_radius clearance)."""
    return houses.free_space(house, config)


@jax.jit
def _distance_fields(free, src, cell_size):
    return jax.vmap(lambda f, c: geodesic.geodesic_distance(f, c, cell_size, 256)[0])(free, src)


def goal_cells(house: House, goal: np.ndarray, config: HouseConfig = HouseConfig(), obj_pos=None) -> np.ndarray:
    """[gx, gy] bool: the grid cells whose centre lies within SUCCESS_DIST of the xy footprint of a goal
    instance (goal [F + O] bool; none: all False)."""
    shape = config.grid_shape
    if not np.any(goal):
        return np.zeros(shape, bool)
    lo, hi = footprints(house, obj_pos)
    centres = _cell_centres(shape, tuple(config.world_origin), config.cell_size)
    return (box_distance(centres, lo[goal], hi[goal]).min(-1) <= SUCCESS_DIST).reshape(shape)


@functools.lru_cache(maxsize=4)
def _cell_centres(shape, origin, cell_size) -> np.ndarray:
    """[gx * gy, 2] xy of the grid's cell centres (row-major)."""
    ii, jj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    return (np.asarray(origin, np.float32) + (np.stack([ii, jj], -1) + 0.5) * cell_size).reshape(-1, 2)


def start_distances(free: np.ndarray, house: np.ndarray, start_xy: np.ndarray, near: np.ndarray,
                    config: HouseConfig = HouseConfig(), batch: int | None = None) -> np.ndarray:
    """d0 (m) of n subtask starts at once: the geodesic on free[house[k]] ([H, gx, gy], `free_grid` per
    house) from start_xy[k] to the nearest free cell of near[k] ([n, gx, gy], `goal_cells`); 0 if the
    start is such a cell; inf if none is reachable. Returns float64 [n].
    The fields are computed `batch` grids per vmapped call (default: 1 on the CPU; 256 on accelerators,
    where the sweeps of one grid are launch-bound and cost about what 256 grids' cost: a chunk's d0 one
    grid at a time took ~50 ms a subtask on an H200, 2026-12-20)."""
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
                   obj_pos=None, free: np.ndarray | None = None) -> float:
    """d0 (m): geodesic from `start_xy` to the nearest free cell within SUCCESS_DIST of a goal instance
    (goal [F + O] bool); 0 if the start already is such a cell; inf if none is reachable. One start of
    `start_distances`."""
    free = free_grid(house, config) if free is None else free
    if not np.any(goal):
        return float("inf")
    near = goal_cells(house, goal, config, obj_pos)
    return float(start_distances(free[None], np.zeros(1, int), np.asarray(start_xy)[None], near[None], config)[0])


# ------------------------------------------------------------------------------------ queries

def _word(kind: str, idx: int) -> str:
    return lexicon.KINDS[kind][idx]


def category_name(k: int) -> str:
    return vocabulary.CATEGORIES[k].replace("_", " ")


def object_goal_query(category: int) -> tuple[str, q.QueryGraph]:
    text = f"find the {category_name(category)}"
    return text, q.build_graph([q.Node(vocabulary.CATEGORIES[category])], [])


def instance_query(house: House, inst: int) -> tuple[str, q.QueryGraph]:
    """A description of truth instance `inst`: its colour and material, and for an object the furniture
    it stands on ("the red ceramic mug on the table")."""
    h = _np(house)
    cats, attrs = truth_categories(house), truth_attributes(house)
    F = h.furn_mask.shape[0]
    name = vocabulary.CATEGORIES[cats[inst]]
    a = {}
    for kind in ("colour", "material"):
        v = attrs[inst, q.ATTR_KINDS.index(kind)]
        if v >= 0:
            a[kind] = _word(kind, int(v))
    nodes, edges = [q.Node(name, a)], []
    words = " ".join([a.get("colour", ""), a.get("material", ""), category_name(cats[inst])]).split()
    text = "find the " + " ".join(words)
    if inst >= F and h.obj_support[inst - F] >= 0:
        sup = int(h.obj_support[inst - F])
        nodes.append(q.Node(vocabulary.CATEGORIES[cats[sup]]))
        edges.append((0, "on", 1))
        text += f" on the {category_name(cats[sup])}"
    return text, q.build_graph(nodes, edges)


# ------------------------------------------------------------------------------------ sampling

@dataclasses.dataclass
class EpisodeInfo:
    """Host-side account of one episode for reports: the query texts and the goal keys."""

    house: int
    task: str
    level: int
    texts: list[str]
    goals: list[list[int]]


def _pad_subtasks(queries, goals, n_truth):
    qs = list(queries) + [queries[-1]] * (MAX_SUBTASKS - len(queries))
    gs = list(goals) + [np.zeros(n_truth, bool)] * (MAX_SUBTASKS - len(goals))
    return jax.tree.map(lambda *x: jnp.stack(x), *qs), np.stack(gs)


def _start_far(rng, starts, house, goal, min_dist):
    """A start among `starts` [n, 2] whose straight-line distance to every goal footprint is >= min_dist
    (the first such after a random rotation of the list; the farthest if none)."""
    lo, hi = footprints(house)
    d = box_distance(starts, lo[goal], hi[goal]).min(-1)
    order = rng.permutation(len(starts))
    ok = [i for i in order if d[i] >= min_dist]
    return starts[ok[0]] if ok else starts[int(np.argmax(d))]


HEAD_CAMERA = (robot.HEAD_CAMERA_POS[0], robot.HEAD_CAMERA_POS[2])   # m: forward offset and height


def _segment_hits_box(p0, p1, lo, hi) -> np.ndarray:
    """Whether segment p0 -> p1 (3,) passes through boxes [n, 3] (slab test, open at the segment's ends)."""
    d = p1 - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - p0) / d, (hi - p0) / d
    tmin = np.where(d == 0, np.where((p0 >= lo) & (p0 <= hi), -np.inf, np.inf), np.minimum(t0, t1))
    tmax = np.where(d == 0, np.where((p0 >= lo) & (p0 <= hi), np.inf, -np.inf), np.maximum(t0, t1))
    enter, leave = tmin.max(-1), tmax.min(-1)
    return (enter < leave) & (leave > 1e-3) & (enter < 1 - 1e-3)


def in_line_of_sight(house, start, o) -> bool:
    """Whether the head camera at base pose `start` (x, y, yaw) sees object slot o: a segment from the
    camera to its centre or to a point 3/4 up its height is clear of every wall, piece of furniture and
    other object box (the object's own box excluded). The head camera sits at 0.35 m, below most tops:
    from a start that merely faces it an object on a table is often hidden by the table's edge or by its
    neighbours."""
    h = _np(house)
    c, s = np.cos(start[2]), np.sin(start[2])
    cam = np.array([start[0] + HEAD_CAMERA[0] * c, start[1] + HEAD_CAMERA[0] * s, HEAD_CAMERA[1]])
    others = np.flatnonzero(h.obj_mask & (np.arange(h.obj_mask.shape[0]) != o))
    lo = np.concatenate([h.wall_lo[h.wall_mask], h.furn_lo[h.furn_mask], h.obj_pos[others] - h.obj_half[others]])
    hi = np.concatenate([h.wall_hi[h.wall_mask], h.furn_hi[h.furn_mask], h.obj_pos[others] + h.obj_half[others]])
    for f in (0.0, 0.75):
        p = h.obj_pos[o] + np.array([0.0, 0.0, f * h.obj_half[o, 2]])
        if not _segment_hits_box(cam, p, lo, hi).any():
            return True
    return False


def facing_start(rng, starts, house, goal, dmin=1.2, dmax=2.5, see_object: int | None = None):
    """A start (x, y, yaw) among `starts` [n, 2] in the room of a goal instance, dmin..dmax (m) from its
    footprint, facing its centre (the target in the initial view; pick-and-place level 1). With
    `see_object` (an object slot), only starts with the object in the camera's line of sight
    (`in_line_of_sight`). None if no start cell qualifies."""
    lo, hi = footprints(house)
    h = _np(house)
    d = box_distance(starts, lo[goal], hi[goal])                     # [n, goals]
    g = np.flatnonzero(goal)
    rooms_lo, rooms_hi = h.room_lo[h.room_mask], h.room_hi[h.room_mask]
    centre = (lo[g] + hi[g]) / 2
    def room(p):
        inside = np.all((p >= rooms_lo) & (p <= rooms_hi), -1)
        return int(np.argmax(inside)) if inside.any() else -1
    ok = []
    for i, p in enumerate(starts):
        for j in range(len(g)):
            if dmin <= d[i, j] <= dmax and room(p) == room(centre[j]) >= 0:
                ok.append((i, j))
    def pose(i, j):
        c = centre[j] - starts[i]
        return np.array([starts[i][0], starts[i][1], np.arctan2(c[1], c[0])], np.float32)

    if see_object is not None:
        ok = [(i, j) for i, j in ok if in_line_of_sight(house, pose(i, j), see_object)]
    if not ok:
        return None
    return pose(*ok[rng.integers(len(ok))])


def _surface_spot(rng, house: House, exclude_room: int, half) -> np.ndarray | None:
    """A resting position on a surface piece of furniture outside `exclude_room` (for a relocation)."""
    h = _np(house)
    surf = [vocabulary.category_id(s) for s in SURFACES]
    cand = [f for f in np.flatnonzero(h.furn_mask) if h.furn_category[f] in surf and h.furn_room[f] != exclude_room]
    if not cand:
        return None
    f = int(rng.choice(cand))
    lo, hi = h.furn_lo[f], h.furn_hi[f]
    span = np.maximum(hi[:2] - lo[:2] - 2 * half[:2], 0.0)
    xy = lo[:2] + half[:2] + rng.uniform(0, 1, 2) * span
    return np.array([xy[0], xy[1], hi[2] + half[2]], np.float32)


def sample(task: str, houses_bank: House, starts: np.ndarray, n: int, seed: int, levels=(1, 2, 3),
           config: HouseConfig = HouseConfig(), max_events: int = 4):
    """n episodes of `task` over the bank (episode i uses house i mod H). `starts` [H, k, 2]: candidate
    start cells per house (the env's `_starts`). Returns (stacked Episode, [EpisodeInfo])."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; expected one of {sorted(TASKS)}")
    bank = _np(houses_bank)
    num_h = bank.wall_mask.shape[0]
    rng = np.random.default_rng(seed)
    eps, infos, per_house = [], [], {}    # per_house: what an episode computes from its house alone
    for i in range(n):
        hi = i % num_h
        house = jax.tree.map(lambda x: x[hi], bank)
        ep, info = _one(task, hi, house, np.asarray(starts[hi]), rng, levels[i % len(levels)], config, max_events,
                        per_house)
        eps.append(ep)
        infos.append(info)
    return jax.tree.map(lambda *x: jnp.stack(x), *eps), infos


def _one(task, hi, house, starts, rng, level, config, max_events, per_house):
    cats = truth_categories(house)
    n_truth = len(cats)
    F = house.furn_mask.shape[0]
    schedule = events.Schedule.empty(max_events)
    yaw = float(rng.uniform(-np.pi, np.pi))
    tid = TASKS[task]
    if tid == OBJECTNAV:
        present = [vocabulary.category_id(c) for c in OBJECTNAV_GOALS if vocabulary.category_id(c) in cats]
        pool = present or sorted(set(cats[cats >= 0].tolist()))
        k = int(rng.choice(pool))
        text, graph = object_goal_query(k)
        goals, texts, queries = [cats == k], [text], [graph]
        start = _start_far(rng, starts, house, goals[0], 2.0)
    elif tid == INSTANCENAV:
        inst = _distractor_target(rng, house, cats)
        text, graph = instance_query(house, inst)
        goals, texts, queries = [np.arange(n_truth) == inst], [text], [graph]
        start = _start_far(rng, starts, house, goals[0], 2.0)
    elif tid == DYNAMIC:
        texts, queries, goals, chosen = [], [], [], set()
        # The 4th target: a movable object whose category is unique in the house, so after relocation
        # no other instance can stand in for it; the 1st: the furniture it stands on; the 2nd and 3rd:
        # object goals or descriptions of other categories.
        movable = vocabulary.movable_table()
        uniq = [o for o in range(F, n_truth) if cats[o] >= 0 and movable[cats[o]] and (cats == cats[o]).sum() == 1]
        # Objects on a support first (`_seen_first`): the 1st target is then that support, so the agent
        # sees the 4th target before it moves (paper: a stale-memory challenge needs a mapped instance to
        # go stale; with the 4th target anywhere, traced episodes never had it in memory at subtask 4).
        if uniq and hi not in per_house:
            per_house[hi] = _seen_first(house, uniq, config)
        last = (int(rng.choice(per_house[hi])) if uniq
                else int(rng.choice(np.flatnonzero(cats[F:] >= 0)) + F))
        chosen.add(cats[last])
        sup = int(house.obj_support[last - F])
        for s in range(3):
            pool = sorted({int(c) for c in cats[cats >= 0]} - chosen)
            inst = sup if s == 0 and sup >= 0 and int(cats[sup]) in pool else None
            k = int(cats[inst]) if inst is not None else int(rng.choice(pool))
            chosen.add(k)
            # the support: by name if it is its category's only instance, else described
            by_name = (cats == k).sum() == 1 if inst is not None else rng.uniform() < 0.5
            if by_name:
                text, graph = object_goal_query(k)
                goals.append(cats == k)
            else:
                inst = int(rng.choice(np.flatnonzero(cats == k))) if inst is None else inst
                text, graph = instance_query(house, inst)
                goals.append(np.arange(n_truth) == inst)
            texts.append(text)
            queries.append(graph)
        text, graph = object_goal_query(int(cats[last]))
        texts.append(text)
        queries.append(graph)
        goals.append(np.arange(n_truth) == last)
        o = last - F
        spot = _surface_spot(rng, house, int(house.obj_room[o]), house.obj_half[o])
        if spot is not None:
            schedule = schedule.add(0, o, after_subtask=1, new_pos=tuple(spot))
        start = _start_far(rng, starts, house, goals[0], 2.0)
    else:
        obj, rec = _pickplace_pair(rng, house, cats)
        o = obj - F
        if (cats == cats[obj]).sum() == 1:
            text, graph = object_goal_query(int(cats[obj]))
        else:                      # another instance of the category: describe this one
            text, graph = instance_query(house, obj)
        goal_a = np.arange(n_truth) == obj
        goal_b = (cats == cats[rec]) & (np.arange(n_truth) < F)
        texts = [text.replace("find the", "pick up the", 1), f"place it on the {category_name(int(cats[rec]))}"]
        queries = [graph, object_goal_query(int(cats[rec]))[1]]
        goals = [goal_a, goal_b]
        start = None
        if level == 1:
            # 0.8-1.3 m: at 64 x 48 a hand-sized object farther away covers a few pixels only, and
            # the detector keeps the largest detections of a frame
            start = facing_start(rng, starts, house, goal_a, 0.8, 1.3, see_object=o)
            if start is not None:
                yaw = float(start[2])
        if start is None:          # level 2 / 3 (or no in-view start for level 1): out of view
            start = _start_other_room(rng, starts, house, goal_a, int(house.obj_room[o]))
        if level == 3:
            spot = _nudge_on_support(rng, house, o)
            if spot is not None:
                schedule = schedule.add(0, o, within=DISTURB_WITHIN, new_pos=tuple(spot))
    query, goal = _pad_subtasks(queries, goals, n_truth)
    ep = Episode(house=jnp.int32(hi), start=jnp.asarray([start[0], start[1], yaw], jnp.float32),
                 task=jnp.int32(tid), level=jnp.int32(level if tid == PICKPLACE else 0),
                 num_subtasks=jnp.int32(len(queries)), query=query, goal=jnp.asarray(goal), schedule=schedule)
    info = EpisodeInfo(house=hi, task=task, level=int(ep.level), texts=texts,
                       goals=[np.flatnonzero(g).tolist() for g in goals])
    return ep, info


# The dynamic task's 4th target must be mapped before it moves, from where subtask 1 (its support) ends:
# within SUCCESS_DIST of the support's footprint, facing it. The head camera sits at 0.35 m: close to a
# cabinet it sees none of its top. Traced with any object on a support (episodes 0-7), the 4th target was
# never in view in subtask 1 where it succeeded (a remote, a cup: 0-1 pixels; a clock on a 0.73 m cabinet:
# hidden by the cabinet's edge from every pose of the approach).


@functools.cache
def _head_pixel() -> tuple[float, float, float]:
    """(tan-plane size of one pixel, tan of half the vertical FOV, minimum depth in m) of the configs' head
    camera (DESIGN.md: 79 deg horizontal, 64 x 48). Built on first use: a JAX value made at import would
    start the backend before `jax.distributed.initialize` (eval/multihost)."""
    cam = Camera.from_fov(64, 48)
    return 1.0 / float(cam.fy), float(cam.cy) / float(cam.fy), float(cam.min_depth)


MIN_VIEW_PIXELS = 8        # the memory's min_detection_points: fewer depth pixels and a detection is dropped
MIN_VIEW_FRACTION = 0.25   # preferred least share of the support's view cells that map the object
VIEW_CELLS = 32            # view cells examined per support (evenly spaced among the free ones)


def view_cells(house, f: int, config: HouseConfig = HouseConfig(), free=None) -> np.ndarray:
    """Up to VIEW_CELLS centres [k, 2] of free cells (`free`: the house's `free_grid`, computed when
    None) within SUCCESS_DIST of furniture slot f's footprint (`goal_cells`): where a subtask that asks
    for f ends (evenly spaced in the grid's order)."""
    free = free_grid(house, config) if free is None else free
    goal = np.arange(len(truth_categories(house))) == f
    cells = np.argwhere(goal_cells(house, goal, config) & free)
    xy = np.asarray(config.world_origin) + (cells + 0.5) * config.cell_size
    return xy[np.linspace(0, len(xy) - 1, min(VIEW_CELLS, len(xy))).astype(int)] if len(xy) else xy


def view_pixels(house, xy, o) -> np.ndarray:
    """Head-camera pixels [k] of object slot o from base positions xy [k, 2] facing it (occlusion not
    counted: see `in_line_of_sight`): the width of its footprint across the view times its face nearest
    the camera from its bottom (the support's top: the bottom face lies on it) to its top, each in the
    pinhole's image plane, the height clipped to the frame (close to a tall support the object is above
    it), over a pixel's area; 0 where that face is nearer than the camera's minimum depth (no depth there,
    so the memory gets no points)."""
    h = _np(house)
    v = h.obj_pos[o, :2] - np.asarray(xy, float)
    dist = np.linalg.norm(v, axis=-1)
    u = np.abs(v / np.maximum(dist, 1e-9)[:, None])
    width = 2 * (u[:, 1] * h.obj_half[o, 0] + u[:, 0] * h.obj_half[o, 1])
    depth = 2 * (u[:, 0] * h.obj_half[o, 0] + u[:, 1] * h.obj_half[o, 1])
    cam = np.maximum(dist - HEAD_CAMERA[0], 0.05)                   # the camera is on the line towards o
    near = np.maximum(cam - depth / 2, 0.05)
    pixel, half, min_depth = _head_pixel()
    z = h.obj_pos[o, 2] + np.array([-1.0, 1.0])[:, None] * h.obj_half[o, 2] - HEAD_CAMERA[1]
    lo, hi = (np.clip(z / near, -half, half) for z in z)
    return np.where(near >= min_depth, (width / cam) * (hi - lo) / pixel ** 2, 0.0)


def mappable(house, o: int, config: HouseConfig = HouseConfig(), free=None) -> float:
    """Share of the view cells of object slot o's support (`view_cells`) from which the head camera,
    facing o, has it in line of sight with >= MIN_VIEW_PIXELS pixels; 0 without a support or cells."""
    h = _np(house)
    f = int(h.obj_support[o])
    xy = view_cells(house, f, config, free) if f >= 0 else np.zeros((0, 2))
    if not len(xy):
        return 0.0
    v = h.obj_pos[o, :2] - xy
    yaw = np.arctan2(v[:, 1], v[:, 0])
    big = view_pixels(house, xy, o) >= MIN_VIEW_PIXELS
    seen = [b and in_line_of_sight(house, np.array([x, y, a]), o) for (x, y), a, b in zip(xy, yaw, big)]
    return float(np.mean(seen))


def _seen_first(house, objs: list[int], config: HouseConfig) -> list[int]:
    """The dynamic task's candidates for the 4th target (truth indices `objs`, non-empty): those on a
    support, then those `mappable` from some view cell, then from MIN_VIEW_FRACTION of them; a
    preference no candidate meets is dropped."""
    h = _np(house)
    F = h.furn_mask.shape[0]
    objs = [i for i in objs if h.obj_support[i - F] >= 0] or objs
    free = free_grid(house, config)
    share = {i: mappable(house, i - F, config, free) for i in objs}
    for least in (1e-9, MIN_VIEW_FRACTION):
        objs = [i for i in objs if share[i] >= least] or objs
    return objs


# Pick-and-place (paper, Long-Horizon Mobile Manipulation Tasks). The arm reaches up to ~0.8 m height at
# <= 0.64 m forward (agent/manipulate.py's tests): objects and receptacles are preferred where it can work.
MAX_TOP = 0.8             # m: preferred highest support / receptacle top
MAX_PLACE_TOP = 0.65      # m: preferred highest receptacle top (the place point is the top + the object's
                          # half height + 2 cm, and the arm's reach ends near 0.8 m)
MAX_EDGE = 0.35           # m: preferred largest distance of the object's footprint from its support's edge
MIN_HALF_Z = 0.04        # m: preferred least half height of the object (flat ones, books, remotes, plates, show
                          # the head camera, below the top's height, a few pixels at most: never confirmed)
DISTURB_WITHIN = 1.5      # m: level 3 moves the object when the base comes this close (xy)
DISTURB_SHIFT = (0.3, 0.5)  # m: how far it is moved on its support


def _edge_distance(house, o) -> float:
    """xy distance from object slot o's footprint to the nearest edge of its support's top."""
    h = _np(house)
    f = int(h.obj_support[o])
    lo, hi = h.obj_pos[o, :2] - h.obj_half[o, :2], h.obj_pos[o, :2] + h.obj_half[o, :2]
    return float(min((lo - h.furn_lo[f, :2]).min(), (h.furn_hi[f, :2] - hi).min()))


def _pickplace_pair(rng, house, cats) -> tuple[int, int]:
    """(object truth index, receptacle truth index): a movable object on a surface (SURFACES) and a
    surface piece of furniture of another category than its support (putting it back does not count as a
    place). Preferred, in order: the object near its support's edge (MAX_EDGE) on a top the arm reaches
    (MAX_TOP), not flat (MIN_HALF_Z), and every receptacle of the queried category (any counts) low enough
    to place on (MAX_PLACE_TOP, then MAX_TOP); the constraints are dropped one by one if no pair meets
    them, so every house with an object on furniture gives an episode."""
    h = _np(house)
    F = h.furn_mask.shape[0]
    movable = vocabulary.movable_table()
    surf = {vocabulary.category_id(c) for c in SURFACES}
    objs = [F + o for o in np.flatnonzero(h.obj_mask) if h.obj_support[o] >= 0 and movable[h.obj_category[o]]]
    if not objs:
        objs = [F + o for o in np.flatnonzero(h.obj_mask)]
    if not objs:
        raise ValueError("pick-and-place: the house has no objects")
    furn = [f for f in np.flatnonzero(h.furn_mask) if h.furn_category[f] in surf]
    if not furn:
        raise ValueError("pick-and-place: the house has no surface furniture (receptacle)")

    def sup(i):
        return int(h.obj_support[i - F])

    def surface(i):
        return sup(i) >= 0 and h.furn_category[sup(i)] in surf

    def reach(i, f):
        return surface(i) and h.furn_hi[sup(i), 2] <= MAX_TOP and h.furn_hi[f, 2] <= MAX_TOP

    def workable(i, f):
        return reach(i, f) and _edge_distance(house, i - F) <= MAX_EDGE and h.obj_half[i - F, 2] >= MIN_HALF_Z

    def tops(f):                 # the receptacle query names a category: every instance of it counts
        return h.furn_hi[np.flatnonzero(h.furn_mask & (h.furn_category == h.furn_category[f])), 2]

    levels = [lambda i, f: workable(i, f) and tops(f).max() <= MAX_PLACE_TOP,
              lambda i, f: workable(i, f) and tops(f).max() <= MAX_TOP, reach,
              lambda i, f: surface(i), lambda i, f: True]
    for ok in levels:
        # the receptacle's category differs from the support's: putting it back does not count as a place
        pairs = [(i, f) for i in objs for f in furn
                 if f != sup(i) and (sup(i) < 0 or cats[f] != cats[sup(i)]) and ok(i, f)]
        if pairs:
            return tuple(int(v) for v in pairs[rng.integers(len(pairs))])
    pairs = [(i, f) for i in objs for f in furn if f != sup(i)]
    if not pairs:
        raise ValueError("pick-and-place: no receptacle other than the object's support")
    return tuple(int(v) for v in pairs[rng.integers(len(pairs))])


def _room_of(house, xy) -> np.ndarray:
    """Room index per point [n, 2] (-1 outside every room)."""
    h = _np(house)
    inside = np.all((np.asarray(xy)[:, None] >= h.room_lo[None]) & (np.asarray(xy)[:, None] <= h.room_hi[None]), -1)
    inside &= h.room_mask[None]
    return np.where(inside.any(-1), np.argmax(inside, -1), -1)


def _start_other_room(rng, starts, house, goal, room):
    """A start out of view of the goal: in another room than `room` if the house has one (at least 2 m
    from the goal's footprint), else `_start_far` among all starts."""
    other = starts[(_room_of(house, starts) != room) & (_room_of(house, starts) >= 0)]
    if len(other):
        return _start_far(rng, other, house, goal, 2.0)
    return _start_far(rng, starts, house, goal, 2.0)


def _nudge_on_support(rng, house, o) -> np.ndarray | None:
    """A new centre for object slot o on its own support's top, DISTURB_SHIFT away in xy (level 3's
    disturbance), inside the top by the object's half size; the farthest feasible shift under the
    range's top if none reaches its bottom; None without a support."""
    h = _np(house)
    f = int(h.obj_support[o])
    if f < 0:
        return None
    p, half = h.obj_pos[o], h.obj_half[o]
    lo, hi = h.furn_lo[f, :2] + half[:2], h.furn_hi[f, :2] - half[:2]
    if np.any(lo > hi):
        return None
    ang = rng.uniform(-np.pi, np.pi) + np.linspace(0, 2 * np.pi, 16, endpoint=False)
    best, best_d = None, -1.0
    for r in (DISTURB_SHIFT[1], 0.5 * sum(DISTURB_SHIFT), DISTURB_SHIFT[0]):
        for a in ang:
            xy = p[:2] + r * np.array([np.cos(a), np.sin(a)])
            if np.all(xy >= lo) and np.all(xy <= hi):
                return np.array([xy[0], xy[1], p[2]], np.float32)
    for a in ang:                      # no shift in range fits: the farthest point of the top on a ray
        xy = np.clip(p[:2] + DISTURB_SHIFT[1] * np.array([np.cos(a), np.sin(a)]), lo, hi)
        d = float(np.linalg.norm(xy - p[:2]))
        if d > best_d:
            best, best_d = xy, d
    return np.array([best[0], best[1], p[2]], np.float32) if best_d > 0 else None


def _distractor_target(rng, house, cats) -> int:
    """An instance whose category has another instance in the house (a same-category distractor), else
    any instance."""
    valid = np.flatnonzero(cats >= 0)
    dup = [i for i in valid if (cats == cats[i]).sum() > 1]
    return int(rng.choice(dup if dup else valid))
