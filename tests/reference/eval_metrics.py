"""Plain Python reference of the evaluation metrics, loop by loop from their formulas.

SPL (Anderson et al. 2018, habitat-lab `SPL`): S · l / max(l, p); l = 0 with success counts as 1 (any p).
SoftSPL (habitat-lab `SoftSPL`): max(0, 1 − d_end / l) · l / max(l, p); l = 0 gives 1 with success, else 0.
Wilson score interval (Wilson 1927): (p̂ + z²/2n ± z √(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n).
Mean interval: mean ± z · s / √n, s the sample standard deviation, clipped to [0, 1].
"""
from __future__ import annotations

import math

Z = 1.959964


def spl(success, d0, path_length):
    out = []
    for s, l, p in zip(success, d0, path_length):
        s, l, p = bool(s), float(l), float(p)
        if not s:
            out.append(0.0)
        elif l == 0.0:  # start already at the goal: counted as optimal whatever the path
            out.append(1.0)
        else:
            out.append(l / max(l, p))
    return out


def soft_spl(success, d0, d_end, path_length):
    out = []
    for s, l, e, p in zip(success, d0, d_end, path_length):
        s, l, e, p = bool(s), float(l), float(e), float(p)
        if l == 0.0:  # no progress ratio: the outcome decides (as SPL's d0 = 0 convention)
            out.append(1.0 if s else 0.0)
        else:
            out.append(max(0.0, 1.0 - e / l) * l / max(l, p))
    return out


def wilson(k, n, z=Z):
    """(point, lo, hi); n = 0 -> (0, 0, 1)."""
    if n == 0:
        return 0.0, 0.0, 1.0
    p = k / n
    denom = 1 + z ** 2 / n
    centre = (p + z ** 2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z ** 2 / (4 * n ** 2)) / denom
    return p, centre - half, centre + half


def mean_interval(values, z=Z):
    n = len(values)
    if n == 0:
        return 0.0, 0.0, 1.0
    m = sum(values) / n
    if n == 1:
        return m, 0.0, 1.0
    var = sum((v - m) ** 2 for v in values) / (n - 1)
    h = z * math.sqrt(var) / math.sqrt(n)
    return m, max(0.0, m - h), min(1.0, m + h)


def paired_difference(results, method, reference, key, z=Z):
    """Δ = method − reference over common episodes, written as loops: per episode, the mean over its real
    subtasks of success (SR) or SPL (SPL), or placed (PP_SR); then mean ± z·s/√n in [−1, 1]."""
    import math

    def values(m):
        out = {}
        for row in range(len(results["method"])):
            if int(results["method"][row]) != m:
                continue
            if key == "PP_SR":
                if int(results["task"][row]) == 3:
                    out[int(results["episode"][row])] = float(results["placed"][row])
                continue
            n = int(results["num_subtasks"][row])
            if n == 0:
                continue
            vals = []
            for s in range(n):
                ok = bool(results["success"][row, s])
                vals.append(float(ok) if key == "SR" else
                            spl([ok], [results["d0"][row, s]], [results["path_length"][row, s]])[0])
            out[int(results["episode"][row])] = sum(vals) / n
        return out

    a, b = values(method), values(reference)
    d = [a[e] - b[e] for e in sorted(a) if e in b]
    n = len(d)
    if n == 0:
        return 0.0, -1.0, 1.0, 0
    m = sum(d) / n
    if n == 1:
        return m, -1.0, 1.0, 1
    h = z * math.sqrt(sum((x - m) ** 2 for x in d) / (n - 1)) / math.sqrt(n)
    return m, max(-1.0, m - h), min(1.0, m + h), n


def random_results(rng, methods=2, episodes=10, task=0, subtasks=(1, 1)):
    """A valid random results table (NumPy; the schema of omninav_jax.eval.metrics) for tests.
    subtasks: inclusive range of num_subtasks; task 3 also draws levels 1..3 and consistent stages."""
    import numpy as np

    rows, S = methods * episodes, 4
    ns = rng.integers(subtasks[0], subtasks[1] + 1, rows).astype(np.int32)
    real = np.arange(S)[None, :] < ns[:, None]
    d0 = np.where(real, rng.uniform(0.0, 8.0, (rows, S)), 0.0).astype(np.float32)
    path = np.where(real, d0 * rng.uniform(1.0, 3.0, (rows, S)), 0.0).astype(np.float32)
    r = {"method": np.repeat(np.arange(methods), episodes).astype(np.int32),
         "episode": np.tile(np.arange(episodes), methods).astype(np.int32),
         "task": np.full(rows, task, np.int32),
         "level": (rng.integers(1, 4, rows) if task == 3 else np.zeros(rows)).astype(np.int32),
         "num_subtasks": ns, "success": real & (rng.random((rows, S)) < 0.6), "d0": d0, "path_length": path,
         "steps": np.where(real, rng.integers(1, 500, (rows, S)), 0).astype(np.int32)}
    reach = rng.random(rows) < (0.9 if task == 3 else 0.0)
    stages = (("align_reached", "aligned"), ("grasp_reached", "grasped"), ("place_reached", "placed"))
    for reached, ok in stages:
        r[reached] = reach
        r[ok] = reach & (rng.random(rows) < 0.8)
        reach = r[ok].copy()
    r["anomalies"] = rng.integers(0, 4, rows).astype(np.float32)
    r["resolved"] = np.floor(r["anomalies"] * rng.random(rows)).astype(np.float32)
    r["overflow"] = rng.random(rows) < 0.1
    # d_end: 0 where the subtask succeeded, else somewhere up to 1.5 d0 from the goal; soft_spl from the loop
    r["d_end"] = np.where(real & ~r["success"], d0 * rng.uniform(0.0, 1.5, (rows, S)), 0.0).astype(np.float32)
    r["stopped"] = r["success"] | (real & (rng.random((rows, S)) < 0.3))
    # stop reasons consistent with success / stopped: a failure without a stop gave up or ran out of steps
    why = np.where(r["success"], 0, np.where(r["stopped"], 1, rng.integers(2, 4, (rows, S))))
    r["stop_reason"] = np.where(real, why, -1).astype(np.int32)
    stop = r["stopped"] & real
    r["stop_category"] = np.where(stop, rng.integers(0, 5, (rows, S)), -1).astype(np.int32)
    r["stop_dist"] = np.where(stop, rng.uniform(0.0, 3.0, (rows, S)), np.nan).astype(np.float32)
    r["soft_spl"] = np.asarray([soft_spl(*x) for x in zip(r["success"], d0, r["d_end"], path)],
                               np.float32).reshape(rows, S)
    r["house"] = (r["episode"] % max(2, episodes // 4)).astype(np.int32)     # a few episodes per house
    r["capacity"] = np.where(r["overflow"], 1 + (r["episode"] % 3) * 8, 0).astype(np.int32)
    # pick-and-place reasons consistent with placed (no draw: the other fields' draws stay as they were)
    r["pp_reason"] = np.where(task == 3, np.where(r["placed"], 0, 1 + r["episode"] % 10), -1).astype(np.int32)
    return r


def cluster_bootstrap(values, clusters, resamples, seed):
    """Plain-loop cluster bootstrap of a pooled mean: draw as many clusters as there are, with
    replacement, pool their rows, take the mean; the 2.5% / 97.5% percentiles of those means.
    Returns (point, lo, hi, number of clusters)."""
    import random

    by = {}
    for v, c in zip(values, clusters):
        by.setdefault(c, []).append(float(v))
    ids = sorted(by)
    point = sum(sum(by[c]) for c in ids) / sum(len(by[c]) for c in ids)
    rnd = random.Random(seed)
    means = []
    for _ in range(resamples):
        pick = [ids[rnd.randrange(len(ids))] for _ in ids]
        means.append(sum(sum(by[c]) for c in pick) / sum(len(by[c]) for c in pick))
    means.sort()
    q = lambda f: means[min(len(means) - 1, max(0, int(round(f * (len(means) - 1)))))]
    return point, q(0.025), q(0.975), len(ids)
