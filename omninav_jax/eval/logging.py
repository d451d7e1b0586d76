"""wandb logging of one experiment run (offline by default: no account, no network).

Logged: the config; per method `<method>/<metric>` = point estimate and `<method>/<metric>_lo`, `_hi`,
`_n` (the 95% interval and its count; report.py says which interval) plus `<method>/episodes` and
`<method>/overflow`, as run summary values; the results table (the CSV's columns) as a wandb.Table.
Offline runs land in <out_dir>/wandb/offline-run-*; `wandb sync` uploads them later.
"""
from __future__ import annotations

from pathlib import Path


def summary_values(tables) -> dict[str, float]:
    """Flat {"<method>/<metric>[_lo|_hi|_n]": value} of a report.Tables."""
    out = {}
    for method, m in tables.summary.items():
        out[f"{method}/episodes"] = m["episodes"]
        out[f"{method}/overflow"] = m["overflow"]
        for key, _ in tables.metrics:
            e = m[key]
            out[f"{method}/{key}"] = e.point
            out[f"{method}/{key}_lo"] = e.lo
            out[f"{method}/{key}_hi"] = e.hi
            out[f"{method}/{key}_n"] = e.n
    return out


def log_run(config: dict, results, method_names, tables, out_dir) -> Path | None:
    """Log one run; return its wandb run folder, or None when config["wandb"]["mode"] is "disabled".

    project, mode: config["wandb"] (defaults omninav-jax, offline); group: config["wandb"]["group"] or the
    config's name; run name: the config's name. `tables` must have been made from `results` and
    `method_names` (checked: the methods must agree); `rows` logs the table's row count."""
    w = dict(config.get("wandb") or {})
    mode = w.get("mode") or "offline"
    if mode not in ("offline", "online", "disabled"):
        raise ValueError(f"wandb.mode must be offline|online|disabled, got {mode!r}")
    if list(tables.summary) != list(method_names):
        raise ValueError(f"tables are for methods {list(tables.summary)}, not {list(method_names)}")
    if mode == "disabled":
        return None
    import wandb  # heavy: only when logging

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = config.get("name")
    # stats sampling and git / code capture add seconds and files that say nothing about the results
    settings = wandb.Settings(x_disable_stats=True, disable_git=True, save_code=False, silent=True,
                              console="off")
    run = wandb.init(project=w.get("project") or "omninav-jax", group=w.get("group") or name, name=name,
                     mode=mode, dir=str(out), config=config, settings=settings, reinit="create_new")
    try:
        run.summary.update({**summary_values(tables), "rows": int(len(results["method"]))})
        run.log({"results": wandb.Table(columns=list(tables.csv_columns),
                                        data=[list(r) for r in tables.csv_rows])})
        run_dir = Path(run.dir).parent  # run.dir is the run's files/ folder
    finally:
        run.finish()
        # finish() can return before the wandb service has written the run's transaction log
        # (docs/implementation.md); teardown waits for the service to exit, so the run folder is complete when
        # we return. Not while the caller has a run of its own open, which the service still serves.
        if wandb.run is None:
            wandb.teardown()
    return run_dir
