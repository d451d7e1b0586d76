"""The simulated VLM's and captioner's error model (issue 37): view quality, attribute rates, colour
confusions and relations read from the visible geometry, against the NumPy references
(tests/reference/sim_perception.py) on random inputs, their draws over many keys, hypothesis properties
(rates are probabilities and grow as the view gets worse; colour errors go to near colours; a fully
visible support is read as the world defines it; a hidden one is not), and the VLM's local graph on
analytic box scenes (`analytic.render`: exact depth, as the MJX renderer gives it)."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from omninav_jax import analytic, geometry
from omninav_jax.search import confirm, query
from omninav_jax.search.params import SearchParams
from omninav_jax.sim import camera, perception as P
from omninav_jax.text import lexicon, vocabulary
from reference import sim_perception as ref

K = vocabulary.NUM_CATEGORIES
CAT = vocabulary.category_id
N_COLOURS = len(lexicon.COLOURS)
PERFECT = P.PerceptionParams(
    p_max=jnp.float32(1.0), area_half=jnp.float32(1e-6), dist_decay=jnp.float32(1e6), border_weight=jnp.float32(1.0),
    false_positive=jnp.float32(0.0), confuse_base=jnp.float32(0.0), confuse_extra=jnp.float32(0.0),
    attr_omit=jnp.zeros(4), attr_omit_extra=jnp.zeros(4), attr_error=jnp.zeros(4), attr_error_extra=jnp.zeros(4),
    edge_miss=jnp.float32(0.0), edge_miss_extra=jnp.float32(0.0), edge_false=jnp.float32(0.0),
    edge_false_extra=jnp.float32(0.0))


# ---- analytic box scenes ----

class Scene:
    """Boxes (lo, hi [3]) with an instance id each (-1: a wall), categories and supports of the
    instances; the world's relations of those boxes (the rule of Truth.from_house / houses._assemble)."""

    def __init__(self, boxes, categories, supports, attr=None):
        self.lo = np.array([b[0] for b in boxes], np.float32)
        self.hi = np.array([b[1] for b in boxes], np.float32)
        self.inst = np.array([b[2] for b in boxes], np.int32)
        self.cat = np.array([CAT(c) for c in categories], np.int32)
        self.sup = np.array(supports, np.int32)
        n = len(categories)
        self.furn = ~vocabulary.movable_table()[self.cat]
        attr = np.tile([[3, 2, 1, 0]], (n, 1)) if attr is None else np.asarray(attr)
        self.truth = P.Truth(category=jnp.asarray(self.cat), attr=jnp.asarray(attr, jnp.int32),
                             valid=jnp.ones(n, bool), relations=jnp.asarray(self.relations()))

    def box_of(self, i):
        k = int(np.flatnonzero(self.inst == i)[0])
        return self.lo[k], self.hi[k]

    def relations(self):
        n = len(self.cat)
        rel = np.zeros((n, n, 4), bool)
        for a in range(n):
            if self.sup[a] >= 0:
                rel[a, self.sup[a], 0] = rel[a, self.sup[a], 2] = rel[self.sup[a], a, 3] = True
        for a in range(n):
            for b in range(n):
                if a == b or not (self.furn[a] or self.furn[b]) or self.sup[a] == b or self.sup[b] == a:
                    continue
                (al, ah), (bl, bh) = self.box_of(a), self.box_of(b)
                d = np.maximum(np.maximum(bl[:2] - ah[:2], al[:2] - bh[:2]), 0.0)
                rel[a, b, 1] = np.sqrt((d ** 2).sum()) <= 0.5
        return rel

    def image(self, pose, cam, noise_key=None):
        depth, ids = analytic.render(cam, pose, jnp.asarray(self.lo), jnp.asarray(self.hi),
                                     jnp.ones(len(self.lo), bool))
        inst = jnp.where(ids >= 0, jnp.asarray(self.inst)[jnp.maximum(ids, 0)], -1)
        ok = depth >= cam.min_depth
        if noise_key is not None:
            depth = depth + (0.005 + 0.004 * depth ** 2) * jax.random.normal(noise_key, depth.shape)
        depth = jnp.where(ok, depth, 0.0)
        inst = jnp.where(ok, inst, -1)
        cat = jnp.where(inst >= 0, jnp.asarray(self.cat)[jnp.maximum(inst, 0)], -1)
        return camera.Image(depth=depth, geom=inst, instance=inst, category=cat, rgb=jnp.zeros(depth.shape + (3,)),
                            pose=pose, camera=cam)


def table_scene(tw=1.2, td=0.7, th=0.75, mug_xy=(0.0, 0.0), mug_half=0.05, mug_h=0.12, extra=()):
    """A table centred at the origin, a mug on it (instance 1), a chair beside it (instance 2), a wall
    behind, and `extra` boxes (lo, hi, instance, category, support)."""
    mx, my = mug_xy
    boxes = [((-tw / 2, -td / 2, 0.0), (tw / 2, td / 2, th), 0),
             ((mx - mug_half, my - mug_half, th), (mx + mug_half, my + mug_half, th + mug_h), 1),
             ((tw / 2 + 0.2, -0.25, 0.0), (tw / 2 + 0.7, 0.25, 0.9), 2),
             ((-4.0, td / 2 + 1.5, 0.0), (4.0, td / 2 + 1.6, 2.5), -1)]
    cats, sups = ["table", "mug", "chair"], [-1, 0, -1]
    for lo, hi, i, c, s in extra:
        boxes.append((lo, hi, i))
        cats.append(c)
        sups.append(s)
    return Scene(boxes, cats, sups)


def front_pose(dist, height, yaw_off=0.0, pitch=0.0, target=(0.0, 0.0)):
    """A camera `dist` m in front of `target` (on -y), looking at it (+y), turned by yaw_off."""
    return geometry.camera_pose_from_base(jnp.float32(target[0]), jnp.float32(target[1] - dist),
                                          jnp.float32(math.pi / 2 + yaw_off), jnp.float32(height),
                                          jnp.float32(pitch))


CAM = camera.head_camera(64, 48)


def _read(img, truth, p):
    n = truth.valid.shape[0]
    area, _, vis = P.instance_visibility(img, n, p)
    seen = (area >= p.min_pixels) & truth.valid
    g = P.visible_geometry(img, n, p)
    furn = jnp.asarray(P._FURNITURE)[jnp.clip(truth.category, 0, K - 1)]
    return P.visible_relations(g, seen, furn, img.pose.trans, img.camera.fy, p), seen, g


READ = jax.jit(_read)


# ---- against the references ----

def _random_posed_image(rng, h=24, w=32, n=10):
    depth = rng.uniform(0.6, 6.0, (h, w)).astype(np.float32)
    inst = np.full((h, w), -1, np.int32)
    for _ in range(12):
        r0, c0 = rng.integers(0, h - 1), rng.integers(0, w - 1)
        inst[r0:r0 + rng.integers(1, 9), c0:c0 + rng.integers(1, 11)] = rng.integers(-1, n)
        depth[r0:r0 + 4, c0:c0 + 4] = rng.uniform(0.6, 6.0)
    depth[rng.random((h, w)) < 0.05] = 0.0
    pose = geometry.camera_pose_from_base(*(jnp.float32(v) for v in (rng.uniform(-2, 2), rng.uniform(-2, 2),
                                                                       rng.uniform(-3, 3), rng.uniform(0.3, 1.5),
                                                                       rng.uniform(-0.3, 0.5))))
    cam = camera.head_camera(w, h)
    return camera.Image(depth=jnp.asarray(depth), geom=jnp.asarray(inst), instance=jnp.asarray(inst),
                        category=jnp.asarray(inst), rgb=jnp.zeros((h, w, 3)), pose=pose, camera=cam)


GEOM = jax.jit(P.visible_geometry, static_argnums=1)


def test_occlusion_and_visible_geometry_match_reference():
    rng = np.random.default_rng(0)
    n = 10
    for trial in range(4):
        img = _random_posed_image(rng, n=n)
        p = P.PerceptionParams(occ_gap=jnp.float32(rng.uniform(0.0, 1.0)))
        g = GEOM(img, n, p)
        d, i = np.asarray(img.depth), np.asarray(img.instance)
        np.testing.assert_allclose(np.asarray(g.occlusion), ref.occlusion(d, i, n, float(p.occ_gap)), atol=1e-6)
        cam = img.camera
        lo, hi, cen, reach = ref.visible_geometry(d, i, np.asarray(img.pose.rot, np.float64), np.asarray(img.pose.trans),
                                                  float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy), n)
        seen = np.asarray(g.area) > 0
        assert seen.sum() >= 3 and (np.asarray(g.occlusion) > 0).any()
        for got, want in ((g.lo, lo), (g.hi, hi), (g.centroid, cen)):
            np.testing.assert_allclose(np.asarray(got)[seen], want[seen], atol=2e-5, rtol=1e-5)
        np.testing.assert_allclose(np.asarray(g.reach)[seen], reach[seen], atol=2e-5, rtol=1e-5)
        last = i[-1][d[-1] > 0]
        np.testing.assert_array_equal(np.asarray(g.bottom_cut), np.isin(np.arange(n), last))
        assert np.isinf(np.asarray(g.lo)[~seen]).all()


REL = jax.jit(P.visible_relations)


def test_visible_relations_match_reference():
    """Random visible bounds (many near-misses of every test: tops at one of a few heights, footprints
    close together, the camera above and below tops) against the pair-by-pair reference."""
    rng = np.random.default_rng(1)
    n = 12
    for trial in range(8):
        xy = rng.uniform(-1.5, 1.5, (n, 2))
        ext = rng.uniform(0.05, 1.0, (n, 2))
        z0 = rng.choice([0.0, 0.45, 0.75], n) + rng.normal(0, 0.04, n)
        lo = np.c_[xy, z0].astype(np.float32)
        hi = np.c_[xy + ext, z0 + rng.choice([0.45, 0.75, 0.1], n)].astype(np.float32)
        cen = ((lo + hi) / 2 + rng.normal(0, 0.1, (n, 3))).astype(np.float32)
        depth = rng.uniform(0.6, 5.0, n).astype(np.float32)
        eye = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0.3, 1.0)], np.float32)
        reach = np.hypot(lo[:, 0] - eye[0], lo[:, 1] - eye[1]).astype(np.float32)
        seen = rng.random(n) < 0.9
        furn = rng.random(n) < 0.5
        cut = rng.random(n) < 0.2
        p = P.PerceptionParams(rel_tol=jnp.float32(rng.uniform(0, 0.1)), rel_tol_px=jnp.float32(rng.uniform(0, 3)),
                               near_dist=jnp.float32(rng.uniform(0.2, 0.8)), hidden_depth=jnp.float32(rng.uniform(0, 1.5)),
                               top_elevation=jnp.float32(rng.uniform(0, 0.5)))
        g = P.VisibleGeometry(area=jnp.ones(n), depth=jnp.asarray(depth), border=jnp.zeros(n, bool),
                              occlusion=jnp.zeros(n), lo=jnp.asarray(lo), hi=jnp.asarray(hi), centroid=jnp.asarray(cen),
                              reach=jnp.asarray(reach), bottom_cut=jnp.asarray(cut))
        got = np.asarray(REL(g, jnp.asarray(seen), jnp.asarray(furn), jnp.asarray(eye), jnp.float32(38.8), p))
        want = ref.visible_relations(lo, hi, cen, reach, depth, seen, furn, eye, 38.8, p, cut)
        np.testing.assert_array_equal(got, want)
    assert want[..., 0].any() or got[..., 1].any()


RATES = jax.jit(P.attribute_rates)
COLQ = jax.jit(P.colour_confusion)


def _random_attr_params(rng):
    u = lambda: jnp.asarray(rng.uniform(0, 0.5, 4), jnp.float32)
    return P.PerceptionParams(attr_omit=u(), attr_omit_extra=u(), attr_error=u(), attr_error_extra=u(),
                              colour_de_scale=jnp.float32(rng.uniform(3, 40)), occ_weight=jnp.float32(rng.uniform()))


def test_attribute_rates_and_colour_confusion_match_reference():
    rng = np.random.default_rng(2)
    de = P.swatch_distance()
    for trial in range(4):
        p = _random_attr_params(rng)
        cq, crowd = ref.colour_neighbours(de, float(p.colour_de_scale))
        gq, gcrowd = (np.asarray(x) for x in COLQ(p))
        np.testing.assert_allclose(gq, cq, atol=1e-6)
        np.testing.assert_allclose(gcrowd, crowd, rtol=1e-5)
        attr = np.stack([rng.integers(-1, len(lexicon.KINDS[k]), 50) for k in P.KINDS], -1)
        vis, occ = rng.uniform(0, 1, 50), rng.uniform(0, 1, 50)
        q = np.array([ref.view_quality(v, o, float(p.occ_weight)) for v, o in zip(vis, occ)])
        np.testing.assert_allclose(np.asarray(P.view_quality(jnp.asarray(vis, jnp.float32), jnp.asarray(occ, jnp.float32), p)),
                                   q, atol=1e-6)
        omit, wrong = (np.asarray(x) for x in RATES(jnp.asarray(attr), jnp.asarray(q, jnp.float32), p))
        for i in range(50):
            ro, rw = ref.attribute_rates(attr[i], q[i], p, crowd)
            np.testing.assert_allclose(omit[i], ro, atol=1e-6)
            np.testing.assert_allclose(wrong[i], rw, atol=1e-5)


def test_edge_rates_match_reference():
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.2, 1.2, 40).astype(np.float32)
    p = P.PerceptionParams(edge_miss=jnp.float32(0.1), edge_miss_extra=jnp.float32(0.4), edge_false=jnp.float32(0.05),
                           edge_false_extra=jnp.float32(0.2))
    miss, false = (np.asarray(x) for x in P.edge_rates(jnp.asarray(q), p))
    want = np.array([ref.edge_rates(float(v), p) for v in q])
    np.testing.assert_allclose(miss, want[:, 0], atol=1e-6)
    np.testing.assert_allclose(false, want[:, 1], atol=1e-6)


def _within(freq, prob, n, sigmas=4.0):
    return np.abs(freq - prob) <= sigmas * np.sqrt(prob * (1 - prob) / n) + 1.0 / n


@pytest.mark.parametrize("q", [1.0, 0.5, 0.1])
def test_noisy_attribute_draws_match_reference(q):
    """Reported-word frequencies over 4,000 keys, per kind (white, the most crowded grey, wood, round,
    small), against `reported_word_distribution` (4 binomial standard errors a cell, as test_perception)."""
    p = P.PerceptionParams()
    de = P.swatch_distance()
    cq, crowd = ref.colour_neighbours(de, float(p.colour_de_scale))
    N = 4000
    for colour_word in (lexicon.COLOURS.index("white"), lexicon.COLOURS.index("grey")):
        attr = jnp.tile(jnp.array([[colour_word, 0, 0, 0]]), (N, 1))
        out = np.asarray(jax.jit(P.noisy_attributes)(jax.random.PRNGKey(11), attr, jnp.full(N, q, jnp.float32), p))
        for k, kind in enumerate(P.KINDS):
            nw = len(lexicon.KINDS[kind])
            word = colour_word if k == 0 else 0
            want = ref.reported_word_distribution(word, k, nw, q, p, crowd, cq)
            freq = np.bincount(np.where(out[:, k] < 0, nw, out[:, k]), minlength=nw + 1) / N
            assert _within(freq, want, N).all(), (kind, q, freq.round(3), want.round(3))


# ---- properties ----

_unit = st.floats(0.0, 1.0, allow_nan=False)


@given(q1=_unit, q2=_unit, colour_word=st.integers(-1, N_COLOURS - 1), seed=st.integers(0, 2**31 - 1))
def test_attribute_rates_are_probabilities_falling_with_quality(q1, q2, colour_word, seed):
    p = _random_attr_params(np.random.default_rng(seed))
    (q1, q2) = sorted((q1, q2))
    attr = jnp.array([[colour_word, 1, 2, 0]] * 2)
    omit, wrong = (np.asarray(x) for x in RATES(attr, jnp.float32([q1, q2]), p))
    for r in (omit, wrong):
        assert ((r >= 0) & (r <= 1)).all()
        assert (r[0] >= r[1] - 1e-6).all()                 # the worse view errs at least as often


_area = st.floats(0.0, 3000.0, allow_nan=False)
_depth = st.floats(0.0, 10.0, allow_nan=False)


@given(a1=_area, a2=_area, d1=_depth, d2=_depth, o1=_unit, o2=_unit, border=st.booleans(), w=_unit)
def test_view_quality_is_monotone_in_distance_size_and_occlusion(a1, a2, d1, d2, o1, o2, border, w):
    """Smaller, farther and more occluded: no better view (so no lower attribute / edge error rates)."""
    p = P.PerceptionParams(occ_weight=jnp.float32(w))
    (a1, a2), (d2, d1), (o2, o1) = sorted((a1, a2)), sorted((d1, d2)), sorted((o1, o2))
    vis = P.visibility(jnp.float32([a1, a2]), jnp.float32([d1, d2]), jnp.bool_([border, border]), p)
    q = np.asarray(P.view_quality(vis, jnp.float32([o1, o2]), p))
    assert ((q >= 0) & (q <= 1)).all() and q[0] <= q[1] + 1e-7
    miss, false = (np.asarray(x) for x in P.edge_rates(jnp.asarray(q), P.PerceptionParams()))
    assert ((miss >= 0) & (miss <= 1) & (false >= 0) & (false <= 1)).all()
    assert miss[0] >= miss[1] - 1e-7 and false[0] >= false[1] - 1e-7


@given(scale=st.floats(2.0, 60.0), i=st.integers(0, N_COLOURS - 1), j=st.integers(0, N_COLOURS - 1),
       k=st.integers(0, N_COLOURS - 1))
def test_colour_errors_go_to_nearer_colours(scale, i, j, k):
    q, crowd = (np.asarray(x) for x in COLQ(P.PerceptionParams(colour_de_scale=jnp.float32(scale))))
    de = P.swatch_distance()
    assert q[i, i] == 0 and abs(q[i].sum() - 1) < 1e-5 and abs(crowd.mean() - 1) < 1e-5
    if i not in (j, k) and de[i, j] < de[i, k]:
        assert q[i, j] > q[i, k]


def test_the_vlm_near_gap_is_the_worlds():
    from omninav_jax.sim import houses
    assert float(P.PerceptionParams().near_dist) == houses.HouseConfig().near_dist


def test_colour_errors_of_white_go_mostly_to_beige():
    q, _ = COLQ(P.PerceptionParams())
    white = lexicon.COLOURS.index("white")
    assert int(np.argmax(np.asarray(q)[white])) == lexicon.COLOURS.index("beige")
    assert float(q[white, lexicon.COLOURS.index("black")]) < 0.01


# ---- relations from what the frame shows (analytic scenes) ----

@settings(max_examples=40, deadline=None)
@given(tw=st.floats(0.8, 1.6), td=st.floats(0.5, 0.9), th=st.floats(0.4, 0.85), mx=st.floats(-0.25, 0.25),
       my=st.floats(-0.15, 0.15), dist=st.floats(1.3, 2.6), height=st.floats(0.5, 1.1), yaw=st.floats(-0.15, 0.15),
       noisy=st.booleans())
def test_a_fully_visible_support_is_read_as_the_world_defines_it(tw, td, th, mx, my, dist, height, yaw, noisy):
    """A mug on a table, both in the frame (no border contact) and the mug at least 8 px: the VLM reads
    on / above / below exactly as the world's truth, whether the camera is above or below the top, with
    or without depth noise."""
    s = table_scene(tw, td, th, (mx * tw, my * td))
    img = s.image(front_pose(dist, height, yaw, pitch=0.25 if height > 0.9 else 0.0), CAM,
                  jax.random.PRNGKey(1) if noisy else None)
    rel, seen, g = READ(img, s.truth, P.PerceptionParams())
    area, border = np.asarray(g.area), np.asarray(g.border)
    if area[1] < 8 or border[:2].any() or not np.asarray(seen)[:2].all():
        return
    rel, t = np.asarray(rel), np.asarray(s.truth.relations)
    for pred in (P.ON, P.ABOVE, P.BELOW):
        np.testing.assert_array_equal(rel[:2, :2, pred], t[:2, :2, pred])


def test_the_fully_visible_scene_reproduces_every_relation():
    """Table, mug on it and a chair 0.2 m beside the table, seen whole from 2.5 m: every relation equal
    to the truth (on, above, below; near of chair and table, of mug and chair)."""
    s = table_scene(extra=[((-0.9, -0.1, 0.0), (-0.7, 0.1, 0.5), 3, "nightstand", -1)])
    img = s.image(front_pose(3.0, 0.65, pitch=0.1), CAM)
    rel, seen, g = READ(img, s.truth, P.PerceptionParams())
    assert np.asarray(seen).all() and not np.asarray(g.border).any()
    np.testing.assert_array_equal(np.asarray(rel), np.asarray(s.truth.relations))
    assert np.asarray(s.truth.relations)[..., P.NEAR].sum() >= 4


def test_a_hidden_support_gives_no_on():
    s0 = table_scene(th=0.45)
    # a cabinet between the camera and the table hides the table entirely, the mug stays in view above it
    hide = table_scene(th=0.45, extra=[((-0.8, -0.9, 0.0), (0.8, -0.7, 0.52), 3, "cabinet", -1)])
    pose = front_pose(2.0, 0.65)
    for s, hidden in ((s0, False), (hide, True)):
        rel, seen, _ = READ(s.image(pose, CAM), s.truth, P.PerceptionParams())
        rel, seen = np.asarray(rel), np.asarray(seen)
        assert seen[1]
        assert bool(rel[1, 0, P.ON]) == (not hidden) and bool(rel[0, 1, P.BELOW]) == (not hidden)
        if hidden:    # what the frame shows fits the mug standing on the cabinet's grazed top: read so
            assert bool(rel[1, 3, P.ON]) and not np.asarray(s.truth.relations)[1, 3, P.ON]
    # a cabinet in front hides the vase's bottom 15 cm deep (more than the tolerance), table visible on
    # both sides: the vase's visible bottom floats above the top, no "on" (the pair may read "near")
    low = table_scene(th=0.45, mug_half=0.08, mug_h=0.3, extra=[((-0.3, -0.9, 0.0), (0.3, -0.7, 0.62), 3, "cabinet", -1)])
    rel, seen, g = READ(low.image(front_pose(2.0, 0.65), CAM), low.truth, P.PerceptionParams())
    assert np.asarray(seen)[:2].all() and not bool(rel[1, 0, P.ON])
    assert float(g.lo[1, 2]) - 0.45 > 0.13


def test_an_object_bottom_out_of_the_frame_gives_no_on():
    """Camera 1.2 m high, pitched so that the image's bottom edge cuts a vase at the table's front edge
    (the table top behind it in view): the vase's bottom is not in the frame, so no "on" is reported."""
    s = table_scene(th=0.45, mug_xy=(0.0, -0.2), mug_half=0.08, mug_h=0.3)
    for pitch, cut in ((0.3, False), (0.1, True)):
        rel, seen, g = READ(s.image(front_pose(1.0, 1.2, pitch=pitch), CAM), s.truth, P.PerceptionParams())
        assert np.asarray(seen)[:2].all() and bool(g.bottom_cut[1]) == cut
        assert bool(rel[1, 0, P.ON]) == (not cut)


def test_vlm_local_graph_from_the_visible_geometry():
    """SimVLM on the scene: node 0 the mug under the candidate mask, its support and (near) the chair;
    with the perfect parameters its edges equal the truth on those nodes and satisfy the query; the
    category path is the detector's; nothing under the mask: not available."""
    s = table_scene(mug_xy=(0.35, 0.0))
    img = s.image(front_pose(2.2, 0.65), CAM)
    vlm = P.SimVLM(max_nodes=4)
    cand = jnp.asarray(np.asarray(img.instance) == 1)
    g = jax.jit(vlm)(jax.random.PRNGKey(5), cand, img, s.truth, PERFECT)
    assert g.category.shape == (4,) and g.attributes.shape == (4, lexicon.NUM_ATTRIBUTES) and g.edges.shape == (4, 4, 4)
    assert bool(g.available) and int(g.category[0]) == CAT("mug")
    ids = {int(c): m for m, c in enumerate(np.asarray(g.category)) if np.asarray(g.valid)[m]}
    assert set(ids) == {CAT("mug"), CAT("table"), CAT("chair")}
    t = np.asarray(s.truth.relations)
    inst = {CAT("mug"): 1, CAT("table"): 0, CAT("chair"): 2}
    for a, ma in ids.items():
        for b, mb in ids.items():
            np.testing.assert_array_equal(np.asarray(g.edges[ma, mb]), t[inst[a], inst[b]] & (ma != mb))
    q = query.build_graph([query.Node("mug", {"colour": lexicon.COLOURS[3]}), query.Node("table")], [(0, "on", 1)])
    assert float(confirm.source_score(q, g, SearchParams())) == pytest.approx(1.0)
    g0 = vlm(jax.random.PRNGKey(5), jnp.zeros(cand.shape, bool), img, s.truth, PERFECT)
    assert not bool(g0.available) and not bool(g0.valid.any())


def test_vlm_relation_errors_grow_as_the_view_gets_worse():
    """Residual edge noise at default rates: the on edge of a vase on a low table seen from 1.5 m is kept
    more often than from 3.5 m (over 2,000 keys), each within the binomial band of edge_rates at the
    pair's view quality."""
    s = table_scene(th=0.45, mug_half=0.12, mug_h=0.3)
    p = P.PerceptionParams(confuse_base=jnp.float32(0.0), confuse_extra=jnp.float32(0.0))
    vlm = P.SimVLM(max_nodes=4)
    kept = []
    for dist in (1.5, 3.5):
        img = s.image(front_pose(dist, 0.65), CAM)
        cand = jnp.asarray(np.asarray(img.instance) == 1)
        g = jax.jit(jax.vmap(lambda k: vlm(k, cand, img, s.truth, p)))(jax.random.split(jax.random.PRNGKey(2), 2000))
        m = int(np.flatnonzero(np.asarray(g.category[0]) == CAT("table"))[0])      # no confusion: fixed
        on = np.asarray(g.edges[:, 0, m, P.ON])
        n = s.truth.valid.shape[0]
        area, _, vis = P.instance_visibility(img, n, p)
        qv = np.asarray(P.view_quality(vis, P.occlusion(img, n, p), p))
        miss, _ = ref.edge_rates(min(qv[0], qv[1]), p)
        assert _within(on.mean(), 1 - miss, len(on))
        kept.append(on.mean())
    assert kept[0] > kept[1]
