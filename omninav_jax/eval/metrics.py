"""Episode metrics of the paper's experiments, computed on the host from a results table (NumPy; scipy
for the Wilson interval).

Results table: a dict of NumPy arrays, one row per (method, episode) pair, S = `MAX_SUBTASKS` subtask
slots per row (`SCHEMA` lists the fields; entries s >= num_subtasks are padding).

Formulas (d0, path length in metres):
  SPL_s   = S_s · d0_s / max(d0_s, p_s)                         (habitat-lab `SPL`, Anderson et al. 2018)
            d0_s = 0 with success gives 1.0 whatever p_s: the start already satisfies the goal, so the
            subtask counts as solved optimally. (habitat-lab's code evaluates the formula as written
            there: 0 / 0 = NaN for p_s = 0 and 0 for p_s > 0.)
  SoftSPL_s = max(0, 1 − d_end_s / d0_s) · d0_s / max(d0_s, p_s)  (habitat-lab `SoftSPL`)
            d_end_s: the geodesic distance to the goal where the subtask ended. Progress instead of success:
            a failure that stopped halfway scores 0.5 · d0 / max(d0, p). d0_s = 0 gives 1.0 with success and
            0.0 without (the progress ratio is 0 / 0 there; we fall back on the outcome, as SPL does).
  SR, SPL, SoftSPL = mean over all real subtasks of all episodes of the method (and per subtask index s).
  SSR     = aligned / align_reached, grasped / grasp_reached, placed / place_reached: each stage's success
            among the trials that reached it.
  PP SR   = placed / pick-and-place trials (per level 1..3 and overall).
  RR      = Σ resolved / Σ anomalies, pooled over the method's episodes.

Intervals (95%):
  proportions (SR, SSR, PP SR, RR): Wilson score interval, z = 1.959964: scipy's
  `binomtest(k, n).proportion_ci(method="wilson")` at the confidence level of z for integer counts (the
  hand formula in `wilson` for pooled non-integer counts, where scipy has no test; both agree to 1e-15);
  SPL, SoftSPL (a mean of values in [0, 1], not a proportion): mean ± z · s / √n with the sample standard deviation
  s (ddof = 1), clipped to [0, 1].
  No data (n = 0) gives point 0 and interval [0, 1]; SPL with n = 1 has no spread estimate: [0, 1].

Paired differences (method − reference, over the episodes both have finished: every method runs the same
episodes, so the per-episode difference removes the variation between episodes, which dominates):
  per-episode value v_e = mean over its real subtasks of S_s (SR) or SPL_s (SPL); placed (PP SR);
  Δ = mean_e (v_e^method − v_e^reference) with mean ± z · s / √n (s of the differences, ddof = 1), in
  [−1, 1]; n = 0 gives 0 and [−1, 1], n = 1 the difference and [−1, 1]. An interval that excludes 0 says
  the two methods differ at the 5% level on these episodes. Kept as this normal interval of the mean
  difference (not a scipy test): the per-episode values are means in [0, 1], not paired binary outcomes,
  so neither McNemar's test nor a binomial interval applies.

House-clustered intervals (`house_bootstrap`, `paired_house_bootstrap`): episodes of one house share its
layout, so they are not independent draws; the interval resamples houses with replacement (a cluster
bootstrap: scipy.stats.bootstrap, percentile method, 2,000 resamples, fixed seed) and recomputes the
pooled statistic  Σ_h sum_h / Σ_h count_h  (SR: successes over real subtasks; Δ: per-episode differences
over episodes). It is wider than the per-episode interval when houses differ; fewer than 2 houses give
the point and the full range (no spread estimate).

Fields added after format 2's first stores (`NEW_FIELDS`: d_end, soft_spl, stopped, stop_reason,
stop_category, stop_dist, house) are filled by `store.ResultStore.read` for older chunks with NEW_FIELDS' value:
NaN for floats, False for bools, STOP_UNKNOWN (-1) for stop_reason and stop_category, -1 for house.

Stop reasons (`stop_reason`, per subtask, codes into STOP_REASONS; `eval.task_env` decides them): success,
wrong_stop (stopped, goal not reached), give_up (ended by the agent without a stop before its step budget
ran out), out_of_steps (never ended, or ended without a stop as the budget ran out); STOP_UNKNOWN: a
padding subtask or an old store. `failure_breakdown` counts them; `sr_by_distance` bins SR by d0
(DISTANCE_BINS).

Pick-and-place reasons (`pp_reason`, per row, codes into PP_REASONS; PP_UNKNOWN for other tasks and old
stores), the first that applies: success (placed on a goal receptacle); wrong_object (the pick ended with
a stop, but not holding A); place_failed also for a place that ended with a stop off the receptacle; then,
for an episode that ended on a failure the agent could not recover from (recovery terminated it, or a
place began with nothing in the gripper after a successful grasp), the last failure's cause:
align_failed (no endpoint, timeout, stall or no progress, IK failed), grasp_missed, slipped (lost after
the grasp: lift, carry, place), place_failed, target_lost (lost from view); replan_exhausted (the last failure was answered by a task
replan and the re-search ended without a new skill); not_found / receptacle_not_found (the subtask ended
without its skill ever starting: search gave up or ran out of steps); out_of_steps (the skill had
started, the step budget ran out).
`pp_failure_breakdown` counts them per method and level.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy import stats

MAX_SUBTASKS = 4
# What a static capacity's overflow can come from (bit k of a row's `capacity`; eval.rollout.capacity_bits).
CAPACITY_FLAGS = ("memory", "camera_rays", "house", "detections", "subgraph", "geodesic")
Z95 = 1.959964  # two-sided 95% normal quantile
TASKS = ("objectnav", "instancenav", "dynamic", "pickplace")
LEVELS = (1, 2, 3)
STAGES = (("align", "align_reached", "aligned"), ("grasp", "grasp_reached", "grasped"),
          ("place", "place_reached", "placed"))

STOP_REASONS = ("success", "wrong_stop", "give_up", "out_of_steps")
SUCCESS, WRONG_STOP, GIVE_UP, OUT_OF_STEPS = range(len(STOP_REASONS))
STOP_UNKNOWN = -1      # padding subtask, or a store from before stop_reason
# How a pick-and-place episode ended (`pp_reason`, one per row; eval.rollout.pickplace_reason decides it):
# module docstring, "Pick-and-place reasons".
PP_REASONS = ("success", "not_found", "wrong_object", "align_failed", "grasp_missed", "slipped", "place_failed",
              "target_lost", "receptacle_not_found", "replan_exhausted", "out_of_steps")
(PP_SUCCESS, PP_NOT_FOUND, PP_WRONG_OBJECT, PP_ALIGN_FAILED, PP_GRASP_MISSED, PP_SLIPPED, PP_PLACE_FAILED,
 PP_TARGET_LOST, PP_RECEPTACLE_NOT_FOUND, PP_REPLAN_EXHAUSTED, PP_OUT_OF_STEPS) = range(len(PP_REASONS))
PP_UNKNOWN = -1        # not a pick-and-place row, or a store from before pp_reason
DISTANCE_BINS = (0.0, 3.0, 6.0, 9.0, 12.0)   # m: d0 bin edges [0, 3), [3, 6), [6, 9), [9, 12), [12, inf)

_S = MAX_SUBTASKS
# name -> (dtype, trailing shape); the leading axis is rows
SCHEMA: dict[str, tuple[np.dtype, tuple[int, ...]]] = {
    "method": (np.dtype(np.int32), ()),
    "episode": (np.dtype(np.int32), ()),
    "task": (np.dtype(np.int32), ()),
    "level": (np.dtype(np.int32), ()),
    "num_subtasks": (np.dtype(np.int32), ()),
    "success": (np.dtype(np.bool_), (_S,)),
    "d0": (np.dtype(np.float32), (_S,)),
    "path_length": (np.dtype(np.float32), (_S,)),
    "steps": (np.dtype(np.int32), (_S,)),
    "align_reached": (np.dtype(np.bool_), ()),
    "aligned": (np.dtype(np.bool_), ()),
    "grasp_reached": (np.dtype(np.bool_), ()),
    "grasped": (np.dtype(np.bool_), ()),
    "place_reached": (np.dtype(np.bool_), ()),
    "placed": (np.dtype(np.bool_), ()),
    "anomalies": (np.dtype(np.float32), ()),
    "resolved": (np.dtype(np.float32), ()),
    "overflow": (np.dtype(np.bool_), ()),
    "d_end": (np.dtype(np.float32), (_S,)),      # m: geodesic distance to the goal at the subtask's end
    "soft_spl": (np.dtype(np.float32), (_S,)),   # habitat-lab SoftSPL per subtask (`soft_spl`)
    "stopped": (np.dtype(np.bool_), (_S,)),      # the agent ended the subtask with its stop
    "stop_reason": (np.dtype(np.int32), (_S,)),  # how it ended: STOP_REASONS code, STOP_UNKNOWN (-1)
    "stop_category": (np.dtype(np.int32), (_S,)),  # at a stop: true category at the agent's believed target (-1)
    "stop_dist": (np.dtype(np.float32), (_S,)),  # m: from the stop's base to that instance's footprint (NaN)
    "house": (np.dtype(np.int32), ()),           # the episode's house (index in the bank; -1: not recorded)
    "capacity": (np.dtype(np.int32), ()),        # bitmask over CAPACITY_FLAGS of what ran out (-1: not recorded)
    "pp_reason": (np.dtype(np.int32), ()),       # pick-and-place: how the episode ended (PP_REASONS, PP_UNKNOWN)
}
# fields added after the first stores were written: what an older chunk gets for them (store.read)
NEW_FIELDS = {"d_end": np.nan, "soft_spl": np.nan, "stopped": False, "stop_reason": STOP_UNKNOWN,
              "stop_category": -1, "stop_dist": np.nan, "house": -1, "capacity": -1, "pp_reason": PP_UNKNOWN}


def validate(results, num_methods: int | None = None) -> dict:
    """Check a results table against `SCHEMA` and its invariants; return it unchanged.

    Raises ValueError naming the field for: a missing field, a dtype of the wrong kind (bool / int /
    float; widths are not checked), a wrong trailing shape or row count, num_subtasks outside 1..S, a
    success in a padding slot, a negative or non-finite d0 / path length of a real subtask, a stage
    reached-flag below its success flag, a negative or infinite d_end or a soft_spl outside [0, 1] of a
    real subtask (NaN allowed: an old store's filled value), a stop_reason outside STOP_UNKNOWN..3 or
    disagreeing with success (a known reason is SUCCESS exactly where success is), a stop_category < -1, a
    negative stop_dist, a pp_reason outside PP_UNKNOWN..10, on a row of another task, or disagreeing with
    placed (a known reason is 'success' exactly where placed is), anomalies < 0 or resolved outside
    [0, anomalies], a method
    index outside 0..num_methods-1. Extra fields are allowed (and not checked).
    """
    if not isinstance(results, dict):
        raise ValueError(f"results must be a dict of arrays, got {type(results).__name__}")
    rows = None
    for name, (dtype, trail) in SCHEMA.items():
        if name not in results:
            raise ValueError(f"results: missing field {name!r}")
        a = np.asarray(results[name])
        if a.dtype.kind != dtype.kind:
            raise ValueError(f"results[{name!r}]: dtype {a.dtype} is not of kind {dtype.kind!r} ({dtype})")
        if a.ndim != 1 + len(trail) or a.shape[1:] != trail:
            raise ValueError(f"results[{name!r}]: shape {a.shape}, expected (rows, *{trail})")
        if rows is None:
            rows = a.shape[0]
        elif a.shape[0] != rows:
            raise ValueError(f"results[{name!r}]: {a.shape[0]} rows, but 'method' has {rows}")
    r = {k: np.asarray(results[k]) for k in SCHEMA}
    ns = r["num_subtasks"]
    if np.any((ns < 1) | (ns > _S)):
        raise ValueError(f"results['num_subtasks']: values must be in 1..{_S}, got {np.unique(ns).tolist()}")
    real = np.arange(_S)[None, :] < ns[:, None]
    if np.any(r["success"] & ~real):
        raise ValueError("results['success']: True in a padding slot (s >= num_subtasks)")
    for f in ("d0", "path_length"):
        v = r[f][real]
        if not np.all(np.isfinite(v) & (v >= 0)):
            raise ValueError(f"results[{f!r}]: real subtasks need finite values >= 0 (m)")
    de, ss = r["d_end"][real], r["soft_spl"][real]
    if np.any(de < 0) or np.any(np.isinf(de)):
        raise ValueError("results['d_end']: real subtasks need values >= 0 (m), finite or NaN (not recorded)")
    if np.any((ss < 0) | (ss > 1)):
        raise ValueError("results['soft_spl']: real subtasks need values in [0, 1] (or NaN: not recorded)")
    _validate_stops(r, real)
    pr = r["pp_reason"]
    if np.any((pr < PP_UNKNOWN) | (pr >= len(PP_REASONS))):
        raise ValueError(f"results['pp_reason']: codes must be in {PP_UNKNOWN}..{len(PP_REASONS) - 1}")
    pp = r["task"] == TASKS.index("pickplace")
    if np.any(~pp & (pr != PP_UNKNOWN)):
        raise ValueError("results['pp_reason']: only pick-and-place rows have a reason")
    if np.any(pp & (pr != PP_UNKNOWN) & ((pr == PP_SUCCESS) != r["placed"])):
        raise ValueError("results['pp_reason']: a known reason must be 'success' exactly where placed is True")
    cap = r["capacity"]
    if np.any((cap < -1) | (cap >= 1 << len(CAPACITY_FLAGS))):
        raise ValueError(f"results['capacity']: a bitmask over {len(CAPACITY_FLAGS)} flags, or -1 (not recorded)")
    if np.any((cap >= 0) & (r["overflow"] != (cap != 0))):
        raise ValueError("results['overflow']: must equal capacity != 0 where capacity is recorded")
    if np.any((r["task"] < 0) | (r["task"] >= len(TASKS))):
        raise ValueError(f"results['task']: values must be in 0..{len(TASKS) - 1}")
    if np.any(r["method"] < 0):
        raise ValueError("results['method']: negative method index")
    if num_methods is not None and np.any(r["method"] >= num_methods):
        raise ValueError(f"results['method']: index {int(r['method'].max())} but only {num_methods} method "
                         "name(s)")
    for _, reached, ok in STAGES:
        if np.any(r[ok] & ~r[reached]):
            raise ValueError(f"results[{ok!r}]: True where {reached!r} is False")
    an, rs = r["anomalies"], r["resolved"]
    if not (np.all(np.isfinite(an) & (an >= 0)) and np.all(np.isfinite(rs) & (rs >= 0) & (rs <= an))):
        raise ValueError("results['resolved']: counts need 0 <= resolved <= anomalies (finite)")
    return results


def _validate_stops(r: dict, real) -> None:
    """validate's checks of stop_reason, stop_category and stop_dist."""
    why = r["stop_reason"]
    if np.any((why < STOP_UNKNOWN) | (why >= len(STOP_REASONS))):
        raise ValueError(f"results['stop_reason']: codes must be in {STOP_UNKNOWN}..{len(STOP_REASONS) - 1}")
    known = real & (why != STOP_UNKNOWN)
    if np.any(known & ((why == SUCCESS) != r["success"])):
        raise ValueError("results['stop_reason']: a known reason must be 'success' exactly where success is True")
    if np.any(r["stop_category"] < -1):
        raise ValueError("results['stop_category']: categories are >= 0, or -1 (none)")
    if np.any(r["stop_dist"] < 0):
        raise ValueError("results['stop_dist']: distances are >= 0 (m), or NaN (none)")


def spl(success, d0, path_length):
    """Per-subtask SPL = S · d0 / max(d0, p), elementwise (d0, p in m); d0 = 0 with success gives 1.0."""
    s = np.asarray(success, bool)
    d0 = np.asarray(d0, np.float64)
    p = np.asarray(path_length, np.float64)
    denom = np.maximum(d0, p)
    # d0 = 0: the formula is 0 / 0 or 0 / p; our convention (module docstring) makes it 1 for a success
    ratio = np.where(d0 > 0, d0 / np.where(d0 > 0, denom, 1.0), 1.0)
    return np.where(s, ratio, 0.0)


def soft_spl(success, d0, d_end, path_length):
    """Per-subtask SoftSPL = max(0, 1 − d_end / d0) · d0 / max(d0, p), elementwise (m); d0 = 0 gives 1.0
    with success, 0.0 without (module docstring). Progress-weighted SPL: a failure still scores by how much
    nearer the goal it ended."""
    s = np.asarray(success, bool)
    d0 = np.asarray(d0, np.float64)
    de = np.asarray(d_end, np.float64)
    p = np.asarray(path_length, np.float64)
    safe = np.where(d0 > 0, d0, 1.0)
    v = np.maximum(0.0, 1.0 - de / safe) * d0 / np.maximum(safe, p)
    return np.where(d0 > 0, v, s.astype(np.float64))


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A point estimate with its 95% interval [lo, hi] and the number n of values it is made of."""

    point: float
    lo: float
    hi: float
    n: float

    def __post_init__(self):
        for f in ("point", "lo", "hi", "n"):  # plain floats: exact repr in CSV, JSON-serialisable for wandb
            object.__setattr__(self, f, float(getattr(self, f)))


def wilson(k, n, z: float = Z95) -> Estimate:
    """Proportion k / n with the Wilson score interval:
    centre = (p̂ + z²/2n) / (1 + z²/n), half-width = z / (1 + z²/n) · √(p̂(1 − p̂)/n + z²/4n²).
    n = 0 gives point 0 and [0, 1] (no information). Integer k, n: scipy.stats.binomtest's Wilson interval;
    k and n may be non-integer (pooled counts): the formula above, which scipy does not take."""
    k, n = float(k), float(n)
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"wilson needs 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return Estimate(0.0, 0.0, 1.0, 0.0)
    p = k / n
    if k.is_integer() and n.is_integer():   # scipy's test; its confidence level is the one of z
        ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=2 * stats.norm.cdf(z) - 1,
                                                            method="wilson")
        return Estimate(p, float(max(0.0, min(p, ci.low))), float(min(1.0, max(p, ci.high))), n)
    d = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z / d * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # clip only floating-point spill: the Wilson interval lies in [0, 1] and contains p
    return Estimate(p, float(max(0.0, min(p, c - h))), float(min(1.0, max(p, c + h))), n)


def mean_interval(values, z: float = Z95, lo: float = 0.0, hi: float = 1.0) -> Estimate:
    """Mean of values in [lo, hi] with mean ± z · std(ddof=1) / √n, clipped to [lo, hi].
    n = 0 gives point 0, [lo, hi]; n = 1 gives the value and [lo, hi] (no spread estimate)."""
    v = np.asarray(values, np.float64).ravel()
    n = v.size
    if n == 0:
        return Estimate(0.0, lo, hi, 0.0)
    m = float(v.mean())
    if n == 1:
        return Estimate(m, lo, hi, 1.0)
    h = z * float(v.std(ddof=1)) / np.sqrt(n)
    return Estimate(m, max(lo, m - h), min(hi, m + h), float(n))


def _proportion(flags) -> Estimate:
    f = np.asarray(flags, bool).ravel()
    return wilson(f.sum(), f.size)


def _method_rows(results: dict, method: int) -> dict:
    """Every SCHEMA field of one method's rows."""
    m = np.asarray(results["method"]) == method
    return {k: np.asarray(results[k])[m] for k in SCHEMA}


def method_metrics(results: dict, method: int) -> dict:
    """Metrics of one method's rows (method index `method`). Keys:

    episodes (int), overflow (int: episodes with a capacity overflow),
    SR, SPL, SoftSPL (over all real subtasks; SoftSPL over those with a recorded soft_spl, not NaN),
    SR@s, SPL@s for s = 1..S (over episodes with a subtask s),
    PP_SR (placed / pick-and-place trials), PP_SR@L1..L3, SSR_align, SSR_grasp, SSR_place, RR:
    each an `Estimate`.
    """
    r = _method_rows(results, method)
    real = np.arange(_S)[None, :] < r["num_subtasks"][:, None]
    spl_v = spl(r["success"], r["d0"], r["path_length"])
    out = {"episodes": len(r["method"]), "overflow": int(r["overflow"].sum()),
           "SR": _proportion(r["success"][real]), "SPL": mean_interval(spl_v[real])}
    soft = r["soft_spl"][real].astype(np.float64)
    out["SoftSPL"] = mean_interval(soft[np.isfinite(soft)])
    for s in range(_S):
        out[f"SR@{s + 1}"] = _proportion(r["success"][real[:, s], s])
        out[f"SPL@{s + 1}"] = mean_interval(spl_v[real[:, s], s])
    pp = r["task"] == TASKS.index("pickplace")
    out["PP_SR"] = _proportion(r["placed"][pp])
    for lv in LEVELS:
        out[f"PP_SR@L{lv}"] = _proportion(r["placed"][pp & (r["level"] == lv)])
    for stage, reached, ok in STAGES:
        out[f"SSR_{stage}"] = _proportion(r[ok][r[reached]])
    out["RR"] = wilson(r["resolved"].sum(dtype=np.float64), r["anomalies"].sum(dtype=np.float64))
    return out


def sr_by_distance(results: dict, method: int) -> list[Estimate]:
    """SR of one method's real subtasks per d0 bin (DISTANCE_BINS: [0, 3), [3, 6), [6, 9), [9, 12),
    [12, inf) m), each a Wilson `Estimate` over the subtasks whose d0 falls in the bin."""
    r = _method_rows(results, method)
    real = np.arange(_S)[None, :] < r["num_subtasks"][:, None]
    d0, ok = r["d0"][real], r["success"][real]
    edges = list(DISTANCE_BINS) + [np.inf]
    return [_proportion(ok[(d0 >= a) & (d0 < b)]) for a, b in zip(edges[:-1], edges[1:])]


def failure_breakdown(results: dict, method: int, top: int = 3) -> dict:
    """How one method's real subtasks ended: n (their number), counts {reason: k} over STOP_REASONS and
    "unknown" (STOP_UNKNOWN: an old store), and wrong_categories: the `top` most frequent stop_category of
    its wrong stops as [(category, k)] (most first, ties by category; -1: stopped with no believed target)."""
    r = _method_rows(results, method)
    real = np.arange(_S)[None, :] < r["num_subtasks"][:, None]
    why = r["stop_reason"][real]
    counts = {name: int(np.sum(why == i)) for i, name in enumerate(STOP_REASONS)}
    counts["unknown"] = int(np.sum(why == STOP_UNKNOWN))
    cats, k = np.unique(r["stop_category"][real][why == WRONG_STOP], return_counts=True)
    order = np.lexsort((cats, -k))[:top]
    return {"n": int(why.size), "counts": counts,
            "wrong_categories": [(int(cats[i]), int(k[i])) for i in order]}


def pp_failure_breakdown(results: dict, method: int, level: int | None = None) -> dict:
    """How one method's pick-and-place episodes (of `level`, or all) ended: n (episodes) and counts
    {reason: k} over PP_REASONS and "unknown" (PP_UNKNOWN: an old store)."""
    r = _method_rows(results, method)
    keep = r["task"] == TASKS.index("pickplace")
    if level is not None:
        keep &= r["level"] == level
    why = r["pp_reason"][keep]
    counts = {name: int(np.sum(why == i)) for i, name in enumerate(PP_REASONS)}
    counts["unknown"] = int(np.sum(why == PP_UNKNOWN))
    return {"n": int(why.size), "counts": counts}


PAIRED_KEYS = {"SR": "ΔSR", "SPL": "ΔSPL", "PP_SR": "ΔSR"}


def episode_values(results: dict, method: int, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(episode ids, per-episode value) of one method's rows for key "SR" / "SPL" (mean over the real
    subtasks) or "PP_SR" (placed; pick-and-place rows only)."""
    r = _method_rows(results, method)
    if key == "PP_SR":
        pp = r["task"] == TASKS.index("pickplace")
        return r["episode"][pp], r["placed"][pp].astype(np.float64)
    if key not in ("SR", "SPL"):
        raise ValueError(f"paired key must be one of {'|'.join(PAIRED_KEYS)}, got {key!r}")
    real = np.arange(_S)[None, :] < r["num_subtasks"][:, None]
    v = r["success"].astype(np.float64) if key == "SR" else spl(r["success"], r["d0"], r["path_length"])
    per = np.sum(np.where(real, v, 0.0), 1) / np.maximum(real.sum(1), 1)
    keep = real.any(1)
    return r["episode"][keep], per[keep]


def paired_difference(results: dict, method: int, reference: int, key: str, z: float = Z95) -> Estimate:
    """Δ = method − reference of `key` over the episodes both methods finished (module docstring)."""
    ea, va = episode_values(results, method, key)
    eb, vb = episode_values(results, reference, key)
    _, ia, ib = np.intersect1d(ea, eb, return_indices=True)
    return mean_interval(va[ia] - vb[ib], z, -1.0, 1.0)


BOOT_RESAMPLES = 2000


def cluster_bootstrap(values, weights, clusters, lo: float = 0.0, hi: float = 1.0,
                      resamples: int = BOOT_RESAMPLES, seed: int = 0) -> Estimate:
    """Σ values / Σ weights with a 95% interval from resampling clusters (houses) with replacement.

    values, weights, clusters [n]: each row's numerator, its weight (a count) and its cluster id. The rows
    are summed per cluster; scipy.stats.bootstrap resamples the clusters' (sum, weight) pairs jointly
    (paired, percentile method) and recomputes the ratio. n is the number of clusters. Fewer than two
    clusters (or no weight) give the point and [lo, hi]."""
    v, w = np.asarray(values, np.float64).ravel(), np.asarray(weights, np.float64).ravel()
    c = np.asarray(clusters).ravel()
    if not (v.shape == w.shape == c.shape):
        raise ValueError(f"cluster_bootstrap: values {v.shape}, weights {w.shape}, clusters {c.shape} differ")
    ids, inv = np.unique(c, return_inverse=True)
    sums, counts = np.bincount(inv, v, len(ids)), np.bincount(inv, w, len(ids))
    if counts.sum() <= 0:
        return Estimate(0.0, lo, hi, float(len(ids)))
    point = float(sums.sum() / counts.sum())
    if len(ids) < 2:
        return Estimate(point, lo, hi, float(len(ids)))

    def ratio(s, k, axis=-1):
        return s.sum(axis) / np.maximum(k.sum(axis), 1e-300)

    res = stats.bootstrap((sums, counts), ratio, paired=True, vectorized=True, n_resamples=resamples,
                          method="percentile", confidence_level=2 * stats.norm.cdf(Z95) - 1,
                          random_state=np.random.default_rng(seed))
    ci = res.confidence_interval
    return Estimate(point, max(lo, min(point, float(ci.low))), min(hi, max(point, float(ci.high))), float(len(ids)))


def house_bootstrap(results: dict, method: int, key: str = "SR") -> Estimate:
    """One method's SR (successes over real subtasks), SPL / SoftSPL (mean over real subtasks) or PP_SR
    (placed over pick-and-place trials) with the house-clustered interval (`cluster_bootstrap`); rows
    without a recorded house (-1) are left out."""
    r = _method_rows(results, method)
    if key == "PP_SR":
        keep = (r["task"] == TASKS.index("pickplace")) & (r["house"] >= 0)
        return cluster_bootstrap(r["placed"][keep].astype(np.float64), np.ones(int(keep.sum())), r["house"][keep])
    real = (np.arange(_S)[None, :] < r["num_subtasks"][:, None]) & (r["house"][:, None] >= 0)
    if key == "SR":
        v = r["success"].astype(np.float64)
    elif key == "SPL":
        v = spl(r["success"], r["d0"], r["path_length"])
    elif key == "SoftSPL":
        v = r["soft_spl"].astype(np.float64)
        real &= np.isfinite(v)
    else:
        raise ValueError(f"house_bootstrap key must be SR|SPL|SoftSPL|PP_SR, got {key!r}")
    houses = np.broadcast_to(r["house"][:, None], real.shape)
    return cluster_bootstrap(v[real], np.ones(int(real.sum())), houses[real])


def paired_house_bootstrap(results: dict, method: int, reference: int, key: str) -> Estimate:
    """Δ = method − reference of `key` (as `paired_difference`) with the house-clustered interval: the
    per-episode differences are resampled by house."""
    ea, va = episode_values(results, method, key)
    eb, vb = episode_values(results, reference, key)
    _, ia, ib = np.intersect1d(ea, eb, return_indices=True)
    house = episode_houses(results, method)
    h = np.asarray([house.get(int(e), -1) for e in ea[ia]])
    keep = h >= 0
    d = (va[ia] - vb[ib])[keep]
    return cluster_bootstrap(d, np.ones(d.size), h[keep], -1.0, 1.0)


def episode_houses(results: dict, method: int) -> dict[int, int]:
    """episode id -> house of one method's rows."""
    r = _method_rows(results, method)
    return dict(zip(r["episode"].tolist(), r["house"].tolist()))


def summarize(results: dict, method_names) -> dict[str, dict]:
    """`method_metrics` for every method, keyed by name in `method_names` order (validates first)."""
    names = list(method_names)
    validate(results, num_methods=len(names))
    return {name: method_metrics(results, i) for i, name in enumerate(names)}
