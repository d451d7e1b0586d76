"""`omninav demo memory`: the memory demo on the analytic scene, with real MiniLM embeddings."""
import subprocess
import sys

import numpy as np

from omninav_jax import demo
from omninav_jax.text import embedding


def test_memory_demo_removes_moved_mug_and_keeps_occluded_book(tmp_path):
    out = demo.run(tmp_path, frames=14, verbose=False)
    h = out["history"]
    assert all(b == 1.0 for b in h["mug"][:6])
    assert h["mug"][6] < 0.1 and np.all(np.isnan(h["mug"][7:]))         # old instance gone
    assert np.all(np.isnan(h["mug (moved)"][:6])) and h["mug (moved)"][6] == 1.0
    assert min(h["book"]) > 0.99 and min(h["table"]) > 0.99           # occlusion did not hurt the book
    assert (tmp_path / "beliefs.png").stat().st_size > 10_000


def test_real_sentence_embeddings_are_offline_and_meaningful():
    e = embedding.encode(["a white ceramic mug", "a white porcelain cup", "a large wooden bed"])
    assert e.shape == (3, 384)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, rtol=1e-5)
    assert e[0] @ e[1] > e[0] @ e[2] + 0.2                               # mug is closer to cup than to bed


def test_cli_help():
    r = subprocess.run([sys.executable, "-m", "omninav_jax.cli", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "demo" in r.stdout
