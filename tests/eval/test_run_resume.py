"""`omninav run` end to end on a tiny config: a run stopped after one chunk and resumed writes the same
table as an uninterrupted run; the same config twice gives the same table; results, tables and plots
are written. Tiny world (16 x 12 depth, 20 steps), one compiled program for the module."""
import copy

import numpy as np

from omninav_jax.eval import config as cfg_mod
from omninav_jax.eval import run as run_mod
from stand_ins import TINY_CONFIG as RAW



def config(tmp_path, name):
    d = copy.deepcopy(RAW)
    d["out"] = str(tmp_path / name)
    return cfg_mod.validate(d)


def test_resume_after_interruption_gives_the_same_table(tmp_path, monkeypatch):
    from omninav_jax.sim import perception as per
    from stand_ins import fake_encode             # consistent stand-in embeddings, no model load
    monkeypatch.setattr(run_mod, "caption_table", lambda: per.CaptionTable.build(fake_encode))
    full = run_mod.run(config(tmp_path, "full"), log=lambda *_: None)
    cut = config(tmp_path, "cut")
    assert run_mod.run(cut, max_chunks=1, log=lambda *_: None) is None          # "killed" after chunk 0
    assert len(list((tmp_path / "cut").glob("chunk_*.npz"))) == 1
    resumed = run_mod.run(cut, log=lambda *_: None)
    for k, v in full["results"].items():
        np.testing.assert_array_equal(v, resumed["results"][k], err_msg=k)
    assert (tmp_path / "full" / "results.md").read_text().split("\n", 1)[1] == \
        (tmp_path / "cut" / "results.md").read_text().split("\n", 1)[1]
    assert (tmp_path / "full" / "per_subtask.png").stat().st_size > 0
    assert list((tmp_path / "full" / "wandb").glob("offline-run-*"))
    # 2 episodes x 2 methods, episode-major rows
    np.testing.assert_array_equal(full["results"]["method"], [0, 1, 0, 1])
    np.testing.assert_array_equal(full["results"]["episode"], [0, 0, 1, 1])
