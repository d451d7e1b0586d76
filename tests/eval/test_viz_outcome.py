"""`eval.viz.outcome_lines` on hand-made records: one line per real subtask, none for the padding subtasks
of a one-subtask task (InstanceNav's picture once listed "subtask 2: unknown (0 steps)"), none past the
subtask where the episode stopped."""
import numpy as np

from omninav_jax.eval import metrics, viz
from omninav_jax.text import vocabulary


def _logged(reason, ended, steps):
    cat = vocabulary.CATEGORIES.index("plant")
    trace = {"progress": np.zeros((1, 4, 4), np.int8), "base": np.zeros((1, 3))}
    rec = {"stop_reason": np.asarray(reason), "ended": np.asarray(ended), "steps": np.asarray(steps)}
    return viz.Logged(trace=trace, record=rec, origin=np.zeros(2), cell_size=0.1,
                      target_category=np.full(len(reason), cat), title="t", num_steps=1)


def test_padding_subtasks_are_not_listed():
    U = metrics.STOP_UNKNOWN
    lines = viz.outcome_lines(_logged([metrics.SUCCESS, U, U, U], [True, False, False, False], [207, 0, 0, 0]))
    assert lines == ["subtask 1: plant: success (207 steps)"]


def test_every_real_subtask_up_to_the_last_begun():
    lg = _logged([metrics.SUCCESS, metrics.GIVE_UP, metrics.OUT_OF_STEPS, metrics.OUT_OF_STEPS],
                 [True, True, False, False], [90, 40, 500, 0])
    assert viz.outcome_lines(lg) == ["subtask 1: plant: success (90 steps)", "subtask 2: plant: gave up (40 steps)",
                                     "subtask 3: plant: out of steps (500 steps)"]
