"""Why the dynamic task's relocated target is seldom found: `python experiments/dynamic_subtask4.py CONFIG
[--episodes 0-15] [--methods omninav] [--batch 8] [--out FILE] [key=value ...]` (dev configs only).

Re-runs episodes of a dynamic config with the package's own rollout (`Rollout.start` / `Rollout.step`, the
rows `omninav run` computes: the config's seed, common random numbers per episode) in blocks of steps,
keeping per step a few numbers reduced on the device (the maps stay there), until every row has ended.
The 4th target moves onto a surface in another room when subtask 2 begins (`tasks/dynamic.py`); per row:
  before move   a valid memory instance of its category within NEAR (1 m) of its old place on the step
                subtask 2 begins (it had been mapped where it stood)
  stale         such an instance still valid when subtask 4 begins (the persistence filter kept it)
  at new        a valid instance of its category within NEAR of its new place when subtask 4 begins
                (mapped after the move, during subtasks 2-3)
  room seen     the share of the new room's map cells (cell centre inside the room) that the progress map
                holds as OBSERVED or EXPLORED when subtask 4 begins; `room explored` EXPLORED alone
  frontiers     frontier cells when subtask 4 begins (0: nowhere left to explore)
  in view       steps of subtask 4 with the target's pixels in the head image (`goal_px`); `detected`
                steps the detector reported it (`goal_detected`)
  end           how subtask 4 ended (metrics.STOP_REASONS), and its steps; `won` / `give-ups` the row's
                subtasks (of 4) that succeeded / ended in a give-up
  exhausted     no reachable frontier when subtask 4 begins (the search's own flag); `free dist` the cells
                from the robot to the planning map outside its own disk (> inflate: trapped in the inflation)
  reach         on the final map (one more step of the ended row): frontier cells, and how many of them
                the robot could reach on the planning map, on the traversable map without inflation, and
                on the planning map without the spurious obstacle cells (occupied, but more than a cell
                from every true footprint), and how many such cells there are (`reachable_frontiers`)
The table groups rows by how subtask 4 ended. Why: on the test houses 78% of OmniNav's subtask-4 attempts
give up (results/README.md, dynamic); this measures, on dev episodes, whether the target's new room had
been seen already, whether memory still held the old instance, and whether the target ever came into view.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from behaviour import parse_range  # noqa: E402
from counterfactual import refuse_test  # noqa: E402

NEAR = 1.0          # m: an instance "at" a place
BLOCK = 50          # steps per device call between checks that every row ended
FIELDS = ("before move", "stale", "at new", "room seen", "room explored", "frontiers", "exhausted", "free dist",
          "in view", "detected", "steps", "frontiers at end", "reach plan", "reach trav", "spurious", "spurious >3",
          "false free", "walls seen", "walls free", "reach clean", "won", "give-ups")
SHARES = ("before move", "stale", "at new", "room seen", "room explored", "exhausted")


def step_summary(out: dict, old_xy, new_xy, room_cells, category, grid=None):
    """The per-step numbers of one row (JAX, under vmap and scan) from `Rollout.step`'s trace `out`:
    subtask, n_old / n_new (valid instances of `category` within NEAR of old_xy / new_xy), seen /
    explored (cells of `room_cells` [gx, gy] at >= OBSERVED / EXPLORED), frontiers, goal_px and
    goal_detected of subtask 4, exhausted (no reachable frontier); with `grid` = (origin xy, cell size,
    inflate cells) also free_dist, cells from the robot's cell to the nearest cell of the planning map
    outside its own disk (`search.grid.planning_map`: traversable and >= inflate cells from any obstacle;
    more than inflate cells means nothing outside the disk can be reached: trapped)."""
    import jax.numpy as jnp

    from omninav_jax import geometry
    from omninav_jax.memory import progress_map as pm
    from omninav_jax.search import grid as grid_mod

    valid = out["inst_valid"] & (out["inst_category"] == category)
    near = lambda xy: jnp.sum(valid & (jnp.linalg.norm(out["inst_xy"] - xy, axis=-1) < NEAR))
    state = out["progress"]
    res = dict(subtask=out["subtask"], n_old=near(old_xy), n_new=near(new_xy),
               seen=jnp.sum(room_cells & (state >= pm.OBSERVED)), explored=jnp.sum(room_cells & (state == pm.EXPLORED)),
               frontiers=jnp.sum(out["frontier"]), goal_px=out["goal_px"][3], goal_detected=out["goal_detected"][3])
    if "exhausted" in out:
        res["exhausted"] = out["exhausted"]
    if grid is not None:
        origin, cs, inflate = grid
        occ = out["occupied"]
        free = (state >= pm.OBSERVED) & ~occ & ~grid_mod.dilate(occ, inflate)
        rc = geometry.world_to_cell(out["base"][:2], jnp.asarray(origin, jnp.float32), cs)
        ii, jj = jnp.meshgrid(jnp.arange(state.shape[0]), jnp.arange(state.shape[1]), indexing="ij")
        d2 = jnp.where(free, (ii - rc[0]) ** 2 + (jj - rc[1]) ** 2, jnp.iinfo(jnp.int32).max)
        res["free_dist"] = jnp.sqrt(jnp.min(d2).astype(jnp.float32))
    return res


def reachable_frontiers(progress, occupied, frontier, base, grid, true_occ=None, walls=None) -> dict:
    """Frontier cells of a final map that the robot could reach (host NumPy, scipy's 8-connected labels;
    the geodesic also forbids cutting corners, so this is an upper bound): `reach plan` on the planning
    map (`search.grid.planning_map`: traversable, obstacles inflated by `inflate` cells, the robot's disk
    kept), `reach trav` on the traversable map without inflation. With `true_occ` [gx, gy] (the house's
    wall / furniture / object footprints on the same grid), also `spurious`, the map's occupied cells
    more than one cell from any true footprint (`spurious >3`: more than three, 0.3 m), `false free`, the
    traversable cells (seen, not occupied) inside a true footprint, and `reach clean`,
    the planning map with those cells taken as free floor. progress, occupied, frontier [gx, gy]; base [3]; grid = (origin xy, cell size,
    inflate). Frontiers reachable only without inflation lie behind passages the inflation closes;
    reachable only on the clean map, behind obstacles the sensor saw where there are none. With `walls`
    [gx, gy] (the walls' footprints alone), `walls seen` (wall cells the map covers) and `walls free` (those
    it holds traversable: a wall never seen within `obstacle_range` is one)."""
    from scipy import ndimage

    from omninav_jax import geometry
    from omninav_jax.search import grid as grid_mod

    origin, cs, inflate = grid
    occ = np.asarray(occupied, bool)
    seen = np.asarray(progress) >= 1
    rc = np.clip(np.asarray(geometry.world_to_cell(np.asarray(base[:2], np.float32), np.asarray(origin, np.float32),
                                                   cs)), 0, np.array(occ.shape) - 1)
    plan = lambda obstacles: np.asarray(grid_mod.planning_map(seen & ~obstacles, obstacles, rc, inflate))
    maps = {"plan": plan(occ), "trav": seen & ~occ}
    out = {}
    if true_occ is not None:
        near = lambda cells: ndimage.maximum_filter(np.asarray(true_occ, bool), size=2 * cells + 1)
        spurious = occ & ~near(1)
        maps["clean"] = plan(occ & ~spurious)
        out["spurious"] = int(spurious.sum())
        out["spurious >3"] = int((occ & ~near(3)).sum())
        out["false free"] = int((seen & ~occ & np.asarray(true_occ, bool)).sum())
    if walls is not None:
        walls = np.asarray(walls, bool)
        out["walls seen"] = int((seen & walls).sum())
        out["walls free"] = int((seen & ~occ & walls).sum())
    for name, free in maps.items():
        free = free.copy()
        free[rc[0], rc[1]] = True                              # the source counts as traversable
        lab, _ = ndimage.label(free, structure=np.ones((3, 3), int))
        out[f"reach {name}"] = int(np.sum(np.asarray(frontier, bool) & (lab == lab[rc[0], rc[1]])))
    return out


def _house_grid(exp, e: int, **parts) -> np.ndarray:
    """`houses.occupancy_grid` of episode e's house on the memory's grid (`parts`: its objects /
    furniture switches)."""
    import jax

    from omninav_jax.sim import houses

    house = jax.tree.map(lambda x: x[int(exp.host_episodes.house[e])], exp.host_bank)
    mc = exp.rollout.config.memory
    return houses.occupancy_grid(house, mc.cell_size, tuple(mc.world_origin[:2]), mc.grid_shape, **parts)


def true_obstacles(exp, e: int) -> np.ndarray:
    """[gx, gy] the house's wall, furniture and object footprints (objects where they start) on the
    memory's grid, episode e."""
    return _house_grid(exp, e)


def true_walls(exp, e: int) -> np.ndarray:
    """[gx, gy] the house's wall footprints alone on the memory's grid, episode e."""
    return _house_grid(exp, e, objects=False, furniture=False)


def row_stats(s: dict, room_size: int, reason: int, steps: int) -> dict:
    """The module docstring's numbers for one row from its per-step summaries `s` ({name: [T]}) over the
    steps it ran, the new room's cell count, subtask 4's stop reason code and steps. A row whose episode
    ended before subtask 4 began gives None."""
    from omninav_jax.eval import metrics

    sub = np.asarray(s["subtask"])
    first = lambda k: np.flatnonzero(sub >= k)
    moved, s4 = first(1), first(3)
    if not s4.size:
        return None
    t4 = int(s4[0])
    in4 = sub == 3
    return {"before move": bool(moved.size and s["n_old"][moved[0]] > 0), "stale": bool(s["n_old"][t4] > 0),
            "at new": bool(s["n_new"][t4] > 0), "room seen": float(s["seen"][t4]) / max(room_size, 1),
            "room explored": float(s["explored"][t4]) / max(room_size, 1), "frontiers": int(s["frontiers"][t4]),
            "in view": int(np.sum(in4 & (np.asarray(s["goal_px"]) > 0))),
            "detected": int(np.sum(in4 & np.asarray(s["goal_detected"]))), "steps": int(steps),
            "end": metrics.STOP_REASONS[reason] if 0 <= reason < len(metrics.STOP_REASONS) else "unknown",
            **({"exhausted": bool(s["exhausted"][t4])} if "exhausted" in s else {}),
            **({"free dist": float(s["free_dist"][t4])} if "free_dist" in s else {})}


def table(stats: list[dict]) -> str:
    """Means (shares for the yes/no columns) per method and by how subtask 4 ended."""
    head = "| method | subtask 4 ended | n | " + " | ".join(FIELDS) + " | in view at all |"
    lines = [head, "|" + "---|" * (len(FIELDS) + 4)]
    for m in dict.fromkeys(s["method"] for s in stats):
        for g in ("all", "success", "wrong_stop", "give_up", "out_of_steps"):
            sel = [s for s in stats if s["method"] == m and (g == "all" or s["end"] == g)]
            if not sel:
                continue
            cell = lambda k: np.mean([float(s.get(k, np.nan)) for s in sel])
            cells = [f"{cell(k):.2f}" if k in SHARES else f"{cell(k):.1f}" for k in FIELDS]
            seen = np.mean([s["in view"] > 0 for s in sel])
            lines.append(f"| {m} | {g} | {len(sel)} | " + " | ".join(cells) + f" | {seen:.2f} |")
    return "\n".join(lines)


def relocation(exp, e: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(old xy, new xy, [gx, gy] cells of the new room, the 4th target's vocabulary category) of episode e."""
    from omninav_jax.eval import tasks, viz

    import jax

    ep = exp.host_episodes
    house = jax.tree.map(lambda x: x[int(ep.house[e])], exp.host_bank)
    slot = int(ep.schedule.slot[e][0])
    old, new = house.obj_pos[slot, :2], ep.schedule.new_pos[e][0, :2]
    mem = exp.rollout.config.memory
    gx, gy = mem.grid_shape
    ij = np.stack(np.meshgrid(np.arange(gx), np.arange(gy), indexing="ij"), -1).reshape(-1, 2)
    xy = np.asarray(mem.world_origin[:2]) + (ij + 0.5) * mem.cell_size
    room = tasks.room_of(house, new[None])[0]
    cells = (tasks.room_of(house, xy) == room).reshape(gx, gy) if room >= 0 else np.zeros((gx, gy), bool)
    return old, new, cells, int(viz.subtask_targets(exp.episodes.query)[e][3])


def run_rows(exp, rows: np.ndarray, batch: int, log=print):
    """Yield (row, per-step summaries {name: [T]}, Record as host arrays, the new room's cell count, the
    final map's `reachable_frontiers`, frontier count and the search's own `exhausted` then: with
    `reach plan` an upper bound, exhausted False and reach plan 0 cannot both hold) for `rows`, `batch` at a time (the last batch
    padded with its last row, so one program compiles), each batch stepped until every row of it ended."""
    import jax
    import jax.numpy as jnp

    ro = dataclasses.replace(exp.rollout, trace=True)
    mc = ro.config.memory
    grid = (tuple(mc.world_origin[:2]), float(mc.cell_size), int(ro.config.search.inflate_cells))
    start = jax.jit(jax.vmap(ro.start))

    def block(slot, ep, pr, aux):
        def body(s, _):
            s, out = ro.step(s, ep, pr)
            return s, step_summary(out, *aux, grid=grid)
        return jax.lax.scan(body, slot, None, length=BLOCK)

    block = jax.jit(jax.vmap(block))
    finish = jax.jit(jax.vmap(ro.finish))
    last = jax.jit(jax.vmap(lambda sl, e, p: {k: v for k, v in ro.step(sl, e, p)[1].items()
                                              if k in ("progress", "occupied", "frontier", "base", "exhausted")}))
    for i in range(0, len(rows), batch):
        idx = rows[i:i + batch]
        idx = np.concatenate([idx, np.repeat(idx[-1:], batch - len(idx))])
        ep, pr, keys, e_idx, _ = exp.rows(idx)
        per = [relocation(exp, int(e)) for e in e_idx]
        aux = tuple(jnp.asarray(np.stack([p[k] for p in per])) for k in range(4))
        slot, parts = start(ep, pr, keys), []
        while True:
            slot, s = block(slot, ep, pr, aux)
            parts.append(jax.tree.map(np.asarray, s))
            t = int(np.asarray(slot.t).min())
            if bool(np.asarray(slot.done).all()) or t >= ro.num_steps:
                break
        log(f"rows {idx.tolist()}: {len(parts) * BLOCK} steps")
        rec = jax.tree.map(np.asarray, finish(slot, ep))
        maps = jax.tree.map(np.asarray, last(slot, ep, pr))      # one more step of the ended rows: their final map
        summ = {k: np.concatenate([p[k] for p in parts], 1) for k in parts[0]}
        for j, r in enumerate(rows[i:i + batch]):
            reach = reachable_frontiers(*(maps[k][j] for k in ("progress", "occupied", "frontier", "base")), grid,
                                        true_obstacles(exp, int(e_idx[j])), true_walls(exp, int(e_idx[j])))
            yield (int(r), {k: v[j] for k, v in summ.items()}, jax.tree.map(lambda x: x[j], rec), int(per[j][2].sum()),
                   {**reach, "frontiers at end": int(maps["frontier"][j].sum()),
                    "exhausted at end": bool(maps["exhausted"][j])})


def main(argv=None) -> int:
    from omninav_jax.eval import config as cfg_mod, metrics, run as run_mod

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("overrides", nargs="*", help="key=value config overrides")
    ap.add_argument("--episodes", default="0-15", help="episode ids: 0-15 or 1,4,9-12")
    ap.add_argument("--methods", default="omninav", help="comma-separated subset of the config's methods")
    ap.add_argument("--batch", type=int, default=8, help="rows stepped at once")
    ap.add_argument("--out", default=None, help="also write the table and per-row lines to FILE")
    a = ap.parse_intermixed_args(argv)
    config = cfg_mod.load(a.config, a.overrides)
    refuse_test(config)
    if config["task"] != "dynamic":
        raise ValueError(f"{a.config}: task {config['task']}: this script reads the dynamic task's relocation")
    eps = parse_range(a.episodes)
    config["episodes"] = max(config["episodes"], int(eps.max()) + 1)   # episode i is the same for any count
    exp = run_mod.build(config)
    methods = [m for m in a.methods.split(",") if m]
    unknown = sorted(set(methods) - set(exp.methods))
    if unknown:
        raise ValueError(f"methods {unknown} are not in the config's {exp.methods}")
    M = len(exp.methods)
    rows = np.asarray([e * M + exp.methods.index(m) for e in eps for m in methods])
    stats, lines = [], []
    for r, s, rec, room_size, reach in run_rows(exp, rows, a.batch):
        st = row_stats(s, room_size, int(rec.stop_reason[3]), int(rec.steps[3]))
        if st is None:
            continue
        st.update(method=exp.methods[r % M], episode=r // M, **reach)
        st["won"] = int(np.sum(np.asarray(rec.success)[:4]))
        st["give-ups"] = int(np.sum(np.asarray(rec.stop_reason)[:4] == metrics.GIVE_UP))
        stats.append(st)
        line = (f"episode {st['episode']} {st['method']}: {st['end']} after {st['steps']} steps; mapped before "
                f"the move {st['before move']}, stale {st['stale']}, at new {st['at new']}, room seen "
                f"{st['room seen']:.2f}, frontiers {st['frontiers']} (none reachable: {st['exhausted']}; free "
                f"cells {st['free dist']:.1f} cells away), in view {st['in view']} steps; subtask 3 "
                f"{metrics.STOP_REASONS[int(rec.stop_reason[2])]}; final map: {st['frontiers at end']} frontier cells, "
                f"{st['reach plan']} reachable on the planning map, {st['reach trav']} without inflation, "
                f"{st['reach clean']} without the {st['spurious']} spurious obstacle cells ({st['spurious >3']} more than "
                f"0.3 m from a true one; {st['false free']} traversable inside a true one, {st['walls free']} of the "
                f"{st['walls seen']} wall cells seen; the search: none reachable "
                f"{st['exhausted at end']}); subtasks won "
                f"{st['won']} of 4, given up {st['give-ups']}")
        lines.append(line)
        print(line, flush=True)
    text = f"\n{config['name']}: episodes {a.episodes}, subtask 4 (the relocated target)\n\n{table(stats)}\n"
    print(text)
    if a.out:
        Path(a.out).write_text("\n".join(lines) + "\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
