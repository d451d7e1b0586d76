"""Simulated perception on synthetic images (no MJX): the sensor model's deterministic parts (visibility,
confusion rows, the false positives' category distribution) against the NumPy reference, its random draws
against the same reference over many keys, hypothesis properties, masks, captions and their embeddings
(two tests with the real MiniLM model), and that Detections feed memory.update. The VLM's local graph
and the view-quality error model are tests/sim/test_vlm.py's."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, strategies as st

from omninav_jax.sim import camera, houses, perception as P
from omninav_jax.text import lexicon, vocabulary
from omninav_jax.types import Pose
import stand_ins
from reference import sim_perception as ref

H, W = 24, 32
HOUSE, _ = houses.generate(21)
HJ = jax.tree.map(jnp.asarray, HOUSE)
TRUTH = P.Truth.from_house(HJ)
F = HOUSE.furn_mask.shape[0]
EMBED = 16


def fake_encode(captions):
    return stand_ins.fake_encode(captions, EMBED)   # a 16-d stand-in keeps the table small


TABLE = P.CaptionTable.build(fake_encode)


def image(patches, depth_bg=3.0):
    """An Image with background (instance -1) at depth_bg and rectangles (instance, r0, r1, c0, c1, depth)."""
    depth = np.full((H, W), depth_bg, np.float32)
    inst = np.full((H, W), -1, np.int32)
    for i, r0, r1, c0, c1, dd in patches:
        depth[r0:r1, c0:c1], inst[r0:r1, c0:c1] = dd, i
    cat = np.where(inst >= 0, np.asarray(TRUTH.category)[np.maximum(inst, 0)], -1)
    return camera.Image(depth=jnp.asarray(depth), geom=jnp.asarray(inst), instance=jnp.asarray(inst),
                        category=jnp.asarray(cat), rgb=jnp.zeros((H, W, 3)), pose=Pose.identity(),
                        camera=camera.head_camera(W, H))


def objects_on_furniture():
    """(object instance, its support instance) pairs of the house."""
    om, sup = np.asarray(HOUSE.obj_mask), np.asarray(HOUSE.obj_support)
    return [(F + o, int(sup[o])) for o in np.flatnonzero(om & (sup >= 0))]


DET = P.SimDetector(max_detections=6)
CAP = P.SimCaptioner(TABLE)
PERCEIVE = jax.jit(lambda k, img, prm: P.perceive(k, img, TRUTH, prm, DET, CAP))
PERFECT = P.PerceptionParams(p_max=jnp.float32(1.0), area_half=jnp.float32(1e-6), dist_decay=jnp.float32(1e6),
                             border_weight=jnp.float32(1.0), false_positive=jnp.float32(0.0),
                             confuse_base=jnp.float32(0.0), confuse_extra=jnp.float32(0.0),
                             attr_omit=jnp.zeros(4), attr_omit_extra=jnp.zeros(4), attr_error=jnp.zeros(4),
                             attr_error_extra=jnp.zeros(4), edge_miss=jnp.float32(0.0),
                             edge_miss_extra=jnp.float32(0.0), edge_false=jnp.float32(0.0),
                             edge_false_extra=jnp.float32(0.0))
K = vocabulary.NUM_CATEGORIES


def test_perfect_detector_and_captioner_report_the_truth():
    (o, f), *_ = objects_on_furniture()
    g = next(i for i in range(F) if HOUSE.furn_mask[i] and i != f)
    img = image([(f, 10, 24, 0, 20, 2.5), (o, 4, 10, 4, 10, 2.0), (g, 0, 6, 24, 32, 4.0)])
    det, raw = PERCEIVE(jax.random.PRNGKey(0), img, PERFECT)
    valid = np.asarray(det.valid)
    inst = np.asarray(raw.instance)
    assert (inst[valid] == [f, g, o]).all()                 # all three, largest first (280, 48, 36 px)
    for k in np.flatnonzero(valid):
        np.testing.assert_array_equal(np.asarray(det.mask[k]), np.asarray(img.instance) == inst[k])
        assert det.category[k] == TRUTH.category[inst[k]]
        a = np.asarray(TRUTH.attr[inst[k]])
        words = [lexicon.KINDS[kd][a[j]] for j, kd in enumerate(P.KINDS) if a[j] >= 0]
        text = P.caption_text(int(TRUTH.category[inst[k]]), *[int(x) for x in a])
        np.testing.assert_array_equal(np.asarray(det.attributes[k]), lexicon.caption_attributes(text))
        assert len(words) >= 2
        np.testing.assert_allclose(np.asarray(det.embedding[k]),
                                   fake_encode([P.caption_text(int(TRUTH.category[inst[k]]), int(a[0]), int(a[1]))])[0],
                                   atol=1e-6)
    assert not np.asarray(det.mask)[~valid].any() and (np.asarray(det.embedding)[~valid] == 0).all()


def test_detection_rate_rises_with_area_and_falls_with_distance():
    p = P.PerceptionParams(false_positive=jnp.float32(0.0))
    ids = [i for i in range(F) if HOUSE.furn_mask[i]][:3]
    patches = [(ids[0], 2, 14, 2, 14, 2.0), (ids[1], 20, 22, 20, 22, 2.0), (ids[2], 12, 23, 1, 12, 5.0)]
    img = image(patches, depth_bg=4.9)
    keys = jax.random.split(jax.random.PRNGKey(1), 400)
    _, raw = jax.vmap(lambda k: PERCEIVE(k, img, p))(keys)
    inst, valid = np.asarray(raw.instance), np.asarray(raw.valid)
    hit = {i: float(np.mean(((inst == i) & valid).any(-1))) for i in ids}
    big_near, small_near, big_far = hit[ids[0]], hit[ids[1]], hit[ids[2]]
    want = functools.partial(ref.detection_probability, p_max=0.95, area_half=12.0, dist_free=2.0, dist_decay=3.0)
    assert abs(big_near - want(144, 2.0)) < 0.06
    assert abs(small_near - want(4, 2.0)) < 0.07
    assert abs(big_far - want(121, 5.0)) < 0.07
    assert big_near > big_far and big_near > small_near


def test_confusion_false_positives_and_attribute_noise():
    mug, book = vocabulary.category_id("mug"), vocabulary.category_id("book")
    look = np.zeros((K, K), bool)
    look[mug, book] = look[book, mug] = True
    obj = next(i for i in range(F, TRUTH.valid.shape[0]) if TRUTH.valid[i])
    truth = TRUTH.replace(category=TRUTH.category.at[obj].set(mug))
    img = image([(obj, 0, 10, 0, 10, 2.0)])
    # Every detection confused, all of it onto the look-alike; false positives in every free slot.
    p = PERFECT.replace(lookalike=jnp.asarray(look), confuse_base=jnp.float32(1.0), lookalike_share=jnp.float32(1.0),
                        false_positive=jnp.float32(50.0), attr_error=jnp.ones(4))
    det, raw = P.perceive(jax.random.PRNGKey(3), img, truth, p, DET, CAP)
    k = int(np.flatnonzero(np.asarray(raw.instance) == obj)[0])
    assert int(det.category[k]) == book
    a = np.asarray(truth.attr[obj])
    rep = np.asarray(det.attributes[k])
    crowd = np.asarray(P.colour_confusion(p)[1])
    for j, kind in enumerate(P.KINDS):                # every reported word is wrong (error rate 1; a colour's
        sl = lexicon.kind_slice(kind)                 # is 1 times its crowding, so only where that is >= 1)
        if a[j] >= 0 and (j > 0 or crowd[a[0]] >= 1):
            assert rep[sl].sum() == 1 and rep[sl][a[j]] == 0
    fp = np.flatnonzero(np.asarray(det.valid) & (np.asarray(raw.instance) < 0))
    assert len(fp) >= 2                               # more than one per frame when the rate says so
    for f in fp:
        m = np.asarray(det.mask[f])
        assert m.sum() >= 3 and (np.asarray(img.instance)[m] == -1).all()
    # Omission rate 1: no attribute words at all.
    det2, _ = P.perceive(jax.random.PRNGKey(3), img, truth, PERFECT.replace(attr_omit=jnp.ones(4)), DET, CAP)
    assert float(det2.attributes.sum()) == 0


def test_noisy_attribute_rates():
    """At view quality 1 with no extra rates the base rates hold per kind (the colour's times its
    crowding, `colour_confusion`); the quality-dependent rates are tests/sim/test_vlm.py's."""
    attr = jnp.tile(jnp.array([[3, 2, 1, 0]]), (4000, 1))
    p = P.PerceptionParams(attr_omit=jnp.array([0.1, 0.0, 0.5, 0.0]), attr_error=jnp.array([0.2, 0.5, 0.0, 0.3]),
                           attr_omit_extra=jnp.zeros(4), attr_error_extra=jnp.zeros(4))
    out = np.asarray(P.noisy_attributes(jax.random.PRNGKey(4), attr, jnp.ones(4000), p))
    omit = (out == -1).mean(0)
    wrong = ((out != np.asarray(attr)) & (out >= 0)).mean(0) / np.maximum(1 - omit, 1e-9)
    crowd = float(P.colour_confusion(p)[1][3])
    np.testing.assert_allclose(omit, [0.1, 0.0, 0.5, 0.0], atol=0.03)
    np.testing.assert_allclose(wrong, [0.2 * crowd, 0.5, 0.0, 0.3], atol=0.03)
    assert (out < np.array([len(lexicon.KINDS[k]) for k in P.KINDS])).all()


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_truth_relations_match_reference(seed):
    h, _ = houses.generate(seed)
    t = P.Truth.from_house(jax.tree.map(jnp.asarray, h))
    np.testing.assert_array_equal(np.asarray(t.relations), ref.relations(h))
    assert (np.asarray(t.category)[~np.asarray(t.valid)] == -1).all()


def test_detections_feed_memory_update():
    from omninav_jax.memory import step as mstep
    from omninav_jax.memory.params import MemoryConfig, MemoryParams
    (o, f), *_ = objects_on_furniture()
    img = image([(f, 10, 24, 0, 20, 2.5), (o, 4, 10, 4, 10, 2.0)])
    det, _ = PERCEIVE(jax.random.PRNGKey(0), img, PERFECT)
    cfg = MemoryConfig(max_instances=8, max_points=16, max_voxels=512, max_regions=4, max_new_per_frame=6,
                       embed_dim=EMBED)
    frame = img.frame()
    new, info = mstep.update(mstep.init(cfg), frame, det, jax.random.PRNGKey(1), MemoryParams(), cfg)
    assert int(new.objects.instances.valid.sum()) == 2
    assert (np.asarray(info["assigned"])[np.asarray(det.valid)] >= 0).all()


@pytest.mark.filterwarnings("ignore")
def test_real_sentence_model_caption_table():
    from omninav_jax.text import embedding
    mug, book = vocabulary.category_id("mug"), vocabulary.category_id("book")
    table = P.CaptionTable.build(embedding.encode, categories=[mug, book])
    assert table.embedding.shape[-1] == embedding.EMBED_DIM
    red, blue = lexicon.COLOURS.index("red"), lexicon.COLOURS.index("blue")
    ceramic = lexicon.MATERIALS.index("ceramic")
    e = np.asarray(table.lookup(jnp.array([mug, mug, book]), jnp.array([red, red, blue]), jnp.array([ceramic, -1, -1])))
    want = embedding.encode(["red ceramic mug", "red mug", "blue book"])
    np.testing.assert_allclose(e, want, atol=1e-5)
    assert e[0] @ e[1] > e[0] @ e[2]
    assert float(jnp.abs(table.embedding[vocabulary.category_id("sofa")]).sum()) == 0


# ---- the sensor model against its NumPy reference (tests/reference/sim_perception.py) ----

VIS = jax.jit(lambda img, prm: P.instance_visibility(img, TRUTH.valid.shape[0], prm) + (
    P.border_contact(img, TRUTH.valid.shape[0]),))
CONF = jax.jit(P.confusion_probabilities)
FPDIST = jax.jit(P.false_positive_distribution)


def random_image(rng, n_patches=8):
    """Random overlapping rectangles of valid instances at random depths, holes of invalid depth."""
    ids = np.flatnonzero(np.asarray(TRUTH.valid))
    patches = []
    for k in range(n_patches):
        r0, c0 = (0 if k == 0 else rng.integers(0, H - 1)), rng.integers(0, W - 1)   # one at the top border
        patches.append((int(rng.choice(ids)), r0, r0 + rng.integers(1, 9), c0, c0 + rng.integers(1, 11),
                        float(rng.uniform(0.6, 7.0))))
    img = image(patches, depth_bg=float(rng.uniform(1.0, 6.0)))
    depth = np.asarray(img.depth).copy()
    depth[rng.random((H, W)) < 0.05] = 0.0
    return img.replace(depth=jnp.asarray(depth))


def random_params(rng, **kw):
    f = lambda lo, hi: jnp.float32(rng.uniform(lo, hi))
    base = float(rng.uniform(0, 0.5))
    return P.PerceptionParams(p_max=f(0.5, 1), area_half=f(1, 40), dist_free=f(0, 3), dist_decay=f(0.5, 5),
                              border_weight=f(0.1, 1), confuse_base=jnp.float32(base),
                              confuse_extra=jnp.float32(rng.uniform(0, 1 - base)), lookalike_share=f(0, 1),
                              isolated_factor=f(0, 1), fp_context=f(0, 1), **kw).check()


def test_visibility_matches_reference():
    rng = np.random.default_rng(0)
    n = TRUTH.valid.shape[0]
    for _ in range(6):
        img, p = random_image(rng), random_params(rng)
        area, depth, vis, border = (np.asarray(x) for x in VIS(img, p))
        ra, rd, rb = ref.instance_stats(np.asarray(img.depth), np.asarray(img.instance), n)
        np.testing.assert_array_equal(area, ra)
        np.testing.assert_array_equal(border, rb)
        np.testing.assert_allclose(depth, rd, rtol=1e-5)
        want = [ref.visibility(ra[i], rd[i], rb[i], p) for i in range(n)]
        np.testing.assert_allclose(vis, want, rtol=1e-5, atol=1e-7)
        assert rb.any() and (~rb & (ra > 0)).any()      # both kinds of instance were drawn


def random_lookalikes(rng, density=0.08):
    look = rng.random((K, K)) < density
    look = look | look.T
    np.fill_diagonal(look, False)
    return jnp.asarray(look)


@pytest.mark.parametrize("case", ["default", "random"])
def test_confusion_probabilities_match_reference(case):
    rng = np.random.default_rng(1)
    if case == "default":
        p = P.PerceptionParams()
    else:   # three confusion classes, one of a single category (never confused), random look-alikes
        cls = rng.integers(0, 2, K)
        cls[5] = 2
        look = random_lookalikes(rng).at[5].set(False).at[:, 5].set(False)
        look = look.at[7, 30].set(True).at[30, 7].set(True)          # a look-alike across classes (allowed)
        p = random_params(rng, lookalike=look, confusion_class=jnp.asarray(cls, jnp.int32))
    cats = np.arange(K)
    vis = rng.uniform(0, 1, K).astype(np.float32)
    got = np.asarray(CONF(jnp.asarray(cats), jnp.asarray(vis), p))
    want = np.stack([ref.confusion_row(int(c), 1.0 - float(v), p) for c, v in zip(cats, vis)])
    np.testing.assert_allclose(got, want, atol=1e-6)
    if case == "random":
        assert got[5, 5] == 1.0


def test_false_positive_distribution_matches_reference():
    rng = np.random.default_rng(2)
    n = TRUTH.valid.shape[0]
    for trial in range(5):
        p = random_params(rng, lookalike=random_lookalikes(rng)) if trial else P.PerceptionParams()
        cat = np.asarray(TRUTH.category)
        visible = np.asarray(TRUTH.valid) & (rng.random(n) < (0.0 if trial == 4 else 0.1))
        got = np.asarray(FPDIST(jnp.asarray(cat), jnp.asarray(visible), p))
        want = ref.false_positive_distribution(cat[visible], p)
        np.testing.assert_allclose(got, want, atol=1e-6)
        assert abs(got.sum() - 1) < 1e-5


def _within(freq, prob, n, sigmas=4.0):
    """|freq - prob| within `sigmas` binomial standard errors of n draws (plus 1/n for prob near 0 or 1)."""
    return np.abs(freq - prob) <= sigmas * np.sqrt(prob * (1 - prob) / n) + 1.0 / n


def test_detector_draws_match_reference():
    """Detection and confusion frequencies over 4,000 keys against the reference's probabilities. Each of
    the ~170 compared cells must lie within 4 binomial standard errors (P(outside) ~ 6e-5 a cell, < 1% for
    all of them: a real error of the kernel, not chance, fails this; the keys are fixed, so it is
    deterministic)."""
    mug, chair, tv = (vocabulary.category_id(c) for c in ("mug", "chair", "tv"))
    objs = [i for i in range(F, TRUTH.valid.shape[0]) if TRUTH.valid[i]][:2]
    furn = [i for i in range(F) if HOUSE.furn_mask[i]][:2]
    truth = TRUTH.replace(category=TRUTH.category.at[objs[0]].set(mug).at[objs[1]].set(mug)
                          .at[furn[0]].set(chair).at[furn[1]].set(tv))
    # a small far mug, a mid mug cut by the border, a large near chair, a mid far tv
    patches = [(objs[0], 3, 5, 3, 5, 4.5), (objs[1], 0, 4, 28, 32, 2.5), (furn[0], 10, 22, 2, 14, 1.5),
               (furn[1], 12, 18, 18, 26, 4.0)]
    img = image(patches, depth_bg=5.0)
    p = P.PerceptionParams(false_positive=jnp.float32(0.0), confuse_base=jnp.float32(0.2),
                           confuse_extra=jnp.float32(0.6), isolated_factor=jnp.float32(0.5))
    N = 4000
    det = jax.jit(jax.vmap(lambda k: DET(k, img, truth, p)))
    raw = det(jax.random.split(jax.random.PRNGKey(7), N))
    inst, valid, cat = np.asarray(raw.instance), np.asarray(raw.valid), np.asarray(raw.category)
    n = TRUTH.valid.shape[0]
    ra, rd, rb = ref.instance_stats(np.asarray(img.depth), np.asarray(img.instance), n)
    assert rb[objs[1]] and not rb[objs[0]]
    for i, _, _, _, _, _ in patches:
        v = ref.visibility(ra[i], rd[i], rb[i], p)
        hit = (inst == i) & valid
        assert _within(hit.any(-1).mean(), 0.95 * v, N)
        reported = cat[hit]
        freq = np.bincount(reported, minlength=K) / len(reported)
        want = ref.confusion_row(int(truth.category[i]), 1.0 - v, p)
        assert _within(freq, want, len(reported)).all(), (i, freq, want)
        assert (freq[want == 0] == 0).all()


def test_false_positive_draws_match_reference():
    """The number and categories of false positives over 4,000 keys against the reference (4 standard
    errors, as above; the count is a thinned, truncated Poisson, so its variance is at most the rate)."""
    objs = [i for i in range(F, TRUTH.valid.shape[0]) if TRUTH.valid[i]][:2]
    img = image([(objs[0], 2, 8, 2, 8, 2.0), (objs[1], 14, 20, 20, 30, 3.0)], depth_bg=4.0)
    rate = 1.5
    p = P.PerceptionParams(p_max=jnp.float32(0.0), false_positive=jnp.float32(rate))   # no detections: 6 free slots
    N = 4000
    raw = jax.jit(jax.vmap(lambda k: DET(k, img, TRUTH, p)))(jax.random.split(jax.random.PRNGKey(8), N))
    valid, inst, cat, mask = (np.asarray(x) for x in (raw.valid, raw.instance, raw.category, raw.mask))
    assert (inst[valid] == -1).all()
    assert not (mask & (np.asarray(img.instance) >= 0)[None, None]).any()
    count = valid.sum(-1)
    ok = ref.false_positive_patch_fraction(np.asarray(img.depth), np.asarray(img.instance), 0.2, 3.0)
    want = ref.expected_false_positives(rate, DET.max_detections, ok)
    assert abs(count.mean() - want) <= 4 * np.sqrt(rate / N)
    assert count.max() >= 3                                          # several in a frame
    n = TRUTH.valid.shape[0]
    ra, _, _ = ref.instance_stats(np.asarray(img.depth), np.asarray(img.instance), n)
    vis_cats = np.asarray(TRUTH.category)[np.asarray(TRUTH.valid) & (ra >= 3)]
    dist = ref.false_positive_distribution(vis_cats, p)
    freq = np.bincount(cat[valid], minlength=K) / valid.sum()
    assert _within(freq, dist, int(valid.sum())).all()


# ---- properties ----

_unit = st.floats(0.0, 1.0, allow_nan=False)
_area = st.floats(0.0, 3000.0, allow_nan=False)
_depth = st.floats(0.0, 10.0, allow_nan=False)
VISF = jax.jit(P.visibility)


def _params(base, extra, border, isolated):
    return P.PerceptionParams(confuse_base=jnp.float32(base), confuse_extra=jnp.float32(extra * (1 - base)),
                              border_weight=jnp.float32(max(border, 0.01)), isolated_factor=jnp.float32(isolated))


@given(a1=_area, a2=_area, d1=_depth, d2=_depth, border=st.booleans(), base=_unit, extra=_unit, bw=_unit,
       iso=_unit, c=st.integers(0, K - 1))
def test_detection_and_confusion_are_monotone_probabilities(a1, a2, d1, d2, border, base, extra, bw, iso, c):
    """P(detect) and P(confused) are probabilities; with (a1 <= a2, d1 >= d2) the first is no easier to
    detect and no less confused; each confusion row sums to 1."""
    p = _params(base, extra, bw, iso)
    (a1, a2), (d2, d1) = sorted((a1, a2)), sorted((d1, d2))
    v = np.asarray(VISF(jnp.float32([a1, a2]), jnp.float32([d1, d2]), jnp.bool_([border, border]), p))
    assert ((v >= 0) & (v <= 1)).all() and v[0] <= v[1] + 1e-7
    det = float(p.p_max) * v
    assert ((det >= 0) & (det <= 1)).all()
    rows = np.asarray(CONF(jnp.int32([c, c]), jnp.asarray(v), p))
    assert ((rows >= -1e-7) & (rows <= 1 + 1e-6)).all()
    np.testing.assert_allclose(rows.sum(-1), 1.0, atol=1e-5)
    assert 1 - rows[0, c] >= 1 - rows[1, c] - 1e-6           # harder: confused at least as often
    # a cut instance is no easier than the same uncut one
    cut = np.asarray(VISF(jnp.float32([a1, a1]), jnp.float32([d1, d1]), jnp.bool_([True, False]), p))
    assert cut[0] <= cut[1] + 1e-7


ISOLATED = [i for i in range(K) if not P.lookalike_table()[i].any()]
GROUPED = [i for i in range(K) if P.lookalike_table()[i].any()]


@given(v=_unit, base=_unit, extra=_unit, iso=_unit, i=st.sampled_from(ISOLATED), j=st.sampled_from(GROUPED))
def test_a_category_without_lookalikes_is_confused_less(v, base, extra, iso, i, j):
    p = _params(base, extra, 1.0, iso)
    rows = np.asarray(CONF(jnp.int32([i, j]), jnp.float32([v, v]), p))
    assert 1 - rows[0, i] <= 1 - rows[1, j] + 1e-6
    # and a grouped category's confusions go mostly to its look-alikes
    look = P.lookalike_table()[j]
    assert rows[1, look].sum() >= float(p.lookalike_share) * (1 - rows[1, j]) - 1e-6


@given(ctx=_unit, seed=st.integers(0, 2**31 - 1))
def test_false_positive_distribution_is_a_distribution(ctx, seed):
    rng = np.random.default_rng(seed)
    visible = jnp.asarray(np.asarray(TRUTH.valid) & (rng.random(TRUTH.valid.shape[0]) < 0.2))
    d = np.asarray(FPDIST(TRUTH.category, visible, P.PerceptionParams(fp_context=jnp.float32(ctx))))
    assert (d >= 0).all() and (d <= 1).all() and abs(d.sum() - 1) < 1e-5
    assert d.min() >= (1 - ctx) / K - 1e-7


# ---- the look-alike table and the params' domain ----

def test_lookalike_groups_are_in_the_vocabulary_and_within_a_mobility_class():
    mov = vocabulary.movable_table()
    for names, reason in P.LOOKALIKES:
        ids = [vocabulary.category_id(c) for c in names]
        assert len(ids) >= 2 and len(set(mov[ids])) == 1 and reason, names
    t = P.lookalike_table()
    assert (t == t.T).all() and not t.diagonal().any()
    assert len(ISOLATED) >= 1


@pytest.mark.filterwarnings("ignore")
def test_lookalikes_agree_with_minilm_name_similarity():
    """MiniLM (text.embedding) cosine of "a photo of a <name>": look-alike pairs are closer than the other
    pairs of their mobility class (measured 0.61 against 0.48; 29 of 32 pairs above the class median)."""
    from omninav_jax.text import embedding
    e = embedding.encode([f"a photo of a {c.replace('_', ' ')}" for c in vocabulary.CATEGORIES])
    s = e @ e.T
    mov = vocabulary.movable_table()
    look = P.lookalike_table()
    other = (mov[:, None] == mov[None, :]) & ~look & ~np.eye(K, dtype=bool)
    assert s[look].mean() > s[other].mean() + 0.05
    assert (s[look] > np.median(s[other])).mean() > 0.8


@pytest.mark.parametrize("field,value", [("p_max", 1.5), ("confuse_base", -0.1), ("confuse_extra", 2.0),
                                         ("lookalike_share", 1.2), ("isolated_factor", -1.0), ("fp_context", 2.0),
                                         ("area_half", 0.0), ("dist_decay", -1.0), ("dist_free", -1.0),
                                         ("min_pixels", -1.0), ("false_positive", -0.5), ("border_weight", 0.0),
                                         ("fp_size", 1.5), ("edge_miss", 1.1), ("edge_false", -0.1),
                                         ("edge_miss_extra", -0.1), ("edge_false_extra", 1.5), ("occ_gap", -0.1),
                                         ("occ_weight", 1.5), ("colour_de_scale", 0.0), ("rel_tol", -0.01),
                                         ("rel_tol_px", -1.0), ("near_dist", -0.5), ("hidden_depth", -1.0),
                                         ("top_elevation", 2.0)])
def test_params_check_rejects_out_of_range_values(field, value):
    P.PerceptionParams().check()
    with pytest.raises(ValueError, match=f"PerceptionParams: {field}") as e:
        P.PerceptionParams(**{field: jnp.float32(value)}).check()
    assert "\n" not in str(e.value)


def test_params_check_rejects_bad_tables():
    with pytest.raises(ValueError, match="confuse_base \\+ confuse_extra"):
        P.PerceptionParams(confuse_base=jnp.float32(0.6), confuse_extra=jnp.float32(0.6)).check()
    with pytest.raises(ValueError, match="diagonal"):
        P.PerceptionParams(lookalike=jnp.eye(K, dtype=bool)).check()
    with pytest.raises(ValueError, match="lookalike must be"):
        P.PerceptionParams(lookalike=jnp.zeros((3, 3), bool)).check()
    with pytest.raises(ValueError, match="attr_omit"):
        P.PerceptionParams(attr_omit=jnp.zeros(3)).check()
    with pytest.raises(ValueError, match="attr_error_extra must"):
        P.PerceptionParams(attr_error_extra=jnp.zeros(3)).check()
    with pytest.raises(ValueError, match="attr_error \\+ attr_error_extra"):
        P.PerceptionParams(attr_error=jnp.full(4, 0.6), attr_error_extra=jnp.full(4, 0.6)).check()
    with pytest.raises(ValueError, match="edge_miss \\+ edge_miss_extra"):
        P.PerceptionParams(edge_miss=jnp.float32(0.6), edge_miss_extra=jnp.float32(0.6)).check()
