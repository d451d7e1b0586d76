"""`omninav` command line: one entry point, subcommands delegate to the module that owns the work.

A command that compiles (run, viz, sweep, demo; shell with the defaults) starts in this order, so a mistake is reported in a
fraction of a second: its arguments; its config, read and checked (file, YAML, keys, types, method
names: `eval.config`, no JAX yet); the quiet start and the compile cache (`eval.startup`); JAX, and
every params range (`eval.run.check`, before anything is built or compiled); then the work.

A user error (a ValueError that the package raises, e.g. a config's, a params range's or a result store's,
or a missing file) is one line on stderr, `omninav: error: <message>`, and exit code 2, as argparse's own
errors; OMNINAV_DEBUG=1 shows its traceback. Any other exception is a bug and shows its traceback.
"""
from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

from . import version  # noqa: F401  (`omninav --version`; the package owns it, so a map file records the same string)
from .eval import startup

PROG = "omninav"


def _config_args(ap):
    ap.add_argument("config", help="YAML experiment config, e.g. configs/quick.yaml")


def _overrides(ap, what="key=value overrides on dotted paths (episodes=8, params.search.lam=0.3, "
                        "methods=[omninav,nearest_frontier])"):
    ap.add_argument("overrides", nargs="*", help=what)


def _allow_outside(ap):
    ap.add_argument("--allow-outside", action="store_true",
                    help="allow an `out` outside the working directory (by default an `out`, or outputs/<name>, "
                         "that resolves outside it is refused)")


def _out_ok(config, a):
    """A results folder outside the working tree is refused unless --allow-outside (eval.store.resolve_out)."""
    from .eval import store

    store.resolve_out(config["out"], a.allow_outside)


def _run_parser():
    ap = argparse.ArgumentParser(prog=f"{PROG} run", description="Run an experiment config (resumable).")
    _config_args(ap)
    _overrides(ap)
    ap.add_argument("--fresh", action="store_true",
                    help="start over: move the store in `out` aside to <out>.old-<timestamp>/ (nothing is deleted)")
    _allow_outside(ap)
    ap.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                    help="stop about SECONDS after the run began (the world's build counts), writing the rows "
                         "finished by then (a resume runs the rest)")
    ap.add_argument("--distributed", action="store_true",
                    help="multi-host: call jax.distributed.initialize() first (coordinator, process count and id "
                         "from the cluster environment, e.g. SLURM, or JAX_COORDINATOR_ADDRESS / "
                         "JAX_NUM_PROCESSES / JAX_PROCESS_ID); a single-host run does not need it")
    startup.add_options(ap)
    return ap


def _viz_parser():
    ap = argparse.ArgumentParser(prog=f"{PROG} viz", description="Top-down video + summary PNG of one episode.")
    _config_args(ap)
    ap.add_argument("episode", type=int, help="episode index in the config's experiment")
    _overrides(ap, "key=value overrides, as for `omninav run`")
    ap.add_argument("--method", default="omninav")
    ap.add_argument("--out", default=None, help="folder (default outputs/<name>/viz)")
    ap.add_argument("--format", choices=["gif", "mp4"], default="gif")
    ap.add_argument("--px", type=int, default=320, help="video frame size (pixels)")
    ap.add_argument("--png-only", action="store_true", help="only the summary PNG (no video)")
    startup.add_options(ap)
    return ap


def _sweep_parser():
    from .eval import sweep

    ap = argparse.ArgumentParser(prog=f"{PROG} sweep", description="Run a grid over config keys (resumable).",
                                 epilog=sweep.__doc__.split("\n\n", 1)[1],       # how points run, the grammar, examples
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    _config_args(ap)
    _overrides(ap, "key=value overrides applied before the grid")
    ap.add_argument("--grid", action="append", default=[], required=True, metavar="KEY=V1,V2,...",
                    help=sweep.GRAMMAR)
    ap.add_argument("--fresh", action="store_true",
                    help="start every grid point over: move its old store aside to <out>.old-<timestamp>/")
    ap.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                    help="stop each run about SECONDS after it began (its world build counts), keeping the rows "
                         "finished so far (resume later)")
    ap.add_argument("--test-study", action="store_true",
                    help="allow a test config (split: test): the grid is a study reported beside the test table "
                         "(the lambda curve), never a choice; what the config uses was chosen on dev")
    _allow_outside(ap)
    startup.add_options(ap)
    return ap


def _paper_parser():
    from .eval import paper

    ap = argparse.ArgumentParser(prog=f"{PROG} paper", description=paper.__doc__.split("\n\n")[0],
                                 epilog="studies: " + "; ".join(f"{s.name}: {s.what}" for s in paper.STUDIES))
    ap.add_argument("--out", default="outputs/paper", help="folder of the studies' stores, one folder each "
                                                          "(default outputs/paper)")
    ap.add_argument("--configs", default="configs", help="folder of the config files (default configs)")
    ap.add_argument("--only", default=None, metavar="NAME,...", help="run only these studies")
    ap.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                    help="stop about SECONDS after the command began, keeping every finished row (a "
                         "resume runs the rest)")
    ap.add_argument("--status", action="store_true", help="print the status table and run nothing")
    ap.add_argument("--jobs", type=int, default=1, metavar="N",
                    help="run up to N studies at once, each in its own process (`omninav run` / `sweep`), so "
                         "one compiles while another runs; each gets 0.9/N of the accelerator's memory "
                         "(default 1: in this process, in order)")
    _overrides(ap, "key=value overrides applied to every study (episodes=8, chunk_size=256)")
    _allow_outside(ap)
    startup.add_options(ap)
    return ap


def _paper(argv) -> int:
    from .eval import paper, store

    a = _paper_parser().parse_intermixed_args(argv)
    if a.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {a.jobs}")
    only = None if a.only is None else [n.strip() for n in a.only.split(",") if n.strip()]
    store.resolve_out(a.out, a.allow_outside)
    out = Path(a.out)
    planned = paper.plan(Path(a.configs), out, a.overrides, only)
    if a.jobs > 1:
        paper.host_only()                   # before anything imports MJX or builds an array
    startup.start(a)                        # (counting a store's rows reads it with the package imported)
    if a.status:
        startup.say(paper.status_table(planned, {p.study.name: paper.rows_done(p) for p in planned}))
        return 0
    paper.check(planned)
    if a.jobs == 1:
        paper.run(planned, out, time_limit=a.time_limit, log=startup.say)
    else:
        options = (["--verbose"] * a.verbose + (["--compile-cache", a.compile_cache] if a.compile_cache else [])
                   + ["--no-compile-cache"] * a.no_compile_cache)
        paper.run_parallel(planned, out, a.jobs, time_limit=a.time_limit, log=startup.say, options=options)
    return 0


def _episodes_parser():
    ap = argparse.ArgumentParser(prog=f"{PROG} episodes",
                                 description="Write a config's episodes as a habitat-style episodes.json.gz "
                                             "(objectnav / instancenav); `omninav run CONFIG episodes_file=PATH` "
                                             "runs them back.")
    ap.add_argument("action", choices=["export"])
    _config_args(ap)
    ap.add_argument("path", help="the file to write (.json.gz)")
    _overrides(ap, "key=value overrides, as for `omninav run`")
    ap.add_argument("--no-d0", action="store_true", help="leave info.geodesic_distance out (faster)")
    startup.add_options(ap)
    return ap


def _episodes(argv) -> int:
    a = _episodes_parser().parse_intermixed_args(argv)
    config, where = _load(a)
    from .eval import habitat_episodes

    if config["task"] not in habitat_episodes.TASKS:
        raise ValueError(f"{where}: task {config['task']}: only {'|'.join(habitat_episodes.TASKS)} episodes have "
                         "a habitat form")
    startup.start(a)
    with startup.stage(startup.say, f"sampling {config['episodes']} episodes and writing {a.path}"):
        habitat_episodes.export(config, a.path, d0=not a.no_d0)
    return 0


def _load(a, extra=()):
    from .eval import config as cfg_mod

    overrides = [*a.overrides, *extra]
    return cfg_mod.load(a.config, overrides), cfg_mod.source(a.config, overrides)


def _run(argv) -> int:
    a = _run_parser().parse_intermixed_args(argv)       # key=value overrides before or after options
    config, where = _load(a)
    _out_ok(config, a)
    startup.start(a)
    import jax

    from .eval import run as run_mod

    if a.distributed:                       # before any computation (the params check makes arrays)
        jax.distributed.initialize()
    run_mod.check(config, where=where)
    run_mod.run(config, fresh=a.fresh, time_limit=a.time_limit, log=startup.say)
    return 0


def _viz(argv) -> int:
    import numpy as np

    a = _viz_parser().parse_intermixed_args(argv)
    config, where = _load(a)
    from .eval import splits
    from .eval.viz import check_row

    try:
        splits.check_may_look(config, "viz")
        check_row(config, a.episode, a.method)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from e
    startup.start(a)
    from .eval import run as run_mod, viz

    run_mod.check(config, where=where)
    lg = viz.trace_episode(config, a.episode, a.method, log=startup.say)
    out = Path(a.out or Path(config["out"]) / "viz")
    stem = f"episode{a.episode}_{a.method}"
    if not a.png_only:
        with startup.stage(startup.say, f"rendering {lg.num_steps} frames to {out / stem}.{a.format}"):
            viz.write_video(lg, out / f"{stem}.{a.format}", px=a.px)
    with startup.stage(startup.say, f"drawing the summary {out / stem}.png"):
        viz.summary_png(lg, out / f"{stem}.png")
    from .eval import logging as wb, store

    # the experiment's wandb run (the id `omninav run` gives it) gets the episode's video and picture
    wb.log_media(config, config["out"], wb.run_id(store.config_hash(config)),
                 video=None if a.png_only else out / f"{stem}.{a.format}", images=[out / f"{stem}.png"])
    startup.say(f"success per subtask {np.asarray(lg.record['success']).astype(int).tolist()}")
    return 0


def _sweep(argv) -> int:
    from .eval import sweep

    a = _sweep_parser().parse_intermixed_args(argv)
    grid = sweep.parse_grid(a.grid)
    config, where = _load(a)
    if config.get("split") == "test" and not a.test_study:
        raise ValueError(f"{where}: split test: a sweep is tuning, and test houses are never tuned on; "
                         "sweep a dev config (split: dev), or pass --test-study for a curve that is reported, "
                         "not chosen from")
    _out_ok(config, a)
    # every grid point's config is checked before anything runs (a bad value of the last point would
    # otherwise stop the sweep after the others ran)
    checked = [_load(a, sweep.point_overrides(p)) for p in sweep.points(grid)]
    startup.start(a)
    from .eval import run as run_mod

    for cfg, where in checked:
        run_mod.check(cfg, where=where)
    sweep.sweep(config, grid, fresh=a.fresh, log=startup.say, time_limit=a.time_limit)
    return 0


def _map(argv) -> int:
    from .data import map_cli

    ap = map_cli.map_parser()
    startup.add_options(ap)
    a = ap.parse_intermixed_args(argv)                 # key=value overrides before or after options
    map_cli.check_map_args(a)
    startup.start(a)                # the detectors' caption rule imports the simulator's perception (mjx)
    map_cli.run_map(a, log=startup.say, code_version=version())
    return 0


def _query(argv) -> int:
    from .data import map_cli

    ap = map_cli.query_parser()
    startup.add_options(ap)
    a = ap.parse_intermixed_args(argv)                 # backend settings before or after options
    map_cli.check_query_args(a)
    startup.start(a, mujoco=False)
    map_cli.run_query(a, log=startup.say)
    return 0


def _top_parser():
    ap = argparse.ArgumentParser(prog=PROG, description="OmniNav in JAX: memory, search, interaction.",
                                 formatter_class=argparse.RawDescriptionHelpFormatter,    # --version on one line
                                 epilog="Errors in a command's input are one line `omninav: error: ...` (exit "
                                        "code 2); OMNINAV_DEBUG=1 shows their traceback.")
    ap.add_argument("--version", action="version", version=version())
    sub = ap.add_subparsers(dest="cmd", required=True)
    demo = sub.add_parser("demo", help="run a demo")
    demo.add_argument("which", choices=["memory"], help="memory: the persistence filter on an analytic scene")
    demo.add_argument("--out", default="outputs/memory_demo", help="folder for the plot")
    demo.add_argument("--frames", type=int, default=16)
    startup.add_options(demo)
    co = sub.add_parser("cooccur", help="the offline co-occurrence prior q(k_i, k_j)")
    co.add_argument("action", choices=["build"])
    co.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of `cooccur build` (see --help)")
    sh = sub.add_parser("shell", help="the offline reachability shell of the arm")
    sh.add_argument("action", choices=["build"])
    sh.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of `shell build` (see --help)")
    for name, what in (("run", "run an experiment config: tables, plots, wandb (resumable)"),
                       ("viz", "top-down video + summary PNG of one episode of a config"),
                       ("sweep", "a grid over config keys, params points batched into one program"),
                       ("paper", "every study behind the paper's tables, one store each (resumable)"),
                       ("episodes", "export a config's episodes as a habitat-style episodes.json.gz"),
                       ("map", "build the scene memory of a recorded posed RGB-D sequence: map.npz + pictures"),
                       ("query", "rank a map file's instances for a query (\"the red mug on the table\")")):
        sub.add_parser(name, help=f"{what}; `omninav {name} --help` for its arguments")
    return ap


# commands with their own parser (so `run --help` and key=value overrides anywhere pass through)
_OWN = {"run": _run, "viz": _viz, "sweep": _sweep, "paper": _paper, "episodes": _episodes, "map": _map, "query": _query}


def _dispatch(argv) -> int:
    if argv[:1] and argv[0] in _OWN:
        return int(_OWN[argv[0]](argv[1:]) or 0)
    a = _top_parser().parse_args(argv)
    if a.cmd == "demo":
        startup.start(a, mujoco=False)
        from . import demo as demo_mod

        demo_mod.run(a.out, frames=a.frames)
        return 0
    if a.cmd == "cooccur":
        from .search import cooccurrence

        return int(cooccurrence.main(a.rest) or 0)
    if a.cmd == "shell":                    # compiles the IK: quiet, with the default compile cache
        startup.start(argparse.Namespace())
        from .interact import shell_cli

        return int(shell_cli.main([a.action, *a.rest]) or 0)
    return 2


_PACKAGE = str(Path(__file__).resolve().parent)


def is_user_error(e: BaseException) -> bool:
    """A missing file, or a ValueError raised by a `raise` statement of this package (a config's, a params
    range's, a result store's error): the input's fault, said in its message. A ValueError raised inside a
    library (jax, numpy) is a bug of ours, whatever its type."""
    if isinstance(e, FileNotFoundError):
        return True
    if not isinstance(e, ValueError) or e.__traceback__ is None:
        return False
    last = traceback.extract_tb(e.__traceback__)[-1]
    return last.filename.startswith(_PACKAGE) and (last.line or "").lstrip().startswith("raise")


def error_line(e: BaseException) -> str:
    """`omninav: error: <message>` on one line (a message's own line breaks become "; ")."""
    text = "; ".join(line.strip() for line in str(e).splitlines() if line.strip()) or type(e).__name__
    return f"{PROG}: error: {text}"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        return _dispatch(argv)
    except KeyboardInterrupt:
        if startup.debug():
            raise
        print(f"{PROG}: interrupted (a run resumes from its last written chunk)", file=sys.stderr)
        return 130
    except Exception as e:
        if startup.debug() or not is_user_error(e):
            raise
        print(error_line(e), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
