"""InstanceNav (paper): find one described instance ("the red ceramic mug on the table"), preferably one
with a same-category distractor in the house, from a start >= 2 m from it."""
from __future__ import annotations

import numpy as np

from .episode import Draft, Draw
from .geometry import start_far
from .queries import instance_query


def draw(rng, d: Draw) -> Draft:
    """The target: `_distractor_target`; only that instance counts."""
    inst = _distractor_target(rng, d.cats)
    text, graph = instance_query(d.house, inst)
    goal = np.arange(len(d.cats)) == inst
    start = start_far(rng, d.starts, d.house, goal, 2.0)
    return Draft([text], [graph], [goal], (start[0], start[1], d.yaw), d.schedule)


def _distractor_target(rng, cats) -> int:
    """An instance whose category has another instance in the house (a same-category distractor), else
    any instance."""
    valid = np.flatnonzero(cats >= 0)
    dup = [i for i in valid if (cats == cats[i]).sum() > 1]
    return int(rng.choice(dup if dup else valid))
