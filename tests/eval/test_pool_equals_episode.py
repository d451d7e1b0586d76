"""The records of the tiny run of tests/eval/test_run_resume.py (2 episodes x 2 methods, a pool of 2 slots,
7-step calls, so episodes end mid-call and rows start in slots another row left) do not depend on how the
rows are laid out:
- the episode pool gives every row the record of the whole-episode program (`Rollout.episode`: one start,
  num_steps steps, one finish), every field of every row's Record;
- with 4 (forced host) devices the pool's 4 slots are split over all of them, one slot a device, and the
  table equals the single-device one (a subprocess: XLA fixes the device count at start-up).
(A pool of 1 slot on one device, bit for bit the pool of 2, was a third check until 2026-12-24: ~150 s of
CI on 2 cores for a layout the 4-device pool runs on each of its devices; CI's 30 minutes decided it.)
Its own file, so these two other programs (the whole episode, the 4-device pool) compile
in the other test worker, beside test_run_resume's runs; the 2-slot pool itself comes from the persistent
compile cache when test_run_resume compiled it first (tests/conftest.py orders the files)."""
import copy
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np

from omninav_jax.eval import run as run_mod
from stand_ins import TINY_RUN as RAW, cpu_devices_env
from stand_ins import tiny_run_config as config

ROOT = Path(__file__).resolve().parents[2]


def test_pool_records_equal_whole_episode_records(tmp_path, stand_in_captions):
    cfg = config(tmp_path, "x")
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


SHARDED = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    sys.path.insert(0, "tests")
    from stand_ins import stand_in_caption_table
    from omninav_jax.eval import config as cfg_mod, run as run_mod
    cfg = cfg_mod.validate(json.loads(sys.argv[1]))
    run_mod.caption_table = stand_in_caption_table
    exp, pool = run_mod._program(cfg, cfg["chunk_size"])
    res = run_mod.run(cfg, log=lambda *_: None)["results"]
    devices = sorted(d.id for d in pool.slots.done.sharding.device_set)
    print(json.dumps({"devices": devices, "n": len(jax.devices()),
                      "res": {k: np.asarray(v).tolist() for k, v in res.items()}}))
""")


def test_four_devices_share_the_pool_and_give_the_single_device_table(full, tmp_path):
    raw = dict(copy.deepcopy(RAW), chunk_size=4, out=str(tmp_path / "x"), wandb={"mode": "disabled"})
    env = cpu_devices_env(4)
    r = subprocess.run([sys.executable, "-c", SHARDED, json.dumps(raw)], env=env, capture_output=True, text=True,
                       timeout=900, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    four = json.loads(r.stdout.strip().splitlines()[-1])
    assert four["n"] == 4 and four["devices"] == [0, 1, 2, 3]
    for k, v in full[1]["results"].items():
        np.testing.assert_allclose(np.asarray(four["res"][k], float), np.asarray(v, float), rtol=1e-5, atol=1e-5,
                                   err_msg=k)
