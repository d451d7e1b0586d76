"""`omninav run CONFIG [key=value ...]`: one experiment from a YAML config to tables, plots and wandb.

  config -> houses (seeded) -> WorldEnv -> episodes (`tasks.sample`) -> method params stacked [M]
         -> rows = every (episode, method) pair (row r: episode r // M, method r % M), started in order
         -> an episode pool: the compiled, vmapped, sharded rollout steps chunk_size rows at once and
            refills a slot with the next row when its episode ends; every chunk_size finished rows, d0 and
            the results table on the host, written atomically to the store as one chunk (an
            interrupted run resumes with the rows not yet stored)
         -> results.md / results.csv / plots / results.parquet, wandb (offline by default)

Every row is computed independently (vmap) and gives the same record whichever pool slot and call it
runs in, so the table does not depend on the pool size or on when a run was interrupted.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import sys
import time
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..agent import methods as agent_methods
from ..agent import policy
from ..agent.params import AgentConfig, AgentParams, NavParams
from ..memory.params import MemoryConfig
from ..search import cooccurrence
from ..search.params import SearchConfig
from ..sim import env as wenv
from ..sim import houses, perception as per, world
from . import logging as wb
from . import metrics, report, splits, store, tasks
from .rollout import Rollout
from .startup import cache_root, stage

S = tasks.MAX_SUBTASKS
SUBTASKS = {"objectnav": 1, "instancenav": 1, "dynamic": 4, "pickplace": 2}


def _replace(obj, fields: dict, where: str):
    """obj.replace(**fields) with float32 / bool arrays (params leaves must keep their dtype)."""
    out = {}
    for k, v in fields.items():
        cur = getattr(obj, k)
        out[k] = jnp.asarray(v, dtype=jnp.asarray(cur).dtype)
        if out[k].shape != jnp.shape(cur):
            raise ValueError(f"{where}.{k}: expected shape {jnp.shape(cur)}, got {out[k].shape}")
    return obj.replace(**out)


def base_params(config: dict) -> AgentParams:
    """OmniNav's params with the config's `params` section applied (methods are changes of these)."""
    p = AgentParams()
    sec = config.get("params", {}) or {}
    p = p.replace(memory=_replace(p.memory, sec.get("memory", {}) or {}, "params.memory"),
                  search=_replace(p.search, sec.get("search", {}) or {}, "params.search"),
                  interact=_replace(p.interact, sec.get("interact", {}) or {}, "params.interact"))
    agent = sec.get("agent", {}) or {}
    unknown = set(agent) - set(NavParams.__dataclass_fields__)
    if unknown:
        raise ValueError(f"params.agent: unknown keys {sorted(unknown)}; known: {sorted(NavParams.__dataclass_fields__)}")
    return p.replace(nav=_replace(p.nav, agent, "params.agent"))


def agent_config(config: dict) -> AgentConfig:
    """The static AgentConfig: `memory` is MemoryConfig's section; `agent` holds AgentConfig's other
    fields, and `agent.search` SearchConfig's (e.g. agent.search.sweep_loop=span)."""
    mem = MemoryConfig(**(config.get("memory") or {}))
    extra = dict(config.get("agent") or {})
    search = extra.pop("search", None) or {}
    if not isinstance(search, dict):
        raise ValueError(f"agent.search must be a mapping of SearchConfig fields, got {search!r}")
    fields = {f.name for f in dataclasses.fields(SearchConfig)}
    if set(search) - fields:
        raise ValueError(f"agent.search: unknown keys {sorted(set(search) - fields)}; known: {sorted(fields)}")
    known = {f.name for f in dataclasses.fields(AgentConfig)} - {"memory", "search", "interact"}
    unknown = set(extra) - known
    if unknown:
        raise ValueError(f"agent: unknown keys {sorted(unknown)}; known: {sorted(known | {'search'})}")
    if "control_dt" in extra:
        raise ValueError("agent.control_dt is the world's: set world.substeps (control period = substeps x "
                         f"{world.WorldConfig.timestep} s)")
    dt = world.WorldConfig.timestep * config.get("world", {}).get("substeps", world.WorldConfig.substeps)
    return AgentConfig(memory=mem, search=SearchConfig(**search), control_dt=dt, **extra)


def perception_params(config: dict) -> per.PerceptionParams:
    """The sensor model's parameters of an experiment: the defaults (a config does not set them yet)."""
    return per.PerceptionParams()


def check(config: dict, variants=None, where: str = "config") -> list[tuple[str, AgentParams]]:
    """(name, params) of every method of a validated config (or of `variants`, [(name, AgentParams)]), each
    checked against its domain (`AgentParams.check`: the config's `params` section, and what a method
    changes), the sensor model's (`PerceptionParams.check`) and the static settings (`agent_config`): an
    out-of-range value fails here, before anything is built or compiled. `where` names the config in the
    error."""
    try:
        _check_world_box(house_config(config["houses"]), agent_config(config).memory)
        perception_params(config).check()
        base = base_params(config).check()
        named = [(n, agent_methods.get(n, base)) for n in config["methods"]] if variants is None else variants
        for name, p in named:
            try:
                p.check()
            except ValueError as e:
                raise ValueError(f"method {name!r}: {e}") from e
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from e
    return list(named)


STARTS_PER_HOUSE = 32     # candidate start cells the episodes are drawn from (WorldEnv.starts)


def house_config(section: dict) -> houses.HouseConfig:
    """The HouseConfig of a config's `houses` section: min_rooms..max_rooms rooms, lattice houses (the
    defaults) or, with layout "corridor", `HouseConfig.corridor()`'s (its 30 x 30 m world box included)."""
    kw = dict(min_rooms=section["min_rooms"], max_rooms=section["max_rooms"])
    if section.get("layout", "lattice") == "corridor":
        return houses.HouseConfig.corridor(**kw)
    return houses.HouseConfig(**kw)


def world_config(config: dict, hc: houses.HouseConfig) -> world.WorldConfig:
    """The WorldConfig of a config's `world` section over houses `hc`: substeps, and the head camera's
    mount height `world.head_height` (absent or null: the MJCF's 0.35 m)."""
    w = config["world"]
    return world.WorldConfig(house=hc, substeps=w["substeps"], head_height=w.get("head_height"))


def view_camera(config: dict, hc: houses.HouseConfig) -> tasks.ViewCamera:
    """The head camera the config's episodes are sampled and scored with (`tasks.ViewCamera.of` its world
    and `world.head` image size): what the rendered camera sees."""
    return tasks.ViewCamera.of(world_config(config, hc), tuple(config["world"]["head"]))


def _check_world_box(hc: houses.HouseConfig, mem: MemoryConfig):
    """The memory's map (MemoryConfig.world_origin / world_extent, xy) must cover the houses' world box:
    outside it the agent maps nothing and clips its own position."""
    lo, hi = np.asarray(mem.world_origin[:2]), np.asarray(mem.world_origin[:2]) + mem.world_extent[:2]
    hlo, hhi = np.asarray(hc.world_origin), np.asarray(hc.world_origin) + hc.world_extent
    if (lo > hlo + 1e-9).any() or (hi < hhi - 1e-9).any():
        box = lambda o, e: f"[{o[0]:g}, {o[1]:g}] + [{e[0]:g}, {e[1]:g}] m"      # noqa: E731
        raise ValueError(f"memory.world_origin / world_extent (xy {box(lo, mem.world_extent)}) must cover the "
                         f"houses' world box ({box(hlo, hc.world_extent)}): set "
                         f"memory.world_origin: [{hlo[0]:g}, {hlo[1]:g}, {mem.world_origin[2]:g}] and "
                         f"memory.world_extent: [{hc.world_extent[0]:g}, {hc.world_extent[1]:g}, "
                         f"{mem.world_extent[2]:g}]")


def caption_table(cache_dir: Path | None = None) -> per.CaptionTable:
    """Every caption of the vocabulary embedded once by MiniLM and cached on disk (keyed by the caption
    list, so a changed vocabulary or lexicon rebuilds it)."""
    from ..text import embedding

    captions = [per.caption_text(k, c, m) for k in range(len(per.vocabulary.CATEGORIES))
                for c in range(-1, len(per.lexicon.COLOURS)) for m in range(-1, len(per.lexicon.MATERIALS))]
    key = hashlib.sha256("\n".join(captions).encode()).hexdigest()[:16]
    cache = Path(cache_dir or cache_root())
    path = cache / f"captions-{key}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as f:
                return per.CaptionTable(embedding=jnp.asarray(f["embedding"]))
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:   # truncated or foreign: rebuilt
            print(f"omninav: {path}: unreadable caption cache ({type(e).__name__}); rebuilding it", file=sys.stderr)
    table = per.CaptionTable.build(embedding.encode)
    cache.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, embedding=np.asarray(table.embedding))
    os.replace(tmp, path)
    return table


@dataclasses.dataclass
class Experiment:
    config: dict
    rollout: Rollout
    episodes: tasks.Episode
    infos: list
    methods: list[str]
    params: AgentParams           # [M]
    house_config: houses.HouseConfig
    bank: houses.House
    camera: tasks.ViewCamera = tasks.HEAD     # the head camera d0's view points are seen by

    @property
    def num_rows(self) -> int:
        return len(self.infos) * len(self.methods)

    @functools.cached_property
    def host_bank(self) -> houses.House:
        """The house bank as NumPy (indexing device arrays row by row costs a dispatch each)."""
        return jax.tree.map(np.asarray, self.bank)

    @functools.cached_property
    def host_episodes(self) -> tasks.Episode:
        """The episodes as NumPy (read on the host by every chunk's results table)."""
        return jax.tree.map(np.asarray, self.episodes)

    @functools.cached_property
    def free_grids(self) -> np.ndarray:
        """[H, gx, gy] `tasks.free_grid` of every house of the bank (the grid d0 is measured on)."""
        h = self.host_bank
        return np.stack([tasks.free_grid(jax.tree.map(lambda x: x[i], h), self.house_config)
                         for i in range(len(h.furn_mask))])

    @functools.cached_property
    def view_memo(self) -> dict:
        """House index -> the `tasks.viewpoints` memo of that house (on its `free_grids` row, by `camera`),
        kept for the run: every chunk's d0 asks again for goals that earlier chunks measured."""
        return {}

    def rows(self, idx: np.ndarray):
        """(episodes, params, keys) of rows `idx` (episode-major: row r = episode r // M, method r % M)."""
        m = len(self.methods)
        e, k = idx // m, idx % m
        ep = jax.tree.map(lambda x: x[e], self.episodes)
        pr = jax.tree.map(lambda x: x[k], self.params)
        keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(self.config["seed"]), i))(jnp.asarray(e))
        return ep, pr, keys, e, k


def _episodes_file(config: dict, bank, seeds, hc):
    """The first config["episodes"] episodes of config["episodes_file"] (eval/habitat_episodes.py)."""
    from . import habitat_episodes

    path = config["episodes_file"]
    data = habitat_episodes.read(path)
    n = config["episodes"]
    if len(data["episodes"]) < n:
        raise ValueError(f"{path}: {len(data['episodes'])} episodes, the config asks for {n}")
    data = {**data, "episodes": data["episodes"][:n]}
    return habitat_episodes.episodes_from(data, config["task"], bank, seeds, hc, where=str(path))


def build(config: dict, captions: per.CaptionTable | None = None, variants=None) -> Experiment:
    """The experiment of a config. `variants`: [(name, AgentParams)] to run instead of config["methods"]
    (a sweep's grid points, see eval/sweep.py). Every method's params are checked first (`check`)."""
    named = check(config, variants)
    task = config["task"]
    h = config["houses"]
    hc = house_config(h)
    seeds = splits.house_seeds(config)
    bank, _ = houses.generate_batch(seeds, hc)
    env = wenv.WorldEnv(bank, wenv.EnvConfig(world=world_config(config, hc), head=tuple(config["world"]["head"]),
                                             rgb=False, starts_per_house=STARTS_PER_HOUSE))
    camera = view_camera(config, hc)
    if config.get("episodes_file"):
        eps, infos = _episodes_file(config, bank, seeds, hc)
    else:
        eps, infos = tasks.sample(task, bank, np.asarray(env.starts), config["episodes"], config["seed"],
                                  config.get("levels") or (1, 2, 3), hc, camera=camera)
    acfg = agent_config(config)
    ctx = policy.Context(cooccurrence=jnp.asarray(cooccurrence.default_table()),
                         arm_home=env.arm_home)
    if task == "pickplace":      # the manipulation agent: only this task compiles the skill
        from ..interact import robot, shell_store

        acfg = dataclasses.replace(acfg, manipulation=True)
        ctx = ctx.replace(chain=robot.chain_for(), shell=shell_store.get_shell())
    n_steps = config["max_steps"] * SUBTASKS[task]
    ro = Rollout(env=env, config=acfg, ctx=ctx, perception=perception_params(config),
                 captions=captions if captions is not None else caption_table(), max_steps=config["max_steps"],
                 num_steps=n_steps)
    names = [n for n, _ in named]
    params = agent_methods.stack_params([p for _, p in named])
    return Experiment(config=config, rollout=ro, episodes=eps, infos=infos, methods=names, params=params,
                      house_config=hc, bank=bank, camera=camera)


def results_table(exp: Experiment, rec, e_idx, m_idx) -> dict:
    """The store's results table (eval.metrics.SCHEMA) for rows of one chunk: d0 from where each subtask
    started and d_end from where it ended (TaskRecord.end_xy), both geodesics on the true occupancy grid to
    the goal's view points (tasks.d0_cells, tasks.start_distances; 0 at one, 0 for a subtask that never
    started); soft_spl from them (metrics.soft_spl); stopped: the agent's stop ended it; stop_reason,
    stop_category, stop_dist as recorded (TaskRecord); pp_reason as recorded (Record.pp_reason)."""
    rec = jax.tree.map(np.asarray, rec)
    n = len(e_idx)
    eps, free = exp.host_episodes, exp.free_grids
    # the subtasks that started (one never reached has success False, so SPL is 0 whatever d0 is)
    pairs = [(r, s) for r in range(n) for s in range(int(eps.num_subtasks[e_idx[r]]))
             if s == 0 or rec.ended[r, s - 1]]
    hi = np.asarray([int(eps.house[e_idx[r]]) for r, _ in pairs], np.int64)
    cache: dict = {}
    near = [_view_cells(exp, int(e_idx[r]), s, rec.obj_pos[r], cache) for r, s in pairs]
    starts = np.asarray([rec.start_xy[r, s] for r, s in pairs])      # (subtask 0 always started: n >= 1)
    d = tasks.start_distances(free, hi, starts, np.asarray(near), exp.house_config)
    d0 = np.zeros((n, S), np.float32)
    for (r, s), v in zip(pairs, d):
        d0[r, s] = v if np.isfinite(v) else 0.0     # unreachable goal (should not be sampled): SPL = SR
    # d_end: the same geodesic from where each started subtask ended (TaskRecord.end_xy); never started: 0
    ends = np.asarray([rec.end_xy[r, s] for r, s in pairs])
    de = tasks.start_distances(free, hi, ends, np.asarray(near), exp.house_config)
    d_end = np.zeros((n, S), np.float32)
    for (r, s), v in zip(pairs, de):
        d_end[r, s] = v if np.isfinite(v) else d0[r, s]   # off the free grid: no progress counted
    path_length = rec.path_length.astype(np.float32)
    soft = metrics.soft_spl(rec.success, d0, d_end, path_length).astype(np.float32)
    real = np.arange(S)[None, :] < eps.num_subtasks[e_idx][:, None]
    soft = np.where(real, soft, 0.0).astype(np.float32)
    stage = {k: np.asarray(getattr(rec, k)).astype(bool).reshape(n) for k in policy.STAGES}
    return dict(method=m_idx.astype(np.int32), episode=e_idx.astype(np.int32), task=eps.task[e_idx].astype(np.int32),
                level=eps.level[e_idx].astype(np.int32), num_subtasks=eps.num_subtasks[e_idx].astype(np.int32),
                success=rec.success.astype(bool), d0=d0, path_length=path_length,
                steps=rec.steps.astype(np.int32), **stage,
                anomalies=np.asarray(rec.anomalies, np.float32).reshape(n),
                resolved=np.asarray(rec.resolved, np.float32).reshape(n),
                overflow=rec.overflow.astype(bool), capacity=np.asarray(rec.capacity, np.int32).reshape(n),
                d_end=d_end, soft_spl=soft,
                stopped=rec.stopped.astype(bool), stop_reason=rec.stop_reason.astype(np.int32),
                stop_category=rec.stop_category.astype(np.int32), stop_dist=rec.stop_dist.astype(np.float32),
                house=eps.house[e_idx].astype(np.int32),
                pp_reason=np.asarray(rec.pp_reason, np.int32).reshape(n))


def _view_cells(exp: Experiment, e: int, s: int, obj_pos, cache: dict) -> np.ndarray:
    """tasks.d0_cells of episode e's subtask s with the objects at obj_pos [O, 3], once per episode of a
    chunk: `cache` is keyed by (episode, subtask, the objects' bytes), which the episode's rows of every
    method share unless one moved an object; each goal instance's view points are measured once per run
    (`Experiment.view_memo`)."""
    key = (e, s, np.asarray(obj_pos, np.float32).tobytes())
    if key not in cache:
        h = int(exp.host_episodes.house[e])
        cache[key] = tasks.d0_cells(jax.tree.map(lambda x: x[h], exp.host_bank), exp.host_episodes.goal[e, s],
                                    exp.house_config, obj_pos=obj_pos, free=exp.free_grids[h], camera=exp.camera,
                                    memo=exp.view_memo.setdefault(h, {}))
    return cache[key]


_EXPERIMENTS: dict = {}
_POOLS: dict = {}


def _program(config: dict, chunk: int, variants=None, tag: str = "", log=None):
    """(Experiment, episode pool) for a config, kept for the process: a resumed or repeated run, another
    method list, params or a sweep's variants on the same world (a notebook, a test) compile once. `tag`
    names the variants (part of the experiment's key); `log` gets a line before and after the build."""
    key = (store.config_hash(config), config["episodes"], tag)   # the store's hash leaves out `episodes`
    if key not in _EXPERIMENTS:
        with stage(log, "building the experiment", "houses, world, episodes, caption embeddings"):
            _EXPERIMENTS[key] = build(config, variants=variants)
    exp = _EXPERIMENTS[key]
    pkey = (exp.rollout.digest(), chunk, config["pool_steps"])
    if pkey not in _POOLS:
        _POOLS[pkey] = exp.rollout.pool(chunk, config["pool_steps"])
    return exp, _POOLS[pkey]


def store_key(config: dict, names: list[str], variant_key: dict | None = None) -> dict:
    """What a run's store is keyed on (its hash, `store.config_hash`): the config, or for a sweep's run
    (`variant_key` given) the config with its row names as methods and the grid."""
    return config if variant_key is None else {**config, "methods": list(names), "variants": variant_key}


def run(config: dict, fresh: bool = False, log=print, max_chunks: int | None = None, variants=None,
        variant_key: dict | None = None, report_out: bool = True, time_limit: float | None = None,
        stop=None) -> dict:
    """Run (or resume) the experiment; returns {"results", "tables", "paths", "out"}.

    Rows run in an episode pool of `chunk_size` slots (`Rollout.pool`): every `pool_steps` steps, the
    slots whose episode ended take the next rows, so a slot never idles while the rest of a batch runs
    out its steps. Every `chunk_size` finished rows are written as one chunk of the store; a resumed run
    skips the rows already stored (an episode cut short by a stop runs again from its start), and a run
    with more `episodes` than its store extends it (fewer: the first ones are read; eval/store.py). The
    store is opened, and locked against a second writer, before the world is built, so a wrong `out` fails
    at once; `fresh` moves an old store aside first. `max_chunks`: stop after writing that many chunks
    (a time-boxed run; the next call resumes) and return None. `time_limit` (s): stop once that long has
    passed since this call began (the world's build and the episodes' sampling count), after writing the
    rows finished so far (the last chunk short), and return None: a run
    under a hard wall-clock limit (a device call) keeps every finished row, where a kill keeps only full
    chunks. `stop`: instead of the clock, a
    callable of the number of rows finished so far, asked after every pool call (True: stop now).
    `variants` [(name, AgentParams)] replace config["methods"]; `variant_key` (JSON-able, e.g. the sweep
    grid) goes into the store's hash so a resumed sweep only trusts chunks of the same
    grid. `report_out` False skips tables, plots and wandb (the sweep reports once for the whole grid).
    Multi-host (after jax.distributed.initialize): every process must call this; every process steps the
    same pool (the done flags come back to all), and process 0 alone writes the store and returns the
    results; the others return None."""
    t_end = None if time_limit is None else time.perf_counter() + time_limit
    out = Path(config["out"])
    names = list(config["methods"]) if variants is None else [n for n, _ in variants]
    key = store_key(config, names, variant_key)
    lead = jax.process_index() == 0
    st = store.ResultStore(out, key, fresh=fresh) if lead else None     # before building: a wrong `out` fails fast
    try:
        return _run(config, st, out, log, max_chunks, variants, variant_key, report_out, stop, t_end)
    finally:
        if st is not None:
            st.close()


def _run(config, st, out, log, max_chunks, variants, variant_key, report_out, stop, t_end):
    """`run` once its store is open (`st`: None on processes other than 0); t_end: the time_limit's
    deadline on time.perf_counter's clock, or None."""
    n_dev = len(jax.devices())
    chunk = int(np.ceil(config["chunk_size"] / n_dev) * n_dev)
    exp, pool = _program(config, chunk, variants, "" if variants is None else repr(variant_key), log=log)
    lead = st is not None
    M = len(exp.methods)
    done = np.zeros(exp.num_rows, bool)
    if lead:
        done[st.rows_done(M)] = True
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        done = np.asarray(multihost_utils.broadcast_one_to_all(done))
        log = log if lead else (lambda *_: None)
    todo = np.flatnonzero(~done)
    log(f"{config['name']}: {exp.num_rows} rows ({len(exp.infos)} episodes x {M} methods) in an episode pool "
        f"of {chunk} slots on {n_dev} device(s); {exp.num_rows - len(todo)} rows already done")

    def write(rec, rows):
        if lead:
            st.write(st.next_index(), results_table(exp, rec, rows // M, rows % M))

    if stop is None and t_end is not None:
        stop = lambda finished: time.perf_counter() >= t_end
    if stop is not None and jax.process_count() > 1:         # every process must stop at the same call
        from jax.experimental import multihost_utils

        own = stop
        stop = lambda finished: bool(multihost_utils.broadcast_one_to_all(np.bool_(own(finished))))
    stopped = _run_pool(exp, pool, todo, write, chunk, max_chunks, config.get("progress", True) and lead, log,
                        stop)
    if stopped or not lead:
        return None
    results = st.load()
    if not report_out:
        return dict(results=results, methods=exp.methods, out=out)
    paths = report.write(out, results, exp.methods, config, made_on=st.made_on())
    tables = report.tables(results, exp.methods, config)
    history = wb.chunk_history([st.read(i) for i in st.done()], exp.methods)
    wb.log_run(config, results, exp.methods, tables, out, rid=wb.run_id(st.hash), history=history,
               images=[p for p in paths if p.suffix == ".png"])
    log(report.markdown(tables, title=config["name"]))
    log("wrote " + ", ".join(str(p) for p in paths))
    return dict(results=results, tables=tables, paths=paths, out=out)


def _run_pool(exp: Experiment, pool, todo: np.ndarray, write, chunk: int, max_chunks: int | None,
              progress: bool, log=None, stop=None) -> bool:
    """Step the pool until every row of `todo` has finished; `write(records, rows)` gets every `chunk`
    finished rows (and the rest at the end), and `log` (if given) a line before and after the first pool
    call (it compiles the pool, or loads it from the compile cache) and a line per chunk with the pool's rate.
    Returns True when stopped first: by `max_chunks`, or by `stop(rows finished so far)` (checked after
    every pool call; the rows finished by then are written, fewer than `chunk` as they are)."""
    queue = list(todo[::-1])
    row = np.full(pool.rows, -1)              # the row each slot holds (-1: none yet)
    live = np.zeros(pool.rows, bool)          # its episode is still running
    fresh = np.ones(pool.rows, bool)
    finished, rows_done, written = [], [], 0
    bar = None                                # from the first call's end: a bar at 0% through the compile says nothing
    calls, t_calls, first = 0, 0.0, True      # rate over the calls after the first (which compiles)
    start = time.perf_counter()

    def rate():
        """Slot-steps per second of the compiled pool over its calls (all slots x steps per call, idle ones
        included; the host's work between calls, writing chunks with their d0, is not counted)."""
        return f"{calls * pool.rows * pool.steps / t_calls:.0f} agent-steps/s" if calls else "first call"
    try:
        while queue or live.any():
            for i in np.flatnonzero(fresh):
                if queue:
                    row[i], live[i] = queue.pop(), True
                elif row[i] < 0:
                    row[i] = todo[0]              # never filled: runs a copy of a row, whose record is not read
                else:
                    fresh[i] = False              # nothing left to start: the slot idles on its ended episode
            t_call = time.perf_counter()
            ep, pr, keys, _, _ = exp.rows(row)
            with stage(log if first and getattr(pool, "slots", None) is None else None, "compiling the rollout",
                       f"the first pool call, {pool.rows} slots x {pool.steps} steps: traced, then compiled "
                       "(minutes on a CPU) or loaded from the compile cache"):
                rec, done = pool.advance(ep, pr, keys, fresh)         # NumPy: the call has finished
            if not first:
                calls, t_calls = calls + 1, t_calls + time.perf_counter() - t_call
            else:
                bar = _progress(len(todo), progress)
            first = False
            end = live & np.asarray(done, bool)
            for i in np.flatnonzero(end):
                finished.append(jax.tree.map(lambda x: x[i], rec))
                rows_done.append(row[i])
            live &= ~end
            fresh = end.copy()
            if bar is not None:
                bar.update(int(end.sum()))
                if calls:
                    bar.set_postfix_str(rate())
            busy = bool(queue or live.any())
            n_done = len(todo) - len(queue) - int(live.sum())
            halt = busy and stop is not None and stop(n_done)
            while len(finished) >= chunk or (finished and (halt or not busy)):
                batch = jax.tree.map(lambda *x: np.stack(x), *finished[:chunk])
                write(batch, np.asarray(rows_done[:chunk]))
                written += 1
                if log is not None:
                    log(f"chunk {written}: {len(rows_done[:chunk])} rows, {time.perf_counter() - start:.0f} s so far; "
                        f"{rate()} over the {calls} calls after the first ({pool.rows} slots x {pool.steps} steps)")
                del finished[:chunk], rows_done[:chunk]
                if max_chunks is not None and written >= max_chunks and (busy or finished):
                    return True
            if halt:
                if log is not None:
                    log(f"stopped after {time.perf_counter() - start:.0f} s: {n_done} rows finished, "
                        f"{int(live.sum())} cut short (they run again from their start on resume)")
                return True
    finally:
        if bar is not None:
            bar.close()
    return False


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="episodes", unit="row", file=sys.stderr)
