"""Batched parameter sweeps: `omninav sweep CONFIG --grid KEY=V1,V2,... [--grid ...] [key=value ...]`.

Every grid point of a `params.*` key (memory / search / interact / agent numbers and switches) is a value
of the params pytree, so the points become extra rows of the same batch: methods x points x episodes run in
one compiled, vmapped program. A grid over any other key (a static size or setting: memory.*, agent.*,
max_steps, world.head, ...) changes shapes, so each of its values is its own run (its own program), in its
own folder under `out`. Every run is resumable like `omninav run`. One table for the whole grid
(`out`/results.md, .csv, plots), one wandb group; a grid of one numeric key also draws `out`/curves.png,
SR and SPL against that key, one line per method (the lambda study: configs/lambda_study.yaml).

Grid grammar: `KEY=V1,V2,...` is read as the YAML flow sequence `[V1,V2,...]`, so each value is YAML as
in an override and a value may itself be a list: `world.head=[64,48],[32,24]` has two values, [64, 48] and
[32, 24]; `world.head=[64,48]` one. A string with a comma is quoted: `name='a,b',c`.

    omninav sweep configs/quick.yaml --grid params.search.lam=0.25,0.5,0.75 methods=[omninav]
    omninav sweep configs/quick.yaml --grid 'world.head=[32,24],[16,12]' --grid params.search.lam=0,0.5
"""
from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import yaml

from .config import yaml_error_line

GRAMMAR = ("the values of KEY are the items of the YAML flow sequence [V1,V2,...], so a value may be a list "
           "(world.head=[64,48],[32,24] is two values); repeat --grid for more keys")


def parse_grid(items) -> dict[str, list]:
    """["params.search.lam=0.25,0.5", "world.head=[64,48],[32,24]"] ->
    {"params.search.lam": [0.25, 0.5], "world.head": [[64, 48], [32, 24]]} (the grammar of the docstring)."""
    grid = {}
    for it in items:
        key, sep, text = str(it).partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--grid {it!r}: expected KEY=V1,V2,...: {GRAMMAR}")
        try:
            vals = yaml.safe_load(f"[{text}]")
        except yaml.YAMLError as e:
            raise ValueError(f"--grid {it!r}: not a list of YAML values ({yaml_error_line(e)}); "
                             f"expected KEY=V1,V2,...: {GRAMMAR}") from e
        if not vals:
            raise ValueError(f"--grid {key}: no values")
        if key in grid:
            raise ValueError(f"--grid {key} given twice (give all its values in one --grid)")
        grid[key] = vals
    return grid


def point_overrides(point: dict) -> list[str]:
    """A grid point {key: value} as `key=value` overrides (JSON values, which YAML reads back as given;
    inf / -inf / nan as YAML's .inf / -.inf / .nan, which JSON cannot write)."""
    return [f"{k}={_yaml_value(v)}" for k, v in point.items()]


def _yaml_value(v) -> str:
    """`v` as YAML flow text that reads back as `v`."""
    if isinstance(v, float) and not math.isfinite(v):
        return ".nan" if math.isnan(v) else (".inf" if v > 0 else "-.inf")
    if isinstance(v, list):
        return "[" + ", ".join(_yaml_value(x) for x in v) + "]"
    return json.dumps(v)


def points(grid: dict) -> list[dict]:
    """Every grid point ({key: value}), the first key varying slowest."""
    keys = list(grid)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]


def curve_key(grid: dict) -> str | None:
    """The swept key when the grid is one key of numbers (a curve per method, `report.plot_curves`)."""
    if len(grid) != 1:
        return None
    key, vals = next(iter(grid.items()))
    ok = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
    return key if ok and len(vals) > 1 else None


def _label(point: dict) -> str:
    return ",".join(f"{k.split('.')[-1]}={v}" for k, v in point.items())


def params_part(grid: dict) -> dict:
    """The grid's `params.*` keys: their points are rows of one program (the others are runs of their own)."""
    return {k: v for k, v in grid.items() if k.startswith("params.")}


def runs(config: dict, grid: dict) -> list[tuple[dict, list[tuple[str, str, dict, dict]], dict]]:
    """The grid's runs, one per point of its static (non-`params.*`) keys: (config, [(row name, method,
    grid point, its params point)] for every method x params point of the run, the run's `variant_key`).
    A run's rows are its names in this order; its store key is `run.store_key(config, names, variant_key)`."""
    from . import config as cfg_mod

    batched = params_part(grid)
    static = {k: v for k, v in grid.items() if k not in batched}
    out = []
    for spoint in points(static):
        cfg = cfg_mod.apply_overrides(config, point_overrides(spoint))
        if spoint:
            cfg["out"] = str(Path(config["out"]) / _label(spoint).replace("=", "-").replace(",", "_"))
        rows = []
        for m in cfg["methods"]:
            for bpoint in points(batched):
                label = _label({**spoint, **bpoint})
                rows.append((f"{m}[{label}]" if label else m, m, {**spoint, **bpoint}, bpoint))
        out.append((cfg, rows, {"grid": grid, "static": spoint}))
    return out


def sweep(config: dict, grid: dict, fresh: bool = False, log=print, max_chunks=None,
          time_limit: float | None = None) -> dict | None:
    """Run every grid point; returns the merged results / tables, or None if `max_chunks` or `time_limit`
    (s, per run: `eval.run.run`'s) stopped a run."""
    import numpy as np

    from ..agent import methods as agent_methods
    from . import config as cfg_mod, logging as wb, report, run as run_mod

    merged, names, where = [], [], []      # where: (method, grid point) of each name
    for cfg, rows, variant_key in runs(config, grid):
        variants = []
        for name, m, point, bpoint in rows:
            c = cfg_mod.apply_overrides(cfg, point_overrides(bpoint))
            variants.append((name, agent_methods.get(m, run_mod.base_params(c))))
            where.append((m, point))
        out = run_mod.run(cfg, fresh=fresh, log=log, max_chunks=max_chunks, time_limit=time_limit, variants=variants,
                          variant_key=variant_key, report_out=False)
        if out is None:
            return None
        res = dict(out["results"])
        res["method"] = res["method"] + len(names)
        names += out["methods"]
        merged.append(res)
    results = {k: np.concatenate([r[k] for r in merged]) for k in merged[0]}
    paths = report.write(config["out"], results, names, config)
    tables = report.tables(results, names, config)
    curve = curve_key(grid)
    if curve is not None:
        curves: dict = {}
        for name, (m, point) in zip(names, where):
            curves.setdefault(m, []).append((float(point[curve]), tables.summary[name]))
        paths.append(report.plot_curves(curves, curve, Path(config["out"]) / "curves.png"))
    from .store import config_hash

    wb.log_run(config, results, names, tables, config["out"], rid=wb.run_id(config_hash({**config, "grid": grid})),
               images=[p for p in paths if p.suffix == ".png"])
    log(report.markdown(tables, title=f"{config['name']} sweep"))
    return dict(results=results, methods=names, tables=tables, paths=paths)
