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
])
def test_mistakes_are_one_line(tmp_path, monkeypatch, capsys, args, says):
    rc, text = _cli(monkeypatch, capsys, "--status", *args)
    lines = text.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("omninav: error:") and says in lines[0], text
    assert not Path("/tmp/omninav-paper-outside").exists()
