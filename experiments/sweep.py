"""Batched parameter sweeps: `python experiments/sweep.py CONFIG --grid key=v1,v2,... [--grid ...]
[key=value ...] [--fresh] [--allow-outside]`.

Every grid point of a `params.*` key (memory / search / interact / agent numbers and switches) is a value
of the params pytree, so the points become extra rows of the same batch: methods x points x episodes run in
one compiled, vmapped program. A grid over any other key (a static size or setting: memory.*, agent.*,
max_steps, world.head, ...) changes shapes, so each of its values is its own run (its own program), in its
own folder under `out`. Every run is resumable like `omninav run`. One table for the whole grid
(`out`/results.md, .csv, plots), one wandb group.

    python experiments/sweep.py configs/quick.yaml --grid params.search.lam=0.25,0.5,0.75 methods=[omninav]
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from omninav_jax.agent import methods as agent_methods  # noqa: E402
from omninav_jax.eval import config as cfg_mod  # noqa: E402
from omninav_jax.eval import logging as wb  # noqa: E402
from omninav_jax.eval import report, run as run_mod, store  # noqa: E402


def parse_grid(items) -> dict[str, list]:
    """["params.search.lam=0.25,0.5"] -> {"params.search.lam": [0.25, 0.5]} (values parsed by YAML)."""
    grid = {}
    for it in items:
        if "=" not in it:
            raise ValueError(f"--grid {it!r}: expected key=v1,v2,...")
        k, v = it.split("=", 1)
        vals = [yaml.safe_load(x) for x in v.split(",") if x.strip()]
        if not vals:
            raise ValueError(f"--grid {k}: no values")
        if k in grid:
            raise ValueError(f"--grid {k} given twice")
        grid[k] = vals
    return grid


def _label(point: dict) -> str:
    return ",".join(f"{k.split('.')[-1]}={v}" for k, v in point.items())


def _points(grid: dict) -> list[dict]:
    keys = list(grid)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]


def sweep(config: dict, grid: dict, fresh: bool = False, log=print, max_chunks=None) -> dict | None:
    """Run every grid point; returns the merged results / tables, or None if `max_chunks` stopped a run."""
    batched = {k: v for k, v in grid.items() if k.startswith("params.")}
    static = {k: v for k, v in grid.items() if not k.startswith("params.")}
    merged, names = [], []
    for spoint in _points(static):
        cfg = cfg_mod.apply_overrides(config, [f"{k}={json.dumps(v)}" for k, v in spoint.items()])
        if spoint:
            cfg["out"] = str(Path(config["out"]) / _label(spoint).replace("=", "-").replace(",", "_"))
        variants = []
        for m in cfg["methods"]:
            for bpoint in _points(batched):
                c = cfg_mod.apply_overrides(cfg, [f"{k}={json.dumps(v)}" for k, v in bpoint.items()])
                label = _label({**spoint, **bpoint})
                variants.append((f"{m}[{label}]" if label else m, agent_methods.get(m, run_mod.base_params(c))))
        out = run_mod.run(cfg, fresh=fresh, log=log, max_chunks=max_chunks, variants=variants,
                          variant_key={"grid": grid, "static": spoint}, report_out=False)
        if out is None:
            return None
        res = dict(out["results"])
        res["method"] = res["method"] + len(names)
        names += out["methods"]
        merged.append(res)
    results = {k: np.concatenate([r[k] for r in merged]) for k in merged[0]}
    paths = report.write(config["out"], results, names, config)
    tables = report.tables(results, names, config)
    wb.log_run(config, results, names, tables, config["out"])
    log(report.markdown(tables, title=f"{config['name']} sweep"))
    return dict(results=results, methods=names, tables=tables, paths=paths)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config")
    ap.add_argument("overrides", nargs="*", help="key=value overrides applied before the grid")
    ap.add_argument("--grid", action="append", default=[], required=True, help="key=v1,v2,... (repeatable)")
    ap.add_argument("--fresh", action="store_true", help="move each run's old store aside to <out>.old-<timestamp>/")
    ap.add_argument("--allow-outside", action="store_true", help="allow an `out` outside the working directory")
    a = ap.parse_intermixed_args(argv)     # key=value overrides before or after options
    config = cfg_mod.load(a.config, a.overrides)
    try:
        store.resolve_out(config["out"], a.allow_outside)
        sweep(config, parse_grid(a.grid), fresh=a.fresh)
    except store.StoreError as e:
        print(f"sweep: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
