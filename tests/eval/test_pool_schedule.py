"""The episode pool's host loop (`eval.run._run_pool`) with a stand-in pool whose episodes have known,
unequal lengths (no JAX program): every row finishes exactly once with its own record, a slot takes the
next row when its episode ends, finished rows are written in chunks, and `max_chunks` stops early."""
import numpy as np
from hypothesis import given, strategies as st

from omninav_jax.eval import run as run_mod


class Rows:
    """Stand-in Experiment: rows(idx) -> (ep, params, keys, episode, method), all the row index itself."""

    def rows(self, idx):
        idx = np.asarray(idx)
        return idx, idx, idx, idx, idx


class FakePool:
    """Slots stepping `steps` a call; row r's episode lasts length[r] steps. The record of a slot is
    (row, steps taken when it ended), frozen once done, like Rollout.step's."""

    def __init__(self, rows, steps, length):
        self.rows, self.steps, self.length = rows, steps, length
        self.row = np.full(rows, -1)
        self.t = np.zeros(rows, int)
        self.ended_at = np.zeros(rows, int)
        self.calls = 0

    def advance(self, ep, params, keys, fresh):
        assert (ep == params).all() and (ep == keys).all()
        fresh = np.asarray(fresh)
        self.row[fresh], self.t[fresh], self.ended_at[fresh] = ep[fresh], 0, 0
        assert (self.row == ep).all(), "a slot that goes on must be passed its own row again"
        for _ in range(self.steps):
            live = self.t < self.length[self.row]
            self.t[live] += 1
            now = live & (self.t >= self.length[self.row])
            self.ended_at[now] = self.t[now]
        self.calls += 1
        done = self.t >= self.length[self.row]
        return {"row": self.row.copy(), "ended_at": self.ended_at.copy()}, done


def run(n_rows, slots, steps, length, chunk, max_chunks=None):
    pool = FakePool(slots, steps, np.asarray(length))
    written, lines = [], []
    stopped = run_mod._run_pool(Rows(), pool, np.arange(n_rows), lambda rec, rows: written.append((rec, rows)),
                                chunk, max_chunks, progress=False, log=lines.append)
    # a line before and after the first (compiling) call, then one line per written chunk, with its row count
    assert lines[0].startswith("compiling the rollout (") and lines[1].startswith("compiling the rollout: ")
    assert [ln.split(",")[0] for ln in lines[2:]] == [f"chunk {i + 1}: {len(r)} rows" for i, (_, r) in enumerate(written)]
    return stopped, written, pool


@given(st.lists(st.integers(1, 60), min_size=1, max_size=40), st.integers(1, 8), st.integers(1, 20),
       st.integers(1, 9))
def test_every_row_finishes_once_with_its_own_record(length, slots, steps, chunk):
    stopped, written, pool = run(len(length), slots, steps, length, chunk)
    assert not stopped
    rows = np.concatenate([r for _, r in written])
    assert sorted(rows.tolist()) == list(range(len(length)))
    for rec, r in written:
        assert len(r) <= chunk
        np.testing.assert_array_equal(rec["row"], r)                      # the record is that row's
        np.testing.assert_array_equal(rec["ended_at"], np.asarray(length)[r])
    assert all(len(r) == chunk for _, r in written[:-1])
    # a slot is refilled at the first call boundary after its episode ends: never more calls than a
    # serial schedule of ceil(length / steps) calls per row over the busiest slot needs
    per_row = -(-np.asarray(length) // steps)
    assert pool.calls <= per_row.sum()
    assert pool.calls >= per_row.max() and pool.calls >= -(-per_row.sum() // slots)


def test_short_rows_make_room_for_the_queue():
    # 2 slots; row 0 is long (50 steps), rows 1..4 short (5): they run one after another in the other
    # slot, all within the long row's 5 calls of 10 steps.
    stopped, written, pool = run(5, 2, 10, [50, 5, 5, 5, 5], chunk=5)
    assert not stopped and pool.calls == 5
    np.testing.assert_array_equal(np.sort(written[0][1]), np.arange(5))


def test_max_chunks_stops_after_that_many_chunks():
    stopped, written, _ = run(10, 2, 5, [7] * 10, chunk=3, max_chunks=2)
    assert stopped and len(written) == 2 and sum(len(r) for _, r in written) == 6
    stopped, written, _ = run(6, 2, 5, [7] * 6, chunk=3, max_chunks=2)     # exactly done: not "stopped"
    assert not stopped and len(written) == 2
