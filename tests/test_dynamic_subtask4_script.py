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
