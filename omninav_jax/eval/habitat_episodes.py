"""Episodes as a habitat-lab style `episodes.json.gz` (ObjectNav / InstanceNav), written and read back.

    omninav episodes export configs/objectnav.yaml episodes.json.gz
    omninav run configs/objectnav.yaml episodes_file=episodes.json.gz

The file follows habitat-lab's ObjectNav dataset (`habitat.datasets.object_nav`): a gzipped JSON object
with `episodes`, each with `episode_id`, `scene_id`, `start_position` [x, y, z], `start_rotation`
[x, y, z, w] (a quaternion), `object_category`, `info.geodesic_distance` and `goals` (each with
`object_id`, `object_category`, `position`), plus `category_to_task_category_id`. Habitat's frame is
y-up with the agent looking along −z; ours is z-up with yaw from +x towards +y, so a point (x, y, z)
here is (x, z, −y) there and yaw θ here is a rotation by θ − π/2 about habitat's +y. What habitat has
no field for (our task id, the query text, the house seed, the truth ids of every goal, the yaw) is kept
under each episode's `omninav` key, so a file read back gives the same episodes bit for bit
(`load(export(...))`: tests/eval/test_habitat_episodes.py).

`scene_id` names the generated house: "omninav/house-<seed>" (its seed in `sim.houses.generate`); a run
that reads a file must have those houses in its bank (its config's house seeds), else a one-line error.
Only single-subtask navigation tasks (objectnav, instancenav) have a habitat form.
"""
from __future__ import annotations

import gzip
import json
import math
import os
from pathlib import Path

import numpy as np

FORMAT = 1
TASKS = ("objectnav", "instancenav")


def to_habitat_position(xyz) -> list[float]:
    """Our (x, y, z), z up, to habitat's (x, y, z), y up: (x, z, −y)."""
    x, y, z = (float(v) for v in xyz)
    return [x, z, -y]


def to_habitat_rotation(yaw: float) -> list[float]:
    """Our yaw (about +z, from +x) as habitat's quaternion [x, y, z, w] about +y (identity looks along −z)."""
    phi = float(yaw) - math.pi / 2
    return [0.0, math.sin(phi / 2), 0.0, math.cos(phi / 2)]


def from_habitat_rotation(q) -> float:
    """Inverse of `to_habitat_rotation`: the yaw in (−π, π]."""
    phi = 2.0 * math.atan2(float(q[1]), float(q[3]))
    return math.atan2(math.sin(phi + math.pi / 2), math.cos(phi + math.pi / 2))


def episodes_dict(config: dict, bank, episodes, infos, seeds, house_config, d0=None) -> dict:
    """The habitat-style dict of sampled episodes (host arrays): see the module docstring. d0 [E] (m), the
    geodesic start distance per episode, or None (written as null)."""
    from ..text import vocabulary
    from . import tasks

    if config["task"] not in TASKS:
        raise ValueError(f"task {config['task']}: only {'|'.join(TASKS)} episodes have a habitat form")
    out = []
    for i, info in enumerate(infos):
        house = tasks.on_host(_house(bank, info.house))
        cats = tasks.truth_categories(house)
        lo, hi = tasks.footprints(house)
        start = np.asarray(episodes.start[i], np.float64)
        goal_ids = info.goals[0]
        target = int(cats[goal_ids[0]]) if goal_ids else -1
        F = house.furn_mask.shape[0]

        def centre(k):
            z = (house.furn_lo[k, 2] + house.furn_hi[k, 2]) / 2 if k < F else house.obj_pos[k - F, 2]
            return [(lo[k, 0] + hi[k, 0]) / 2, (lo[k, 1] + hi[k, 1]) / 2, z]

        out.append({
            "episode_id": str(i), "scene_id": f"omninav/house-{int(seeds[info.house])}",
            "start_position": to_habitat_position([start[0], start[1], 0.0]),
            "start_rotation": to_habitat_rotation(start[2]),
            "object_category": vocabulary.CATEGORIES[target] if target >= 0 else None,
            "info": {"geodesic_distance": None if d0 is None else float(d0[i])},
            "goals": [{"object_id": int(k), "object_category": vocabulary.CATEGORIES[int(cats[k])],
                       "position": to_habitat_position(centre(k))} for k in goal_ids],
            "omninav": {"task": info.task, "house_seed": int(seeds[info.house]), "text": info.texts[0],
                        "goal_ids": [int(k) for k in goal_ids], "start": [float(v) for v in start]},
        })
    cats = sorted({e["object_category"] for e in out if e["object_category"]})
    return {"episodes": out, "category_to_task_category_id": {c: k for k, c in enumerate(cats)},
            "omninav": {"format": FORMAT, "task": config["task"], "house_seeds": [int(s) for s in seeds],
                        "frame": "habitat: y up; position (x, z, -y) of ours; rotation about +y by yaw - pi/2"}}


def _house(bank, h: int):
    import jax

    return jax.tree.map(lambda x: x[h], bank)


def write(path, data: dict) -> Path:
    """Write `data` gzipped to `path` atomically (a temporary file renamed over it); mode 0644."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with gzip.open(tmp, "wt", encoding="utf-8") as f:
        json.dump(data, f, allow_nan=False)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)
    return path


def read(path) -> dict:
    """The dict of a habitat-style episodes file; a missing, truncated or foreign file is a one-line error."""
    path = Path(path)
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            data = json.load(f)
    except FileNotFoundError as e:
        raise ValueError(f"{path}: no such episodes file") from e
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not a gzipped JSON episodes file ({type(e).__name__}: {e})") from e
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise ValueError(f"{path}: no 'episodes' list: not a habitat-style episodes file")
    return data


def episodes_from(data: dict, task: str, bank, seeds, house_config, where: str = "episodes file"):
    """(stacked Episode, [EpisodeInfo]) of a habitat-style dict, over a bank built from house `seeds`.
    Each episode's house is found by its seed (`omninav.house_seed`, else the scene id); its goals are
    the truth ids it lists (ObjectNav without them: every instance of `object_category`)."""
    import jax
    import jax.numpy as jnp

    from ..sim import events
    from ..text import vocabulary
    from . import tasks

    index = {int(s): h for h, s in enumerate(seeds)}
    eps, infos = [], []
    for n, e in enumerate(data["episodes"]):
        own = e.get("omninav") or {}
        if own.get("task", task) != task:
            raise ValueError(f"{where}: episode {n} is a {own.get('task')} episode, the config's task is {task}")
        seed = own.get("house_seed")
        if seed is None:
            seed = int(str(e.get("scene_id", "")).rsplit("-", 1)[-1]) if "house-" in str(e.get("scene_id")) else None
        if seed is None or int(seed) not in index:
            raise ValueError(f"{where}: episode {n}'s house {e.get('scene_id')!r} is not among the config's house "
                             f"seeds {min(seeds)}..{max(seeds)}")
        hi = index[int(seed)]
        house = tasks.on_host(_house(bank, hi))
        cats = tasks.truth_categories(house)
        if "start" in own:
            start = np.asarray(own["start"], np.float32)
        else:
            p = e["start_position"]
            start = np.asarray([p[0], -p[2], from_habitat_rotation(e["start_rotation"])], np.float32)
        ids = own.get("goal_ids")
        if ids is None:
            ids = [g["object_id"] for g in e.get("goals") or []]
        if not ids and task == "objectnav" and e.get("object_category") in vocabulary.CATEGORIES:
            ids = np.flatnonzero(cats == vocabulary.category_id(e["object_category"])).tolist()
        if not ids or any(not (0 <= int(k) < len(cats)) or cats[int(k)] < 0 for k in ids):
            raise ValueError(f"{where}: episode {n} names no goal instance of its house (goal ids {ids})")
        goal = np.zeros(len(cats), bool)
        goal[np.asarray(ids, int)] = True
        if task == "objectnav":
            text, graph = tasks.object_goal_query(int(cats[int(ids[0])]))
        else:
            text, graph = tasks.instance_query(house, int(ids[0]))
        query, goals = tasks.pad_subtasks([graph], [goal], len(cats))
        eps.append(tasks.Episode(house=jnp.int32(hi), start=jnp.asarray(start, jnp.float32),
                                 task=jnp.int32(tasks.TASKS[task]), level=jnp.int32(0), num_subtasks=jnp.int32(1),
                                 query=query, goal=jnp.asarray(goals), schedule=events.Schedule.empty(4)))
        infos.append(tasks.EpisodeInfo(house=hi, task=task, level=0, texts=[text], goals=[sorted(int(k) for k in ids)]))
    if not eps:
        raise ValueError(f"{where}: no episodes")
    return jax.tree.map(lambda *x: jnp.stack(x), *eps), infos


def export(config: dict, path, d0: bool = True) -> Path:
    """Sample the config's episodes (as `omninav run` does) and write them to `path` (habitat-style),
    with each episode's geodesic start distance when `d0` (on the true grid, to a success cell)."""
    from ..sim import env as wenv, houses
    from . import run as run_mod, splits, tasks

    hc = run_mod.house_config(config["houses"])
    seeds = splits.house_seeds(config)
    bank, _ = houses.generate_batch(seeds, hc)
    # the env's start cells (WorldEnv.starts, without building the MJX world)
    starts = np.stack([wenv.start_cells(_house(bank, h), hc, run_mod.STARTS_PER_HOUSE, h) for h in range(len(seeds))])
    eps, infos = tasks.sample(config["task"], bank, starts, config["episodes"], config["seed"], (1, 2, 3), hc,
                              camera=run_mod.view_camera(config, hc))
    host = tasks.on_host(eps)
    dist = None
    if d0:
        free = np.stack([tasks.free_grid(_house(bank, h), hc) for h in range(len(seeds))])
        near = np.stack([tasks.goal_cells(_house(bank, int(host.house[i])), host.goal[i, 0], hc)
                         for i in range(len(infos))])
        dist = tasks.start_distances(free, host.house, host.start[:, :2], near, hc)
        dist = np.where(np.isfinite(dist), dist, -1.0)
    return write(path, episodes_dict(config, bank, host, infos, seeds, hc, dist))
