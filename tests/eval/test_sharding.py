"""Sharded rollouts: with 4 (forced host) devices the row batch is split over all of them and the table
equals the single-device table (rows are independent; the only communication is gathering records).
The 4-device run is a subprocess, since XLA fixes the device count at start-up."""
import json
import os
import subprocess
import sys
import textwrap

import numpy as np

from stand_ins import TINY_CONFIG as RAW

SCRIPT = textwrap.dedent("""
    import copy, json, sys
    import jax, numpy as np
    sys.path.insert(0, "tests")
    from stand_ins import fake_encode
    from omninav_jax.eval import config as cfg_mod, run as run_mod
    from omninav_jax.sim import perception as per
    raw = json.loads(sys.argv[1])
    cfg = cfg_mod.validate(raw)
    run_mod.caption_table = lambda: per.CaptionTable.build(fake_encode)
    exp, fn = run_mod._program(cfg, cfg["chunk_size"])
    recs = []
    for lo in range(0, exp.num_rows, cfg["chunk_size"]):           # rows are independent: chunks concatenate
        ep, pr, keys, e, k = exp.rows(np.arange(lo, lo + cfg["chunk_size"]))
        recs.append(fn(ep, pr, keys))
    devices = sorted(d.id for d in recs[0].success.sharding.device_set)
    out = {f: np.concatenate([np.asarray(getattr(r, f)) for r in recs]).tolist()
           for f in ("success", "steps", "path_length", "start_xy")}
    print(json.dumps({"devices": devices, "n": len(jax.devices()), "rec": out}))
""")


def run(raw, devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(raw)], env=env, capture_output=True, text=True,
                       timeout=900, cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_four_devices_share_the_batch_and_give_the_single_device_table(tmp_path):
    # 4 rows (2 episodes x 2 methods) in one chunk over 4 devices; on 1 device in chunks of 2 rows: the
    # program of tests/eval/test_run_resume.py, which the persistent compilation cache then supplies.
    raw = dict(RAW, chunk_size=4, out=str(tmp_path / "x"))
    four, one = run(raw, 4), run(dict(raw, chunk_size=2), 1)
    assert four["n"] == 4 and four["devices"] == [0, 1, 2, 3]
    assert one["n"] == 1 and one["devices"] == [0]
    for f, v in four["rec"].items():
        np.testing.assert_allclose(np.asarray(v), np.asarray(one["rec"][f]), rtol=1e-5, atol=1e-5, err_msg=f)
