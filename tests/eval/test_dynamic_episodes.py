"""Episodes of the dynamic long-horizon task (paper, Dynamic Long-Horizon Object Navigation): four
sequential targets of different categories, all present at the start; after the first subtask the 4th
target moves to another room. For the move to leave a stale instance in memory the agent must have
seen the 4th target first: `tasks.sample` makes the 1st target the furniture the 4th stands on, and
prefers a 4th target the low head camera can map from there (large enough, not flat, on a low top).
Host-only (no world is built): houses like configs/dynamic.yaml's, start cells as the env draws them."""
import jax
import numpy as np
import pytest

from omninav_jax.eval import tasks
from omninav_jax.sim import env as wenv, houses
from omninav_jax.text import vocabulary

HC = houses.HouseConfig(min_rooms=3, max_rooms=8)
BANK, _ = houses.generate_batch(range(3000, 3008), HC)
STARTS = np.stack([wenv.start_cells(jax.tree.map(lambda x: x[i], BANK), HC, 32, i) for i in range(8)])
N = 48
EPS, INFOS = tasks.sample("dynamic", BANK, STARTS, N, seed=5, config=HC)


def _episode(i):
    ep = jax.tree.map(lambda x: np.asarray(x[i]), EPS)
    house = jax.tree.map(lambda x: x[int(ep.house)], BANK)
    return ep, house


@pytest.mark.parametrize("i", range(N))
def test_four_targets_of_different_categories_the_4th_unique_and_movable(i):
    ep, house = _episode(i)
    cats = tasks.truth_categories(house)
    F = house.furn_mask.shape[0]
    assert int(ep.num_subtasks) == 4 and int(ep.task) == tasks.DYNAMIC
    goal_cats = [set(cats[np.flatnonzero(ep.goal[s])].tolist()) for s in range(4)]
    assert all(len(g) == 1 for g in goal_cats), goal_cats
    assert len(set().union(*goal_cats)) == 4, "four different categories"
    (last,) = np.flatnonzero(ep.goal[3])
    assert last >= F and vocabulary.movable_table()[cats[last]]
    assert (cats == cats[last]).sum() == 1, "no other instance can stand in for the moved one"
    for s in range(4):        # a goal is every instance of its category (named) or one instance (described)
        g = np.flatnonzero(ep.goal[s])
        assert len(g) == 1 or set(g) == set(np.flatnonzero(cats == cats[g[0]]))


@pytest.mark.parametrize("i", range(N))
def test_the_4th_target_moves_to_another_room_after_subtask_1(i):
    ep, house = _episode(i)
    F = house.furn_mask.shape[0]
    (last,) = np.flatnonzero(ep.goal[3])
    sch = ep.schedule
    used = np.flatnonzero(sch.slot >= 0)
    assert len(used) == 1 and sch.slot[used[0]] == last - F
    e = used[0]
    assert sch.after_subtask[e] == 1 and sch.within[e] <= 0 and not sch.remove[e] and not sch.fired[e]
    room_new = tasks._room_of(house, sch.new_pos[e][None, :2])[0]
    assert room_new >= 0 and room_new != house.obj_room[last - F]
    # it rests on top of a surface piece of furniture, inside its footprint
    half = house.obj_half[last - F]
    on = [f for f in np.flatnonzero(house.furn_mask)
          if vocabulary.CATEGORIES[tasks.truth_categories(house)[f]] in tasks.SURFACES
          and np.isclose(sch.new_pos[e][2], house.furn_hi[f, 2] + half[2])
          and np.all(sch.new_pos[e][:2] >= house.furn_lo[f, :2]) and np.all(sch.new_pos[e][:2] <= house.furn_hi[f, :2])]
    assert on


@pytest.mark.parametrize("i", range(N))
def test_the_1st_target_is_the_support_of_the_4th_and_the_start_is_away_from_it(i):
    ep, house = _episode(i)
    cats = tasks.truth_categories(house)
    F = house.furn_mask.shape[0]
    (last,) = np.flatnonzero(ep.goal[3])
    sup = int(house.obj_support[last - F])
    movable = vocabulary.movable_table()
    on_top = [o for o in range(F, len(cats)) if cats[o] >= 0 and movable[cats[o]]
              and (cats == cats[o]).sum() == 1 and house.obj_support[o - F] >= 0]
    assert bool(on_top) == (sup >= 0), "an object with a support is chosen whenever the house has one"
    if sup >= 0:
        g = np.flatnonzero(ep.goal[0])
        unique = (cats == cats[sup]).sum() == 1
        assert sup in g and (unique or g.tolist() == [sup])
        name = tasks.category_name(int(cats[sup]))
        assert INFOS[i].texts[0].endswith(name) if unique else INFOS[i].texts[0] == tasks.instance_query(house, sup)[0]
    lo, hi = tasks.footprints(house)
    d = lambda xy: tasks.box_distance(xy, lo[ep.goal[0]], hi[ep.goal[0]]).min(-1)
    starts = STARTS[int(ep.house)]
    assert np.any(np.all(np.isclose(starts, ep.start[:2]), -1)), "a start cell of the house"
    assert d(ep.start[:2]) >= min(2.0, d(starts).max()), "2 m from the 1st target, or the farthest start"


def test_most_episodes_ask_for_the_support():
    sup = [int(_episode(i)[1].obj_support[np.flatnonzero(_episode(i)[0].goal[3])[0] - BANK.furn_mask.shape[1]])
           for i in range(N)]
    assert np.mean(np.array(sup) >= 0) >= 0.9


def _seeable(house, i):
    """The 4th target's preferences, from their definition: on a support whose top is at most 0.8 m, half
    height >= 4 cm, a side face covering 8 head-camera pixels (64 x 48, fovy 63.42 deg) at 1.5 m."""
    F = house.furn_mask.shape[0]
    o = i - F
    sup = int(house.obj_support[o])
    half = np.asarray(house.obj_half[o])
    pixel = 2 * 1.5 * np.tan(np.radians(63.42) / 2) / 48
    return (sup >= 0 and float(house.furn_hi[sup, 2]) <= 0.8 and half[2] >= 0.04
            and 4 * half[:2].max() * half[2] >= 8 * pixel ** 2)


@pytest.mark.parametrize("i", range(N))
def test_the_4th_target_is_one_the_head_camera_can_map_when_the_house_has_one(i):
    ep, house = _episode(i)
    cats = tasks.truth_categories(house)
    F = house.furn_mask.shape[0]
    movable = vocabulary.movable_table()
    (last,) = np.flatnonzero(ep.goal[3])
    cands = [o for o in range(F, len(cats)) if cats[o] >= 0 and movable[cats[o]] and (cats == cats[o]).sum() == 1]
    if any(_seeable(house, o) for o in cands):
        assert _seeable(house, last)
    else:
        assert last in cands


def test_most_4th_targets_can_be_mapped():
    # 5 of these 8 houses have one; over configs/dynamic.yaml's 64 houses, 77% of 128 sampled episodes
    assert np.mean([_seeable(_episode(i)[1], np.flatnonzero(_episode(i)[0].goal[3])[0]) for i in range(N)]) >= 0.6
