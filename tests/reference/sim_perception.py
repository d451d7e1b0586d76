"""NumPy references for the simulated perception: ground-truth relations of a house, loop by loop, and the
detection probability of one instance."""
import math

import numpy as np


def relations(house):
    """[N, N, 4] (on, near, above, below) over instances (furniture f -> f, object o -> F + o)."""
    F, O = len(house.furn_mask), len(house.obj_mask)
    n = F + O
    valid = np.r_[house.furn_mask, house.obj_mask]
    rel = np.zeros((n, n, 4), bool)
    for f in range(F):
        s = house.furn_support[f]
        if house.furn_mask[f] and s >= 0:
            rel[f, s, 0] = rel[f, s, 2] = rel[s, f, 3] = True
        for g in range(F):
            if house.furn_near[f, g]:
                rel[f, g, 1] = rel[g, f, 1] = True
    for o in range(O):
        s = house.obj_support[o]
        if house.obj_mask[o] and s >= 0:
            rel[F + o, s, 0] = rel[F + o, s, 2] = rel[s, F + o, 3] = True
        for g in range(F):
            if house.obj_near[o, g]:
                rel[F + o, g, 1] = rel[g, F + o, 1] = True
    for a in range(n):
        for b in range(n):
            if not (valid[a] and valid[b]):
                rel[a, b] = False
    return rel


def detection_probability(area, depth, p_max, area_half, dist_free, dist_decay):
    return p_max * area / (area + area_half) * math.exp(-max(depth - dist_free, 0.0) / dist_decay)
