"""experiments/dynamic_subtask4.py: its per-step reduction on a constructed step trace and its per-row
numbers on constructed summaries, counted by hand; a test config is refused."""
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import dynamic_subtask4 as d4  # noqa: E402

from omninav_jax.eval import metrics  # noqa: E402
from omninav_jax.memory import progress_map as pm  # noqa: E402


def test_step_summary_counts_instances_near_each_place_and_the_room_cells():
    # 4 instance slots: cat 7 at the old place (0.5 m off), cat 7 at the new place, cat 3 at the new place,
    # an invalid cat 7 at the old place
    out = dict(subtask=jnp.int32(3), inst_valid=jnp.array([True, True, True, False]),
               inst_category=jnp.array([7, 7, 3, 7]),
               inst_xy=jnp.array([[0.5, 0.0], [5.0, 5.2], [5.0, 5.0], [0.0, 0.0]]),
               progress=jnp.array([[pm.UNKNOWN, pm.OBSERVED], [pm.EXPLORED, pm.EXPLORED]], jnp.int8),
               frontier=jnp.array([[True, False], [True, True]]), goal_px=jnp.array([0, 0, 0, 12]),
               goal_detected=jnp.array([False, False, False, True]))
    room = jnp.array([[True, True], [True, False]])
    s = d4.step_summary(out, jnp.array([0.0, 0.0]), jnp.array([5.0, 5.0]), room, 7)
    got = {k: int(v) for k, v in s.items()}
    assert got == dict(subtask=3, n_old=1, n_new=1, seen=2, explored=1, frontiers=3, goal_px=12, goal_detected=1)


def test_free_dist_is_the_distance_to_the_planning_map_outside_the_robots_disk():
    # 9 x 9 seen floor, 1 m cells from (0, 0); an obstacle at cell (1, 1); the robot at cell (1, 2)
    occ = jnp.zeros((9, 9), bool).at[1, 1].set(True)
    out = dict(subtask=jnp.int32(0), inst_valid=jnp.zeros(1, bool), inst_category=jnp.zeros(1, jnp.int32),
               inst_xy=jnp.zeros((1, 2)), progress=jnp.full((9, 9), pm.OBSERVED, jnp.int8), occupied=occ,
               frontier=jnp.zeros((9, 9), bool), goal_px=jnp.zeros(4, jnp.int32), goal_detected=jnp.zeros(4, bool),
               exhausted=jnp.bool_(True), base=jnp.array([1.5, 2.5, 0.0]))
    z = jnp.zeros(2)
    # inflate 1: cells within one (Chebyshev) of (1, 1) are closed; the nearest open one is (1, 3), 1 away
    s = d4.step_summary(out, z, z, jnp.zeros((9, 9), bool), 0, grid=((0.0, 0.0), 1.0, 1))
    assert float(s["free_dist"]) == 1.0 and bool(s["exhausted"])
    # inflate 3: closed up to (4, 4); the nearest open cell is (1, 5), 3 away
    s = d4.step_summary(out, z, z, jnp.zeros((9, 9), bool), 0, grid=((0.0, 0.0), 1.0, 3))
    assert float(s["free_dist"]) == 3.0


def _summary():
    # 10 steps: subtask 1 at steps 0-2, the move at step 3 (subtask 2), subtask 4 from step 7
    sub = np.array([0, 0, 0, 1, 1, 2, 2, 3, 3, 3])
    return dict(subtask=sub, n_old=np.array([0, 0, 1, 1, 1, 1, 0, 0, 0, 0]),
                n_new=np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 1]), seen=np.array([0, 0, 0, 0, 5, 6, 8, 8, 9, 10]),
                explored=np.array([0, 0, 0, 0, 1, 2, 3, 4, 4, 4]), frontiers=np.array([9, 9, 9, 9, 9, 9, 9, 0, 0, 0]),
                goal_px=np.array([0, 0, 0, 0, 0, 3, 0, 0, 4, 5]),
                goal_detected=np.array([0, 0, 0, 0, 0, 1, 0, 0, 0, 1], bool))


def test_row_stats_reads_the_move_and_the_start_of_subtask_4():
    st = d4.row_stats(_summary(), room_size=16, reason=metrics.GIVE_UP, steps=3)
    assert st == {"before move": True, "stale": False, "at new": True, "room seen": 0.5, "room explored": 0.25,
                  "frontiers": 0, "in view": 2, "detected": 1, "steps": 3, "end": "give_up"}
    early = {k: v[:6] for k, v in _summary().items()}              # ended before subtask 4 began
    assert d4.row_stats(early, 16, metrics.STOP_UNKNOWN, 0) is None


def test_table_groups_rows_by_how_subtask_4_ended():
    a = d4.row_stats(_summary(), 16, metrics.GIVE_UP, 3)
    b = dict(a, end="success", stale=True, **{"in view": 0})
    rows = [dict(a, method="omninav"), dict(b, method="omninav")]
    text = d4.table(rows)
    assert "| omninav | all | 2 | 1.00 | 0.50 |" in text          # mapped before: both; stale: one of two
    assert "| omninav | give_up | 1 | 1.00 | 0.00 |" in text and "| omninav | success | 1 | 1.00 | 1.00 |" in text
    assert text.splitlines()[2].endswith("| 0.50 |")              # in view at all: one of two


def test_a_test_config_is_refused():
    with pytest.raises(ValueError, match="split test"):
        d4.main([str(Path(__file__).resolve().parents[1] / "configs" / "dynamic.yaml"), "--episodes", "0"])


def test_reachable_frontiers_tells_the_inflation_from_a_wall():
    # 12 x 7 seen floor, 1 m cells; a wall at row 6 with a 1-cell gap at (6, 3); the robot at (2, 3) on the
    # left; frontier cells (10, 1..5) on the right, and (0, 0) on the left
    occ = np.zeros((12, 7), bool)
    occ[6] = True
    occ[6, 3] = False
    progress = np.full((12, 7), pm.OBSERVED, np.int8)
    frontier = np.zeros((12, 7), bool)
    frontier[10, 1:6] = True
    frontier[0, 0] = True
    base = np.array([2.5, 3.5, 0.0])
    # inflate 1 closes the gap for the planning map; the traversable map goes through it
    assert d4.reachable_frontiers(progress, occ, frontier, base, ((0.0, 0.0), 1.0, 1)) == {"reach plan": 1,
                                                                                             "reach trav": 6}
    assert d4.reachable_frontiers(progress, occ, frontier, base, ((0.0, 0.0), 1.0, 0)) == {"reach plan": 6,
                                                                                             "reach trav": 6}
    occ[6, 3] = True                                             # no gap: nothing on the right is reachable
    assert d4.reachable_frontiers(progress, occ, frontier, base, ((0.0, 0.0), 1.0, 0)) == {"reach plan": 1,
                                                                                             "reach trav": 1}


def test_spurious_obstacles_are_those_far_from_every_true_footprint():
    # an open 12 x 7 floor with one true box at (2, 0); the map also holds a noise cell at (6, 3) that,
    # inflated by 3, cuts the floor from wall to wall, and one at (4, 1), two cells from the box (spurious,
    # not more than three away); frontier cells (10, 1..5)
    occ = np.zeros((12, 7), bool)
    occ[2, 0] = occ[6, 3] = occ[4, 1] = True
    true = np.zeros((12, 7), bool)
    true[2, 1] = True                                          # the box, one cell off: not spurious
    progress = np.full((12, 7), pm.OBSERVED, np.int8)
    frontier = np.zeros((12, 7), bool)
    frontier[10, 1:6] = True
    got = d4.reachable_frontiers(progress, occ, frontier, np.array([0.5, 3.5, 0.0]), ((0.0, 0.0), 1.0, 3), true)
    # the box's own cell is observed and not occupied in the map: false free 1 (plus the wall cell at
    # (8, 5) below, which the map never marked: 2)
    assert got == {"spurious": 2, "spurious >3": 1, "false free": 1, "reach plan": 0, "reach trav": 5,
                   "reach clean": 5}
    true[8, 5] = True
    got = d4.reachable_frontiers(progress, occ, frontier, np.array([0.5, 3.5, 0.0]), ((0.0, 0.0), 1.0, 3), true)
    assert got["false free"] == 2 and got["spurious"] == 2
    walls = np.zeros((12, 7), bool)
    walls[8, 4:6] = True                                       # (8, 4) seen and occupied, (8, 5) seen and free
    occ[8, 4] = True
    got = d4.reachable_frontiers(progress, occ, frontier, np.array([0.5, 3.5, 0.0]), ((0.0, 0.0), 1.0, 0), true,
                                 walls)
    assert got["walls seen"] == 2 and got["walls free"] == 1
