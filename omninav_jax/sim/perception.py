"""Simulated perception behind small protocols: an open-vocabulary detector, a captioner and a VLM.

All three read a rendered `camera.Image` and the ground truth of the house (`Truth`), and return what a
real model would report, so a real detector / captioner / VLM can replace each (same call, same pytree):

- `Detector`: (key, image, truth, params) -> `RawDetections` (masks, categories, valid; the ground-truth
  instance behind each, -1 for a false positive, for metrics only). `SimDetector`: each visible instance
  (>= min_pixels pixels with valid depth) is detected with probability
      p = p_max * a / (a + area_half) * exp(-max(d - dist_free, 0) / dist_decay)
  (rising with pixel area a, falling with its mean depth d); the largest `max_detections` detections are
  kept; a detected category is drawn from row `true category` of a confusion table; with probability
  false_positive a background patch (a random rectangle of wall / floor pixels) is reported as a
  uniformly drawn category. A mask is the instance's pixels with valid depth.
- `Captioner`: (key, raw, truth, params) -> (embedding [D, E], attribute counts [D, A]). `SimCaptioner`
  reports each ground-truth attribute (colour, material, shape, size) with per-kind probabilities of
  omission and of replacement by another word of its kind, forms the caption
  "[size] [shape] [colour] [material] <category>", takes its lexicon counts
  (`text.lexicon.caption_attributes` of that caption, computed here as one-hots) and looks up the sentence
  embedding of "[colour] [material] <category>" in a `CaptionTable` computed on the host once per
  distinct caption (`text.embedding.encode`, all-MiniLM-L6-v2). Size and shape words enter the counts but
  not the embedding table: keeping them would make the table 21x larger (K x 13 x 10 captions now).
- `VLM`: (key, candidate mask, image, truth, params) -> `types.LocalGraph` (the search factor's
  VLM-subgraph schema): node 0 is the instance under most of the candidate mask's pixels, nodes 1.. the
  visible instances related to it in the ground truth (on / near / above / below), largest first; with
  error rates on categories (the confusion table), attributes (as the captioner) and edges (a true edge
  missed, a false one added). `available` is False when no instance covers min_pixels of the mask.

Instance ids are those of `camera.instance_tables` (furniture slot f -> f, object slot o -> F + o).
"""
from __future__ import annotations

from typing import Callable, Protocol, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from ..text import lexicon, vocabulary
from ..types import PREDICATES, Detections, LocalGraph
from .camera import Image
from .houses import House

KINDS = tuple(lexicon.KINDS)        # colour, material, shape, size
_NK = np.array([len(lexicon.KINDS[k]) for k in KINDS])
_OFF = np.array([lexicon.kind_slice(k).start for k in KINDS])
ON, NEAR, ABOVE, BELOW = (PREDICATES.index(p) for p in ("on", "near", "above", "below"))


def _f32(x):
    return struct.field(default_factory=lambda: jnp.float32(x))


def confusion_table(rate: float = 0.1) -> np.ndarray:
    """[K, K] P(reported | true): 1 - rate on the diagonal, `rate` spread uniformly over the other
    categories of the same mobility class (furniture is mistaken for furniture, objects for objects)."""
    mov = vocabulary.movable_table()
    same = (mov[:, None] == mov[None, :]) & ~np.eye(len(mov), dtype=bool)
    t = rate * same / same.sum(1, keepdims=True)
    return (t + (1 - rate) * np.eye(len(mov))).astype(np.float32)


@struct.dataclass
class PerceptionParams:
    """Defaults are our choice: a detector that reliably sees a 64 x 48 image's large, near things."""

    p_max: Float[Array, ""] = _f32(0.95)
    area_half: Float[Array, ""] = _f32(12.0)          # pixels at which the area factor is 1/2
    dist_free: Float[Array, ""] = _f32(2.0)           # m without distance falloff
    dist_decay: Float[Array, ""] = _f32(3.0)          # m, e-folding of the falloff beyond dist_free
    min_pixels: Float[Array, ""] = _f32(3.0)
    false_positive: Float[Array, ""] = _f32(0.05)     # P(one false positive) per frame
    fp_size: Float[Array, ""] = _f32(0.2)             # false-positive patch side / image side
    confusion: Float[Array, "k k"] = struct.field(default_factory=lambda: jnp.asarray(confusion_table(0.1)))
    # per KINDS (colour, material, shape, size): P(omitted), P(replaced by another word | not omitted)
    attr_omit: Float[Array, "4"] = struct.field(default_factory=lambda: jnp.asarray([0.05, 0.2, 0.3, 0.3], jnp.float32))
    attr_error: Float[Array, "4"] = struct.field(default_factory=lambda: jnp.asarray([0.1, 0.15, 0.15, 0.2], jnp.float32))
    edge_miss: Float[Array, ""] = _f32(0.1)           # VLM: P(a true relation is not reported)
    edge_false: Float[Array, ""] = _f32(0.02)         # VLM: P(a false relation is reported), per pair


@struct.dataclass
class Truth:
    """Per-instance ground truth [N = F + O] of one house: category, attribute word ids per KINDS (-1
    none), valid, and relations [N, N, 4] in PREDICATES order."""

    category: Int[Array, "n"]
    attr: Int[Array, "n 4"]
    valid: Bool[Array, "n"]
    relations: Bool[Array, "n n 4"]

    @classmethod
    def from_house(cls, house: House, present=None) -> "Truth":
        """jnp, unbatched (vmap it). `present` [O] masks removed objects (default: the house's mask)."""
        om = house.obj_mask if present is None else present
        valid = jnp.concatenate([house.furn_mask, om])
        cat = jnp.concatenate([house.furn_category, house.obj_category])
        attr = jnp.stack([jnp.concatenate([getattr(house, f"furn_{k}"), getattr(house, f"obj_{k}")])
                          for k in ("colour", "material", "shape", "size")], -1)
        F, O = house.furn_mask.shape[0], house.obj_mask.shape[0]
        n = F + O
        sup = jnp.concatenate([house.furn_support, jnp.where(house.obj_support >= 0, house.obj_support, -1)])
        on = (sup[:, None] == jnp.arange(n)[None, :]) & (sup[:, None] >= 0)
        near = jnp.zeros((n, n), bool)
        near = near.at[:F, :F].set(house.furn_near).at[F:, :F].set(house.obj_near)
        near = near | near.T
        pair = valid[:, None] & valid[None, :]
        rel = jnp.stack([on, near, on, on.T], -1) & pair[..., None]
        return cls(category=jnp.where(valid, cat, -1), attr=jnp.where(valid[:, None], attr, -1), valid=valid,
                   relations=rel)


@struct.dataclass
class RawDetections:
    mask: Bool[Array, "d h w"]
    category: Int[Array, "d"]
    instance: Int[Array, "d"]         # ground truth behind the detection (-1: false positive / padding)
    valid: Bool[Array, "d"]


class Detector(Protocol):
    def __call__(self, key: jax.Array, image: Image, truth: Truth, params: PerceptionParams) -> RawDetections: ...


class Captioner(Protocol):
    def __call__(self, key: jax.Array, raw: RawDetections, truth: Truth, params: PerceptionParams): ...


class VLM(Protocol):
    def __call__(self, key: jax.Array, candidate: Bool[Array, "h w"], image: Image, truth: Truth,
                 params: PerceptionParams) -> LocalGraph: ...


def instance_stats(image: Image, n: int):
    """(pixel count [n], mean depth [n]) of each instance over pixels with valid depth."""
    inst = jnp.where(image.depth > 0, image.instance, -1).ravel()
    seg = jnp.where(inst >= 0, inst, n)
    area = jax.ops.segment_sum(jnp.ones_like(seg, jnp.float32), seg, n + 1)[:n]
    dsum = jax.ops.segment_sum(image.depth.ravel(), seg, n + 1)[:n]
    return area, dsum / jnp.maximum(area, 1.0)


def _confuse(key, cat, table):
    logits = jnp.log(jnp.maximum(table[jnp.clip(cat, 0, table.shape[0] - 1)], 1e-12))
    return jnp.where(cat >= 0, jax.random.categorical(key, logits), cat).astype(jnp.int32)


@struct.dataclass
class SimDetector:
    max_detections: int = struct.field(pytree_node=False, default=8)

    def __call__(self, key, image: Image, truth: Truth, params: PerceptionParams) -> RawDetections:
        n, D = truth.valid.shape[0], self.max_detections
        h, w = image.depth.shape
        k_det, k_cat, k_fp, k_pos, k_fcat = jax.random.split(key, 5)
        area, depth = instance_stats(image, n)
        p = (params.p_max * area / (area + params.area_half)
             * jnp.exp(-jnp.maximum(depth - params.dist_free, 0.0) / params.dist_decay))
        det = truth.valid & (area >= params.min_pixels) & (jax.random.uniform(k_det, (n,)) < p)
        score, ids = jax.lax.top_k(jnp.where(det, area, -1.0), D)
        valid = score >= 0
        ids = jnp.where(valid, ids, -1)
        good = image.depth > 0
        mask = (image.instance[None] == ids[:, None, None]) & good[None] & valid[:, None, None]
        cat = _confuse(k_cat, jnp.where(valid, truth.category[jnp.maximum(ids, 0)], -1), params.confusion)
        # One false positive in the first free slot: a background rectangle with valid depth.
        free = jnp.argmin(valid)
        hh = jnp.maximum(jnp.round(params.fp_size * h), 1).astype(jnp.int32)
        ww = jnp.maximum(jnp.round(params.fp_size * w), 1).astype(jnp.int32)
        r0 = jax.random.randint(k_pos, (), 0, h)
        c0 = jax.random.randint(jax.random.fold_in(k_pos, 1), (), 0, w)
        rows, cols = jnp.arange(h)[:, None], jnp.arange(w)[None, :]
        rect = (rows >= r0) & (rows < r0 + hh) & (cols >= c0) & (cols < c0 + ww) & good & (image.instance < 0)
        fp = (~valid[free]) & (jax.random.uniform(k_fp) < params.false_positive) & (rect.sum() >= params.min_pixels)
        sel = (jnp.arange(D) == free) & fp
        mask = jnp.where(sel[:, None, None], rect[None], mask)
        cat = jnp.where(sel, jax.random.randint(k_fcat, (), 0, params.confusion.shape[0]), cat)
        return RawDetections(mask=mask, category=cat.astype(jnp.int32), instance=ids.astype(jnp.int32),
                             valid=valid | sel)


def noisy_attributes(key, attr: Int[Array, "... 4"], params: PerceptionParams) -> Int[Array, "... 4"]:
    """Per KINDS: omit (-1) with attr_omit, else replace by a uniform other word with attr_error."""
    k1, k2, k3 = jax.random.split(key, 3)
    nk = jnp.asarray(_NK)
    omit = jax.random.uniform(k1, attr.shape) < params.attr_omit
    wrong = jax.random.uniform(k2, attr.shape) < params.attr_error
    shift = jax.random.randint(k3, attr.shape, 1, 1 << 20) % (nk - 1) + 1
    other = (attr + shift) % nk
    out = jnp.where(wrong, other, attr)
    return jnp.where(omit | (attr < 0), -1, out).astype(jnp.int32)


def attribute_counts(attr: Int[Array, "... 4"]) -> Float[Array, "... a"]:
    """Lexicon count vector [NUM_ATTRIBUTES] of reported word ids (-1 = none)."""
    flat = jnp.where(attr >= 0, attr + jnp.asarray(_OFF), -1)
    return jnp.sum(jax.nn.one_hot(flat, lexicon.NUM_ATTRIBUTES), -2)


def caption_text(category: int, colour: int = -1, material: int = -1, shape: int = -1, size: int = -1) -> str:
    """The caption of reported ids (-1 = none): "[size] [shape] [colour] [material] <category>"."""
    words = [lexicon.SIZES[size] if size >= 0 else "", lexicon.SHAPES[shape] if shape >= 0 else "",
             lexicon.COLOURS[colour] if colour >= 0 else "", lexicon.MATERIALS[material] if material >= 0 else "",
             vocabulary.CATEGORIES[category].replace("_", " ")]
    return " ".join(w for w in words if w)


@struct.dataclass
class CaptionTable:
    """Sentence embeddings of "[colour] [material] <category>" for every (category, colour | none,
    material | none): embedding[k, c + 1, m + 1]. Rows of categories not built are zero."""

    embedding: Float[Array, "k c1 m1 e"]

    @classmethod
    def build(cls, encode: Callable[[list[str]], np.ndarray], categories: Sequence[int] | None = None) -> "CaptionTable":
        """Encode each distinct caption once on the host (e.g. `text.embedding.encode`)."""
        cats = range(vocabulary.NUM_CATEGORIES) if categories is None else categories
        keys = [(k, c, m) for k in cats for c in range(-1, len(lexicon.COLOURS))
                for m in range(-1, len(lexicon.MATERIALS))]
        emb = np.asarray(encode([caption_text(k, c, m) for k, c, m in keys]), np.float32)
        out = np.zeros((vocabulary.NUM_CATEGORIES, len(lexicon.COLOURS) + 1, len(lexicon.MATERIALS) + 1,
                        emb.shape[1]), np.float32)
        for (k, c, m), e in zip(keys, emb):
            out[k, c + 1, m + 1] = e
        return cls(embedding=jnp.asarray(out))

    def lookup(self, category, colour, material):
        k = jnp.clip(category, 0, self.embedding.shape[0] - 1)
        return self.embedding[k, jnp.maximum(colour, -1) + 1, jnp.maximum(material, -1) + 1]


@struct.dataclass
class SimCaptioner:
    table: CaptionTable

    def __call__(self, key, raw: RawDetections, truth: Truth, params: PerceptionParams):
        k_attr, k_fp = jax.random.split(key)
        inst = jnp.maximum(raw.instance, 0)
        gt = jnp.where((raw.instance >= 0)[:, None], truth.attr[inst], -1)
        # False positives get random words (then the same noise).
        rnd = jax.random.randint(k_fp, gt.shape, 0, 1 << 20) % jnp.asarray(_NK)
        gt = jnp.where((raw.instance < 0)[:, None], rnd, gt)
        rep = noisy_attributes(k_attr, gt, params)
        emb = self.table.lookup(raw.category, rep[:, 0], rep[:, 1])
        ok = raw.valid
        return jnp.where(ok[:, None], emb, 0.0), jnp.where(ok[:, None], attribute_counts(rep), 0.0)


def detections(raw: RawDetections, embedding, attributes) -> Detections:
    """The memory's observation pytree."""
    return Detections(mask=raw.mask, category=raw.category, embedding=embedding, attributes=attributes,
                      valid=raw.valid)


@jax.named_scope("perceive")
def perceive(key, image: Image, truth: Truth, params: PerceptionParams, detector: Detector,
             captioner: Captioner):
    """Detector then captioner: (Detections, RawDetections)."""
    k1, k2 = jax.random.split(key)
    raw = detector(k1, image, truth, params)
    emb, att = captioner(k2, raw, truth, params)
    return detections(raw, emb, att), raw


@struct.dataclass
class SimVLM:
    max_nodes: int = struct.field(pytree_node=False, default=6)

    def __call__(self, key, candidate, image: Image, truth: Truth, params: PerceptionParams) -> LocalGraph:
        n, M = truth.valid.shape[0], self.max_nodes
        area, _ = instance_stats(image, n)
        inst = jnp.where(candidate & (image.depth > 0), image.instance, -1).ravel()
        votes = jax.ops.segment_sum(jnp.ones_like(inst, jnp.float32), jnp.where(inst >= 0, inst, n), n + 1)[:n]
        c = jnp.argmax(votes)
        available = (votes[c] >= params.min_pixels) & truth.valid[c]
        rel = truth.relations
        visible = (area >= params.min_pixels) & truth.valid
        linked = (rel[c].any(-1) | rel[:, c].any(-1)) & visible & (jnp.arange(n) != c)
        _, nb = jax.lax.top_k(jnp.where(linked, area, -1.0), M - 1)
        ids = jnp.concatenate([c[None], nb])
        valid = jnp.concatenate([available[None], linked[nb] & available])
        k_cat, k_attr, k_miss, k_false = jax.random.split(key, 4)
        cat = _confuse(k_cat, truth.category[ids], params.confusion)
        att = attribute_counts(noisy_attributes(k_attr, truth.attr[ids], params))
        e = rel[ids][:, ids]
        e = e & (jax.random.uniform(k_miss, e.shape) >= params.edge_miss)
        e = e | (jax.random.uniform(k_false, e.shape) < params.edge_false)
        pair = valid[:, None] & valid[None, :] & ~jnp.eye(M, dtype=bool)
        return LocalGraph(category=jnp.where(valid, cat, -1), attributes=jnp.where(valid[:, None], att, 0.0),
                          valid=valid, edges=e & pair[..., None], n_obs=jnp.float32(0.0), available=available,
                          overflow=jnp.sum(linked) > M - 1)
