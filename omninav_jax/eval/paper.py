"""`omninav paper`: every experiment behind the paper's tables, each in its own result store, resumable.

One command runs the studies of `STUDIES` in order, each as `omninav run` (or, with a grid, `omninav sweep`)
would, into `OUT/<study>`; a call stops when its time limit is spent and the next call resumes where it
stopped (the stores' own resume: `eval.run.run`). A complete study costs nothing: its rows are counted from
its store before anything is built. Every call ends with the status table (`OUT/paper.md`): rows done of
rows wanted per study, and where each finished study's table is.

The studies run the test configs (split: test): they are run once per result version, and their tables
are written before anyone reads their episodes (results/README.md). The lambda curve is a study reported
beside the ObjectNav table, never a choice (`omninav sweep --test-study`); lambda 1 is the ObjectNav study.
Overrides apply to every study (e.g. `episodes=8` for a smoke run, `chunk_size=256`): a store keyed on
other values is refused, as `omninav run` refuses it. `--jobs N` runs up to N studies at once, each as its
own `omninav run` / `omninav sweep` process (`run_parallel`): one compiles while another's pool runs.
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from . import config as cfg_mod, store, sweep


@dataclasses.dataclass(frozen=True)
class Study:
    """One result of the paper.

    name       its folder under the paper's `out`
    config     its config file, relative to the configs folder
    what       the paper's table or claim it answers
    overrides  key=value overrides of the config (before the command's own)
    grid       `--grid` items (KEY=V1,V2,...): a sweep; () a plain run
    """
    name: str
    config: str
    what: str
    overrides: tuple[str, ...] = ()
    grid: tuple[str, ...] = ()


STUDIES = (
    Study("objectnav", "objectnav.yaml", "ObjectNav: OmniNav, w/o exploration progress, w/o DA-RPA, nearest "
                                         "frontier, semantic prior only (lambda 1)"),
    Study("lambda", "objectnav.yaml", "ObjectNav's lambda curve at 0 and 0.5, one line per method",
          overrides=("methods=[omninav,without_progress,without_dpa,semantic_prior_only]",),
          grid=("params.search.lam=0,0.5",)),
    Study("instancenav", "instancenav.yaml", "InstanceNav: OmniNav, w/o VLM evidence, w/o E-E transition"),
    Study("dynamic", "dynamic.yaml", "dynamic relocation: OmniNav, OmniNav*, w/o dynamic memory"),
    Study("pickplace", "pickplace.yaml", "pick-and-place, levels 1-3: OmniNav, OK-Robot*, w/o base alignment, "
                                         "w/o recovery"),
)


@dataclasses.dataclass(frozen=True)
class Planned:
    """A study with its config read: `runs` are (config, row names, variant_key or None), one per store
    (a sweep over a static key has several); `where` names the config and overrides for messages; `path`
    and `overrides` are the config file and every override that made `config` (`child_argv`)."""
    study: Study
    config: dict
    grid: dict | None
    runs: tuple
    where: str
    path: Path
    overrides: tuple[str, ...]

    @property
    def rows(self) -> int:
        """Rows wanted: episodes x row names, over every store."""
        return sum(c["episodes"] * len(names) for c, names, _ in self.runs)


def plan(configs: Path, out: Path, overrides=(), only=None, studies=STUDIES) -> list[Planned]:
    """The studies (those named in `only`, if given, in `studies`' order) with their configs read and
    checked, `out` = out/<name>. Unknown names in `only` are a ValueError."""
    names = [s.name for s in studies]
    unknown = [n for n in (only or ()) if n not in names]
    if unknown:
        raise ValueError(f"no study {', '.join(unknown)}; the paper's studies are {', '.join(names)}")
    chosen = [s for s in studies if only is None or s.name in only]
    return [_plan_one(s, Path(configs), Path(out), overrides) for s in chosen]


def _plan_one(s: Study, configs: Path, out: Path, overrides) -> Planned:
    path = configs / s.config
    ovr = [*s.overrides, *overrides, f"out={out / s.name}"]
    config, where = cfg_mod.load(path, ovr), cfg_mod.source(path, ovr)
    if not s.grid:
        return Planned(s, config, None, ((config, list(config["methods"]), None),), where, path, tuple(ovr))
    grid = sweep.parse_grid(s.grid)
    runs = tuple((c, [row[0] for row in rows], vk) for c, rows, vk in sweep.runs(config, grid))
    return Planned(s, config, grid, runs, where, path, tuple(ovr))


def check(planned: list[Planned]) -> None:
    """Every study's params ranges (`eval.run.check`), every grid point's too, before anything runs: a
    bad value of the last study would otherwise stop the command after the others ran."""
    from . import run as run_mod

    for p in planned:
        points = sweep.points(sweep.params_part(p.grid or {}))
        for c, _, _ in p.runs:
            for point in points:
                run_mod.check(cfg_mod.apply_overrides(c, sweep.point_overrides(point)), where=p.where)


def rows_done(p: Planned) -> int:
    """Rows its stores hold, of the episodes wanted; a store keyed on another config is a StoreError (a
    run would refuse it too)."""
    from . import run as run_mod

    n = 0
    for c, names, vk in p.runs:
        folder = Path(c["out"])
        if not (folder / store.MANIFEST).is_file():
            continue
        st = store.ResultStore(folder)
        want = store.config_hash(run_mod.store_key(c, names, vk))
        if st.hash != want:
            raise store.StoreError(f"{folder} holds results of another config or RESULTS_VERSION than study "
                                   f"{p.study.name} ({p.where}): pick another --out, or move it aside")
        if st.done():
            n += int((st.load(c["episodes"])["episode"] < c["episodes"]).sum())
    return n


def status_table(planned: list[Planned], done: dict[str, int]) -> str:
    """The Markdown status: one line per study (rows done / wanted, complete or not, its table)."""
    lines = ["| study | rows done | of | state | table | what |", "|---|---:|---:|---|---|---|"]
    for p in planned:
        d = done[p.study.name]
        state = "complete" if d >= p.rows else ("not started" if d == 0 else "partial")
        table = Path(p.config["out"]) / "results.md"
        lines.append(f"| {p.study.name} | {d:,} | {p.rows:,} | {state} | "
                     f"{table if state == 'complete' and table.is_file() else '-'} | {p.study.what} |")
    return "\n".join(lines)


def run(planned: list[Planned], out: Path, time_limit: float | None = None, log=print) -> bool:
    """Run or resume every study that is not complete, in order, within `time_limit` seconds in all
    (each run gets what is left; it stops after its next pool call once that is spent, keeping its
    rows). Writes out/paper.md; returns whether every study is complete."""
    from . import run as run_mod

    t_end = None if time_limit is None else time.perf_counter() + time_limit
    done = {p.study.name: rows_done(p) for p in planned}
    for p in planned:
        if done[p.study.name] >= p.rows:
            log(f"{p.study.name}: complete ({p.rows:,} rows)")
            continue
        left = None if t_end is None else t_end - time.perf_counter()
        if left is not None and left <= 0:
            break
        log(f"{p.study.name}: {done[p.study.name]:,} of {p.rows:,} rows done; running {p.where}")
        if p.grid is None:
            res = run_mod.run(p.config, log=log, time_limit=left)
        else:
            res = sweep.sweep(p.config, p.grid, log=log, time_limit=left)
        done[p.study.name] = rows_done(p)
        if res is None:                 # stopped by the clock
            break
    return _finish(planned, out, done, log)


def _finish(planned: list[Planned], out: Path, done: dict[str, int], log) -> bool:
    """Write out/paper.md (atomically) and log it; whether every study is complete."""
    table = status_table(planned, done)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "paper.md.tmp"
    tmp.write_text(f"# The paper's studies\n\n{table}\n")
    tmp.replace(out / "paper.md")
    log(table)
    return all(done[p.study.name] >= p.rows for p in planned)


def child_argv(p: Planned, time_limit: float | None = None, options=()) -> list[str]:
    """The command line that runs study `p` in a process of its own, as `run` would in this one:
    `omninav run CONFIG OVERRIDES` (a sweep: `omninav sweep ... --grid ...`, `--test-study` on test
    houses, where the curve is reported, never chosen from), with `--time-limit` when given. Its store is
    the study's (`out=` is among the overrides); `--allow-outside`: the paper's `out` was checked already;
    `options`: the command's own startup options (--verbose, --compile-cache ...), passed on."""
    import sys

    argv = [sys.executable, "-m", "omninav_jax.cli", "run" if p.grid is None else "sweep", str(p.path),
            *p.overrides, "--allow-outside", *options]
    for g in p.study.grid:
        argv += ["--grid", g]
    if p.grid is not None and p.config.get("split") == "test":
        argv.append("--test-study")
    if time_limit is not None:
        argv += ["--time-limit", f"{time_limit:.0f}"]
    return argv


def host_only() -> None:
    """This process on the CPU alone (JAX's `jax_platforms`; the environment is untouched, so the children
    `run_parallel` starts still see the accelerator). For `--jobs N > 1`, whose children do all the
    accelerator's work: checking the studies' params builds small arrays, and on a GPU that made the parent
    take the card first (JAX preallocates 75% of its memory). On one NVIDIA H200 (2026-12-25) the first of
    two children then failed to initialise CUDA ("no supported devices found"); the other ran. That the
    parent's hold was the cause is the likely reading, not re-run."""
    import jax

    jax.config.update("jax_platforms", "cpu")


def run_parallel(planned: list[Planned], out: Path, jobs: int, time_limit: float | None = None, log=print,
                 options=(), argv_of=child_argv, poll: float = 1.0) -> bool:
    """`run` with up to `jobs` studies at once, each in a process of its own (`child_argv`), so one study
    compiles while another's pool runs on the accelerator. Each child gets what is left of `time_limit`
    when it starts, and 0.9 / jobs of the accelerator's memory (XLA_PYTHON_CLIENT_MEM_FRACTION, unless
    set); its output lines are logged with its study's name in front. A child that fails is logged and
    the others go on. Writes out/paper.md; returns whether every study is complete.
    Why processes: a jitted program's trace and compile hold one Python thread for minutes (the first pool
    call of a Habitat-scale study: 160-175 s on the H100 box), while the accelerator waits."""
    import os
    import subprocess
    import threading

    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    t_end = None if time_limit is None else time.perf_counter() + time_limit
    done = {p.study.name: rows_done(p) for p in planned}
    pending = [p for p in planned if done[p.study.name] < p.rows]
    for p in planned:
        if done[p.study.name] >= p.rows:
            log(f"{p.study.name}: complete ({p.rows:,} rows)")
    env = dict(os.environ)
    env.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", f"{0.9 / jobs:.2f}")
    running: dict[str, tuple] = {}

    def relay(name, stream):
        for line in stream:
            log(f"[{name}] {line.rstrip()}")

    while pending or running:
        left = None if t_end is None else t_end - time.perf_counter()
        while pending and len(running) < jobs and (left is None or left > 0):
            p = pending.pop(0)
            log(f"{p.study.name}: {done[p.study.name]:,} of {p.rows:,} rows done; running {p.where} (own process)")
            proc = subprocess.Popen(argv_of(p, left, options), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                    env=env)
            th = threading.Thread(target=relay, args=(p.study.name, proc.stdout), daemon=True)
            th.start()
            running[p.study.name] = (proc, th)
        if left is not None and left <= 0:
            pending.clear()
        for name, (proc, th) in list(running.items()):
            if proc.poll() is not None:
                th.join()
                if proc.returncode:
                    log(f"{name}: its process failed (exit {proc.returncode})")
                del running[name]
        if running:
            time.sleep(poll)
    done = {p.study.name: rows_done(p) for p in planned}
    return _finish(planned, out, done, log)
