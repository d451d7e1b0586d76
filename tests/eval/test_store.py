import json

import numpy as np
import pytest

from omninav_jax.eval import store
from omninav_jax.eval.store import ResultStore, config_hash
from reference import eval_metrics as ref

CFG = {"name": "t", "task": "objectnav", "methods": ["a", "b"], "episodes": 4, "seed": 0,
       "out": "x", "wandb": {"mode": "offline"}, "progress": True}


def _chunk(seed):
    return ref.random_results(np.random.default_rng(seed), methods=2, episodes=3)


def test_config_hash_ignores_presentation_keys_only():
    h = config_hash(CFG)
    assert h == config_hash({**CFG, "out": "elsewhere", "wandb": {"mode": "disabled"}, "progress": False})
    assert h == config_hash({**CFG, "chunk_size": 7, "pool_steps": 3})     # batching changes no result
    assert h == config_hash(dict(reversed(list(CFG.items()))))  # key order does not matter
    agent = {**CFG, "agent": {}}                                # nor how the geodesic compiles (bit-equal forms)
    assert config_hash(agent) == config_hash({**agent, "agent": {"search": {"sweep_loop": "kernel", "sweep_unroll": 2}}})
    assert config_hash(agent) != config_hash({**agent, "agent": {"search": {"max_passes": 8, "sweep_loop": "kernel"}}})
    assert h != config_hash({**CFG, "seed": 1})
    assert len(h) == 64
    with pytest.raises(ValueError, match="plain JSON"):
        config_hash({**CFG, "seed": object()})


def test_write_done_load_roundtrip(tmp_path):
    s = ResultStore(tmp_path / "run", CFG)
    assert s.done() == []
    c0, c1, c2 = _chunk(0), _chunk(1), _chunk(2)
    s.write(2, c2)
    s.write(0, c0)
    s.write(1, c1)
    assert s.done() == [0, 1, 2]
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["config"] == CFG and manifest["config_hash"] == config_hash(CFG)
    # reopen (a resume) and load: rows sorted by (episode, method), ties in chunk-index order, dtypes kept
    s = ResultStore(tmp_path / "run", {**CFG, "out": "moved"})
    out = s.load()
    cat = {k: np.concatenate([c0[k], c1[k], c2[k]]) for k in c0}
    order = np.lexsort((cat["method"], cat["episode"]))
    assert (np.diff(out["episode"]) >= 0).all()
    for k, v in c0.items():
        np.testing.assert_array_equal(out[k], cat[k][order])
        assert out[k].dtype == v.dtype
    assert s.next_index() == 3
    np.testing.assert_array_equal(s.rows_done(2), np.unique(cat["episode"] * 2 + cat["method"]))


def test_write_validates_schema(tmp_path):
    s = ResultStore(tmp_path, CFG)
    bad = _chunk(0)
    del bad["overflow"]
    with pytest.raises(ValueError, match="overflow"):
        s.write(0, bad)
    bad = _chunk(0)
    bad["method"][0] = 2  # only two methods in the config
    with pytest.raises(ValueError, match="method"):
        s.write(0, bad)
    with pytest.raises(ValueError, match="cannot be stored"):
        s.write(0, {**_chunk(0), "note": np.array(["x"], dtype=object)})
    assert s.done() == []


def test_other_config_is_refused_and_fresh_clears(tmp_path):
    ResultStore(tmp_path, CFG).write(0, _chunk(0))
    with pytest.raises(ValueError, match="different config.*another `out`.*--fresh"):
        ResultStore(tmp_path, {**CFG, "episodes": 8})
    s = ResultStore(tmp_path, {**CFG, "episodes": 8}, fresh=True)
    assert s.done() == []
    assert json.loads((tmp_path / "manifest.json").read_text())["config"]["episodes"] == 8


def test_a_results_version_bump_stops_old_stores_resuming(tmp_path, monkeypatch):
    from omninav_jax.eval import store

    ResultStore(tmp_path, CFG).write(0, _chunk(0))
    old, now = config_hash(CFG), store.RESULTS_VERSION
    monkeypatch.setattr(store, "RESULTS_VERSION", now + 1)
    assert config_hash(CFG) != old
    with pytest.raises(ValueError, match="different config"):
        ResultStore(tmp_path, CFG)
    monkeypatch.setattr(store, "RESULTS_VERSION", now)
    assert config_hash(CFG) == old and ResultStore(tmp_path, CFG).done() == [0]


def test_chunks_without_manifest_are_refused(tmp_path):
    ResultStore(tmp_path, CFG).write(0, _chunk(0))
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(ValueError, match="no manifest.json"):
        ResultStore(tmp_path, CFG)


def test_corrupt_manifest_names_file(tmp_path):
    ResultStore(tmp_path, CFG)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(ValueError, match="manifest.json: unreadable manifest"):
        ResultStore(tmp_path, CFG)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "missing_field"])
def test_corrupt_chunk_names_file(tmp_path, damage):
    s = ResultStore(tmp_path, CFG)
    path = s.write(0, _chunk(0))
    s.write(1, _chunk(1))
    if damage == "truncate":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"\x00" * 100)
    else:
        c = _chunk(0)
        del c["steps"]
        np.savez(path, **c)  # a well-formed file with the wrong content
    with pytest.raises(ValueError, match="chunk_00000.npz"):
        s.load()


def test_crash_temp_files_are_ignored_and_cleaned(tmp_path):
    s = ResultStore(tmp_path, CFG)
    s.write(0, _chunk(0))
    # what a crash between open and rename leaves: a temporary name, half a file
    tmp = tmp_path / ".chunk_00001.npz.abc123.tmp"
    tmp.write_bytes(b"PK\x03\x04half")
    other = tmp_path / ".notes.tmp"  # not a name the store writes: left alone
    other.write_text("mine")
    assert s.done() == [0]
    s2 = ResultStore(tmp_path, CFG)
    assert not tmp.exists() and other.exists()
    assert s2.done() == [0] and len(s2.load()["method"]) == 6


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    s = ResultStore(tmp_path, CFG)

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(store.np, "savez", boom)
    with pytest.raises(OSError, match="disk full"):
        s.write(0, _chunk(0))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json"]
