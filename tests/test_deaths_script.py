"""experiments/deaths.py's removals on a constructed trace, found by hand: which slot disappears when, with
the counts of that step's filter and the distance to the nearest true box of its category."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import deaths  # noqa: E402


def test_removals_of_a_constructed_trace():
    T, N = 4, 3
    valid = np.array([[1, 1, 0], [1, 1, 1], [1, 0, 1], [0, 0, 1]], bool)   # slot 1 dies at 2, slot 0 at 3
    xy = np.zeros((T, N, 2))
    xy[:, 0] = [5.0, 5.0]                                 # slot 0: 2 m right of the box of category 7
    xy[:, 1] = [0.5, 0.5]                                 # slot 1: inside the box of category 3
    category = np.tile([7, 3, 3], (T, 1))
    counts = np.zeros((T, N, 3), int)
    counts[2, 1] = [0, 11, 0]
    counts[3, 0] = [1, 4, 2]
    points = np.tile([40, 6, 9], (T, 1))
    lo = np.array([[0.0, 0.0], [1.0, 4.0], [np.inf, np.inf]])
    hi = np.array([[1.0, 1.0], [3.0, 6.0], [-np.inf, -np.inf]])
    cat = np.array([3, 7, 7])                             # the third is an empty slot (inverted box)
    got = deaths.removals(valid, xy, category, counts, points, lo, hi, cat)
    assert [(r["step"], r["slot"], r["category"], r["points"], r["counts"]) for r in got] == \
        [(2, 1, 3, 6, (0, 11, 0)), (3, 0, 7, 40, (1, 4, 2))]
    assert got[0]["dist"] == 0.0 and np.isclose(got[1]["dist"], 2.0)
    text = deaths.table([("a", got), ("b", [])], ["a", "b"], near=1.0)
    assert "| a | 1 | 2 | 1 | 6 | 0.0 / 11.0 / 0.0 |" in text and "| b | 1 | 0 | 0 | - |" in text


def test_removals_of_a_category_the_house_lacks_are_far():
    valid = np.array([[1], [0]], bool)
    got = deaths.removals(valid, np.zeros((2, 1, 2)), np.array([[5], [5]]), np.zeros((2, 1, 3), int),
                          np.ones((2, 1), int), np.zeros((1, 2)), np.ones((1, 2)), np.array([3]))
    assert got[0]["dist"] == np.inf


def test_last_target_categories_are_those_of_the_last_subtask_goal():
    goal = np.zeros((4, 5), bool)
    goal[0, 1] = True                                     # subtask 1: truth instance 1
    goal[2, [0, 3]] = True                                # subtask 3 (the last of 3): instances 0 and 3
    goal[3, 4] = True                                     # padding beyond num_subtasks: not read
    category = np.array([7, 2, 9, 7, 5])
    assert deaths.last_target_categories(goal, 3, category) == [7]
    assert deaths.last_target_categories(goal, 1, category) == [2]
