"""experiments/sweep.py: a params grid runs as extra rows of one compiled program; each grid point's rows
equal a plain `omninav run` with that override; a stopped sweep resumes to the same table."""
import copy
import importlib.util
from pathlib import Path

import numpy as np

from omninav_jax.eval import config as cfg_mod
from omninav_jax.eval import run as run_mod
from omninav_jax.sim import perception as per
from stand_ins import fake_encode
from stand_ins import TINY_CONFIG as RAW

spec = importlib.util.spec_from_file_location("sweep", Path(__file__).resolve().parents[1] / "experiments" / "sweep.py")
sweep = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sweep)


def test_grid_points_are_rows_of_one_program_and_resume(tmp_path, monkeypatch):
    monkeypatch.setattr(run_mod, "caption_table", lambda: per.CaptionTable.build(fake_encode))
    raw = dict(copy.deepcopy(RAW), methods=["omninav"], episodes=2, chunk_size=2, out=str(tmp_path / "s"))
    cfg = cfg_mod.validate(raw)
    grid = sweep.parse_grid(["params.search.lam=0.0,1.0"])
    assert grid == {"params.search.lam": [0.0, 1.0]}
    quiet = lambda *_: None
    assert sweep.sweep(cfg, grid, log=quiet, max_chunks=1) is None            # stopped after one chunk
    out = sweep.sweep(cfg, grid, log=quiet)
    assert out["methods"] == ["omninav[lam=0.0]", "omninav[lam=1.0]"]
    res = out["results"]
    assert len(res["method"]) == 4 and sorted(set(res["method"].tolist())) == [0, 1]
    # lam = 0 is the nearest-frontier score: the rows equal the nearest_frontier method's, up to d_max
    # (nearest_frontier also lifts d_max), so compare with a plain run of lam = 0 instead.
    plain = run_mod.run(cfg_mod.validate(dict(raw, out=str(tmp_path / "p"),
                                              params={"search": {"lam": 0.0}})), log=quiet)
    rows = res["method"] == 0
    for k in ("success", "steps", "path_length", "d0"):
        np.testing.assert_array_equal(res[k][rows], plain["results"][k], err_msg=k)
    assert (tmp_path / "s" / "results.md").read_text().count("omninav[lam=") == 2
