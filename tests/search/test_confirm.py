"""Fine-grained confirmation (paper Section FGTC): colour distance against the published CIEDE2000 test
data, WordNet path similarity, constraint satisfaction / S_x / fusion / E-E decision against the
loop-by-loop reference, and the stated properties."""
import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, strategies as st

from omninav_jax.agent.methods import get as method_params
from omninav_jax.types import PREDICATES, LocalGraph
from omninav_jax.search import colour, confirm, query, taxonomy
from omninav_jax.search.params import SearchParams
from omninav_jax.text import lexicon, vocabulary
from reference import search_confirm as ref

SEEDS = st.integers(0, 2**32 - 1)
A = lexicon.NUM_ATTRIBUTES
M = 6
cid = vocabulary.category_id

# Sharma, Wu & Dalal (2005), Table 1: (L1, a1, b1), (L2, a2, b2), ΔE00.
SHARMA = [
    ((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
    ((50.0, 3.1571, -77.2803), (50.0, 0.0, -82.7485), 2.8615),
    ((50.0, 2.8361, -74.0200), (50.0, 0.0, -82.7485), 3.4412),
    ((50.0, -1.3802, -84.2814), (50.0, 0.0, -82.7485), 1.0000),
    ((50.0, -1.1848, -84.8006), (50.0, 0.0, -82.7485), 1.0000),
    ((50.0, -0.9009, -85.5211), (50.0, 0.0, -82.7485), 1.0000),
    ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
    ((50.0, -1.0, 2.0), (50.0, 0.0, 0.0), 2.3669),
    ((50.0, 2.4900, -0.0010), (50.0, -2.4900, 0.0009), 7.1792),
    ((50.0, 2.4900, -0.0010), (50.0, -2.4900, 0.0010), 7.1792),
    ((50.0, 2.4900, -0.0010), (50.0, -2.4900, 0.0011), 7.2195),
    ((50.0, 2.4900, -0.0010), (50.0, -2.4900, 0.0012), 7.2195),
    ((50.0, -0.0010, 2.4900), (50.0, 0.0009, -2.4900), 4.8045),
    ((50.0, -0.0010, 2.4900), (50.0, 0.0010, -2.4900), 4.8045),
    ((50.0, -0.0010, 2.4900), (50.0, 0.0011, -2.4900), 4.7461),
    ((50.0, 2.5, 0.0), (50.0, 0.0, -2.5), 4.3065),
    ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
    ((50.0, 2.5, 0.0), (61.0, -5.0, 29.0), 22.8977),
    ((50.0, 2.5, 0.0), (56.0, -27.0, -3.0), 31.9030),
    ((50.0, 2.5, 0.0), (58.0, 24.0, 15.0), 19.4535),
    ((50.0, 2.5, 0.0), (50.0, 3.1736, 0.5854), 1.0000),
    ((50.0, 2.5, 0.0), (50.0, 3.2972, 0.0), 1.0000),
    ((50.0, 2.5, 0.0), (50.0, 1.8634, 0.5757), 1.0000),
    ((50.0, 2.5, 0.0), (50.0, 3.2592, 0.3350), 1.0000),
    ((60.2574, -34.0099, 36.2677), (60.4626, -34.1751, 39.4387), 1.2644),
    ((63.0109, -31.0961, -5.8663), (62.8187, -29.7946, -4.0864), 1.2630),
    ((61.2901, 3.7196, -5.3901), (61.4292, 2.2480, -4.9620), 1.8731),
    ((35.0831, -44.1164, 3.7933), (35.0232, -40.0716, 1.5901), 1.8645),
    ((22.7233, 20.0904, -46.6940), (23.0331, 14.9730, -42.5619), 2.0373),
    ((36.4612, 47.8580, 18.3852), (36.2715, 50.5065, 21.2231), 1.4146),
    ((90.8027, -2.0831, 1.4410), (91.1528, -1.6435, 0.0447), 1.4441),
    ((90.9257, -0.5406, -0.9208), (88.6381, -0.8985, -0.7239), 1.5381),
    ((6.7747, -0.2908, -2.4247), (5.8714, -0.0985, -2.2286), 0.6377),
    ((2.0776, 0.0795, -1.1350), (0.9033, -0.0636, -0.5514), 0.9082),
]


def test_ciede2000_published_pairs():
    lab1 = np.array([p[0] for p in SHARMA], np.float32)
    lab2 = np.array([p[1] for p in SHARMA], np.float32)
    want = np.array([p[2] for p in SHARMA])
    got = np.asarray(jax.jit(colour.ciede2000)(lab1, lab2))
    np.testing.assert_allclose(got, want, atol=2e-3)                      # float32 kernel
    np.testing.assert_allclose([ref.ciede2000(a, b) for a, b, _ in SHARMA], want, atol=1e-4)
    np.testing.assert_allclose(np.asarray(colour.ciede2000(lab2, lab1)), got, atol=1e-4)   # symmetric


@given(st.lists(st.floats(0, 1), min_size=3, max_size=3), st.lists(st.floats(0, 1), min_size=3, max_size=3))
def test_srgb_lab_and_distance_match_reference(c1, c2):
    l1, l2 = np.asarray(colour.srgb_to_lab(np.array(c1))), np.asarray(colour.srgb_to_lab(np.array(c2)))
    np.testing.assert_allclose(l1, ref.srgb_to_lab(c1), atol=2e-3)
    d = float(colour.ciede2000(l1, l2))
    assert np.isfinite(d) and d >= 0
    np.testing.assert_allclose(d, ref.ciede2000(tuple(map(float, l1)), tuple(map(float, l2))), atol=5e-3)


def test_srgb_known_values():
    np.testing.assert_allclose(np.asarray(colour.srgb_to_lab(np.array([1.0, 0, 0]))), [53.24, 80.09, 67.20],
                               atol=0.05)
    np.testing.assert_allclose(np.asarray(colour.srgb_to_lab(np.ones(3))), [100, 0, 0], atol=0.02)
    np.testing.assert_allclose(np.asarray(colour.srgb_to_lab(np.zeros(3))), [0, 0, 0], atol=1e-4)
    d = colour.palette_distance()
    assert np.all(np.diag(d) == 0) and np.allclose(d, d.T, atol=1e-3)
    w = lexicon.COLOURS.index
    assert d[w("white"), w("beige")] < d[w("white"), w("black")]


def test_wordnet_similarity():
    for path in taxonomy.HYPERNYM_PATHS.values():
        assert path[-1] == "entity.n.01" and len(set(path)) == len(path)
    # shared synsets have the same ancestors in every path (one tree, not contradictory chains)
    where = {}
    for path in taxonomy.HYPERNYM_PATHS.values():
        for i, s in enumerate(path):
            assert where.setdefault(s, path[i:]) == path[i:]
    for kind in ("material", "shape"):
        t = taxonomy.similarity_table(kind)
        words = lexicon.KINDS[kind]
        want = [[ref.path_similarity(taxonomy.HYPERNYM_PATHS, a, b) for b in words] for a in words]
        np.testing.assert_allclose(t, want, atol=1e-7)
        assert np.all(np.diag(t) == 1) and np.all(t[~np.eye(len(words), dtype=bool)] < 1)
    m = lexicon.MATERIALS.index
    t = taxonomy.similarity_table("material")
    assert t[m("wood"), m("paper")] > t[m("wood"), m("leather")]
    s = lexicon.SHAPES.index
    assert taxonomy.similarity_table("shape")[s("square"), s("rectangular")] == 0.5
    with pytest.raises(KeyError):
        taxonomy.similarity_table("colour")


# ------------------------------------------------------------------------ constraint satisfaction

SAT = jax.jit(chex.assert_max_traces(confirm.constraint_sat, n=1))
CONFIRM = jax.jit(chex.assert_max_traces(confirm.confirm_score, n=1))
DECIDE = jax.jit(chex.assert_max_traces(confirm.decide, n=1))
CATS = [cid(c) for c in ("chair", "table", "book", "shelf", "window")]


def random_graph(rng, available=True):
    cat = rng.choice(CATS, M).astype(np.int32)
    cat[0] = CATS[0]
    att = np.where(rng.random((M, A)) < 0.2, rng.integers(1, 4, (M, A)), 0).astype(np.float32)
    valid = rng.random(M) < 0.8
    valid[0] = rng.random() < 0.95
    edges = (rng.random((M, M, 4)) < 0.25) & valid[:, None, None] & valid[None, :, None]
    edges &= ~np.eye(M, dtype=bool)[..., None]
    return LocalGraph(category=jnp.asarray(cat), attributes=jnp.asarray(att), valid=jnp.asarray(valid),
                              edges=jnp.asarray(edges), n_obs=jnp.float32(rng.integers(0, 20)),
                              available=jnp.bool_(available))


def random_query(rng):
    nodes = []
    for j in range(rng.integers(1, query.MAX_REFS + 2)):
        cat = vocabulary.CATEGORIES[CATS[0] if j == 0 else rng.choice(CATS[1:])]
        attrs = {k: lexicon.KINDS[k][rng.integers(len(lexicon.KINDS[k]))] for k in query.ATTR_KINDS
                 if rng.random() < 0.4}
        nodes.append(query.Node(cat, attrs))
    edges = [(0, PREDICATES[rng.integers(4)], int(o)) for o in range(1, len(nodes)) if rng.random() < 0.8]
    if len(nodes) > 2 and rng.random() < 0.5:
        edges.append((1, PREDICATES[rng.integers(4)], 2))                # a reference-reference relation
    return query.build_graph(nodes, edges[: query.MAX_EDGES])


def as_ref(qg, g):
    qd = dict(category=np.asarray(qg.category), node_valid=np.asarray(qg.node_valid), attr=np.asarray(qg.attr),
              edges=[(int(s), int(p), int(o)) for s, p, o, v in zip(qg.edge_src, qg.edge_pred, qg.edge_dst,
                                                                    qg.edge_valid) if v])
    gd = dict(category=np.asarray(g.category), attributes=np.asarray(g.attributes), valid=np.asarray(g.valid),
              edges=np.asarray(g.edges), available=bool(g.available))
    return qd, gd


def ref_sims(p):
    de = colour.palette_distance().astype(np.float64)
    dm = float(p.de_max)
    n = len(lexicon.SIZES)
    return {"colour": 1 - np.minimum(de, dm) / dm, "material": taxonomy.similarity_table("material"),
            "shape": taxonomy.similarity_table("shape"),
            "size": [[1 - abs(i - j) / (n - 1) for j in range(n)] for i in range(n)]}


SLICES = [(k, lexicon.kind_slice(k)) for k in query.ATTR_KINDS]


@given(SEEDS, st.booleans(), st.floats(5.0, 80.0))
def test_constraint_sat_matches_reference(seed, available, de_max):
    rng = np.random.default_rng(seed)
    qg, g = random_query(rng), random_graph(rng, available)
    p = SearchParams(de_max=jnp.float32(de_max), low=jnp.float32(rng.uniform(0, 0.3)))
    sat, active = SAT(qg, g, p)
    got = np.asarray(sat)[np.asarray(active)]
    qd, gd = as_ref(qg, g)
    want = ref.constraint_sat(qd, gd, ref_sims(p), SLICES, float(p.neutral), float(p.low))
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.all((got >= 0) & (got <= 1))
    s = float(confirm.source_score(qg, g, p))
    np.testing.assert_allclose(s, ref.source_score(want), atol=1e-5)


@given(SEEDS)
def test_fusion_and_decision_match_reference(seed):
    rng = np.random.default_rng(seed)
    qg, mem, vlm = random_query(rng), random_graph(rng), random_graph(rng, rng.random() < 0.7)
    p = SearchParams(n0=jnp.float32(rng.uniform(0.5, 10)), use_vlm=jnp.bool_(rng.random() < 0.7))
    s, s_mem, s_vlm = CONFIRM(qg, mem, vlm, p)
    want = ref.fuse(float(s_mem), float(s_vlm), float(mem.n_obs), float(p.n0), bool(p.use_vlm))
    np.testing.assert_allclose(float(s), want, atol=1e-6)
    scores = rng.uniform(0, 1, 5).astype(np.float32)
    valid = rng.random(5) < 0.7
    eta = float(rng.uniform(0, 1))
    pd = SearchParams(tau_confirm=jnp.float32(rng.uniform(0.3, 0.9)), beta=jnp.float32(rng.uniform(0, 0.5)),
                      tau_ee=jnp.float32(rng.uniform(0.1, 0.6)), use_ee=jnp.bool_(rng.random() < 0.7))
    out = DECIDE(scores, valid, jnp.float32(eta), pd)
    w = ref.decide(scores.astype(np.float64), valid, eta, float(pd.tau_confirm), float(pd.beta),
                   float(pd.tau_ee), bool(pd.use_ee))
    assert int(out["best"]) == w["best"] and bool(out["accept"]) == w["accept"]
    assert bool(out["exploit"]) == w["exploit"]
    np.testing.assert_allclose(float(out["s_best"]), w["s_best"], atol=1e-6)
    h = np.asarray(out["hypothesis"])                                    # Eq. candidate_factor
    if valid.any() and scores[valid].sum() > 0:
        np.testing.assert_allclose(h, np.where(valid, scores, 0) / scores[valid].sum(), atol=1e-6)
    else:
        assert np.all(h == 0)


@given(st.floats(0, 1e3), st.floats(0, 1e3), st.floats(0.1, 50))
def test_alpha_increasing_in_observations(n1, n2, n0):
    p = SearchParams(n0=jnp.float32(n0))
    lo, hi = sorted((n1, n2))
    a_lo, a_hi = float(confirm.alpha(lo, p)), float(confirm.alpha(hi, p))
    assert 0 <= a_lo <= a_hi <= 1
    if hi - lo > 1e-2 * n0 and a_hi < 1 - 1e-6:
        assert a_lo < a_hi
    assert float(confirm.alpha(0.0, p)) == 0.0
    assert float(confirm.alpha(lo, method_params("without_vlm").search)) == 1.0


def hand_graph(colour_word=None, material=None, near_table=True, table=True, n_obs=3.0, available=True):
    att = np.zeros((M, A), np.float32)
    if colour_word:
        att[0, lexicon.attribute_id("colour", colour_word)] = 2
    if material:
        att[0, lexicon.attribute_id("material", material)] = 1
    cat = np.array([cid("chair"), cid("table") if table else cid("bed")] + [cid("book")] * (M - 2), np.int32)
    valid = np.zeros(M, bool)
    valid[:2] = True
    edges = np.zeros((M, M, 4), bool)
    edges[0, 1, PREDICATES.index("near")] = edges[1, 0, PREDICATES.index("near")] = near_table
    return LocalGraph(category=jnp.asarray(cat), attributes=jnp.asarray(att), valid=jnp.asarray(valid),
                              edges=jnp.asarray(edges), n_obs=jnp.float32(n_obs), available=jnp.bool_(available))


def test_neutral_when_unavailable_low_when_inconsistent():
    qg = query.parse("the white plastic chair next to a table")
    p = SearchParams()
    sat = lambda g: np.asarray(SAT(qg, g, p)[0])[np.asarray(SAT(qg, g, p)[1])]
    np.testing.assert_allclose(sat(hand_graph("white", "plastic")), [1, 1, 1])
    np.testing.assert_allclose(sat(hand_graph()), [0.5, 0.5, 1])                  # no attributes observed
    np.testing.assert_allclose(sat(hand_graph(table=False)), [0.5, 0.5, 0.5])     # no table to relate to
    got = sat(hand_graph("black", "metal", near_table=False))
    assert got[0] == 0.0 and got[1] < 0.2 and got[2] == 0.0                       # evaluable, inconsistent
    np.testing.assert_allclose(sat(hand_graph("white", available=False)), [0.5, 0.5, 0.5])
    assert 0.5 < sat(hand_graph("beige"))[0] < 1                                  # near colours score high
    obj = query.parse("chair")
    assert float(confirm.source_score(obj, hand_graph("black"), p)) == 1.0        # object goal: accepted


def test_ablations_and_ee_transition():
    qg = query.parse("the white plastic chair next to a table")
    good_vlm, bad_mem = hand_graph("white", "plastic"), hand_graph("black", "metal", near_table=False, n_obs=1)
    s, s_mem, s_vlm = CONFIRM(qg, bad_mem, good_vlm, SearchParams())
    assert float(s_mem) < float(s) < float(s_vlm)                                 # few views: VLM weighs more
    s_only, _, _ = CONFIRM(qg, bad_mem, good_vlm, method_params("without_vlm").search)
    assert float(s_only) == float(s_mem)
    scores = jnp.array([0.7, 0.3, 0.0, 0.0, 0.0], jnp.float32)          # 5 candidate slots, 2 valid
    valid = jnp.array([True, True, False, False, False])
    # 0.7 - 0.3 (1 - η): exploit once the search has progressed far enough, never below τ_confirm without E-E
    early, late = DECIDE(scores, valid, jnp.float32(0.0), SearchParams()), DECIDE(scores, valid, jnp.float32(0.9),
                                                                               SearchParams())
    assert not bool(early["exploit"]) and bool(early["explore"]) and bool(late["exploit"])
    assert not bool(DECIDE(scores, valid, jnp.float32(0.9), method_params("without_ee").search)["exploit"])
    assert bool(DECIDE(jnp.array([0.9, 0.1, 0, 0, 0], jnp.float32), valid, jnp.float32(0.0), SearchParams())["accept"])
    none = DECIDE(scores, jnp.zeros(5, bool), jnp.float32(1.0), SearchParams())
    assert int(none["best"]) == -1 and not bool(none["accept"]) and not bool(none["exploit"])


def test_memory_subgraph_from_scene_graph():
    n = 7
    edges = np.zeros((n, n, 4), bool)
    edges[2, 4, 0] = True                       # 2 on 4
    edges[5, 2, 1] = True                       # 5 near 2
    edges[4, 5, 1] = True                       # 4 near 5 (context-context edge kept)
    edges[1, 3, 1] = True                       # unrelated pair
    valid = np.array([1, 1, 1, 1, 1, 1, 0], bool)
    cat = np.arange(n, dtype=np.int32)
    att = np.arange(n * A, dtype=np.float32).reshape(n, A)
    nobs = np.arange(n, dtype=np.int32) * 2
    g = confirm.memory_subgraph(jnp.int32(2), valid, cat, att, nobs, jnp.asarray(edges), 3)
    np.testing.assert_array_equal(np.asarray(g.category), [2, 4, 5])
    np.testing.assert_array_equal(np.asarray(g.attributes), att[[2, 4, 5]])
    assert float(g.n_obs) == 4.0 and bool(g.available) and not bool(g.overflow)
    e = np.asarray(g.edges)
    assert e[0, 1, 0] and e[2, 0, 1] and e[1, 2, 1] and e.sum() == 3
    g2 = confirm.memory_subgraph(jnp.int32(2), valid, cat, att, nobs, jnp.asarray(edges), 2)
    assert bool(g2.overflow) and np.asarray(g2.category).tolist() == [2, 4]
    g3 = confirm.memory_subgraph(jnp.int32(6), valid, cat, att, nobs, jnp.asarray(edges), 3)
    assert not bool(g3.available) and not np.asarray(g3.valid).any()
    g4 = confirm.memory_subgraph(jnp.int32(-1), valid, cat, att, nobs, jnp.asarray(edges), 3)
    assert not bool(g4.available) and not np.asarray(g4.valid).any()


def test_target_decomposition_adds_the_two_factors():
    post = jnp.array([0.2, 0.6, 0.0])
    rv = jnp.array([True, True, False])
    xi = jnp.array([False, True, False])
    hyp = jnp.array([0.25, 0.75, 0.0])
    got = float(confirm.log_target_posterior(post, xi, rv, hyp, jnp.int32(1)))
    np.testing.assert_allclose(got, np.log(0.8) + np.log(0.6) + np.log(0.75), rtol=1e-5)
    assert np.isfinite(float(confirm.log_target_posterior(post, xi, rv, hyp, jnp.int32(7))))


def test_decision_ignores_non_finite_scores():
    """A NaN S_confirm is not a best score (jnp.argmax would pick it and jnp.max return NaN): that candidate
    is skipped and weighs 0 in the hypothesis; +inf is no score either; a NaN η_search is 0."""
    p = SearchParams()
    scores = np.array([np.nan, 0.6, np.inf, 0.2, 0.1], np.float32)      # 5 slots: DECIDE's one program
    valid = np.array([True, True, True, True, False])
    out = DECIDE(scores, valid, jnp.float32(np.nan), p)
    w = ref.decide(scores.astype(np.float64), valid, float("nan"), float(p.tau_confirm), float(p.beta),
                   float(p.tau_ee), bool(p.use_ee))
    assert int(out["best"]) == w["best"] == 1 and float(out["s_best"]) == pytest.approx(0.6)
    assert np.isfinite(float(out["s_ee"])) and bool(out["exploit"]) == w["exploit"]
    np.testing.assert_allclose(np.asarray(out["hypothesis"]), [0.0, 0.75, 0.0, 0.25, 0.0], atol=1e-6)
    out = DECIDE(np.full(5, np.nan, np.float32), valid, jnp.float32(0.5), p)
    assert int(out["best"]) == -1 and float(out["s_best"]) == 0.0 and not bool(out["accept"])
    assert np.all(np.asarray(out["hypothesis"]) == 0)
    # α and η_search for counts outside their range: NaN / negative counts count 0
    np.testing.assert_array_equal(np.asarray(confirm.alpha(jnp.array([np.nan, -3.0, 0.0]), p)), 0.0)
    assert float(confirm.alpha(jnp.float32(np.inf), p)) == 1.0
    assert float(confirm.search_progress(-5, 3)) == 0.0 and float(confirm.search_progress(7, -1)) == 1.0
    assert float(confirm.search_progress(np.nan, 2.0)) == 0.0


def test_shipped_delta_e_tables_are_the_eager_values():
    """The two ΔE00 tables the kernels read (the lexicon's words, the world's swatches) are shipped for
    today's colours on the CPU under every XLA_FLAGS setting of SHIPPED_FLAGS (the suite runs under one of
    them), and hold `delta_e_eager`'s values (bit for bit on the CPU that wrote them; within the spread of
    XLA's compile settings elsewhere); a palette, backend or setting without a table is computed."""
    from omninav_jax.sim import perception
    from omninav_jax.text import colour

    shipped = colour._shipped()
    assert len(shipped) == 2 * len(colour.SHIPPED_FLAGS)
    for rgb in (colour.palette_rgb(), perception.swatch_rgb()):
        for flags in colour.SHIPPED_FLAGS:
            assert colour.table_key(rgb, "cpu", flags) in shipped, "run python scripts/delta_e_tables.py"
        here = shipped[colour.table_key(rgb)]
        np.testing.assert_allclose(here, colour.delta_e_eager(rgb), rtol=0, atol=2e-3)
        np.testing.assert_array_equal(colour.delta_e_table(rgb), here)
    assert colour.table_key(colour.palette_rgb(), "gpu", "") not in shipped
    other = colour.palette_rgb()[:3] * 0.5
    assert colour.table_key(other) not in shipped
    np.testing.assert_array_equal(colour.delta_e_table(other), colour.delta_e_eager(other))
    ref_de = [[ref.ciede2000(tuple(map(float, a)), tuple(map(float, b))) for b in colour._lab(other)]
              for a in colour._lab(other)]
    np.testing.assert_allclose(colour.delta_e_table(other), ref_de, atol=5e-3)
