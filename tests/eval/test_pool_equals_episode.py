"""The episode pool gives every row the record of the whole-episode program (`Rollout.episode`: one start,
num_steps steps, one finish): on the tiny run of tests/eval/test_run_resume.py (2 episodes x 2 methods,
2 slots, 7-step calls, so episodes end mid-call and rows start in slots another row left), every field of
every row's Record is the same. Its own file: the second compiled program (the whole episode) then builds
in the other test worker, beside test_run_resume's runs."""
import copy

import jax
import numpy as np

from omninav_jax.eval import config as cfg_mod
from omninav_jax.eval import run as run_mod
from omninav_jax.sim import perception as per
from stand_ins import TINY_CONFIG, fake_encode


def test_pool_records_equal_whole_episode_records(tmp_path, monkeypatch):
    monkeypatch.setattr(run_mod, "caption_table", lambda: per.CaptionTable.build(fake_encode))
    cfg = cfg_mod.validate(dict(copy.deepcopy(TINY_CONFIG), pool_steps=7, out=str(tmp_path / "x")))
    exp, pool = run_mod._program(cfg, cfg["chunk_size"])
    rows = np.arange(exp.num_rows)
    assert pool.rows < len(rows)                 # slots are reused

    got = {}

    def write(rec, idx):
        for j, r in enumerate(idx):
            got[int(r)] = jax.tree.map(lambda x: np.asarray(x)[j], rec)

    run_mod._run_pool(exp, pool, rows, write, chunk=1, max_chunks=None, progress=False)
    assert sorted(got) == rows.tolist()
    ep, params, keys, _, _ = exp.rows(rows)
    whole = jax.tree.map(np.asarray, exp.rollout.compiled(len(rows))(ep, params, keys))
    assert whole.ended[:, 0].all() and whole.path_length[:, 0].max() > 0      # the episodes moved and ended
    assert whole.steps[:, 0].max() % cfg["pool_steps"] != 0                  # mid-call
    for name in whole.__dataclass_fields__:
        want = np.asarray(getattr(whole, name))
        have = np.stack([np.asarray(getattr(got[r], name)) for r in rows.tolist()])
        np.testing.assert_allclose(have.astype(float), want.astype(float), rtol=1e-6, atol=1e-6, err_msg=name)
