"""Which instances the persistence filter removes, against the ground truth: `python experiments/deaths.py
CONFIG [--episodes 0-7] [--methods a,b] [--batch 8] [key=value ...]`.

Re-runs episodes of a config traced (the rows `omninav run` computes) and lists every instance removal:
the step, the slot, its category, the stored points it had, this frame's counts (support / empty /
occluded) and the xy distance from its centroid to the nearest true thing of its category (furniture, or
an object where it stands when the episode ends). A removal within `--near` m of such a thing removed an
instance of something still there (a false death); the table counts them per method. Why: on
2026-12-22 most removals in dynamic episodes were of furniture and objects that had not moved, read as
empty space at the image's edge or at grazing view (results/README.md, dynamic).
"""
from __future__ import annotations

import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from behaviour import selected_rows, trace_parser  # noqa: E402

from omninav_jax.eval import tasks, viz  # noqa: E402


def removals(valid, xy, category, counts, points, truth_lo, truth_hi, truth_cat) -> list[dict]:
    """Every slot valid at step t - 1 and not at t, for one traced row: valid [T, N], xy [T, N, 2], category
    [T, N], counts [T, N, 3] (the filter of step t on the slots of step t - 1), points [T, N] (stored);
    truth boxes truth_lo / truth_hi [K, 2] with categories truth_cat [K] (empty slots: inverted boxes).
    Each removal: step, slot, category, stored points, counts, and `dist`, the xy distance (m) from the
    centroid to the nearest true box of its category (inf if the house has none)."""
    valid, xy, category = np.asarray(valid), np.asarray(xy), np.asarray(category)
    out = []
    for t, n in zip(*np.nonzero(valid[:-1] & ~valid[1:])):
        c, p = int(category[t, n]), xy[t, n]
        own = truth_cat == c
        gap = np.maximum(np.maximum(truth_lo[own] - p, p - truth_hi[own]), 0.0)
        dist = float(np.min(np.linalg.norm(gap, axis=-1))) if own.any() else np.inf
        out.append(dict(step=int(t) + 1, slot=int(n), category=c, points=int(points[t, n]),
                        counts=tuple(int(x) for x in counts[t + 1, n]), dist=dist))
    return out


def last_target_categories(goal, num_subtasks: int, category) -> list[int]:
    """Categories of the last subtask's goal instances: goal bool [S, K] over the house's truth instances,
    category [K]. The dynamic task relocates that target after subtask 1, so a far removal of one of these
    categories is its stale instance, not a false death."""
    return sorted({int(c) for c in np.asarray(category)[np.asarray(goal)[num_subtasks - 1]]})


def table(rows: list[tuple[str, list[dict]]], methods: list[str], near: float) -> str:
    lines = [f"| method | episodes | removals | of a thing still there (<= {near} m) | their median stored points "
             "| their mean counts s / e / o |", "|---|---:|---:|---:|---:|---|"]
    for m in methods:
        rem = [r for name, rs in rows if name == m for r in rs]
        false = [r for r in rem if r["dist"] <= near]
        cnt = np.mean([r["counts"] for r in false], 0) if false else np.zeros(3)
        med = f"{np.median([r['points'] for r in false]):.0f}" if false else "-"
        lines.append(f"| {m} | {sum(name == m for name, _ in rows)} | {len(rem)} | {len(false)} | {med} | "
                     + " / ".join(f"{x:.1f}" for x in cnt) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = trace_parser(__doc__.splitlines()[0], "0-7")
    ap.add_argument("--near", type=float, default=1.0, help="m: a removal this close to a true thing is false")
    a = ap.parse_intermixed_args(argv)
    config, exp, methods, rows = selected_rows(a)
    M = len(exp.methods)
    bank, eps = exp.host_bank, exp.host_episodes
    houses = eps.house
    out = []
    for i in range(0, len(rows), a.batch):
        idx = rows[i:i + a.batch]
        rec, tr = viz.trace_rows(exp, np.concatenate([idx, np.repeat(idx[-1:], a.batch - len(idx))]))
        for j, r in enumerate(idx):
            ep = r // M
            h = int(houses[ep])
            house = jax.tree.map(lambda x: x[h], bank)                     # the row's house
            lo, hi = tasks.footprints(house, np.asarray(rec.obj_pos)[j])
            cat = np.concatenate([house.furn_category, house.obj_category])
            rs = removals(tr["inst_valid"][j], tr["inst_xy"][j], tr["inst_category"][j], tr["inst_counts"][j],
                          tr["inst_points"][j], lo, hi, cat)
            name = exp.methods[r % M]
            out.append((name, rs))
            won = "".join("1" if x else "0" for x in np.asarray(rec.success)[j])
            goal = last_target_categories(eps.goal[ep], int(eps.num_subtasks[ep]), cat)
            print(f"episode {ep} {name} (subtasks won {won}; last target category {goal}): {len(rs)} removals, "
                  f"{sum(x['dist'] <= a.near for x in rs)} of a thing "
                  "still there: " + "; ".join(f"t {x['step']} cat {x['category']} {x['points']} pts "
                                               f"{x['counts']} {x['dist']:.2f} m" for x in rs), flush=True)
    print(f"\n{config['name']}: episodes {a.episodes}\n")
    print(table(out, methods, a.near))
    return 0


if __name__ == "__main__":
    sys.exit(main())
