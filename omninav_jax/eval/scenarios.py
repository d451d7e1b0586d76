"""Constructed episodes with known outcomes, for tests, notebooks and pictures: ObjectNav with the target in
view from the start, and the relocation episode of the dynamic experiment (a target seen in subtask 1 is
moved before subtask 2 asks for it). Pure NumPy on a house bank; deterministic (fixed seeds)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..sim import events, houses
from ..text import vocabulary
from . import tasks


def house(bank: houses.House, i: int) -> houses.House:
    return jax.tree.map(lambda x: np.asarray(x[i]), bank)


def free_cells(h: houses.House, hc: houses.HouseConfig) -> np.ndarray:
    """Centres of the free cells (robot clearance) of house `h`: candidate starts."""
    return tasks.cell_xy(np.argwhere(tasks.free_grid(h, hc)), hc)


def episode(h: houses.House, hi: int, start, queries, goals, schedule=None) -> tasks.Episode:
    """A dynamic-task Episode in house `hi` (= `h`) from per-subtask queries and goal masks."""
    n_truth = len(tasks.truth_categories(h))
    q, g = tasks.pad_subtasks(queries, goals, n_truth)
    return tasks.Episode(house=jnp.int32(hi), start=jnp.asarray(start, jnp.float32), task=jnp.int32(tasks.DYNAMIC),
                         level=jnp.int32(0), num_subtasks=jnp.int32(len(queries)), query=q, goal=jnp.asarray(g),
                         schedule=schedule if schedule is not None else events.Schedule.empty(4))


def in_view(bank: houses.House, hc: houses.HouseConfig) -> tasks.Episode:
    """The first house / furniture category (sofa, bed, table) with a start 1.2-2.5 m away facing it."""
    rng = np.random.default_rng(0)
    for hi in range(bank.furn_mask.shape[0]):
        h = house(bank, hi)
        cats = tasks.truth_categories(h)
        for name in ("sofa", "bed", "table"):
            goal = cats == vocabulary.category_id(name)
            st = tasks.facing_start(rng, free_cells(h, hc), h, goal) if goal.any() else None
            if st is not None:
                return episode(h, hi, st, [tasks.object_goal_query(vocabulary.category_id(name))[1]], [goal])
    raise ValueError("no in-view ObjectNav start in these houses")


def relocation(bank: houses.House, hc: houses.HouseConfig) -> tasks.Episode:
    """Subtask 1: go to a piece of furniture (unique category) holding a movable object of a unique
    category; the object is then moved onto the floor elsewhere, >= 2.2 m away; subtask 2 asks for
    the object. OmniNav* trusts the instance it mapped in subtask 1."""
    rng = np.random.default_rng(1)
    for hi in range(bank.furn_mask.shape[0]):
        h = house(bank, hi)
        cats = tasks.truth_categories(h)
        F = h.furn_mask.shape[0]
        free = tasks.free_grid(h, hc)
        for o in np.flatnonzero(h.obj_mask):
            sup = h.obj_support[o]
            if (sup < 0 or (cats == h.obj_category[o]).sum() != 1 or (cats == cats[sup]).sum() != 1
                    or h.obj_half[o].min() < 0.1 or h.furn_hi[sup, 2] > 0.8):      # big enough to detect at 32 x 24
                continue
            goal1 = cats == cats[sup]
            st = tasks.facing_start(rng, free_cells(h, hc), h, goal1)
            if st is None:
                continue
            # A free floor cell inside a room, 2.2-4 m from the support's footprint: the robot ends subtask
            # 1 within 0.9 m of that footprint, so it then stands > 1.1 m from the new place.
            xy = tasks.cell_xy(np.argwhere(free), hc)
            rlo, rhi = h.room_lo[h.room_mask], h.room_hi[h.room_mask]
            inside = np.any(np.all((xy[:, None] > rlo + 0.5) & (xy[:, None] < rhi - 0.5), -1), -1)
            flo, fhi = tasks.footprints(h)
            d = tasks.box_distance(xy, flo[sup][None], fhi[sup][None])[:, 0]
            ok = inside & (d >= 2.2) & (d <= 4.0)
            if not ok.any():
                continue
            dest = xy[np.flatnonzero(ok)[np.argmin(np.abs(d[ok] - 2.5))]]
            sched = events.Schedule.empty(4).add(0, int(o), after_subtask=1,
                                                 new_pos=(dest[0], dest[1], float(h.obj_half[o, 2])))
            q1 = tasks.object_goal_query(int(cats[sup]))[1]
            q2 = tasks.object_goal_query(int(h.obj_category[o]))[1]
            return episode(h, hi, st, [q1, q2], [goal1, np.arange(len(cats)) == F + o], sched)
    raise ValueError("no relocation scenario in these houses")
