import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from omninav_jax.eval import metrics
from reference import eval_metrics as ref

prob = st.floats(0.0, 50.0, allow_nan=False)


def test_spl_matches_reference_on_random_inputs():
    rng = np.random.default_rng(0)
    n = 500
    s = rng.random(n) < 0.6
    d0 = rng.uniform(0, 10, n) * (rng.random(n) > 0.1)  # some d0 = 0
    p = rng.uniform(0, 20, n) * (rng.random(n) > 0.1)
    np.testing.assert_allclose(metrics.spl(s, d0, p), ref.spl(s, d0, p), rtol=1e-12)


def test_spl_known_values():
    # d0 = 2, path 4 -> 0.5; path below d0 (noise) -> 1; failure -> 0; d0 = 0 with success -> 1 (any path)
    np.testing.assert_allclose(metrics.spl([True, True, False, True, True], [2, 2, 2, 0, 0], [4, 1, 2, 0, 3]),
                               [0.5, 1.0, 0.0, 1.0, 1.0])


@given(d0=prob, p=prob, extra=st.floats(0.0, 50.0), s=st.booleans())
def test_spl_properties(d0, p, extra, s):
    v = float(metrics.spl(s, d0, p))
    assert 0.0 <= v <= 1.0
    assert float(metrics.spl(s, d0, d0)) == float(s)
    assert float(metrics.spl(s, d0, p + extra)) <= v + 1e-12  # non-increasing in path length
    if not s:
        assert v == 0.0


def test_wilson_matches_reference():
    rng = np.random.default_rng(1)
    for _ in range(200):
        n = int(rng.integers(1, 300))
        k = int(rng.integers(0, n + 1))
        e = metrics.wilson(k, n)
        np.testing.assert_allclose([e.point, e.lo, e.hi], ref.wilson(k, n), rtol=1e-12, atol=1e-15)
        assert e.n == n


def test_wilson_known_value_and_empty():
    # 5 / 8: the textbook Wilson interval is [0.306, 0.863]
    e = metrics.wilson(5, 8)
    assert (round(e.point, 3), round(e.lo, 3), round(e.hi, 3)) == (0.625, 0.306, 0.863)
    assert metrics.wilson(0, 0) == metrics.Estimate(0.0, 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="k <= n"):
        metrics.wilson(3, 2)


@given(n=st.integers(1, 2000), frac=st.floats(0.0, 1.0))
def test_wilson_properties(n, frac):
    k = int(round(frac * n))
    e = metrics.wilson(k, n)
    assert 0.0 <= e.lo <= e.point <= e.hi <= 1.0
    bigger = metrics.wilson(4 * k, 4 * n)  # same proportion, four times the data
    assert bigger.hi - bigger.lo < e.hi - e.lo


def test_mean_interval_matches_reference():
    rng = np.random.default_rng(2)
    for n in (0, 1, 2, 5, 50):
        v = rng.random(n) * (rng.random(n) < 0.7)
        e = metrics.mean_interval(v)
        np.testing.assert_allclose([e.point, e.lo, e.hi], ref.mean_interval(list(v)), rtol=1e-12, atol=1e-15)
    e = metrics.mean_interval([1.0, 1.0, 1.0, 0.9])  # the upper bound clips at 1
    assert e.hi == 1.0 and e.lo < e.point


def _table(rng, **kw):
    return ref.random_results(rng, **kw)


def test_method_metrics_against_loops():
    rng = np.random.default_rng(3)
    r = _table(rng, methods=3, episodes=30, task=2, subtasks=(2, 4))
    out = metrics.summarize(r, ["a", "b", "c"])
    for mi, name in enumerate(["a", "b", "c"]):
        succ, spls, per = [], [], {s: [] for s in range(4)}
        for row in range(len(r["method"])):
            if r["method"][row] != mi:
                continue
            for s in range(int(r["num_subtasks"][row])):
                v = ref.spl([r["success"][row, s]], [r["d0"][row, s]], [r["path_length"][row, s]])[0]
                succ.append(bool(r["success"][row, s]))
                spls.append(v)
                per[s].append(bool(r["success"][row, s]))
        m = out[name]
        assert m["episodes"] == 30
        np.testing.assert_allclose([m["SR"].point, m["SR"].lo, m["SR"].hi], ref.wilson(sum(succ), len(succ)))
        np.testing.assert_allclose([m["SPL"].point, m["SPL"].lo, m["SPL"].hi], ref.mean_interval(spls),
                                   rtol=1e-6)
        for s in range(4):
            assert m[f"SR@{s + 1}"].n == len(per[s])
            np.testing.assert_allclose(m[f"SR@{s + 1}"].point, ref.wilson(sum(per[s]), len(per[s]))[0])


def test_pickplace_metrics_against_loops():
    rng = np.random.default_rng(4)
    r = _table(rng, methods=2, episodes=60, task=3)
    m = metrics.summarize(r, ["x", "y"])["y"]
    sel = r["method"] == 1
    for stage, reached, ok in metrics.STAGES:
        k = sum(bool(a) and bool(b) for a, b in zip(r[reached][sel], r[ok][sel]))
        n = int(r[reached][sel].sum())
        assert m[f"SSR_{stage}"].n == n and m[f"SSR_{stage}"].point == pytest.approx(k / n)
    for lv in (1, 2, 3):
        rows = [i for i in np.nonzero(sel)[0] if r["level"][i] == lv]
        assert m[f"PP_SR@L{lv}"].point == pytest.approx(sum(r["placed"][i] for i in rows) / len(rows))
    assert m["PP_SR"].point == pytest.approx(r["placed"][sel].mean())
    assert m["RR"].point == pytest.approx(r["resolved"][sel].sum() / r["anomalies"][sel].sum())
    assert m["overflow"] == int(r["overflow"][sel].sum())


@pytest.mark.parametrize("task,key", [(0, "SR"), (2, "SPL"), (2, "SR"), (3, "PP_SR")])
def test_paired_difference_against_loops(task, key):
    rng = np.random.default_rng(6)
    r = _table(rng, methods=3, episodes=40, task=task, subtasks=(1, 4) if task == 2 else (1, 1))
    keep = rng.random(len(r["method"])) < 0.8                       # unfinished rows: fewer common episodes
    r = {k: v[keep] for k, v in r.items()}
    for m, ref_m in ((1, 0), (2, 0), (0, 2)):
        e = metrics.paired_difference(r, m, ref_m, key)
        want = ref.paired_difference(r, m, ref_m, key)
        np.testing.assert_allclose([e.point, e.lo, e.hi, e.n], want, rtol=1e-9, atol=1e-12)
        assert 0 < e.n < 40


@given(seed=st.integers(0, 2**31 - 1), episodes=st.integers(0, 30))
def test_paired_difference_properties(seed, episodes):
    rng = np.random.default_rng(seed)
    r = _table(rng, methods=2, episodes=episodes, task=2, subtasks=(1, 4))
    for key in ("SR", "SPL"):
        ab, ba = metrics.paired_difference(r, 1, 0, key), metrics.paired_difference(r, 0, 1, key)
        assert ab.n == ba.n == episodes
        assert -1.0 <= ab.lo <= ab.point <= ab.hi <= 1.0
        np.testing.assert_allclose([ab.point, ab.lo, ab.hi], [-ba.point, -ba.hi, -ba.lo], atol=1e-12)
        same = metrics.paired_difference(r, 0, 0, key)                  # a method against itself: exactly 0
        assert same.point == 0.0 and (same.lo, same.hi) == ((0.0, 0.0) if episodes > 1 else (-1.0, 1.0))
    with pytest.raises(ValueError, match="paired key"):
        metrics.paired_difference(r, 1, 0, "RR")


def test_validate_names_the_bad_field():
    rng = np.random.default_rng(5)
    good = _table(rng)
    metrics.validate(good)
    cases = [
        ("success", lambda r: r.pop("success"), "missing field 'success'"),
        ("d0", lambda r: r.__setitem__("d0", r["d0"].astype(np.int32)), r"results\['d0'\]: dtype"),
        ("steps", lambda r: r.__setitem__("steps", r["steps"][:, :3]), r"results\['steps'\]: shape"),
        ("level", lambda r: r.__setitem__("level", r["level"][:-1]), r"results\['level'\]: 19 rows"),
        ("num_subtasks", lambda r: r["num_subtasks"].__setitem__(0, 5), "num_subtasks"),
        ("padding", lambda r: r["success"].__setitem__((0, 3), True), "padding slot"),
        ("path", lambda r: r["path_length"].__setitem__((0, 0), np.nan), "path_length"),
        ("stage", lambda r: (r["grasped"].__setitem__(0, True), r["grasp_reached"].__setitem__(0, False)),
         "grasped"),
        ("resolved", lambda r: r["resolved"].__setitem__(0, r["anomalies"][0] + 1), "resolved"),
        ("reason code", lambda r: r["stop_reason"].__setitem__((0, 0), 4), "stop_reason"),
        ("reason vs success", lambda r: r["stop_reason"].__setitem__((0, 0), int(r["success"][0, 0])),
         "'success' exactly where"),
        ("category", lambda r: r["stop_category"].__setitem__((0, 0), -2), "stop_category"),
        ("stop dist", lambda r: r["stop_dist"].__setitem__((0, 0), -1.0), "stop_dist"),
    ]
    for _, mutate, msg in cases:
        r = {k: v.copy() for k, v in good.items()}
        mutate(r)
        with pytest.raises(ValueError, match=msg):
            metrics.validate(r)
    with pytest.raises(ValueError, match="method"):
        metrics.summarize(good, ["only_one"])  # two methods' rows, one name


def test_soft_spl_hand_cases_and_reference():
    # success at the goal (d_end = 0) equals SPL; a failure halfway gives 0.5 · d0 / max(d0, p)
    assert metrics.soft_spl([True], [4.0], [0.0], [5.0])[0] == pytest.approx(metrics.spl([True], [4.0], [5.0])[0])
    assert metrics.soft_spl([False], [4.0], [2.0], [5.0])[0] == pytest.approx(0.5 * 4.0 / 5.0)
    assert metrics.soft_spl([False], [4.0], [2.0], [3.0])[0] == pytest.approx(0.5)
    assert metrics.soft_spl([False], [4.0], [6.0], [3.0])[0] == 0.0          # ended farther than it began
    # d0 = 0: the outcome decides (1.0 with success, 0.0 without), whatever d_end and p
    np.testing.assert_array_equal(metrics.soft_spl([True, False], [0.0, 0.0], [0.0, 1.0], [3.0, 0.0]), [1.0, 0.0])
    rng = np.random.default_rng(5)
    n = 200
    s, d0 = rng.random(n) < 0.5, np.where(rng.random(n) < 0.1, 0.0, rng.uniform(0, 8, n))
    de, p = rng.uniform(0, 10, n), d0 * rng.uniform(0.5, 3, n)
    np.testing.assert_allclose(metrics.soft_spl(s, d0, de, p), ref.soft_spl(s, d0, de, p), rtol=1e-12)


@given(d0=prob, p=prob, de=prob, extra=st.floats(0.0, 50.0), s=st.booleans())
def test_soft_spl_properties(d0, p, de, extra, s):
    """In [0, 1]; non-increasing in the end distance and in the path length; SPL at the goal (d_end = 0);
    0 when it ended no nearer than it began (d0 > 0)."""
    v = float(metrics.soft_spl(s, d0, de, p)[()])
    assert 0.0 <= v <= 1.0
    assert float(metrics.soft_spl(s, d0, de + extra, p)[()]) <= v + 1e-12
    assert float(metrics.soft_spl(s, d0, de, p + extra)[()]) <= v + 1e-12
    if d0 > 0:
        assert float(metrics.soft_spl(True, d0, 0.0, p)[()]) == pytest.approx(float(metrics.spl(True, d0, p)))
        assert float(metrics.soft_spl(s, d0, d0 + extra, p)[()]) == 0.0


def test_wilson_is_scipys_and_the_formula():
    """The integer path (scipy.stats.binomtest) gives the hand formula's numbers, 0 and n included; a
    non-integer pooled count takes the formula."""
    for k, n in [(0, 1), (1, 1), (0, 10), (10, 10), (3, 10), (1, 2), (50, 97), (0, 500), (500, 500)]:
        e = metrics.wilson(k, n)
        np.testing.assert_allclose([e.point, e.lo, e.hi], ref.wilson(k, n), rtol=0, atol=1e-14)
    e = metrics.wilson(2.5, 7.5)
    np.testing.assert_allclose([e.point, e.lo, e.hi], ref.wilson(2.5, 7.5), rtol=1e-12)


def test_soft_spl_summary_and_old_rows():
    r = ref.random_results(np.random.default_rng(2), methods=1, episodes=20, subtasks=(1, 1))
    m = metrics.method_metrics(r, 0)
    assert m["SoftSPL"].point == pytest.approx(float(np.mean(r["soft_spl"][:, 0])))
    r["soft_spl"][:5] = np.nan                                   # an old chunk's rows: left out
    assert metrics.method_metrics(r, 0)["SoftSPL"].n == 15
    bad = dict(r, soft_spl=np.full_like(r["soft_spl"], 1.5))
    with pytest.raises(ValueError, match="soft_spl"):
        metrics.validate(bad)


def _clustered(rng, houses=20, per=(3, 12), spread=0.3):
    """Per-episode 0/1 outcomes whose rate differs by house (rate ~ U(0.5 ± spread))."""
    vals, cl = [], []
    for h in range(houses):
        p = rng.uniform(0.5 - spread, 0.5 + spread)
        k = int(rng.integers(*per))
        vals += list((rng.random(k) < p).astype(float))
        cl += [h] * k
    return np.asarray(vals), np.asarray(cl)


def test_cluster_bootstrap_against_a_plain_loop():
    rng = np.random.default_rng(5)
    v, c = _clustered(rng)
    e = metrics.cluster_bootstrap(v, np.ones_like(v), c)
    point, lo, hi, n = ref.cluster_bootstrap(v, c, 4000, seed=1)
    assert e.point == pytest.approx(point, abs=1e-12) and e.n == n == 20
    # two independent Monte-Carlo runs of the same interval: endpoints agree to a few hundredths
    assert e.lo == pytest.approx(lo, abs=0.03) and e.hi == pytest.approx(hi, abs=0.03)


def test_cluster_bootstrap_is_wider_than_the_episode_interval_when_houses_differ():
    rng = np.random.default_rng(6)
    v, c = _clustered(rng, houses=16, per=(20, 40), spread=0.45)
    e = metrics.cluster_bootstrap(v, np.ones_like(v), c)
    w = metrics.wilson(v.sum(), v.size)
    assert (e.hi - e.lo) > 1.5 * (w.hi - w.lo)


def test_cluster_bootstrap_edges():
    one = metrics.cluster_bootstrap([1.0, 0.0, 1.0], [1, 1, 1], [7, 7, 7])
    assert (one.point, one.lo, one.hi, one.n) == (pytest.approx(2 / 3), 0.0, 1.0, 1.0)
    same = metrics.cluster_bootstrap([1.0, 0.0] * 5, np.ones(10), np.repeat(np.arange(5), 2))
    assert same.lo == same.point == same.hi == 0.5          # every house alike: no spread between houses
    empty = metrics.cluster_bootstrap([], [], [])
    assert (empty.point, empty.lo, empty.hi, empty.n) == (0.0, 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="differ"):
        metrics.cluster_bootstrap([1.0], [1.0, 1.0], [0])


@given(st.integers(0, 10_000), st.integers(2, 12))
@settings(max_examples=20)
def test_cluster_bootstrap_properties(seed, houses):
    rng = np.random.default_rng(seed)
    v, c = _clustered(rng, houses=houses, per=(1, 6))
    e = metrics.cluster_bootstrap(v, np.ones_like(v), c, resamples=300)
    assert 0.0 <= e.lo <= e.point <= e.hi <= 1.0 and e.n == houses
    d = metrics.cluster_bootstrap(v - 0.5, np.ones_like(v), c, -1.0, 1.0, resamples=300)
    assert -1.0 <= d.lo <= d.point <= d.hi <= 1.0 and d.point == pytest.approx(e.point - 0.5)


def test_house_intervals_of_a_results_table():
    rng = np.random.default_rng(8)
    r = _table(rng, methods=2, episodes=40, task=0, subtasks=(1, 1))
    e = metrics.house_bootstrap(r, 0, "SR")
    m = r["method"] == 0
    assert e.point == pytest.approx(r["success"][m, 0].mean()) and e.n == 10
    d = metrics.paired_house_bootstrap(r, 1, 0, "SR")
    assert d.point == pytest.approx(metrics.paired_difference(r, 1, 0, "SR").point) and d.n == 10
    r["house"][:] = -1                                            # an old store: no houses recorded
    assert metrics.house_bootstrap(r, 0, "SR").n == 0


def test_validate_capacity_bits():
    r = _table(np.random.default_rng(4), methods=1, episodes=6)
    metrics.validate(r)
    bad = {**r, "capacity": np.where(np.arange(6) == 0, 1 << len(metrics.CAPACITY_FLAGS), r["capacity"]).astype(np.int32)}
    with pytest.raises(ValueError, match="capacity"):
        metrics.validate(bad)
    off = {**r, "overflow": ~r["overflow"]}
    with pytest.raises(ValueError, match="overflow"):
        metrics.validate(off)
    old = {**r, "capacity": np.full(6, -1, np.int32), "overflow": ~r["overflow"]}   # an old store: not checked
    metrics.validate(old)


def test_validate_and_count_pickplace_reasons():
    r = ref.random_results(np.random.default_rng(5), methods=2, episodes=12, task=3)
    metrics.validate(r)
    pp = r["pp_reason"]
    assert np.all((pp == metrics.PP_SUCCESS) == r["placed"])
    b = metrics.pp_failure_breakdown(r, 0)
    m0 = r["method"] == 0
    assert b["n"] == int(m0.sum()) and sum(b["counts"].values()) == b["n"]
    assert b["counts"]["success"] == int(r["placed"][m0].sum())
    lv = metrics.pp_failure_breakdown(r, 0, level=2)
    assert lv["n"] == int((m0 & (r["level"] == 2)).sum())
    bad = {**r, "pp_reason": np.where(r["placed"], metrics.PP_GRASP_MISSED, pp).astype(np.int32)}
    if r["placed"].any():
        with pytest.raises(ValueError, match="pp_reason"):
            metrics.validate(bad)
    with pytest.raises(ValueError, match="pp_reason"):
        metrics.validate({**r, "pp_reason": np.full_like(pp, len(metrics.PP_REASONS))})
    nav = ref.random_results(np.random.default_rng(5), methods=1, episodes=4, task=0)
    metrics.validate(nav)
    with pytest.raises(ValueError, match="only pick-and-place"):
        metrics.validate({**nav, "pp_reason": np.zeros_like(nav["pp_reason"])})
    old = {**r, "pp_reason": np.full_like(pp, metrics.PP_UNKNOWN)}     # an old store's rows
    metrics.validate(old)
    assert metrics.pp_failure_breakdown(old, 0)["counts"]["unknown"] == int(m0.sum())
