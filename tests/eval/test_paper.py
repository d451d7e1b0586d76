"""`omninav paper`'s plan of the paper's studies (eval/paper.py) on the real test configs, and its command
line: the studies read and checked without building anything, rows counted from their stores, mistakes
one line. Running studies and resuming them: tests/eval/test_run_resume.py (the tiny config's program)."""
from pathlib import Path

import pytest

from omninav_jax import cli
from omninav_jax.eval import paper

ROOT = Path(__file__).resolve().parents[2]


def test_the_paper_plan_is_the_test_configs_at_1000_episodes_per_method(tmp_path):
    planned = paper.plan(ROOT / "configs", tmp_path / "p")
    got = {p.study.name: (p.config["split"], p.rows, len(p.runs)) for p in planned}
    # ObjectNav 5 methods; the lambda curve 4 methods x 2 lambdas (lambda 1 is objectnav); InstanceNav and
    # dynamic 3 methods; pick-and-place 4 methods x 3 levels x 1,000
    assert got == {"objectnav": ("test", 5000, 1), "lambda": ("test", 8000, 1), "instancenav": ("test", 3000, 1),
                   "dynamic": ("test", 3000, 1), "pickplace": ("test", 12000, 1)}
    for p in planned:
        assert p.config["out"] == str(tmp_path / "p" / p.study.name) and paper.rows_done(p) == 0
        assert p.rows // len(p.runs[0][1]) >= 1000
    assert [p.study.name for p in paper.plan(ROOT / "configs", tmp_path, only=["dynamic", "objectnav"])] == \
        ["objectnav", "dynamic"]                      # the plan's order, not the order asked


def _cli(monkeypatch, capsys, *args):
    monkeypatch.chdir(ROOT)
    capsys.readouterr()
    rc = cli.main(["paper", *args])
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


def test_status_prints_every_study_and_runs_nothing(tmp_path, monkeypatch, capsys):
    rc, text = _cli(monkeypatch, capsys, "--status", "--out", str(tmp_path / "p"), "--allow-outside")
    assert rc == 0
    for s in paper.STUDIES:
        assert f"| {s.name} | 0 |" in text and "not started" in text
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("args, says", [
    (["--only", "objectnav,nope"], "no study nope"),
    (["--out", "/tmp/omninav-paper-outside"], "outside the working directory"),
    (["episodes=many"], "episodes"),
    (["--jobs", "0"], "--jobs must be >= 1"),
])
def test_mistakes_are_one_line(tmp_path, monkeypatch, capsys, args, says):
    rc, text = _cli(monkeypatch, capsys, "--status", *args)
    lines = text.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("omninav: error:") and says in lines[0], text
    assert not Path("/tmp/omninav-paper-outside").exists()


def test_a_child_process_runs_the_study_config_itself(tmp_path):
    """`--jobs`: each study's own command line (`child_argv`) reads back, through the CLI's own parser and
    loader, to the config the plan holds, with the lambda curve a test study of its grid."""
    planned = paper.plan(ROOT / "configs", tmp_path / "p", overrides=["episodes=8"])
    for p in planned:
        argv = paper.child_argv(p, time_limit=99.6, options=["--verbose"])
        assert argv[1:3] == ["-m", "omninav_jax.cli"] and argv[-2:] == ["--time-limit", "100"]
        parser = cli._run_parser() if p.grid is None else cli._sweep_parser()
        a = parser.parse_intermixed_args(argv[4:])
        assert argv[3] == ("run" if p.grid is None else "sweep") and a.allow_outside and a.verbose
        config, _ = cli._load(a)
        assert config == p.config and config["out"] == str(tmp_path / "p" / p.study.name)
        if p.grid is not None:
            assert a.grid == list(p.study.grid) and a.test_study
    assert "--time-limit" not in paper.child_argv(planned[0])


def test_jobs_run_at_most_n_studies_at_once_and_write_the_status(tmp_path):
    """run_parallel's schedule, with stand-in children (a short Python each, no program compiled): every
    pending study starts, never more than `jobs` at once, each line logged under its study's name, a
    failed child reported, paper.md written; a spent time limit starts nothing."""
    import sys

    planned = paper.plan(ROOT / "configs", tmp_path / "p", only=["objectnav", "lambda", "instancenav"])
    marks = tmp_path / "marks"
    marks.mkdir()

    def argv_of(p, left, options):
        code = (f"import time, pathlib; d = pathlib.Path({str(marks)!r}); "
                f"(d / '{p.study.name}.start').write_text(repr(time.time())); print('hello from', {p.study.name!r}); "
                f"time.sleep(1.0); (d / '{p.study.name}.end').write_text(repr(time.time())); "
                f"raise SystemExit(3 if {p.study.name!r} == 'lambda' else 0)")
        return [sys.executable, "-c", code]

    lines = []
    assert paper.run_parallel(planned, tmp_path / "p", 2, log=lines.append, argv_of=argv_of, poll=0.05) is False
    spans = {p.study.name: (float((marks / f"{p.study.name}.start").read_text()),
                            float((marks / f"{p.study.name}.end").read_text())) for p in planned}
    at_once = max(sum(s <= t < e for s, e in spans.values()) for t, _ in spans.values())
    assert at_once == 2                                     # two ran together,
    assert spans["instancenav"][0] >= min(spans["objectnav"][1], spans["lambda"][1])   # the third waited for one
    assert "[objectnav] hello from objectnav" in lines and "lambda: its process failed (exit 3)" in lines
    assert "| instancenav | 0 | 3,000 | not started |" in (tmp_path / "p" / "paper.md").read_text()
    for f in marks.iterdir():
        f.unlink()
    assert paper.run_parallel(planned, tmp_path / "p", 2, time_limit=0, log=lines.append, argv_of=argv_of) is False
    assert not list(marks.iterdir())


def test_with_jobs_the_parent_process_keeps_off_the_accelerator(tmp_path):
    """`--jobs 2`: the parent only plans, checks and waits, so it runs on the CPU (`paper.host_only`) and
    leaves the accelerator to its children, whose environment still names none. Run in a fresh process
    without JAX_PLATFORMS (the suite's own process has JAX started already); the children are stood in for."""
    import os
    import subprocess
    import sys

    code = f"""
import os, sys, jax
sys.path.insert(0, {str(ROOT)!r})
from omninav_jax import cli
from omninav_jax.eval import paper
def stand_in(planned, out, jobs, **kw):
    print("platforms", jax.config.jax_platforms, "backend", jax.default_backend(),
          "env", os.environ.get("JAX_PLATFORMS"), "studies", [p.study.name for p in planned], "jobs", jobs)
    return True
paper.run_parallel = stand_in
os.chdir({str(ROOT)!r})
sys.exit(cli.main(["paper", "--jobs", "2", "--only", "instancenav", "--out", {str(tmp_path / "p")!r},
                   "--allow-outside", "episodes=1"]))
"""
    env = {k: v for k, v in os.environ.items() if k != "JAX_PLATFORMS"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "platforms cpu backend cpu env None studies ['instancenav'] jobs 2" in done.stdout, done.stdout
