"""Simulated perception on synthetic images (no MJX): detection probability against area and distance,
confusion, false positives, masks, captions and their embeddings (one test with the real MiniLM model),
the VLM's local graph in the search factor's schema, and that Detections feed memory.update."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from omninav_jax.types import LocalGraph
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
                             false_positive=jnp.float32(0.0), confusion=jnp.eye(vocabulary.NUM_CATEGORIES),
                             attr_omit=jnp.zeros(4), attr_error=jnp.zeros(4), edge_miss=jnp.float32(0.0),
                             edge_false=jnp.float32(0.0))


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
    patches = [(ids[0], 0, 12, 0, 12, 2.0), (ids[1], 20, 22, 20, 22, 2.0), (ids[2], 12, 24, 0, 12, 5.0)]
    img = image(patches, depth_bg=4.9)
    keys = jax.random.split(jax.random.PRNGKey(1), 400)
    _, raw = jax.vmap(lambda k: PERCEIVE(k, img, p))(keys)
    inst, valid = np.asarray(raw.instance), np.asarray(raw.valid)
    hit = {i: float(np.mean(((inst == i) & valid).any(-1))) for i in ids}
    big_near, small_near, big_far = hit[ids[0]], hit[ids[1]], hit[ids[2]]
    want = functools.partial(ref.detection_probability, p_max=0.95, area_half=12.0, dist_free=2.0, dist_decay=3.0)
    assert abs(big_near - want(144, 2.0)) < 0.06
    assert abs(small_near - want(4, 2.0)) < 0.07
    assert abs(big_far - want(144, 5.0)) < 0.07
    assert big_near > big_far and big_near > small_near


def test_confusion_false_positives_and_attribute_noise():
    mug, book = vocabulary.category_id("mug"), vocabulary.category_id("book")
    table = np.eye(vocabulary.NUM_CATEGORIES, dtype=np.float32)
    table[mug] = 0
    table[mug, book] = 1.0
    obj = next(i for i in range(F, TRUTH.valid.shape[0]) if TRUTH.valid[i])
    truth = TRUTH.replace(category=TRUTH.category.at[obj].set(mug))
    img = image([(obj, 0, 10, 0, 10, 2.0)])
    p = PERFECT.replace(confusion=jnp.asarray(table), false_positive=jnp.float32(1.0),
                        attr_error=jnp.ones(4))
    det, raw = P.perceive(jax.random.PRNGKey(3), img, truth, p, DET, CAP)
    k = int(np.flatnonzero(np.asarray(raw.instance) == obj)[0])
    assert int(det.category[k]) == book
    a = np.asarray(truth.attr[obj])
    rep = np.asarray(det.attributes[k])
    for j, kind in enumerate(P.KINDS):                # every reported word is wrong (error rate 1)
        sl = lexicon.kind_slice(kind)
        if a[j] >= 0:
            assert rep[sl].sum() == 1 and rep[sl][a[j]] == 0
    fp = np.flatnonzero(np.asarray(det.valid) & (np.asarray(raw.instance) < 0))
    assert len(fp) == 1
    m = np.asarray(det.mask[fp[0]])
    assert m.sum() >= 3 and (np.asarray(img.instance)[m] == -1).all()
    # Omission rate 1: no attribute words at all.
    det2, _ = P.perceive(jax.random.PRNGKey(3), img, truth, PERFECT.replace(attr_omit=jnp.ones(4)), DET, CAP)
    assert float(det2.attributes.sum()) == 0


def test_noisy_attribute_rates():
    attr = jnp.tile(jnp.array([[3, 2, 1, 0]]), (4000, 1))
    p = P.PerceptionParams(attr_omit=jnp.array([0.1, 0.0, 0.5, 0.0]), attr_error=jnp.array([0.2, 0.5, 0.0, 0.3]))
    out = np.asarray(P.noisy_attributes(jax.random.PRNGKey(4), attr, p))
    omit = (out == -1).mean(0)
    wrong = ((out != np.asarray(attr)) & (out >= 0)).mean(0) / np.maximum(1 - omit, 1e-9)
    np.testing.assert_allclose(omit, [0.1, 0.0, 0.5, 0.0], atol=0.03)
    np.testing.assert_allclose(wrong, [0.2, 0.5, 0.0, 0.3], atol=0.03)
    assert (out < np.array([len(lexicon.KINDS[k]) for k in P.KINDS])).all()


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_truth_relations_match_reference(seed):
    h, _ = houses.generate(seed)
    t = P.Truth.from_house(jax.tree.map(jnp.asarray, h))
    np.testing.assert_array_equal(np.asarray(t.relations), ref.relations(h))
    assert (np.asarray(t.category)[~np.asarray(t.valid)] == -1).all()


def test_vlm_local_graph_schema_and_relations():
    (o, f), *_ = objects_on_furniture()
    img = image([(f, 10, 24, 0, 20, 2.5), (o, 4, 10, 4, 10, 2.0)])
    vlm = P.SimVLM(max_nodes=4)
    cand = jnp.asarray(np.asarray(img.instance) == o)
    g = jax.jit(vlm)(jax.random.PRNGKey(5), cand, img, TRUTH, PERFECT)
    assert isinstance(g, LocalGraph)
    assert g.category.shape == (4,) and g.attributes.shape == (4, lexicon.NUM_ATTRIBUTES) and g.edges.shape == (4, 4, 4)
    assert bool(g.available) and int(g.category[0]) == int(TRUTH.category[o])
    j = int(np.flatnonzero(np.asarray(g.valid[1:]) & (np.asarray(g.category[1:]) == int(TRUTH.category[f])))[0]) + 1
    assert bool(g.edges[0, j, P.ON]) and bool(g.edges[0, j, P.ABOVE]) and bool(g.edges[j, 0, P.BELOW])
    assert not bool(g.edges[j, 0, P.ON])
    # The search factor scores it: the candidate's true colour and its support satisfy the query fully.
    from omninav_jax.search import confirm, query
    from omninav_jax.search.params import SearchParams
    name = lambda i: vocabulary.CATEGORIES[int(TRUTH.category[i])]
    colour = lexicon.COLOURS[int(TRUTH.attr[o, 0])]
    q = query.build_graph([query.Node(name(o), {"colour": colour}), query.Node(name(f))], [(0, "on", 1)])
    assert float(confirm.source_score(q, g, SearchParams())) == pytest.approx(1.0)
    # Nothing under the mask: not available.
    g0 = vlm(jax.random.PRNGKey(5), jnp.zeros((H, W), bool), img, TRUTH, PERFECT)
    assert not bool(g0.available) and not bool(g0.valid.any())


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
