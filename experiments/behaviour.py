"""How the agent spends its steps, per method: `python experiments/behaviour.py CONFIG [--episodes 0-15]
[--methods a,b] [--batch 8] [key=value ...]`.

Re-runs episodes of a config traced (the same rows `omninav run` computes: episode-major, the config's
seed) and counts, over the steps before each episode ended:
  goal switches  steps in EXPLORE whose frontier goal differs from the previous step's (also in EXPLORE)
  turn           steps turning in place (|vx| < 1 cm/s, |wz| >= 0.05 rad/s)
  slow           steps driving below half the speed limit (vx < v_max / 2, not turning in place)
  still          steps with neither (|vx| < 1 cm/s, |wz| < 0.05 rad/s)
  scan           turning steps in EXPLORE with no reachable frontier (the agent turns in place to map)
  explore / approach / verify   steps in each mode
  path           metres walked (sum of the base's xy displacement per step)
The table gives means per episode for each method, over all episodes and by how they ended (success /
early: stopped or gave up before the step budget without success / out of steps). Why: to tell where the
500-step budget goes when methods differ mostly in running out of it (results/README.md, objectnav).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from omninav_jax.agent import policy  # noqa: E402
from omninav_jax.eval import config as cfg_mod  # noqa: E402
from omninav_jax.eval import run as run_mod, viz  # noqa: E402

TURN_WZ = 0.05     # rad/s
STILL_VX = 0.01    # m/s
FIELDS = ("goal switches", "turn", "scan", "slow", "still", "explore", "approach", "verify", "path")


def row_stats(mode, goal, action, base, exhausted, v_max: float) -> dict:
    """The counts of the module docstring for one traced row: mode [T], goal [T, 2], action [T, A]
    (vx at 0, wz at 2), base [T, 3], exhausted [T] (no reachable frontier). Steps from the first DONE on
    are not counted."""
    mode, goal, action, base, exhausted = (np.asarray(a) for a in (mode, goal, action, base, exhausted))
    done = np.flatnonzero(mode == policy.DONE)
    n = int(done[0]) if done.size else len(mode)
    mode, goal, base, exhausted = mode[:n], goal[:n], base[:n], exhausted[:n]
    vx, wz = np.abs(action[:n, 0]), np.abs(action[:n, 2])
    ex = mode == policy.EXPLORE
    switch = ex[1:] & ex[:-1] & np.any(goal[1:] != goal[:-1], -1) & (goal[1:, 0] >= 0) & (goal[:-1, 0] >= 0)
    turn = (vx < STILL_VX) & (wz >= TURN_WZ)
    still = (vx < STILL_VX) & (wz < TURN_WZ)
    slow = (vx >= STILL_VX) & (vx < 0.5 * v_max)
    path = float(np.sum(np.linalg.norm(np.diff(base[:, :2], axis=0), axis=-1))) if n > 1 else 0.0
    return {"steps": n, "goal switches": int(switch.sum()), "turn": int(turn.sum()),
            "scan": int((turn & ex & exhausted).sum()), "slow": int(slow.sum()),
            "still": int(still.sum()), "explore": int(ex.sum()), "approach": int((mode == policy.APPROACH).sum()),
            "verify": int((mode == policy.VERIFY).sum()), "path": path}


def outcome(success: bool, steps: int, max_steps: int) -> str:
    return "success" if success else ("out of steps" if steps >= max_steps else "early")


def traced(exp, rows: np.ndarray, batch: int):
    """Yield (row, trace of that row as host arrays, success and steps of subtask 0) for `rows`, `batch`
    at a time (`eval.viz.trace_rows`; the last batch padded, so one program compiles)."""
    for i in range(0, len(rows), batch):
        idx = rows[i:i + batch]
        rec, tr = viz.trace_rows(exp, np.concatenate([idx, np.repeat(idx[-1:], batch - len(idx))]))
        keep = {k: tr[k] for k in ("mode", "goal", "action", "base", "exhausted")}
        succ, steps = np.asarray(rec.success)[:, 0], np.asarray(rec.steps)[:, 0]
        for j, r in enumerate(idx):
            yield int(r), {k: v[j] for k, v in keep.items()}, bool(succ[j]), int(steps[j])


def table(stats: list[dict], methods: list[str]) -> str:
    groups = ("all", "success", "early", "out of steps")
    head = "| method | ends | n | steps | " + " | ".join(FIELDS) + " |"
    lines = [head, "|" + "---|" * (4 + len(FIELDS))]
    for m in methods:
        for g in groups:
            sel = [s for s in stats if s["method"] == m and (g == "all" or s["end"] == g)]
            if not sel:
                continue
            mean = lambda k: np.mean([s[k] for s in sel])
            cells = [f"{mean(k):.2f}" if k == "path" else f"{mean(k):.1f}" for k in FIELDS]
            lines.append(f"| {m} | {g} | {len(sel)} | {mean('steps'):.0f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def parse_range(text: str) -> np.ndarray:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return np.asarray(out)


def trace_parser(description: str, episodes: str) -> argparse.ArgumentParser:
    """The arguments of the scripts that re-run a config's episodes traced (this one, deaths.py)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("config")
    ap.add_argument("overrides", nargs="*", help="key=value config overrides")
    ap.add_argument("--episodes", default=episodes, help=f"episode ids: {episodes} or 1,4,9-12")
    ap.add_argument("--methods", default="", help="comma-separated subset of the config's methods")
    ap.add_argument("--batch", type=int, default=8, help="rows traced at once")
    return ap


def selected_rows(a):
    """(config, experiment, methods, rows) of parsed `trace_parser` arguments: the rows `omninav run`
    computes for those episodes and methods (episode-major)."""
    config = cfg_mod.load(a.config, a.overrides)
    eps = parse_range(a.episodes)
    config["episodes"] = max(config["episodes"], int(eps.max()) + 1)   # episode i is the same for any count
    exp = run_mod.build(config)
    methods = [m for m in a.methods.split(",") if m] or list(exp.methods)
    unknown = sorted(set(methods) - set(exp.methods))
    if unknown:
        raise SystemExit(f"methods {unknown} are not in the config's {exp.methods}")
    m_idx = [exp.methods.index(m) for m in methods]
    return config, exp, methods, np.asarray([e * len(exp.methods) + k for e in eps for k in m_idx])


def main(argv=None) -> int:
    a = trace_parser(__doc__.splitlines()[0], "0-15").parse_intermixed_args(argv)   # overrides anywhere
    config, exp, methods, rows = selected_rows(a)
    v_max = float(np.asarray(exp.params.nav.v_max).reshape(-1)[0])
    max_steps = int(config["max_steps"])
    stats = []
    for r, tr, succ, steps in traced(exp, rows, a.batch):
        s = row_stats(tr["mode"], tr["goal"], tr["action"], tr["base"], tr["exhausted"], v_max)
        s.update(method=exp.methods[r % len(exp.methods)], episode=r // len(exp.methods),
                 end=outcome(succ, steps, max_steps))
        stats.append(s)
        print(f"episode {s['episode']} {s['method']}: {s['end']}, {s['steps']} steps, "
              f"{s['goal switches']} switches, {s['turn']} turning, {s['path']:.2f} m", flush=True)
    print(f"\n{config['name']}: episodes {a.episodes}, means per episode\n")
    print(table(stats, methods))
    return 0


if __name__ == "__main__":
    sys.exit(main())
