"""`omninav run` end to end on a tiny config (16 x 12 depth, 20 steps, 2 episodes x 2 methods), all on
one compiled episode pool of 2 slots refilled every 7 steps (episodes end mid-call; rows start in slots
another row left):
- a run stopped after one chunk and resumed writes the same table as an uninterrupted run; results,
  tables, plots and the wandb run are written;
- a run killed (SIGKILL) in a subprocess after its first chunk resumes to the same table;
- a row's record does not depend on its slot or on when it starts (the rows again in reverse order);
- a finished store grown from 2 episodes to 3 keeps its chunks and adds the third episode's rows; shrunk to
  1 it reads the first episode's;
- `omninav run`'s user mistakes about `out` (outside the working directory, a garbage manifest, a folder
  another writer holds) are one line on stderr and exit status 2;
- eval/sweep.py (`omninav sweep`): a params grid runs as extra rows of the same program; each grid point's rows
  equal a plain run with that override; a stopped sweep resumes to the same table.
One module, so every run shares the one compiled pool (`run._program` keys it by the world's config); the
killed subprocesses load it from the persistent compile cache. The same table from other layouts of the
pool (4 devices, the whole-episode program) is tests/eval/test_pool_equals_episode.py, in the
other test worker."""
import copy
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml

from omninav_jax import cli
from omninav_jax.eval import run as run_mod
from omninav_jax.eval import sweep
from stand_ins import TINY_RUN as RAW, quiet
from stand_ins import tiny_run_config as config

ROOT = Path(__file__).resolve().parents[2]


def test_resume_after_interruption_gives_the_same_table(full, tmp_path, stand_in_captions):
    cfg, out = full
    cut = config(tmp_path, "cut")
    assert run_mod.run(cut, max_chunks=1, log=quiet) is None          # "killed" after chunk 0
    assert len(list((tmp_path / "cut").glob("chunk_*.npz"))) == 1
    resumed = run_mod.run(cut, log=quiet)
    for k, v in out["results"].items():
        np.testing.assert_array_equal(v, resumed["results"][k], err_msg=k)
    full_dir = Path(cfg["out"])
    assert (full_dir / "results.md").read_text().split("\n", 1)[1] == \
        (tmp_path / "cut" / "results.md").read_text().split("\n", 1)[1]
    assert (full_dir / "per_subtask.png").stat().st_size > 0
    assert list((full_dir / "wandb").glob("offline-run-*"))
    # 2 episodes x 2 methods, sorted by (episode, method)
    np.testing.assert_array_equal(out["results"]["method"], [0, 1, 0, 1])
    np.testing.assert_array_equal(out["results"]["episode"], [0, 0, 1, 1])
    assert out["results"]["path_length"].max() > 0                      # the episodes moved


def test_row_records_do_not_depend_on_slot_or_start_time(full):
    cfg, out = full
    exp, pool = run_mod._program(cfg, cfg["chunk_size"])
    got = []
    reverse = np.arange(exp.num_rows)[::-1]
    run_mod._run_pool(exp, pool, reverse, lambda rec, rows: got.append(
        run_mod.results_table(exp, rec, rows // 2, rows % 2)), chunk=1, max_chunks=None, progress=False)
    res = {k: np.concatenate([g[k] for g in got]) for k in got[0]}
    order = np.lexsort((res["method"], res["episode"]))
    for k, v in out["results"].items():
        np.testing.assert_allclose(np.asarray(res[k][order], float), np.asarray(v, float), rtol=1e-6,
                                   atol=1e-6, err_msg=k)


def test_a_stopped_pool_writes_its_finished_rows_and_the_rest_resumes(full):
    """A time-boxed run (`run(time_limit=...)`) stops through the same `stop` hook: here at the first call
    after which a row has finished, with a write threshold (4) above what finished, so the rows come out
    as a short chunk; the rest, run afterwards, completes the full run's records."""
    cfg, out = full
    exp, pool = run_mod._program(cfg, cfg["chunk_size"])
    got = []
    write = lambda rec, rows: got.append(run_mod.results_table(exp, rec, rows // 2, rows % 2))
    todo = np.arange(exp.num_rows)
    assert run_mod._run_pool(exp, pool, todo, write, chunk=4, max_chunks=None, progress=False,
                             stop=lambda finished: finished >= 1) is True
    assert len(got) == 1 and 1 <= len(got[0]["method"]) < len(todo)
    first = set(zip(got[0]["episode"].tolist(), got[0]["method"].tolist()))
    rest = np.array([r for r in todo if (r // 2, r % 2) not in first])
    assert run_mod._run_pool(exp, pool, rest, write, chunk=4, max_chunks=None, progress=False,
                             stop=lambda finished: False) is False
    res = {k: np.concatenate([g[k] for g in got]) for k in got[0]}
    order = np.lexsort((res["method"], res["episode"]))
    for k, v in out["results"].items():
        np.testing.assert_allclose(np.asarray(res[k][order], float), np.asarray(v, float), rtol=1e-6,
                                   atol=1e-6, err_msg=k)


def test_grid_points_are_rows_of_one_program_and_resume(full, tmp_path, stand_in_captions):
    cfg = config(tmp_path, "s", methods=["omninav"])
    grid = sweep.parse_grid(["params.search.lam=0.0,0.5"])
    assert grid == {"params.search.lam": [0.0, 0.5]}
    assert sweep.sweep(cfg, grid, log=quiet, max_chunks=1) is None            # stopped after one chunk
    out = sweep.sweep(cfg, grid, log=quiet)
    assert out["methods"] == ["omninav[lam=0.0]", "omninav[lam=0.5]"]
    res = out["results"]
    assert len(res["method"]) == 4 and sorted(set(res["method"].tolist())) == [0, 1]
    # lam = 0 is the nearest-frontier score: the rows equal the nearest_frontier method's, up to d_max
    # (nearest_frontier also lifts d_max), so compare with a plain run of lam = 0 instead.
    plain = run_mod.run(config(tmp_path, "p", methods=["omninav"], params={"search": {"lam": 0.0}}), log=quiet)
    rows = res["method"] == 0
    for k in ("success", "steps", "path_length", "d0"):
        np.testing.assert_array_equal(res[k][rows], plain["results"][k], err_msg=k)
    md = (tmp_path / "s" / "results.md").read_text()
    main, paired = md.split("| vs omninav[lam=0.0] |")                  # the method table, the paired one
    paired = paired.split("\n\n")[0]                                    # (the tables after it list methods too)
    assert main.count("| omninav[lam=") == 2 and paired.count("| omninav[lam=0.5] |") == 1
    assert any(p.name == "curves.png" for p in out["paths"]) and (tmp_path / "s" / "curves.png").stat().st_size > 0
    # lam = 0.5 (OmniNav's default): the rows equal the omninav rows of the uninterrupted run
    for k in ("success", "steps", "path_length", "d0"):
        np.testing.assert_array_equal(res[k][res["method"] == 1], full[1]["results"][k][::2], err_msg=k)


def test_paper_runs_each_study_once_and_resumes(full, tmp_path, stand_in_captions):
    """`omninav paper` (eval/paper.py) over two studies of the tiny config, a run and a lambda sweep: a call
    with no time left runs nothing and says so; `only` runs the first alone; the next call skips it (its
    chunks untouched) and runs the sweep; a third runs nothing. Each study's rows are the plain run's /
    sweep's. A store keyed on another config is refused before anything runs."""
    from omninav_jax.eval import paper, store

    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "tiny.yaml").write_text(yaml.safe_dump(RAW))
    studies = (paper.Study("nav", "tiny.yaml", "the run"),
               paper.Study("lam", "tiny.yaml", "the curve", overrides=("methods=[omninav]",),
                           grid=("params.search.lam=0.0,0.5",)))
    out = tmp_path / "paper"

    def plan(only=None, overrides=()):
        return paper.plan(tmp_path / "configs", out, overrides, only, studies=studies)

    assert [p.rows for p in plan()] == [4, 4]
    assert paper.run(plan(), out, time_limit=0, log=quiet) is False
    md = (out / "paper.md").read_text()
    assert "| nav | 0 | 4 | not started | - |" in md and "| lam | 0 | 4 | not started | - |" in md
    assert paper.run(plan(["nav"]), out, log=quiet) is True
    nav = {p.name: p.stat().st_mtime_ns for p in (out / "nav").glob("chunk_*.npz")}
    assert paper.rows_done(plan()[1]) == 0 and len(nav) == 2
    assert paper.run(plan(), out, log=quiet) is True
    assert {p.name: p.stat().st_mtime_ns for p in (out / "nav").glob("chunk_*.npz")} == nav
    md = (out / "paper.md").read_text()
    assert f"| nav | 4 | 4 | complete | {out / 'nav' / 'results.md'} |" in md
    assert f"| lam | 4 | 4 | complete | {out / 'lam' / 'results.md'} |" in md and (out / "lam" / "curves.png").is_file()
    for k, v in full[1]["results"].items():
        np.testing.assert_array_equal(store.ResultStore(out / "nav").load()[k], v, err_msg=k)
    lam = store.ResultStore(out / "lam").load()
    for k in ("success", "steps", "path_length", "d0"):      # lam = 0.5 (the default): the omninav rows
        np.testing.assert_array_equal(lam[k][lam["method"] == 1], full[1]["results"][k][::2], err_msg=k)
    chunks = sorted(out.glob("*/chunk_*.npz"))
    assert paper.run(plan(), out, log=quiet) is True and sorted(out.glob("*/chunk_*.npz")) == chunks
    with pytest.raises(store.StoreError, match="another config"):
        paper.rows_done(plan(overrides=["max_steps=19"])[0])
    with pytest.raises(ValueError, match="no study objectnav"):
        plan(["objectnav"])


def test_more_episodes_extend_a_finished_store_and_fewer_read_its_first(full, tmp_path, stand_in_captions):
    """A finished 2-episode store, grown to 3: the stored chunks are kept as they are (bytes, inodes), the
    third episode's rows come as one new chunk, and the first rows equal the 2-episode run's. Episode i of
    `tasks.sample` does not depend on how many are drawn (the first two of 3 equal the 2). Shrunk to 1, the
    store reads the first episode's rows and writes nothing."""
    cfg, out = full
    grow = tmp_path / "grow"
    grow.mkdir()
    for p in Path(cfg["out"]).glob("chunk_*.npz"):
        shutil.copy2(p, grow / p.name)
    shutil.copy2(Path(cfg["out"]) / "manifest.json", grow / "manifest.json")
    kept = {p.name: (p.read_bytes(), p.stat().st_ino) for p in grow.glob("chunk_*.npz")}
    three = config(tmp_path, "grow", episodes=3)
    res = run_mod.run(three, log=quiet, report_out=False)["results"]
    assert {p.name: (p.read_bytes(), p.stat().st_ino) for p in grow.glob("chunk_*.npz") if p.name in kept} == kept
    reader = run_mod.store.ResultStore(grow)
    added = [reader.read(i) for i in reader.done() if f"chunk_{i:05d}.npz" not in kept]
    assert added and sorted((int(e), int(m)) for a in added for e, m in zip(a["episode"], a["method"])) == \
        [(2, 0), (2, 1)]
    np.testing.assert_array_equal(res["episode"], [0, 0, 1, 1, 2, 2])
    for k, v in out["results"].items():
        np.testing.assert_array_equal(res[k][:4], v, err_msg=k)
    exp2 = run_mod._program(cfg, cfg["chunk_size"])[0]
    exp3 = run_mod._program(three, three["chunk_size"])[0]
    for a, b in zip(jax.tree.leaves(exp2.host_episodes), jax.tree.leaves(exp3.host_episodes)):
        np.testing.assert_array_equal(b[:2], a)
    before = sorted(p.name for p in grow.iterdir())
    one = run_mod.run(config(tmp_path, "grow", episodes=1), log=quiet, report_out=False)["results"]
    assert sorted(p.name for p in grow.iterdir()) == before
    for k, v in out["results"].items():
        np.testing.assert_array_equal(one[k], v[:2], err_msg=k)


def _cli(tmp_path, monkeypatch, capsys, *args):
    """`omninav run tiny.yaml *args` in tmp_path: (exit status, stderr lines)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(RAW))
    capsys.readouterr()
    rc = cli.main(["run", "tiny.yaml", *args])
    return rc, capsys.readouterr().err.splitlines()


@pytest.mark.parametrize("args", [["name=../../x"], ["out=/tmp/omninav-outside"], ["out=.."]])
def test_cli_refuses_an_out_outside_the_working_directory(tmp_path, monkeypatch, capsys, args):
    rc, err = _cli(tmp_path, monkeypatch, capsys, *args)
    assert rc == 2 and len(err) == 1 and err[0].startswith("omninav: error: out=") and "Traceback" not in err[0]
    assert "--allow-outside" in err[0] or "folder above it" in err[0]
    assert not Path("/tmp/omninav-outside").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["tiny.yaml"]


def test_cli_store_mistakes_are_one_line(tmp_path, monkeypatch, capsys):
    bad = tmp_path / "outputs" / "bad"
    bad.mkdir(parents=True)
    (bad / "manifest.json").write_text("{not json")
    rc, err = _cli(tmp_path, monkeypatch, capsys, "out=outputs/bad")
    assert rc == 2 and len(err) == 1 and "manifest.json: unreadable manifest" in err[0] and "delete" not in err[0]
    with run_mod.store.ResultStore(tmp_path / "outputs" / "held", {"name": "other"}):
        rc, err = _cli(tmp_path, monkeypatch, capsys, "out=outputs/held")
    assert rc == 2 and len(err) == 1 and f"is open by another writer (pid {os.getpid()} on" in err[0]
    assert "--allow-outside" in run_mod_help(capsys)


def run_mod_help(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    return " ".join(capsys.readouterr().out.split())


# A real run in a subprocess (stand-in captions, as `full`), its first chunk written, then held: the test
# kills it there, as a user's Ctrl-C or the OOM killer would.
KILLABLE = textwrap.dedent("""
    import json, sys, time
    sys.path.insert(0, "tests")
    from omninav_jax.eval import config as cfg_mod, run as run_mod, store
    from stand_ins import stand_in_caption_table
    run_mod.caption_table = stand_in_caption_table
    write = store.ResultStore.write
    def held(self, i, results):
        path = write(self, i, results)
        print("wrote", path, flush=True)
        time.sleep(600)                      # killed here
        return path
    store.ResultStore.write = held
    run_mod.run(cfg_mod.validate(json.loads(sys.argv[1])), log=lambda *a: None)
""")


# SIGKILL only: the harshest stop (no handler, no finally: a temp file may stay for the next writer to clean,
# the flock goes with the process). SIGINT (Ctrl-C)
# unwinds through Python's KeyboardInterrupt and the same atomic writes; its own subprocess run (~130 s of
# CI on 2 cores) was dropped on 2026-12-24 for CI's 30 minutes.
@pytest.mark.parametrize("sig", ["SIGKILL"])
def test_a_killed_run_resumes_to_the_uninterrupted_table(full, tmp_path, stand_in_captions, sig):
    import signal

    raw = dict(copy.deepcopy(RAW), out=str(tmp_path / "k"))
    # stderr to a file, not a pipe nobody reads while the child runs (a full pipe would block its exit);
    # the child loads the pool `full` compiled from the persistent compile cache (conftest.py).
    with open(tmp_path / "stderr.txt", "w+") as err:
        p = subprocess.Popen([sys.executable, "-c", KILLABLE, json.dumps(raw)], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=err, text=True)
        try:
            line = p.stdout.readline()
            while line and not line.startswith("wrote"):   # (mujoco-mjx's warp note comes first)
                line = p.stdout.readline()
            assert line.startswith("wrote"), (tmp_path / "stderr.txt").read_text()[-3000:]   # the first chunk is on disk
            p.send_signal(getattr(signal, sig))
            # Generous: on 2 cores beside the other test worker's compiles, a loaded machine once took > 120 s.
            p.wait(timeout=600)
        finally:
            p.kill()
            p.wait()
    assert p.returncode != 0
    chunks = sorted(Path(raw["out"]).glob("chunk_*.npz"))
    assert len(chunks) == 1                          # killed before the second chunk
    out = run_mod.run(config(tmp_path, "k"), log=quiet)   # resumes: the missing rows only
    for k, v in full[1]["results"].items():
        np.testing.assert_array_equal(out["results"][k], v, err_msg=k)
    assert (Path(raw["out"]) / "results.md").read_text() == (Path(full[0]["out"]) / "results.md").read_text()
