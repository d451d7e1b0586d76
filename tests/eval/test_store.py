import hashlib
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from omninav_jax.eval import store
from omninav_jax.eval.store import ResultStore, StoreError, config_hash
from reference import eval_metrics as ref

CFG = {"name": "t", "task": "objectnav", "methods": ["a", "b"], "episodes": 4, "seed": 0,
       "out": "x", "wandb": {"mode": "offline"}, "progress": True}


def _chunk(seed, episodes=3, first=0):
    c = ref.random_results(np.random.default_rng(seed), methods=2, episodes=episodes)
    c["episode"] = c["episode"] + first
    return c


def _files(d):
    return sorted(p.name for p in d.iterdir())


def _writer(path, config=CFG, **kw):
    notes = []
    return ResultStore(path, config, warn=notes.append, **kw), notes


def test_config_hash_ignores_presentation_keys_and_the_episode_count_only():
    h = config_hash(CFG)
    assert h == config_hash({**CFG, "out": "elsewhere", "wandb": {"mode": "disabled"}, "progress": False})
    assert h == config_hash({**CFG, "chunk_size": 7, "pool_steps": 3})     # batching changes no result
    assert h == config_hash({**CFG, "episodes": 9})                        # how many rows, not what they hold
    assert config_hash(CFG, drop=store.NON_RESULT_KEYS) != config_hash({**CFG, "episodes": 9},
                                                                      drop=store.NON_RESULT_KEYS)  # format 1
    assert h == config_hash(dict(reversed(list(CFG.items()))))  # key order does not matter
    agent = {**CFG, "agent": {}}                                # nor how the geodesic compiles (bit-equal forms)
    assert config_hash(agent) == config_hash({**agent, "agent": {"search": {"sweep_loop": "kernel", "sweep_unroll": 2}}})
    assert config_hash(agent) != config_hash({**agent, "agent": {"search": {"max_passes": 8, "sweep_loop": "kernel"}}})
    assert h != config_hash({**CFG, "seed": 1})
    assert len(h) == 64
    with pytest.raises(StoreError, match="plain JSON"):
        config_hash({**CFG, "seed": object()})


def test_config_hash_takes_non_finite_floats():
    """A config may hold inf (obstacle_range .inf): it hashes, apart from any finite value and from -inf."""
    def with_range(r):
        return {**CFG, "params": {"memory": {"obstacle_range": r}}}
    hs = {config_hash(with_range(r)) for r in (float("inf"), float("-inf"), 3.0, 1e308)}
    assert len(hs) == 4
    assert config_hash(with_range(float("inf"))) == config_hash(with_range(float("inf")))


def test_chunks_record_the_device_their_rows_ran_on(tmp_path, monkeypatch):
    """Each chunk names the device of its rows (a GPU result names its card); made_on counts rows by device
    and results.md states it (report.made_on_line)."""
    import jax

    from omninav_jax.eval import report

    here = f"{jax.devices()[0].platform}: {jax.devices()[0].device_kind}"
    assert store.device() == here
    s, _ = _writer(tmp_path / "run")
    s.write(0, _chunk(0))
    monkeypatch.setattr(store, "device", lambda: "gpu: NVIDIA H100 80GB HBM3")
    s.write(1, _chunk(1, first=3))
    n0, n1 = len(_chunk(0)["method"]), len(_chunk(1, first=3)["method"])
    assert s.made_on() == {here: n0, "gpu: NVIDIA H100 80GB HBM3": n1}
    assert report.made_on_line({"gpu: NVIDIA H100 80GB HBM3": 2721, "cpu: cpu": 279}) == \
        "Rows made on: cpu: cpu (279), gpu: NVIDIA H100 80GB HBM3 (2,721)."


def test_write_done_load_roundtrip(tmp_path):
    s, _ = _writer(tmp_path / "run")
    assert s.done() == []
    c0, c1, c2 = _chunk(0), _chunk(1, first=3), _chunk(2, episodes=1, first=6)
    s.write(2, c2)
    s.write(0, c0)
    s.write(1, c1)
    assert s.done() == [0, 1, 2]
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["config"] == CFG and manifest["config_hash"] == config_hash(CFG)
    assert manifest["format"] == 2
    assert manifest["versions"] == store.versions() and set(manifest["versions"]) == {"jax", "mujoco", "mujoco-mjx"}
    for i in range(3):
        e = manifest["chunks"][f"chunk_{i:05d}.npz"]
        data = (tmp_path / "run" / f"chunk_{i:05d}.npz").read_bytes()
        assert e["bytes"] == len(data) and e["rows"] == len((c0, c1, c2)[i]["method"])
        assert e["device"] == store.device()
        assert e["sha256"] == hashlib.sha256(data).hexdigest()
    s.close()
    # reopen (a resume) and load: rows sorted by (episode, method), dtypes kept; episodes=4 keeps 0..3
    s, notes = _writer(tmp_path / "run", {**CFG, "out": "moved", "episodes": 99})
    out = s.load()
    cat = {k: np.concatenate([c0[k], c1[k], c2[k]]) for k in c0}
    order = np.lexsort((cat["method"], cat["episode"]))
    assert (np.diff(out["episode"]) >= 0).all()
    for k, v in c0.items():
        np.testing.assert_array_equal(out[k], cat[k][order])
        assert out[k].dtype == v.dtype
    assert s.next_index() == 3 and notes == []
    np.testing.assert_array_equal(s.rows_done(2), np.sort(cat["episode"] * 2 + cat["method"]))


def test_write_validates_schema(tmp_path):
    s, _ = _writer(tmp_path)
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
    assert s.done() == [] and s.manifest["chunks"] == {}


def test_other_config_is_refused_and_fresh_moves_it_aside(tmp_path):
    d = tmp_path / "run"
    s, _ = _writer(d)
    s.write(0, _chunk(0))
    data = (d / "chunk_00000.npz").read_bytes()
    s.close()
    with pytest.raises(StoreError, match="another config.*another `out`.*--fresh to move them aside") as e:
        ResultStore(d, {**CFG, "seed": 1})
    assert "delete" not in str(e.value) and "\n" not in str(e.value)
    s, notes = _writer(d, {**CFG, "seed": 1}, fresh=True)
    assert s.done() == [] and json.loads((d / "manifest.json").read_text())["config"]["seed"] == 1
    (aside,) = [p for p in tmp_path.iterdir() if p.name.startswith("run.old-")]
    assert s.moved_to == aside and notes == [f"{d}: moved the old store aside to {aside}"]
    assert (aside / "chunk_00000.npz").read_bytes() == data            # nothing deleted
    assert ResultStore(aside, warn=lambda _: None).load()["method"].size == 6
    s.close()
    s, _ = _writer(d, {**CFG, "seed": 1}, fresh=True)                  # an empty store: nothing to move
    assert len([p for p in tmp_path.iterdir() if p.name.startswith("run.old-")]) == 2   # (its manifest was)
    s.close()
    plain = tmp_path / "notes"
    plain.mkdir()
    (plain / "mine.txt").write_text("x")
    _writer(plain, fresh=True)[0].close()                              # not a store: nothing moved
    assert (plain / "mine.txt").exists() and not list(tmp_path.glob("notes.old-*"))


def test_a_results_version_bump_stops_old_stores_resuming(tmp_path, monkeypatch):
    ResultStore(tmp_path, CFG).write(0, _chunk(0))
    old, now = config_hash(CFG), store.RESULTS_VERSION
    monkeypatch.setattr(store, "RESULTS_VERSION", now + 1)
    assert config_hash(CFG) != old
    with pytest.raises(StoreError, match="another config or RESULTS_VERSION"):
        ResultStore(tmp_path, CFG)
    monkeypatch.setattr(store, "RESULTS_VERSION", now)
    assert config_hash(CFG) == old and ResultStore(tmp_path, CFG).done() == [0]


def test_chunks_without_manifest_are_refused(tmp_path):
    ResultStore(tmp_path, CFG).write(0, _chunk(0))
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(StoreError, match="no manifest.json.*move them aside") as e:
        ResultStore(tmp_path, CFG)
    assert "delete" not in str(e.value)


def test_garbage_manifest_names_file_changes_nothing_and_says_how_to_move_it_aside(tmp_path):
    s = ResultStore(tmp_path, CFG)
    s.write(0, _chunk(0))
    s.close()
    (tmp_path / "manifest.json").write_text("{not json")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    for opener in (lambda: ResultStore(tmp_path, CFG), lambda: ResultStore(tmp_path)):
        with pytest.raises(StoreError, match=r"manifest.json: unreadable manifest .*nothing was changed.*mv .*--fresh"
                           ) as e:
            opener()
        assert "delete" not in str(e.value) and "\n" not in str(e.value)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    (tmp_path / "manifest.json").write_text('{"config": {}, "config_hash": "x", "format": 2, "chunks": []}')
    with pytest.raises(StoreError, match="'chunks' is not"):
        ResultStore(tmp_path)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "missing_field", "flip_a_byte", "append"])
def test_changed_or_corrupt_chunk_is_an_error_naming_it(tmp_path, damage):
    s = ResultStore(tmp_path, CFG)
    path = s.write(0, _chunk(0))
    s.write(1, _chunk(1, first=3))
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"\x00" * 100)
    elif damage == "missing_field":
        c = _chunk(0)
        del c["steps"]
        np.savez(path, **c)  # a well-formed file with the wrong content
    elif damage == "flip_a_byte":   # the same size: only the hash tells
        b = bytearray(data)
        b[len(b) // 2] ^= 1
        path.write_bytes(bytes(b))
    else:
        path.write_bytes(data + b"\x00")
    msg = ("bytes, but it was written with \\d+: truncated or changed" if damage != "flip_a_byte" else
           "its content changed")                     # (the new file of missing_field has another size too)
    for call in (s.load, lambda: s.rows_done(2), ResultStore(tmp_path, warn=print).load):
        with pytest.raises(StoreError, match=f"chunk_00000.npz: .*{msg}") as e:
            call()
        assert "delete" not in str(e.value)


def test_a_row_stored_twice_is_an_error_naming_both_files(tmp_path):
    s = ResultStore(tmp_path, CFG)
    s.write(0, _chunk(0))
    s.write(1, _chunk(1, first=3))
    s.write(2, _chunk(0))                    # the same rows again, written through the store
    with pytest.raises(StoreError, match=r"\(episode 0, method 0\) is in both chunk_00000.npz and chunk_00002.npz "
                                         r"\(6 duplicated rows"):
        s.load()
    with pytest.raises(StoreError, match="in both chunk_00000.npz and chunk_00002.npz"):
        s.rows_done(2)                       # (np.unique used to hide them)
    (tmp_path / "chunk_00002.npz").unlink()
    del s.manifest["chunks"]["chunk_00002.npz"]
    twice = _chunk(4, episodes=1, first=7)
    s.write(2, {k: np.concatenate([v, v]) for k, v in twice.items()})
    with pytest.raises(StoreError, match=r"\(episode 7, method 0\) is twice in chunk_00002.npz"):
        s.load()


def test_a_copied_chunk_file_is_refused_not_counted(tmp_path):
    """The fault-injection case: 8 episodes, a copy of one chunk file; it used to load as n = 9."""
    s = ResultStore(tmp_path, {**CFG, "episodes": 8})
    for i in range(4):
        s.write(i, _chunk(i, episodes=2, first=2 * i))
    shutil.copy(tmp_path / "chunk_00001.npz", tmp_path / "chunk_00004.npz")
    with pytest.raises(StoreError, match="chunk_00004.npz: not in manifest.json"):
        s.load()
    # a legacy store has no list: the duplicate check catches the copy and names both files
    _make_legacy(tmp_path, {**CFG, "episodes": 8})
    with pytest.raises(StoreError, match="in both chunk_00001.npz and chunk_00004.npz"):
        ResultStore(tmp_path, warn=lambda _: None).load()


def test_a_listed_chunk_that_is_missing_is_reported_and_recomputed(tmp_path):
    s = ResultStore(tmp_path, CFG)
    s.write(0, _chunk(0))
    s.write(1, _chunk(1, first=3))
    s.close()
    (tmp_path / "chunk_00001.npz").rename(tmp_path.parent / f"{tmp_path.name}-moved.npz")
    notes = []
    assert ResultStore(tmp_path, warn=notes.append).load()["method"].size == 6
    assert len(notes) == 1 and "chunk_00001.npz: listed in manifest.json but missing" in notes[0]
    s, notes = _writer(tmp_path)
    assert "its rows are computed again" in notes[0] and list(s.manifest["chunks"]) == ["chunk_00000.npz"]
    np.testing.assert_array_equal(s.rows_done(2), np.sort(_chunk(0)["episode"] * 2 + _chunk(0)["method"]))


def test_a_second_writer_is_refused_in_this_process(tmp_path):
    s = ResultStore(tmp_path, CFG)
    with pytest.raises(StoreError, match=f"{tmp_path} is open by another writer \\(pid {os.getpid()} on "):
        ResultStore(tmp_path, CFG)
    reader = ResultStore(tmp_path)                 # readers take no lock
    assert reader.manifest["config_hash"] == config_hash(CFG)
    with pytest.raises(StoreError, match="opened for reading"):
        reader.write(0, _chunk(0))
    s.close()
    with ResultStore(tmp_path, CFG) as s2:        # released: the next writer opens it
        s2.write(0, _chunk(0))
    with pytest.raises(StoreError, match="opened for reading \\(or closed\\)"):
        s2.write(1, _chunk(1))


HOLD = """
import sys
from omninav_jax.eval.store import ResultStore
s = ResultStore(sys.argv[1], {"name": "t", "methods": ["a", "b"], "episodes": 4})
print("open", flush=True)
sys.stdin.readline()
"""


def test_a_second_writer_is_refused_in_another_process(tmp_path):
    cfg = {"name": "t", "methods": ["a", "b"], "episodes": 4}
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        assert p.stdout.readline().strip() == "open"
        with pytest.raises(StoreError, match=f"{tmp_path} is open by another writer \\(pid {p.pid} on "):
            ResultStore(tmp_path, cfg)
    finally:
        p.stdin.close()
        p.wait(timeout=60)
    ResultStore(tmp_path, cfg).close()             # the holder exited: its lock went with it


def test_only_dead_writers_temp_files_are_cleaned(tmp_path):
    s = ResultStore(tmp_path, CFG)
    s.write(0, _chunk(0))
    s.close()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    # what a crash between open and rename leaves: a temporary name with its writer's pid, half a file
    stale = tmp_path / f".chunk_00001.npz.{dead}.abc123.tmp"
    live = tmp_path / f".chunk_00001.npz.{os.getppid()}.def456.tmp"   # a live process's: left alone
    other = tmp_path / ".notes.tmp"                                   # not a name the store writes: left alone
    for p in (stale, live, other):
        p.write_bytes(b"PK\x03\x04half")
    assert s.done() == [0]
    s2 = ResultStore(tmp_path, CFG)
    assert not stale.exists() and live.exists() and other.exists()
    assert s2.done() == [0] and len(s2.load()["method"]) == 6


def test_failed_write_leaves_no_file_and_no_entry(tmp_path, monkeypatch):
    s = ResultStore(tmp_path, CFG)
    real = store._atomic_write

    def boom(path, data):
        if path.name.startswith("chunk_"):
            raise OSError("disk full")
        real(path, data)

    monkeypatch.setattr(store, "_atomic_write", boom)
    with pytest.raises(OSError, match="disk full"):
        s.write(0, _chunk(0))
    assert _files(tmp_path) == [".writer.lock", "manifest.json"]
    assert json.loads((tmp_path / "manifest.json").read_text())["chunks"] == {}


def test_reading_never_writes(tmp_path):
    missing = tmp_path / "no" / "such"
    with pytest.raises(StoreError, match="no such result store"):
        ResultStore(missing).load()
    assert not (tmp_path / "no").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(StoreError, match="not a result store \\(no manifest.json\\)"):
        ResultStore(tmp_path / "empty")
    assert _files(tmp_path / "empty") == []
    d = tmp_path / "run"
    with ResultStore(d, CFG) as s:
        s.write(0, _chunk(0))
    (d / ".writer.lock").unlink()
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in d.iterdir()}
    r = ResultStore(d)
    assert r.config == CFG and r.load()["method"].size == 6 and r.rows_done(2).size == 6
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in d.iterdir()} == before


def test_files_are_0644_and_folders_0755(tmp_path):
    old = os.umask(0o022)
    try:
        d = tmp_path / "a" / "run"
        with ResultStore(d, CFG) as s:
            s.write(0, _chunk(0))
    finally:
        os.umask(old)
    for p in d.iterdir():
        assert oct(p.stat().st_mode & 0o777) == oct(0o644), p.name
    assert oct(d.stat().st_mode & 0o777) == oct(0o755) == oct((tmp_path / "a").stat().st_mode & 0o777)


def test_more_episodes_extend_the_store_and_fewer_read_the_first(tmp_path):
    with ResultStore(tmp_path, {**CFG, "episodes": 3}) as s:
        s.write(0, _chunk(0, episodes=3))
    chunk0 = (tmp_path / "chunk_00000.npz").read_bytes()
    with ResultStore(tmp_path, {**CFG, "episodes": 5}) as s:          # grows: the 6 rows count as done
        np.testing.assert_array_equal(s.rows_done(2), np.arange(6))
        s.write(s.next_index(), _chunk(1, episodes=2, first=3))
        assert s.load()["episode"].tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    assert (tmp_path / "chunk_00000.npz").read_bytes() == chunk0
    assert json.loads((tmp_path / "manifest.json").read_text())["config"]["episodes"] == 5
    with ResultStore(tmp_path, {**CFG, "episodes": 2}) as s:          # shrinks: the first episodes only
        assert s.load()["episode"].tolist() == [0, 0, 1, 1]
        np.testing.assert_array_equal(s.rows_done(2), np.arange(4))
        assert s.load(episodes=9)["episode"].size == 10
    assert ResultStore(tmp_path).load()["episode"].size == 4          # a reader: the last writer's episodes


def _make_legacy(d, config):
    """Turn the store in `d` into format 1: only config and its hash with `episodes` (no hashes, no versions)."""
    (d / "manifest.json").write_text(json.dumps(
        {"config": config, "config_hash": config_hash(config, drop=store.NON_RESULT_KEYS)}, indent=2))


def test_a_legacy_store_reads_unverified_and_a_writer_records_its_hashes(tmp_path):
    with ResultStore(tmp_path, CFG) as s:
        s.write(0, _chunk(0))
        s.write(1, _chunk(1, first=3))
    _make_legacy(tmp_path, CFG)
    before = (tmp_path / "manifest.json").read_text()
    notes = []
    assert ResultStore(tmp_path, warn=notes.append).load()["method"].size == 8     # episodes < 4 of 6 stored
    assert len(notes) == 1 and "legacy store (format 1, no chunk hashes)" in notes[0] and "unverified" in notes[0]
    assert (tmp_path / "manifest.json").read_text() == before
    with pytest.raises(StoreError, match="another config"):                 # its old hash still tells configs apart
        ResultStore(tmp_path, {**CFG, "seed": 5})
    s, notes = _writer(tmp_path, {**CFG, "episodes": 6})                   # and it grows like any other
    assert notes == [f"{tmp_path}: legacy store (format 1): recorded the sha256 of its 2 chunks as they are now "
                     "(unverified before)"]
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["format"] == 2 and sorted(m["chunks"]) == ["chunk_00000.npz", "chunk_00001.npz"] and m["versions"] is None
    assert all(e["versions"] is None and e["rows"] is None for e in m["chunks"].values())   # not known, not guessed
    assert s.load()["method"].size == 12
    s.close()
    path = tmp_path / "chunk_00001.npz"
    b = bytearray(path.read_bytes())
    b[-30] ^= 1
    path.write_bytes(bytes(b))
    with pytest.raises(StoreError, match="chunk_00001.npz: its content changed"):
        ResultStore(tmp_path).load()


def test_other_package_versions_warn_once_and_resume(tmp_path, monkeypatch):
    with ResultStore(tmp_path, CFG) as s:
        s.write(0, _chunk(0))
    made = store.versions()
    monkeypatch.setattr(store, "versions", lambda: {**made, "jax": "0.0.1"})
    s, notes = _writer(tmp_path)
    assert len(notes) == 1 and "made with jax " in notes[0] and "resumed with jax 0.0.1" in notes[0]
    s.write(1, _chunk(1, first=3))
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["versions"] == made and m["chunks"]["chunk_00001.npz"]["versions"]["jax"] == "0.0.1"
    assert s.load(episodes=6)["method"].size == 12


def test_output_paths_stay_under_the_working_directory(tmp_path):
    cwd = tmp_path / "repo"
    cwd.mkdir()
    assert store.resolve_out("outputs/quick", cwd=cwd) == cwd / "outputs" / "quick"
    assert store.resolve_out("outputs/../x", cwd=cwd) == cwd / "x"
    for bad in ("outputs/../../x", str(tmp_path / "elsewhere"), "/etc/x"):
        with pytest.raises(StoreError, match="outside the working directory.*--allow-outside") as e:
            store.resolve_out(bad, cwd=cwd)
        assert "\n" not in str(e.value)
        assert store.resolve_out(bad, allow_outside=True, cwd=cwd).is_absolute()
    for bad in (".", "outputs/..", "..", "/"):                   # never the working tree itself
        with pytest.raises(StoreError, match="the working directory or a folder above it"):
            store.resolve_out(bad, allow_outside=True, cwd=cwd)


def _write_old_chunk(d, name, chunk):
    """Put `chunk` without metrics.NEW_FIELDS into store `d` as `name`, listed with its hash (what a writer
    before those fields left)."""
    import io

    from omninav_jax.eval import metrics

    buf = io.BytesIO()
    np.savez(buf, **{k: v for k, v in chunk.items() if k not in metrics.NEW_FIELDS})
    data = buf.getvalue()
    (d / name).write_bytes(data)
    m = json.loads((d / "manifest.json").read_text())
    m["chunks"][name] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data),
                         "rows": len(chunk["method"]), "versions": None}
    (d / "manifest.json").write_text(json.dumps(m))


def test_an_old_store_without_the_new_fields_loads_filled(tmp_path):
    """Chunks written before d_end / soft_spl / stopped / stop_reason / stop_category / stop_dist load with
    NaN / False / -1 (unknown) there, beside new chunks; their hashes are still checked and duplicates still
    refused."""
    from omninav_jax.eval import metrics

    s, _ = _writer(tmp_path)
    new = _chunk(1, first=3)
    s.write(1, new)
    old = _chunk(0)
    _write_old_chunk(tmp_path, "chunk_00000.npz", old)
    s.close()
    r = ResultStore(tmp_path, warn=lambda _: None).load(episodes=99)
    first = r["episode"] < 3
    assert np.isnan(r["d_end"][first]).all() and np.isnan(r["soft_spl"][first]).all()
    assert not r["stopped"][first].any() and r["stopped"].dtype == bool and r["d_end"].dtype == np.float32
    assert (r["stop_reason"][first] == metrics.STOP_UNKNOWN).all() and r["stop_reason"].dtype == np.int32
    assert (r["stop_category"][first] == -1).all() and np.isnan(r["stop_dist"][first]).all()
    assert (r["stop_reason"][~first] >= -1).all() and not (r["stop_reason"][~first] == -1).all()
    np.testing.assert_array_equal(r["soft_spl"][~first], new["soft_spl"][np.lexsort((new["method"], new["episode"]))])
    for k in metrics.SCHEMA:
        if k not in metrics.NEW_FIELDS:
            assert len(r[k]) == 12
    m = metrics.summarize(r, ["a", "b"])
    assert m["a"]["SoftSPL"].n == 3                           # only the new chunk's (1 subtask x 3 episodes)
    # the hash check still holds for an old chunk, and a copy of it is still a duplicate
    p = tmp_path / "chunk_00000.npz"
    data = p.read_bytes()
    p.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))
    with pytest.raises(StoreError, match="chunk_00000.npz"):
        ResultStore(tmp_path, warn=lambda _: None).load(episodes=99)
    _write_old_chunk(tmp_path, "chunk_00000.npz", old)
    _write_old_chunk(tmp_path, "chunk_00002.npz", old)
    with pytest.raises(StoreError, match="in both chunk_00000.npz and chunk_00002.npz"):
        ResultStore(tmp_path, warn=lambda _: None).load(episodes=99)
