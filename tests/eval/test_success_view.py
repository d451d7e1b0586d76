"""Success needs the goal in view (issue 34, item 4; habitat-lab ObjectNav v2): the device rule
(`task_env.nav_hit`, checked at the stop pose) and the host view points (`tasks.viewpoints`, what d0 is
measured to) agree cell for cell on a generated house; on hand-built boxes a goal within 1 m in the open
counts, the same goal behind a wall or a tall cabinet does not, nor one too far, and a low piece of
furniture in between hides nothing. Then the record's stop fields (`TaskEnv._stop_record`,
`stop_instance`) on hand-made steps."""
import dataclasses
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from omninav_jax.agent.io import Command
from omninav_jax.eval import metrics, task_env, tasks
from omninav_jax.sim import houses
from omninav_jax.text import vocabulary

CFG = houses.HouseConfig(min_rooms=2, max_rooms=3)
CHUNK = 128                                       # view points per device call (one compiled shape)
NAV_HIT = jax.jit(jax.vmap(task_env.nav_hit, in_axes=(None, None, None, None, 0)))


def _device_mask(house, goal, cells):
    """nav_hit at the centres of grid cells [k, 2] (float32, as the base pose is), padded to CHUNK."""
    xy = tasks.cell_xy(cells, CFG).astype(np.float32)
    pad = -len(xy) % CHUNK
    xy = np.concatenate([xy, np.repeat(xy[-1:], pad, 0)])
    h = jax.tree.map(jnp.asarray, house)
    out = [np.asarray(NAV_HIT(h, h.obj_mask, h.obj_pos, jnp.asarray(goal), jnp.asarray(xy[a:a + CHUNK])))
           for a in range(0, len(xy), CHUNK)]
    return np.concatenate(out)[:len(cells)]


def test_the_device_rule_equals_the_host_view_points_at_cell_centres():
    bank, _ = houses.generate_batch([11], CFG)
    h = tasks.on_host(jax.tree.map(lambda x: x[0], bank))
    free = tasks.free_grid(h, CFG)
    cats = tasks.truth_categories(h)
    F = h.furn_mask.shape[0]
    idx = np.arange(len(cats))
    objs = np.flatnonzero(cats[F:] >= 0)[:3] + F
    goals = [idx == g for g in list(np.flatnonzero(h.furn_mask)[:3]) + list(objs)]
    goals.append(cats == np.bincount(cats[:F][h.furn_mask]).argmax())      # a category: every instance counts
    seen = blocked = 0
    for goal in goals:
        near = tasks.goal_cells(h, goal, CFG) & free
        vp = tasks.viewpoints(h, goal, CFG, free=free)
        assert not (vp & ~near).any()                                       # view points are goal cells
        cells = np.argwhere(near)
        np.testing.assert_array_equal(_device_mask(h, goal, cells), vp[tuple(cells.T)])
        seen, blocked = seen + vp.sum(), blocked + (near & ~vp).sum()
    assert seen > 100 and blocked > 100                                      # both outcomes were compared


# ------------------------------------------------------------------------------------ hand-built boxes

def hand_house(walls=(), furniture=(), objects=()):
    """A House of the given boxes only: walls [(lo, hi)], furniture [(lo, hi, category name)], objects
    [(centre, half, category name)]; one slot more of each kind, unused (masks False), and no rooms or
    doors in use."""
    tpl = tasks.on_host(jax.tree.map(lambda x: x[0], houses.generate_batch([11], CFG)[0]))
    n = {"wall": len(walls) + 1, "furn": len(furniture) + 1, "obj": len(objects) + 1, "room": 1, "door": 1}
    out = {}
    for f in dataclasses.fields(houses.House):
        a = np.asarray(getattr(tpl, f.name))
        kind = f.name.split("_")[0]
        shape = a.shape if kind not in n else (n[kind],) + a.shape[1:]
        shape = {"furn_near": (n["furn"],) * 2, "obj_near": (n["obj"], n["furn"])}.get(f.name, shape)
        out[f.name] = np.full(shape, -1 if a.dtype.kind == "i" else 0, a.dtype)
    for i, (lo, hi) in enumerate(walls):
        out["wall_lo"][i], out["wall_hi"][i], out["wall_mask"][i] = lo, hi, True
    for i, (lo, hi, cat) in enumerate(furniture):
        out["furn_lo"][i], out["furn_hi"][i], out["furn_mask"][i] = lo, hi, True
        out["furn_category"][i] = vocabulary.category_id(cat)
    out["obj_pos"][:] = (9.0, 9.0, 0.1)                                  # the unused slot, far away
    for i, (c, half, cat) in enumerate(objects):
        out["obj_pos"][i], out["obj_half"][i], out["obj_mask"][i] = c, half, True
        out["obj_category"][i] = vocabulary.category_id(cat)
    return houses.House(**out)


TABLE = ((0.0, 0.0, 0.0), (1.0, 1.0, 0.5), "table")          # the goal: furniture slot 0
WALL = ((1.3, -3.0, 0.0), (1.4, 4.0, 2.5))                   # between it and x = 1.8
TALL = ((1.2, -1.0, 0.0), (1.5, 2.0, 2.0), "cabinet")
LOW = ((1.2, -1.0, 0.0), (1.5, 2.0, 0.2), "cabinet")


@pytest.mark.parametrize("walls, furniture, xy, want", [
    ((), (TABLE,), (1.8, 0.5), True),            # 0.8 m in the open
    ((WALL,), (TABLE,), (1.8, 0.5), False),      # the same distance behind a wall
    ((), (TABLE,), (2.5, 0.5), False),           # 1.5 m: in view, too far
    ((), (TABLE, TALL), (1.8, 0.5), False),      # a tall cabinet in between hides it
    ((), (TABLE, LOW), (1.8, 0.5), True),        # a low one does not
    ((WALL,), (TABLE,), (0.5, -0.7), True),      # the wall is not between (0.7 m, in front)
])
def test_hand_built_cases_device_and_host(walls, furniture, xy, want):
    h = hand_house(walls, furniture)
    goal = np.arange(len(furniture) + 1 + 1) == 0
    hj = jax.tree.map(jnp.asarray, h)
    got = task_env.nav_hit(hj, hj.obj_mask, hj.obj_pos, jnp.asarray(goal), jnp.asarray(xy, jnp.float32))
    assert bool(got) == want
    host = tasks.box_distance(np.asarray(xy), *[b[:1] for b in tasks.footprints(h)])[0] <= tasks.SUCCESS_DIST
    assert bool(host and tasks.visible_from(h, 0, np.asarray(xy)[None])[0]) == want


def test_a_tables_top_hides_a_flat_object_not_a_tall_one():
    """From the 0.35 m camera 0.85 m away, a table's top hides a flat object in its middle; a tall one shows
    over the edge."""
    flat = hand_house(furniture=[((0.0, 0.0, 0.0), (1.0, 1.0, 0.5), "table")],
                      objects=[((0.5, 0.5, 0.52), (0.1, 0.1, 0.02), "book")])
    tall = hand_house(furniture=[((0.0, 0.0, 0.0), (1.0, 1.0, 0.5), "table")],
                      objects=[((0.5, 0.5, 0.7), (0.05, 0.05, 0.2), "vase")])
    o = 2                                         # truth index: furniture slots (2) first
    assert not tasks.visible_from(flat, o, np.array([[1.45, 0.5]]))[0]
    assert tasks.visible_from(tall, o, np.array([[1.45, 0.5]]))[0]
    goal = np.arange(4) == o
    for h, want in ((flat, False), (tall, True)):
        hj = jax.tree.map(jnp.asarray, h)
        assert bool(task_env.nav_hit(hj, hj.obj_mask, hj.obj_pos, jnp.asarray(goal), jnp.float32([1.45, 0.5]))) == want


def test_from_a_0_88_m_camera_the_table_top_hides_the_flat_object_no_more():
    """The view rule follows the camera's height (`tasks.ViewCamera`, TaskEnv.view_height): from a 0.88 m
    mast the same flat book shows over the table's edge, host and device."""
    flat = hand_house(furniture=[((0.0, 0.0, 0.0), (1.0, 1.0, 0.5), "table")],
                      objects=[((0.5, 0.5, 0.52), (0.1, 0.1, 0.02), "book")])
    xy, goal = np.array([[1.45, 0.5]]), np.arange(4) == 2
    assert tasks.visible_from(flat, 2, xy, camera=tasks.ViewCamera(height=0.88))[0]
    assert tasks.viewpoints(flat, goal, CFG, camera=tasks.ViewCamera(height=0.88)).any()
    hj = jax.tree.map(jnp.asarray, flat)
    for height, want in ((tasks.VIEW_HEIGHT, False), (0.88, True)):
        got = task_env.nav_hit(hj, hj.obj_mask, hj.obj_pos, jnp.asarray(goal), jnp.float32(xy[0]), view_height=height)
        assert bool(got) == want


# ------------------------------------------------------------------------------------ the stop record

MUG = ((0.5, 0.5, 0.56), (0.05, 0.05, 0.06), "mug")


def test_stop_instance_tells_the_object_from_its_support():
    h = jax.tree.map(jnp.asarray, hand_house(furniture=[TABLE], objects=[MUG]))
    present = h.obj_mask
    cat, d = task_env.stop_instance(h, present, h.obj_pos, jnp.float32([0.5, 0.5, 0.56]), jnp.float32([1.8, 0.5]))
    assert int(cat) == vocabulary.category_id("mug") and float(d) == pytest.approx(1.25)
    cat, d = task_env.stop_instance(h, present, h.obj_pos, jnp.float32([0.5, 0.9, 0.25]), jnp.float32([1.8, 0.5]))
    assert int(cat) == vocabulary.category_id("table") and float(d) == pytest.approx(0.8)
    cat, d = task_env.stop_instance(h, present, h.obj_pos, jnp.full(3, jnp.nan), jnp.float32([1.8, 0.5]))
    assert int(cat) == -1 and np.isnan(float(d))


def _record(S=4):
    z = jnp.zeros(S, bool)
    return task_env.TaskRecord(ended=z, stopped=z, success=z, steps=jnp.zeros(S, jnp.int32),
                               path_length=jnp.zeros(S), start_xy=jnp.zeros((S, 2)), end_xy=jnp.zeros((S, 2)),
                               obj_pos=jnp.zeros((2, 3)), stop_reason=jnp.int32([3, 3, 3, -1]),
                               stop_category=jnp.full(S, -1, jnp.int32), stop_dist=jnp.full(S, jnp.nan))


@pytest.mark.parametrize("stop, hit, steps, end_episode, want", [
    (True, True, 5, False, [metrics.SUCCESS, 3, 3, -1]),
    (True, False, 5, False, [metrics.WRONG_STOP, 3, 3, -1]),
    (False, False, 5, False, [metrics.GIVE_UP, 3, 3, -1]),
    (False, False, 10, False, [metrics.OUT_OF_STEPS, 3, 3, -1]),     # ended as the budget (10) ran out
    (False, False, 5, True, [metrics.GIVE_UP] * 3 + [-1]),           # the rest abandoned with the episode
])
def test_stop_reason_codes(stop, hit, steps, end_episode, want):
    te = task_env.TaskEnv(None, num_steps=30, max_steps=10)
    h = jax.tree.map(jnp.asarray, hand_house(furniture=[TABLE], objects=[MUG]))
    rec = _record().replace(steps=jnp.int32([steps, 0, 0, 0]))
    ep = types.SimpleNamespace(num_subtasks=jnp.int32(3))
    ws = types.SimpleNamespace(house=h, present=h.obj_mask)
    cmd = Command(control=jnp.zeros(10), end_subtask=jnp.bool_(True), stop=jnp.bool_(stop),
                  end_episode=jnp.bool_(end_episode), target=jnp.float32([0.5, 0.5, 0.56]))
    onehot = jnp.arange(4) == 0
    out = te._stop_record(rec, ep, ws, cmd, onehot, jnp.bool_(hit), jnp.bool_(True), 0, jnp.float32([1.8, 0.5, 0.0]),
                          h.obj_pos)
    assert np.asarray(out.stop_reason).tolist() == want
    assert int(out.stop_category[0]) == (vocabulary.category_id("mug") if stop else -1)
    assert np.isnan(out.stop_dist[0]) != stop and np.all(np.asarray(out.stop_category[1:]) == -1)
