"""Checks of a rollout's Record that hold for every row of every navigation task, shared by the tests
that run rollouts (no program of their own)."""
import numpy as np

from omninav_jax.eval import metrics


def assert_stop_reasons_agree(rec, num_subtasks, max_steps: int, what: str = ""):
    """Issue 34's per-subtask fields agree with the Record, row by row (rec: a Record of [rows, S] fields as
    NumPy; num_subtasks [rows]): a subtask past the episode's count has no reason, every real one has one;
    success iff the reason is success; a stop that failed is a wrong stop; a give-up ended without a stop
    before the budget; out_of_steps never ended or ended as the budget ran out; a stop has a true category
    and a finite distance, nothing else does."""
    why = np.asarray(rec.stop_reason)
    real = np.arange(why.shape[1])[None, :] < np.asarray(num_subtasks)[:, None]
    assert (why[~real] == metrics.STOP_UNKNOWN).all() and (why[real] >= 0).all(), what
    np.testing.assert_array_equal(why == metrics.SUCCESS, rec.success, err_msg=what)
    np.testing.assert_array_equal(why == metrics.WRONG_STOP, rec.stopped & ~rec.success, err_msg=what)
    give_up, out = why == metrics.GIVE_UP, why == metrics.OUT_OF_STEPS
    assert not (give_up & ~(rec.ended & ~rec.stopped & (rec.steps < max_steps))).any(), what
    assert not (out & ~(~rec.stopped & (~rec.ended | (rec.steps >= max_steps)))).any(), what
    np.testing.assert_array_equal(rec.stop_category >= 0, rec.stopped, err_msg=what)
    np.testing.assert_array_equal(np.isfinite(rec.stop_dist), rec.stopped, err_msg=what)
