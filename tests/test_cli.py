"""`omninav` at the command line: a user's mistake is one line `omninav: error: ...` on stderr with exit
code 2 and no traceback, found before JAX is imported where the check needs no JAX (the config's file,
YAML, keys, types, methods, task) and before anything is built where it does (the params ranges);
`--version`; the sweep's grid grammar with list values; the compile cache folder; the quiet start.

Nothing here compiles a rollout: every bad input fails before the experiment is built. One driver process
runs every bad input through `cli.main` (JAX loads once, for the range checks, after the cases that must
not load it); a few run as `python -m omninav_jax.cli` itself."""
import json
import os
import subprocess
import sys
import textwrap
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from omninav_jax import cli
from omninav_jax.eval import config as cfg_mod
from omninav_jax.eval import startup, sweep

ROOT = Path(__file__).resolve().parents[1]
QUICK = "configs/quick.yaml"


def _env(**kw):
    env = {k: v for k, v in os.environ.items() if k not in ("OMNINAV_DEBUG", "TF_CPP_MIN_LOG_LEVEL")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return dict(env, **kw)


def _cli(*args, **env):
    return subprocess.run([sys.executable, "-m", "omninav_jax.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, env=_env(**env), timeout=300)


def _one_error_line(stderr: str, pattern: str):
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("omninav: error: "), stderr
    assert "Traceback" not in stderr
    assert __import__("re").search(pattern, lines[0]), (pattern, lines[0])


# (arguments, pattern of the message); {yaml} is a file with a YAML syntax error
NO_JAX = [
    (["run", "nope.yaml"], r"nope.yaml: cannot read config \(No such file or directory\)"),
    (["run", "{yaml}"], r"bad.yaml: YAML syntax error: expected ',' or '\]'.* at line 2"),
    (["run", QUICK, "params.search.lamm=1"], r"unknown key 'params.search.lamm' \(not a field of SearchParams\)"),
    (["run", QUICK, "episodes=abc"], r"quick.yaml \(with overrides episodes=abc\): episodes must be an int > 0, got 'abc'"),
    (["run", QUICK, "episodes=-3"], r"episodes must be an int > 0, got -3"),
    (["run", QUICK, "methods=[omninav,cow]"], r"unknown method\(s\) 'cow' in methods; expected some of omninav, "),
    (["run", QUICK, "task=flying"], r"task must be one of objectnav\|instancenav\|dynamic\|pickplace, got 'flying'"),
    (["run", QUICK, "params.agent.vmax=1"], r"unknown key 'params.agent.vmax' \(not a field of NavParams\)"),
    (["run", QUICK, "episodes"], r"override 'episodes': expected key=value"),
    (["viz", QUICK, "7"], r"episode 7 is not in 0..1"),
    (["viz", QUICK, "0", "--method", "without_vlm"], r"method 'without_vlm' is not in the config's methods"),
    (["sweep", QUICK, "--grid", "episodes=2,abc"], r"episodes must be an int > 0, got 'abc'"),
    (["sweep", QUICK, "--grid", "world.head=[1,2"], r"--grid 'world.head=\[1,2': not a list of YAML values"),
    (["sweep", QUICK, "--grid", "params.search.lamm=1,2"], r"unknown key 'params.search.lamm'"),
    (["run", QUICK, "split=test"], r"houses.seed 0 contradicts split test"),
    (["episodes", "export", QUICK, "e.json.gz", "task=dynamic"], r"task dynamic: only objectnav\|instancenav episodes"),
    (["viz", QUICK, "0", "split=test", "houses.seed=null", "out=outputs/never_run"],
     r"split test: viz shows single test episodes, allowed only after the table is written"),
    (["sweep", QUICK, "split=dev", "houses.seed=null", "split=test", "--grid", "params.search.lam=0,1"],
     r"split test: a sweep is tuning"),
]
RANGES = [
    (["run", QUICK, "params.search.lam=-5"], r"\(with overrides params.search.lam=-5\): SearchParams: lam must be in \[0, 1\]"),
    (["run", QUICK, "params.memory.phi_s_pos=1.5"], r"MemoryParams: phi_s_pos must be in \(0, 1\)"),
    (["run", QUICK, "params.memory.tau_death=2"], r"MemoryParams: tau_death must be in \[0, 1\)"),
    (["run", QUICK, "params.search.d_max=0"], r"SearchParams: d_max must be > 0"),
    (["run", QUICK, "params.interact.w_align=-1"], r"InteractParams: w_align must be >= 0"),
    (["run", QUICK, "params.agent.fuse_range=0"], r"NavParams: fuse_range must be > 0"),
    (["run", QUICK, "memory.voxel_size=0"], r"MemoryConfig.voxel_size and cell_size must be positive"),
    (["viz", QUICK, "0", "params.search.tau_ee=2"], r"SearchParams: tau_ee must be in \[0, 1\]"),
    (["sweep", QUICK, "--grid", "params.search.lam=0.5,7"], r"\(with overrides params.search.lam=7\): SearchParams: lam"),
    # --test-study passes the split gate (the range check after it is what stops this one)
    (["sweep", QUICK, "split=dev", "houses.seed=null", "split=test", "--test-study", "--grid",
      "params.search.lam=0.5,7"], r"split=test params.search.lam=7\): SearchParams: lam must be in"),
]

DRIVER = textwrap.dedent("""
    import contextlib, io, json, os, sys, traceback
    from omninav_jax import cli
    results = []
    for args in json.loads(sys.argv[1]):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(args)
            except SystemExit as e:
                rc = e.code
            except BaseException:
                traceback.print_exc()
                rc = None
        jax = sys.modules.get("jax")
        results.append(dict(rc=rc, out=out.getvalue(), err=err.getvalue(), jax=jax is not None,
                            tf=os.environ.get("TF_CPP_MIN_LOG_LEVEL"),
                            cache=jax and [jax.config.jax_enable_compilation_cache, jax.config.jax_compilation_cache_dir]))
    print(json.dumps(results))
""")


@pytest.fixture(scope="module")
def driven(tmp_path_factory):
    """Every bad input through `cli.main` in one fresh process: [(case, pattern, result)]. The range
    cases run last (they load JAX); two of them name the compile cache."""
    tmp = tmp_path_factory.mktemp("cli")
    bad = tmp / "bad.yaml"
    bad.write_text("task: [objectnav\n")
    cases = [([a.replace("{yaml}", str(bad)) for a in args], pat) for args, pat in NO_JAX + RANGES]
    cases[len(NO_JAX)] = (cases[len(NO_JAX)][0] + ["--compile-cache", str(tmp / "cc")], cases[len(NO_JAX)][1])
    cases[len(NO_JAX) + 1] = (cases[len(NO_JAX) + 1][0] + ["--no-compile-cache"], cases[len(NO_JAX) + 1][1])
    r = subprocess.run([sys.executable, "-c", DRIVER, json.dumps([c for c, _ in cases])], capture_output=True,
                       text=True, cwd=ROOT, env=_env(JAX_COMPILATION_CACHE_DIR=str(tmp / "env_cache")), timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return tmp, [(c, p, res) for (c, p), res in zip(cases, json.loads(r.stdout.splitlines()[-1]))]


def test_every_bad_input_is_one_error_line_with_exit_code_2(driven):
    _, results = driven
    assert len(results) == len(NO_JAX) + len(RANGES)
    for args, pattern, res in results:
        assert res["rc"] == 2, (args, res)
        _one_error_line(res["err"], pattern)
        assert "Failed to import warp" not in res["out"]                  # the quiet start


def test_config_errors_come_before_jax_is_imported(driven):
    _, results = driven
    assert [res["jax"] for _, _, res in results[:len(NO_JAX)]] == [False] * len(NO_JAX)
    assert all(res["jax"] for _, _, res in results[len(NO_JAX):])        # a params range needs the params


def test_the_compile_cache_options_set_jax_config(driven):
    tmp, results = driven
    flagged, off, default = (res for _, _, res in results[len(NO_JAX):len(NO_JAX) + 3])
    assert flagged["cache"] == [True, str(tmp / "cc")] and (tmp / "cc").is_dir()
    assert off["cache"][0] is False
    assert default["cache"] == [True, str(tmp / "env_cache")]           # JAX_COMPILATION_CACHE_DIR is kept
    assert default["tf"] == "3"                                         # XLA's C++ log below FATAL is quiet


def test_the_entry_point_itself(tmp_path):
    """`python -m omninav_jax.cli`: a config error in well under JAX's import time, a range error, the
    traceback with OMNINAV_DEBUG=1, argparse's own errors, --version."""
    r = _cli("run", QUICK, "episodes=abc")
    assert r.returncode == 2 and r.stdout == ""
    _one_error_line(r.stderr, r"episodes must be an int > 0, got 'abc'")
    r = _cli("run", QUICK, "params.search.lam=-5")
    assert r.returncode == 2
    _one_error_line(r.stderr, r"SearchParams: lam must be in \[0, 1\]")
    assert "Failed to import warp" not in r.stdout
    r = _cli("run", "nope.yaml", OMNINAV_DEBUG="1")
    assert r.returncode == 1 and "Traceback" in r.stderr and r.stderr.rstrip().endswith("(No such file or directory)")
    r = _cli("run", QUICK, "--bogus")
    assert r.returncode == 2 and "unrecognized arguments: --bogus" in r.stderr
    r = _cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("omninav-jax 0.") and len(r.stdout.splitlines()) == 1
    for lib in ("jax ", "jaxlib ", "mujoco ", "mujoco-mjx "):
        assert lib in r.stdout


def test_verbose_keeps_mujoco_mjx_warp_line():
    import importlib.util

    if importlib.util.find_spec("warp") is not None:
        pytest.skip("warp is installed: mujoco-mjx prints no warp line")
    r = _cli("run", QUICK, "params.search.lam=-5", "--verbose")
    assert r.returncode == 2 and "Failed to import warp" in r.stdout
    _one_error_line(r.stderr, r"lam must be in")


def test_user_errors_and_bugs_are_told_apart(tmp_path):
    def caught(fn):
        try:
            fn()
        except BaseException as e:
            return e
        raise AssertionError("no exception")

    assert cli.is_user_error(caught(lambda: cfg_mod.load(tmp_path / "nope.yaml")))
    assert cli.is_user_error(caught(lambda: open(tmp_path / "nope.txt")))              # a missing file
    assert not cli.is_user_error(caught(lambda: np.reshape(np.zeros(3), (2,))))       # raised in numpy
    assert not cli.is_user_error(caught(lambda: {}["x"]))
    assert cli.error_line(ValueError("a\n  b\n")) == "omninav: error: a; b"


@pytest.mark.parametrize("items, grid", [
    (["params.search.lam=0.25,0.5,0.75"], {"params.search.lam": [0.25, 0.5, 0.75]}),
    (["world.head=[64,48],[32,24]"], {"world.head": [[64, 48], [32, 24]]}),
    (["world.head=[64,48]"], {"world.head": [[64, 48]]}),
    (["methods=[omninav],[omninav, nearest_frontier]", "seed=1,2"],
     {"methods": [["omninav"], ["omninav", "nearest_frontier"]], "seed": [1, 2]}),
    (["name='a,b',c", "wandb.group=null,x"], {"name": ["a,b", "c"], "wandb.group": [None, "x"]}),
    (["params.search.use_dpa=true,false,"], {"params.search.use_dpa": [True, False]}),
])
def test_grid_grammar_takes_list_values(items, grid):
    assert sweep.parse_grid(items) == grid


@pytest.mark.parametrize("items, msg", [
    (["lam"], r"expected KEY=V1,V2"), (["=1,2"], r"expected KEY=V1,V2"), (["lam="], r"--grid lam: no values"),
    (["lam=1", "lam=2"], r"given twice"), (["world.head=[1,2"], r"not a list of YAML values"),
])
def test_grid_grammar_errors(items, msg):
    with pytest.raises(ValueError, match=msg):
        sweep.parse_grid(items)


def test_grid_points_become_overrides_that_read_back():
    grid = sweep.parse_grid(["world.head=[64,48],[32,24]", "params.search.lam=0,0.5"])
    pts = sweep.points(grid)
    assert pts[1] == {"world.head": [64, 48], "params.search.lam": 0.5} and len(pts) == 4
    raw = cfg_mod.apply_overrides({}, sweep.point_overrides(pts[2]))
    assert raw == {"world": {"head": [32, 24]}, "params": {"search": {"lam": 0}}}


def test_grid_non_finite_values_read_back():
    """JSON cannot write inf: the override is YAML's .inf, so `obstacle_range=.inf,2` sweeps inf, not a string."""
    pts = sweep.points(sweep.parse_grid(["params.memory.obstacle_range=.inf,2", "x=[-.inf,.nan]"]))
    raw = cfg_mod.apply_overrides({}, sweep.point_overrides(pts[0]))
    assert raw["params"]["memory"]["obstacle_range"] == float("inf")
    lo, nan = raw["x"]
    assert lo == float("-inf") and nan != nan
    raw = cfg_mod.apply_overrides({}, sweep.point_overrides(pts[1]))
    assert raw["params"]["memory"]["obstacle_range"] == 2


def test_compile_cache_folder_order(tmp_path):
    home = Path.home() / ".cache" / "omninav_jax" / "jax"
    assert startup.compile_cache_dir(None, False, {}) == home
    assert startup.compile_cache_dir(None, False, {"OMNINAV_CACHE": "/c"}) == Path("/c/jax")
    env = {"OMNINAV_CACHE": "/c", "JAX_COMPILATION_CACHE_DIR": "/j"}
    assert startup.compile_cache_dir(None, False, env) == Path("/j")
    assert startup.compile_cache_dir("/d", False, env) == Path("/d")
    assert startup.compile_cache_dir("/d", True, env) is None
    for argv, want in ((["c.yaml", "--compile-cache", str(tmp_path)], tmp_path), (["c.yaml", "--no-compile-cache"], None),
                       (["c.yaml", "episodes=2"], Path("/j"))):
        for parser in (cli._run_parser, cli._sweep_parser):
            a = parser().parse_intermixed_args(argv + (["--grid", "seed=1"] if parser is cli._sweep_parser else []))
            assert startup.compile_cache_dir(a.compile_cache, a.no_compile_cache, env) == want
    a = cli._viz_parser().parse_intermixed_args(["c.yaml", "3", "seed=1", "--no-compile-cache"])
    assert (a.episode, a.overrides, a.no_compile_cache) == (3, ["seed=1"], True)


def test_import_mjx_quietly_drops_only_the_warp_lines(monkeypatch, capsys):
    """The filter on what the import prints (a stand-in module that prints three lines)."""
    import types

    def fake_import(name, *args, **kw):
        if name == "mujoco.mjx":
            print("Failed to import warp: No module named 'warp'")
            print("something else")
            print("Failed to import mujoco_warp: x")
            return types.ModuleType(name)
        return real(name, *args, **kw)

    real = __builtins__["__import__"] if isinstance(__builtins__, dict) else __builtins__.__import__
    monkeypatch.delitem(sys.modules, "mujoco.mjx", raising=False)
    monkeypatch.setattr("builtins.__import__", fake_import)
    startup.import_mjx_quietly()
    monkeypatch.undo()
    assert capsys.readouterr().out == "something else\n"


def test_start_reads_debug_and_verbose(monkeypatch):
    calls = []
    monkeypatch.setattr(startup, "quiet_env", lambda: calls.append("env"))
    monkeypatch.setattr(startup, "import_mjx_quietly", lambda: calls.append("mjx"))
    monkeypatch.setattr(startup, "use_compile_cache", lambda folder: calls.append(folder))
    monkeypatch.delenv("OMNINAV_DEBUG", raising=False)
    startup.start(Namespace(verbose=False, compile_cache="/x", no_compile_cache=False))
    startup.start(Namespace(verbose=True, compile_cache=None, no_compile_cache=True))
    monkeypatch.setenv("OMNINAV_DEBUG", "1")
    startup.start(Namespace(verbose=False, compile_cache=None, no_compile_cache=True), mujoco=False)
    assert calls == ["env", "mjx", Path("/x"), None, None]
