"""Simulated perception behind small protocols: an open-vocabulary detector, a captioner and a VLM.

All three read a rendered `camera.Image` and the ground truth of the house (`Truth`), and return what a
real model would report, so a real detector / captioner / VLM can replace each (same call, same pytree):

- `Detector`: (key, image, truth, params) -> `RawDetections` (masks, categories, valid; the ground-truth
  instance behind each, -1 for a false positive, for metrics only). `SimDetector` has the three failure
  modes of an open-vocabulary detector (TIDE's missed, classification and background errors; Bolya et al.
  2020, arXiv:2008.08115), all set by `PerceptionParams`:
  misses: each visible instance (>= min_pixels pixels with valid depth) is detected with probability
      p = p_max * v,   v = a / (a + area_half) * exp(-max(d - dist_free, 0) / dist_decay)
    (v, the visibility, rises with pixel area a and falls with mean depth d; a is weighed by border_weight
    when the instance is cut by the image border). The largest `max_detections` detections are kept.
  confusion: a detected category is reported as another with the rate
      r = min(1, confuse_base + confuse_extra * (1 - v)),
    which grows as the detection gets harder (smaller, farther); lookalike_share of r goes to the
    category's look-alikes (`LOOKALIKES`, a hand-written table), the rest to the other categories of its
    confusion class (furniture for furniture, objects for objects); a category with no look-alike is
    confused at isolated_factor * r (`confusion_probabilities`).
  false positives: a Poisson(false_positive) number of background patches (random rectangles of wall /
    floor pixels) fill free detection slots, each reported as a category in view or a look-alike of one
    (fp_context) or a uniformly drawn category (`false_positive_distribution`).
  A mask is the instance's pixels with valid depth.
- `Captioner`: (key, raw, image, truth, params) -> (embedding [D, E], attribute counts [D, A]).
  `SimCaptioner` reports each ground-truth attribute (colour, material, shape, size) with probabilities of
  omission and of replacement that grow as the detection's view gets worse (`attribute_rates`: the
  quality q of `view_quality`, from pixel area, depth, border cut and occlusion); a wrong colour goes to
  a perceptually near one (`colour_confusion`: ΔE00 between the world's rendered swatches), the other
  kinds to a uniform other word. It forms the caption "[size] [shape] [colour] [material] <category>",
  takes its lexicon counts (`text.lexicon.caption_attributes` of that caption, computed here as one-hots)
  and looks up the sentence embedding of "[colour] [material] <category>" in a `CaptionTable` computed on
  the host once per distinct caption (`text.embedding.encode`, all-MiniLM-L6-v2). Size and shape words
  enter the counts but not the embedding table: keeping them would make the table 21x larger (K x 13 x 10
  captions now).
- `VLM`: (key, candidate mask, image, truth, params) -> `types.LocalGraph` (the search factor's
  VLM-subgraph schema): node 0 is the instance under most of the candidate mask's pixels, nodes 1.. the
  visible instances it relates to in the VLM's reading of the frame (on / near / above / below), largest
  first. The relations are not read from the ground truth: `visible_relations` applies the world's
  predicate rules (`Truth.from_house`, `houses._assemble`) to the geometry the frame shows (each
  instance's visible pixels back-projected with the noisy depth, `visible_geometry`), so a hidden
  support, an object's bottom out of view or behind an edge, or a cut silhouette changes what is
  reported; a residual miss / false-edge noise grows as the worse view of the pair gets worse
  (`edge_rates`). Categories have the detector's confusion (at each node's visibility), attributes the
  captioner's noise (at each node's view quality). `available` is False when no instance covers
  min_pixels of the mask.

Instance ids are those of `camera.instance_tables` (furniture slot f -> f, object slot o -> F + o).
"""
from __future__ import annotations

from typing import Callable, Protocol, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from .. import geometry
from ..text import colour, lexicon, vocabulary
from ..types import PREDICATES, Detections, LocalGraph
from . import house_rules
from .camera import Image
from .houses import House

KINDS = tuple(lexicon.KINDS)        # colour, material, shape, size
_NK = np.array([len(lexicon.KINDS[k]) for k in KINDS])
_OFF = np.array([lexicon.kind_slice(k).start for k in KINDS])
ON, NEAR, ABOVE, BELOW = (PREDICATES.index(p) for p in ("on", "near", "above", "below"))


def _f32(x):
    return struct.field(default_factory=lambda: jnp.float32(x))


# Look-alike groups: categories an open-vocabulary detector mistakes for one another, with the reason.
# Two categories are look-alikes if they share a group; groups stay within a mobility class (furniture,
# objects), as the memory's class-gated association assumes (MemoryParams.assoc_same_class). tv, lamp,
# clock and backpack have no look-alike here. Written by hand (no category similarity exists in the repo;
# MiniLM name embeddings mix co-occurrence, bed ~ nightstand, with likeness); tests check it against MiniLM.
LOOKALIKES: tuple[tuple[tuple[str, ...], str], ...] = (
    (("chair", "armchair", "sofa"), "seats with a back: an armchair is a chair with arms, a sofa a wide one"),
    (("bed", "sofa"), "long upholstered tops at seat height (sofa beds exist)"),
    (("table", "desk", "counter"), "flat work tops at 0.7-0.9 m"),
    (("cabinet", "dresser", "nightstand", "wardrobe"), "boxes with doors or drawers, differing mostly in size"),
    (("shelf", "cabinet"), "a cabinet is a shelf with doors"),
    (("refrigerator", "wardrobe"), "tall boxes with full-height doors"),
    (("stove", "counter"), "a cooktop is a counter run with burners"),
    (("toilet", "sink", "bathtub"), "white glazed basins of the bathroom"),
    (("window", "door"), "framed rectangular openings in a wall"),
    (("mug", "cup"), "a mug is a cup with a handle"),
    (("cup", "bowl"), "open round vessels"),
    (("bowl", "plate"), "round dishes: a plate is a flat bowl"),
    (("bottle", "vase"), "narrow-necked vessels"),
    (("vase", "plant"), "a potted plant stands in a vase-like pot"),
    (("tissue_box", "box"), "a tissue box is a small box"),
    (("book", "box"), "closed rectangular blocks"),
    (("laptop", "keyboard"), "a laptop's lower half is a keyboard"),
    (("phone", "remote"), "small dark hand-held slabs with buttons"),
    (("pillow", "towel", "toy"), "soft fabric shapes: a cushion, a folded towel, a stuffed animal"),
)


def lookalike_table() -> np.ndarray:
    """[K, K] bool: True where two distinct categories share a `LOOKALIKES` group (symmetric)."""
    K = vocabulary.NUM_CATEGORIES
    out = np.zeros((K, K), bool)
    for names, _ in LOOKALIKES:
        ids = [vocabulary.category_id(c) for c in names]
        out[np.ix_(ids, ids)] = True
    np.fill_diagonal(out, False)
    return out


# The flat per-KINDS rates of the previous VLM / captioner (P(omitted), P(wrong | reported)): the new
# rates equal them at view quality 0.5 (PerceptionParams, "Attributes").
_OLD_OMIT = np.array([0.05, 0.2, 0.3, 0.3], np.float32)
_OLD_ERROR = np.array([0.1, 0.15, 0.15, 0.2], np.float32)


def _vec(x):
    return struct.field(default_factory=lambda: jnp.asarray(x, jnp.float32))


def _bool_table(f):
    return struct.field(default_factory=lambda: jnp.asarray(f()))


@struct.dataclass
class PerceptionParams:
    """The sensor model's parameters (our choices, for a 64 x 48 head camera; reasons in
    docs/parameters.md, "PerceptionParams"). Probabilities are per detection unless said otherwise.

    Misses (SimDetector; also the VLM's visibility):
      p_max         0.95  P(detect) of a large, near, uncut instance: even easy objects are missed
                          sometimes (a motion-blurred or badly lit frame).
      area_half     12 px the visible pixel area at which the area factor a / (a + area_half) is 1/2
                          (12 px of 3,072 is a ~3.5 x 3.5 px blob: a 10 cm mug at ~2 m).
      dist_free     2.0 m mean depth up to which distance costs nothing (the head camera's close range).
      dist_decay    3.0 m e-folding length of the falloff beyond dist_free (at 5 m: x0.37).
      min_pixels    3 px  fewer visible pixels are never detected (nor offered to the VLM).
      border_weight 0.5   an instance touching the image border counts with this fraction of its pixels
                          in the visibility: a cut-off silhouette shows less of its shape than its pixel
                          count says (KITTI grades truncated objects as harder).
    Confusion (SimDetector, SimVLM):
      confuse_base  0.05  the confusion rate of the easiest detection (visibility 1).
      confuse_extra 0.25  added at visibility 0: rate = min(1, base + extra * (1 - visibility)), 0.30
                          for the hardest, as classification error grows for small, far objects.
      lookalike_share 0.8 share of a confusion that goes to the category's look-alikes (LOOKALIKES);
                          the rest is spread over the other categories of its confusion class.
      isolated_factor 0.25 rate multiplier of a category without look-alikes (tv, lamp, clock, backpack):
                          a distinctive thing is mistaken less often.
      lookalike     [K, K] bool look-alike pairs (lookalike_table(); the diagonal must be False).
      confusion_class [K] int  categories are confused only within their class (default: mobility,
                          vocabulary.movable_table(): furniture for furniture, objects for objects).
    False positives (SimDetector):
      false_positive 0.05 mean number of background false positives per frame (Poisson; those beyond the
                          free detection slots, or on a patch of fewer than min_pixels background pixels,
                          are dropped): about one frame in twenty reports a wall or floor patch.
      fp_size       0.2   a false positive's rectangle side / image side.
      fp_context    0.8   P(a false positive's category is one in view or a look-alike of one): a
                          detector hallucinates what the scene suggests; otherwise uniform over K.
    View quality (SimCaptioner, SimVLM): q = visibility * (1 - occ_weight * occlusion) in [0, 1]
      (`view_quality`), where occlusion is the fraction of an instance's outline pixels whose neighbour
      of another id is nearer by more than occ_gap (`occlusion`): an occluding contour.
      occ_gap       0.2 m  depth step that makes a neighbour an occluder: 2 sigma of the depth noise at
                          5 m (std 0.105 m). A supporting top seen at a grazing angle steps by more
                          between pixel rows, so it reads as an occluder of a small thing on it (a
                          known artefact: a 4 px mug at 3 m has occlusion 0.5).
      occ_weight    0.5   a fully occluded outline halves q: the hidden pixels already left the area, so
                          this term is only what a cut outline misleads (shape, size, the colour of the
                          visible part).
    Attributes (SimCaptioner, SimVLM; `attribute_rates`), per KINDS (colour, material, shape, size):
      P(omitted) = clip(attr_omit + attr_omit_extra * (1 - q), 0, 1), P(wrong | not omitted) = clip(
      (attr_error + attr_error_extra * (1 - q)) * crowd, 0, 1) (crowd: 1 for other kinds; for colour the
      true colour's `colour_confusion` crowding, mean 1 over the palette).
      attr_omit [4] = (0.017, 0.067, 0.1, 0.1), attr_error [4] = (0.033, 0.05, 0.05, 0.067): the rates
                          of the best view (q = 1), a third of the old flat rates (a VLM reads a near,
                          large, whole object well).
      attr_omit_extra [4] = (0.067, 0.267, 0.4, 0.4), attr_error_extra [4] = (0.133, 0.2, 0.2, 0.267):
                          added at q = 0, so that the median candidate view (q = 0.5; 0.43 measured on
                          InstanceNav-like frames at 1-3.5 m) has the old flat rates (0.05, 0.2, 0.3,
                          0.3) / (0.1, 0.15, 0.15, 0.2) and the worst 5/3 of them; colour is read best,
                          shape and size (which need the whole outline and the scale) worst.
      colour_de_scale 15  ΔE00: a wrong colour is swatch j with P ∝ exp(-ΔE00(i, j) / colour_de_scale)
                          over the world's rendered swatches (house_rules.SRGB): white is misread as
                          beige (ΔE 17) 2.4x as often as pink (ΔE 30), ~100x as often as black (ΔE 88):
                          colour-naming errors fall between neighbouring names.
    Relations (SimVLM; `visible_relations`, `edge_rates`):
      rel_tol       0.05 m, rel_tol_px 1.5 px  tolerance of the "on" tests (bottom on top, centroid over
                          the footprint): rel_tol + rel_tol_px * (mean depth / fy) of the farther of
                          the two, since pixel centres sample an edge up to a pixel inside it (1.5 px:
                          0.12 m at 3 m). Chosen on analytic frames of generated houses (docs).
      near_dist     0.5 m the world's "near" gap (HouseConfig.near_dist), applied to visible footprints.
      hidden_depth  1.0 m how far a support's top may reach behind its visible front when the camera is
                          below that top or grazes it: the deepest furniture top is ~1 m.
      top_elevation 0.17 rad (10 deg)  a top seen from less than this elevation is grazed: at 10 deg a
                          0.5 m deep top at 1 m spans ~3 pixel rows of the 64 x 48 head camera, so its
                          visible far edge is not its true one.
      edge_miss 0.02, edge_miss_extra 0.1  P(a derived relation is not reported) = edge_miss +
                          edge_miss_extra * (1 - min(q_a, q_b)): a residual slip beyond the geometry.
      edge_false 0.0, edge_false_extra 0.01  P(a relation that the geometry does not give is reported),
                          per pair and predicate, = edge_false + edge_false_extra * (1 - min(q_a, q_b)):
                          a hallucinated edge, mostly between badly seen instances.
    """

    p_max: Float[Array, ""] = _f32(0.95)
    area_half: Float[Array, ""] = _f32(12.0)
    dist_free: Float[Array, ""] = _f32(2.0)
    dist_decay: Float[Array, ""] = _f32(3.0)
    min_pixels: Float[Array, ""] = _f32(3.0)
    border_weight: Float[Array, ""] = _f32(0.5)
    confuse_base: Float[Array, ""] = _f32(0.05)
    confuse_extra: Float[Array, ""] = _f32(0.25)
    lookalike_share: Float[Array, ""] = _f32(0.8)
    isolated_factor: Float[Array, ""] = _f32(0.25)
    lookalike: Bool[Array, "k k"] = _bool_table(lookalike_table)
    confusion_class: Int[Array, "k"] = struct.field(
        default_factory=lambda: jnp.asarray(vocabulary.movable_table().astype(np.int32)))
    false_positive: Float[Array, ""] = _f32(0.05)
    fp_size: Float[Array, ""] = _f32(0.2)
    fp_context: Float[Array, ""] = _f32(0.8)
    occ_gap: Float[Array, ""] = _f32(0.2)
    occ_weight: Float[Array, ""] = _f32(0.5)
    attr_omit: Float[Array, "4"] = _vec(_OLD_OMIT / 3)
    attr_omit_extra: Float[Array, "4"] = _vec(_OLD_OMIT * 4 / 3)
    attr_error: Float[Array, "4"] = _vec(_OLD_ERROR / 3)
    attr_error_extra: Float[Array, "4"] = _vec(_OLD_ERROR * 4 / 3)
    colour_de_scale: Float[Array, ""] = _f32(15.0)
    rel_tol: Float[Array, ""] = _f32(0.05)
    rel_tol_px: Float[Array, ""] = _f32(1.5)
    near_dist: Float[Array, ""] = _f32(0.5)
    hidden_depth: Float[Array, ""] = _f32(1.0)
    top_elevation: Float[Array, ""] = _f32(0.17)
    edge_miss: Float[Array, ""] = _f32(0.02)
    edge_miss_extra: Float[Array, ""] = _f32(0.1)
    edge_false: Float[Array, ""] = _f32(0.0)
    edge_false_extra: Float[Array, ""] = _f32(0.01)

    def check(self) -> "PerceptionParams":
        """Raise a one-line error for values outside their domain (concrete, unbatched params)."""
        v = {k: np.asarray(getattr(self, k)) for k in self.__dataclass_fields__}

        def need(cond, msg):
            if not np.all(cond):
                raise ValueError(f"PerceptionParams: {msg}")
        for k in ("p_max", "confuse_base", "confuse_extra", "lookalike_share", "isolated_factor", "fp_context",
                  "occ_weight", "attr_omit", "attr_omit_extra", "attr_error", "attr_error_extra", "edge_miss",
                  "edge_miss_extra", "edge_false", "edge_false_extra"):
            need((v[k] >= 0) & (v[k] <= 1), f"{k} must be in [0, 1]")
        need(v["confuse_base"] + v["confuse_extra"] <= 1, "confuse_base + confuse_extra must be <= 1")
        for k in ("attr_omit", "attr_omit_extra", "attr_error", "attr_error_extra"):
            need(v[k].shape == (len(KINDS),), f"{k} must have one value per KINDS ({len(KINDS)})")
        for a, b in (("attr_omit", "attr_omit_extra"), ("attr_error", "attr_error_extra"),
                     ("edge_miss", "edge_miss_extra"), ("edge_false", "edge_false_extra")):
            need(v[a] + v[b] <= 1, f"{a} + {b} must be <= 1 (a probability at view quality 0)")
        for k in ("area_half", "dist_decay", "colour_de_scale"):
            need(v[k] > 0, f"{k} must be > 0")
        for k in ("dist_free", "min_pixels", "false_positive", "occ_gap", "rel_tol", "rel_tol_px", "near_dist",
                  "hidden_depth"):
            need(v[k] >= 0, f"{k} must be >= 0")
        need((v["top_elevation"] >= 0) & (v["top_elevation"] < np.pi / 2), "top_elevation must be in [0, pi/2)")
        for k in ("border_weight", "fp_size"):
            need((v[k] > 0) & (v[k] <= 1), f"{k} must be in (0, 1]")
        K = v["confusion_class"].shape[-1] if v["confusion_class"].ndim else 0
        need(v["confusion_class"].ndim == 1, "confusion_class must be [K]")
        need(v["lookalike"].shape == (K, K), f"lookalike must be [K, K] = [{K}, {K}]")
        need(~np.diagonal(v["lookalike"]), "lookalike's diagonal must be False (a category is not its own look-alike)")
        return self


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
    # more instances were detected than the D slots hold (the smallest were left out)
    overflow: Bool[Array, ""] = struct.field(default_factory=lambda: jnp.bool_(False))


class Detector(Protocol):
    def __call__(self, key: jax.Array, image: Image, truth: Truth, params: PerceptionParams) -> RawDetections: ...


class Captioner(Protocol):
    def __call__(self, key: jax.Array, raw: RawDetections, image: Image, truth: Truth,
                 params: PerceptionParams): ...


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


def border_contact(image: Image, n: int) -> Bool[Array, "n"]:
    """[n] True for instances with a valid-depth pixel on the image's outermost rows or columns."""
    h, w = image.depth.shape
    rows, cols = jnp.arange(h)[:, None], jnp.arange(w)[None, :]
    edge = (rows == 0) | (rows == h - 1) | (cols == 0) | (cols == w - 1)
    inst = jnp.where((image.depth > 0) & edge, image.instance, -1).ravel()
    seg = jnp.where(inst >= 0, inst, n)
    return jax.ops.segment_sum(jnp.ones_like(seg, jnp.float32), seg, n + 1)[:n] > 0


def visibility(area, depth, border, params: PerceptionParams):
    """a / (a + area_half) * exp(-max(d - dist_free, 0) / dist_decay) in [0, 1), with the area of an
    instance cut by the image border weighed by border_weight: P(detect) = p_max * visibility, and
    1 - visibility is the hardness the confusion rate grows with."""
    a = area * jnp.where(border, params.border_weight, 1.0)
    return a / (a + params.area_half) * jnp.exp(-jnp.maximum(depth - params.dist_free, 0.0) / params.dist_decay)


def instance_visibility(image: Image, n: int, params: PerceptionParams):
    """(pixel count [n], mean depth [n], visibility [n]) of each instance of an image."""
    area, depth = instance_stats(image, n)
    return area, depth, visibility(area, depth, border_contact(image, n), params)


def occlusion(image: Image, n: int, params: PerceptionParams) -> Float[Array, "n"]:
    """[n] in [0, 1]: the fraction of each instance's outline pixels (valid-depth pixels with a 4-neighbour
    of another id inside the image) that have such a neighbour with valid depth nearer by more than
    occ_gap, i.e. that lie on an occluding contour of something in front. 0 without an outline.

    Why: the instance image holds only visible pixels, so the area already counts what is hidden; this is
    the image's cue that the outline is not the object's own (a cut shape misleads shape and size)."""
    h, w = image.depth.shape
    inst, d = image.instance, image.depth
    own = (inst >= 0) & (d > 0)
    pi = jnp.pad(inst, 1, constant_values=-3)          # -3: outside the image (no outline there)
    pd = jnp.pad(d, 1)
    outline = jnp.zeros((h, w), bool)
    occluded = jnp.zeros((h, w), bool)
    for r, c in ((0, 1), (2, 1), (1, 0), (1, 2)):
        ni, nd = pi[r:r + h, c:c + w], pd[r:r + h, c:c + w]
        other = (ni != inst) & (ni != -3)
        outline = outline | other
        occluded = occluded | (other & (nd > 0) & (nd < d - params.occ_gap))
    seg = jnp.where(own, inst, n).ravel()
    n_out = jax.ops.segment_sum((outline & own).ravel().astype(jnp.float32), seg, n + 1)[:n]
    n_occ = jax.ops.segment_sum((occluded & own).ravel().astype(jnp.float32), seg, n + 1)[:n]
    return n_occ / jnp.maximum(n_out, 1.0)


def view_quality(vis, occ, params: PerceptionParams):
    """q = visibility * (1 - occ_weight * occlusion) in [0, 1]: how well a captioner / VLM sees an instance
    (1 - q is the hardness its attribute and relation errors grow with). Shapes broadcast."""
    return jnp.clip(vis * (1.0 - params.occ_weight * occ), 0.0, 1.0)


def swatch_distance() -> np.ndarray:
    """[C, C] ΔE00 between the world's rendered colour swatches (house_rules.SRGB, in lexicon.COLOURS
    order): what a model reading the image confuses is how the colours look in it."""
    return colour.delta_e_table(swatch_rgb())


def swatch_rgb() -> np.ndarray:
    """[C, 3] sRGB in [0, 1] of the world's rendered colour swatches (house_rules.SRGB), lexicon.COLOURS order."""
    return np.array([house_rules.SRGB[c] for c in lexicon.COLOURS], np.float32)


def colour_confusion(params: PerceptionParams):
    """(q [C, C], crowd [C]) of colour errors: q[i, j] = P(reported j | a wrong report of true colour i) ∝
    exp(-ΔE00(i, j) / colour_de_scale) for j != i (zero diagonal, rows sum to 1), and crowd[i] = s_i /
    mean(s), s_i = Σ_{j != i} exp(-ΔE00(i, j) / colour_de_scale): a colour with near neighbours (grey) is
    misread more often, one standing apart less; the mean over the palette is 1, so the palette-average
    rate is attr_error's."""
    de = jnp.asarray(swatch_distance())
    C = de.shape[0]
    wgt = jnp.exp(-de / params.colour_de_scale) * (1.0 - jnp.eye(C))
    tot = jnp.sum(wgt, 1)
    return wgt / tot[:, None], tot / jnp.mean(tot)


def attribute_rates(attr: Int[Array, "... 4"], quality, params: PerceptionParams):
    """(P(omitted) [..., 4], P(wrong | reported) [..., 4]) per KINDS at view quality `quality` [...]:
    omit = clip(attr_omit + attr_omit_extra (1 - q)), wrong = clip((attr_error + attr_error_extra (1 - q))
    * crowd), crowd the true colour's `colour_confusion` crowding for the colour kind, 1 for the others.
    Both are non-increasing in q, so they grow with distance, small pixel area, a border cut and
    occlusion (through `visibility` and `view_quality`)."""
    h = (1.0 - jnp.asarray(quality, jnp.float32))[..., None]
    omit = jnp.clip(params.attr_omit + params.attr_omit_extra * h, 0.0, 1.0)
    _, crowd = colour_confusion(params)
    c = jnp.clip(attr[..., 0], 0, crowd.shape[0] - 1)
    scale = jnp.concatenate([jnp.where(attr[..., :1] >= 0, crowd[c][..., None], 1.0),
                             jnp.ones(attr.shape[:-1] + (len(KINDS) - 1,))], -1)
    wrong = jnp.clip((params.attr_error + params.attr_error_extra * h) * scale, 0.0, 1.0)
    return omit, wrong


@struct.dataclass
class VisibleGeometry:
    """What one frame shows of each instance [n] (world frame, z up): pixel count and mean depth over
    valid-depth pixels, border contact, `occlusion`, and the axis-aligned bounds lo / hi [n, 3] and
    centroid [n, 3] of its visible pixels back-projected with the (noisy) depth, and reach [n], the
    horizontal distance from the camera of its nearest visible pixel, and bottom_cut [n], whether it has a
    valid-depth pixel on the image's bottom row (its bottom may be out of the frame); bounds of an instance
    without pixels are +inf / -inf, its reach +inf."""

    area: Float[Array, "n"]
    depth: Float[Array, "n"]
    border: Bool[Array, "n"]
    occlusion: Float[Array, "n"]
    lo: Float[Array, "n 3"]
    hi: Float[Array, "n 3"]
    centroid: Float[Array, "n 3"]
    reach: Float[Array, "n"]
    bottom_cut: Bool[Array, "n"]


def visible_geometry(image: Image, n: int, params: PerceptionParams) -> VisibleGeometry:
    """Per-instance statistics and visible point bounds of an image (`VisibleGeometry`)."""
    area, depth = instance_stats(image, n)
    pts = geometry.transform(image.pose, geometry.backproject(image.camera, image.depth)).reshape(-1, 3)
    own = ((image.instance >= 0) & (image.depth > 0)).ravel()
    seg = jnp.where(own, image.instance.ravel(), n)
    lo = jax.ops.segment_min(jnp.where(own[:, None], pts, jnp.inf), seg, n + 1)[:n]
    hi = jax.ops.segment_max(jnp.where(own[:, None], pts, -jnp.inf), seg, n + 1)[:n]
    cen = jax.ops.segment_sum(jnp.where(own[:, None], pts, 0.0), seg, n + 1)[:n] / jnp.maximum(area, 1.0)[:, None]
    flat = jnp.sqrt(jnp.sum((pts[:, :2] - image.pose.trans[:2]) ** 2, -1))
    reach = jax.ops.segment_min(jnp.where(own, flat, jnp.inf), seg, n + 1)[:n]
    last = jnp.where(image.depth[-1] > 0, image.instance[-1], -1)
    cut = jax.ops.segment_sum(jnp.ones_like(last, jnp.float32), jnp.where(last >= 0, last, n), n + 1)[:n] > 0
    return VisibleGeometry(area=area, depth=depth, border=border_contact(image, n),
                           occlusion=occlusion(image, n, params), lo=lo, hi=hi, centroid=cen, reach=reach,
                           bottom_cut=cut)


def visible_relations(g: VisibleGeometry, seen: Bool[Array, "n"], furniture: Bool[Array, "n"], eye,
                      fy, params: PerceptionParams) -> Bool[Array, "n n 4"]:
    """[n, n, 4] relations in PREDICATES order that the world's rules give on the geometry the frame
    shows (`seen` [n]: instances with at least min_pixels; `furniture` [n]: the mobility class of each
    instance's category; `eye` [3]: the camera centre; `fy`: its focal length in pixels).

    The world (`Truth.from_house`, `houses._assemble`) defines: on(a, b) iff b is the furniture a stands
    on (a's bottom on b's top, a's footprint inside b's); above = on, below = on transposed; near(a, b)
    iff the footprint gap <= near_dist, a or b furniture (never two objects), not a support pair, same
    room. From the visible bounds, with tol_ab = rel_tol + rel_tol_px * max(depth_a, depth_b) / fy:
      on(a, b): b furniture, a's bottom in the frame (a not on the image's bottom row: else uncertain,
        not reported); a's visible bottom lo_z(a) within tol_ab of b's visible top hi_z(b), or, when the
        camera sees that top from below or from less than top_elevation above (at b's reach), up to the
        sight line over b's nearest visible
        point (height eye_z + (hi_z(b) - eye_z) r_a / reach_b at a's horizontal range r_a: b's front
        edge hides a's bottom below it) plus tol_ab; a's visible centroid inside b's visible footprint
        grown by tol_ab and, with the top unseen or grazed, by hidden_depth away from the camera along each axis
        the camera lies outside of; of several such b, the one with the smallest excess over the
        allowed band (a thing has one support).
      near(a, b): gap of the visible footprints <= near_dist (no tolerance: visible bounds lie inside
        the true box, so partial views only widen the gap, and depth noise, which widens the bounds,
        roughly offsets the pixel sampling), a or b furniture, a != b, neither on the other.
    Not reproducible from pixels, so not applied: the "same room" condition of near (a wall between two
    things within near_dist, both seen through a door, is reported near). Partial views are where this
    differs from the truth: visible bounds lie inside the true box, so a hidden back or a cut silhouette
    widens the gap (near missed; tall furniture whose top is above the camera shows only its front), a
    bottom hidden behind a nearer thing or out of the frame lifts lo_z (on missed, and the pair then
    reads near), an occluded top edge lowers hi_z (on missed); depth noise moves all bounds.
    Chosen on analytic frames of generated houses (docs/parameters.md, PerceptionParams, relations)."""
    n = seen.shape[0]
    pix = jnp.where(seen, g.depth, 0.0) / fy
    tol = params.rel_tol + params.rel_tol_px * jnp.maximum(pix[:, None], pix[None, :])        # [n, n]
    pair = seen[:, None] & seen[None, :] & ~jnp.eye(n, dtype=bool)
    lo = jnp.where(seen[:, None], g.lo, 0.0)
    hi = jnp.where(seen[:, None], g.hi, 0.0)
    # on: a's bottom at b's top (or hidden behind b's front edge), a's centroid over b's footprint
    top = hi[:, 2]
    # [n] (as b): b's top is unseen (the camera below it) or seen at a grazing elevation (foreshortened to
    # a few rows, its far part unresolved)
    below = eye[2] - top < jnp.tan(params.top_elevation) * g.reach
    ra = jnp.sqrt(jnp.sum((g.centroid[:, :2] - eye[:2]) ** 2, -1))
    sight = eye[2] + (top[None, :] - eye[2]) * ra[:, None] / jnp.maximum(g.reach[None, :], 1e-3)
    lift = jnp.where(below[None, :], jnp.maximum(sight - top[None, :], 0.0), 0.0)
    dz = lo[:, None, 2] - top[None, :]
    excess = jnp.maximum(jnp.maximum(-dz, dz - lift), 0.0)
    ext = jnp.where(below, params.hidden_depth, 0.0)[:, None]
    blo = lo[:, :2] - ext * (eye[None, :2] > hi[:, :2])         # the camera beyond hi: the top runs to lower
    bhi = hi[:, :2] + ext * (eye[None, :2] < lo[:, :2])
    c = g.centroid[:, None, :2]
    inside = jnp.all((c >= blo[None] - tol[..., None]) & (c <= bhi[None] + tol[..., None]), -1)
    cand = pair & furniture[None, :] & ~g.bottom_cut[:, None] & (excess <= tol) & inside
    best = jnp.argmin(jnp.where(cand, excess + 1e-3 * jnp.abs(dz), jnp.inf), 1)
    on = cand & (jnp.arange(n)[None, :] == best[:, None])
    # near: visible footprint gap
    d = jnp.maximum(jnp.maximum(lo[None, :, :2] - hi[:, None, :2], lo[:, None, :2] - hi[None, :, :2]), 0.0)
    gap = jnp.sqrt(jnp.sum(d * d, -1))
    near = (pair & (furniture[:, None] | furniture[None, :]) & (gap <= params.near_dist)
            & ~on & ~on.T)
    return jnp.stack([on, near, on, on.T], -1)


def edge_rates(quality_pair, params: PerceptionParams):
    """(P(a derived relation is not reported), P(an underived one is reported)) at the pair's view quality
    min(q_a, q_b): edge_miss + edge_miss_extra (1 - q), edge_false + edge_false_extra (1 - q), in [0, 1]:
    the residual slips of a VLM beyond what the geometry decides, more for a badly seen pair."""
    h = 1.0 - jnp.clip(quality_pair, 0.0, 1.0)
    return (jnp.clip(params.edge_miss + params.edge_miss_extra * h, 0.0, 1.0),
            jnp.clip(params.edge_false + params.edge_false_extra * h, 0.0, 1.0))


def confusion_rows(params: PerceptionParams):
    """(q [K, K], m [K]): where a confusion of category i goes (row q[i], zero diagonal, sums to 1 where
    m[i] > 0) and how confusable i is (1 with look-alikes, isolated_factor without, 0 alone in its class)."""
    K = params.confusion_class.shape[0]
    off = ~jnp.eye(K, dtype=bool)
    look = params.lookalike & off
    same = (params.confusion_class[:, None] == params.confusion_class[None, :]) & off
    other = same & ~look
    nl, no, ns = (jnp.sum(x, 1).astype(jnp.float32) for x in (look, other, same))
    share = jnp.where(no > 0, params.lookalike_share, 1.0)[:, None]
    q_look = share * look / jnp.maximum(nl, 1.0)[:, None] + (1 - share) * other / jnp.maximum(no, 1.0)[:, None]
    q = jnp.where((nl > 0)[:, None], q_look, same / jnp.maximum(ns, 1.0)[:, None])
    m = jnp.where(nl > 0, 1.0, jnp.where(ns > 0, params.isolated_factor, 0.0))
    return q, m


def confusion_rate(visibility, params: PerceptionParams):
    """min(1, confuse_base + confuse_extra * (1 - visibility)) (before the isolated_factor)."""
    return jnp.clip(params.confuse_base + params.confuse_extra * (1.0 - visibility), 0.0, 1.0)


def confusion_probabilities(category, visibility, params: PerceptionParams) -> Float[Array, "... k"]:
    """P(reported j | true `category`) [..., K] of detections of the given visibility: 1 - r * m[i] on the
    true category, r * m[i] * q[i] elsewhere (`confusion_rows`, `confusion_rate`). Each row sums to 1."""
    q, m = confusion_rows(params)
    K = q.shape[0]
    c = jnp.clip(category, 0, K - 1)
    r = confusion_rate(visibility, params) * m[c]
    return (1.0 - r)[..., None] * jax.nn.one_hot(c, K) + r[..., None] * q[c]


def _confuse(key, cat, vis, params):
    prob = confusion_probabilities(cat, vis, params)
    logits = jnp.where(prob > 0, jnp.log(jnp.maximum(prob, 1e-30)), -jnp.inf)
    return jnp.where(cat >= 0, jax.random.categorical(key, logits), cat).astype(jnp.int32)


def false_positive_distribution(category, visible, params: PerceptionParams) -> Float[Array, "k"]:
    """P(category) [K] of a false positive in a frame whose visible instances have categories `category`
    [n] (`visible` [n] bool): with fp_context a visible instance's category or one of its look-alikes (each
    visible instance equally, then the category and its look-alikes equally), else uniform over K. With
    nothing visible, uniform."""
    K = params.confusion_class.shape[0]
    look = (params.lookalike & ~jnp.eye(K, dtype=bool)).astype(jnp.float32)
    c = jnp.clip(category, 0, K - 1)
    rows = (jax.nn.one_hot(c, K) + look[c]) / (1.0 + jnp.sum(look, 1))[c][:, None]
    w = visible.astype(jnp.float32)
    ctx = jnp.sum(w[:, None] * rows, 0) / jnp.maximum(jnp.sum(w), 1.0)
    ctx = jnp.where(jnp.sum(w) > 0, ctx, 1.0 / K)
    return params.fp_context * ctx + (1.0 - params.fp_context) / K


@struct.dataclass
class SimDetector:
    max_detections: int = struct.field(pytree_node=False, default=8)

    def __call__(self, key, image: Image, truth: Truth, params: PerceptionParams) -> RawDetections:
        n, D = truth.valid.shape[0], self.max_detections
        h, w = image.depth.shape
        k_det, k_cat, k_fp, k_pos, k_fcat = jax.random.split(key, 5)
        area, _, vis = instance_visibility(image, n, params)
        visible = truth.valid & (area >= params.min_pixels)
        det = visible & (jax.random.uniform(k_det, (n,)) < params.p_max * vis)
        score, ids = jax.lax.top_k(jnp.where(det, area, -1.0), D)
        valid = score >= 0
        ids = jnp.where(valid, ids, -1)
        good = image.depth > 0
        mask = (image.instance[None] == ids[:, None, None]) & good[None] & valid[:, None, None]
        idx = jnp.maximum(ids, 0)
        cat = _confuse(k_cat, jnp.where(valid, truth.category[idx], -1), vis[idx], params)
        # False positives: a Poisson number of background rectangles (valid depth, no instance) in the
        # free slots (after the detections: top_k puts them first), in order; a patch of fewer than
        # min_pixels background pixels is dropped.
        n_fp = jax.random.poisson(k_fp, params.false_positive)
        rank = jnp.cumsum(~valid) - 1
        hh = jnp.maximum(jnp.round(params.fp_size * h), 1).astype(jnp.int32)
        ww = jnp.maximum(jnp.round(params.fp_size * w), 1).astype(jnp.int32)
        r0 = jax.random.randint(k_pos, (D, 1, 1), 0, h)
        c0 = jax.random.randint(jax.random.fold_in(k_pos, 1), (D, 1, 1), 0, w)
        rows, cols = jnp.arange(h)[None, :, None], jnp.arange(w)[None, None, :]
        rect = ((rows >= r0) & (rows < r0 + hh) & (cols >= c0) & (cols < c0 + ww)
                & (good & (image.instance < 0))[None])
        sel = (~valid) & (rank < n_fp) & (jnp.sum(rect, (1, 2)) >= params.min_pixels)
        mask = jnp.where(sel[:, None, None], rect, mask)
        dist = false_positive_distribution(truth.category, visible, params)
        fcat = jax.random.categorical(k_fcat, jnp.log(jnp.maximum(dist, 1e-30)), shape=(D,))
        cat = jnp.where(sel, fcat, cat)
        return RawDetections(mask=mask, category=cat.astype(jnp.int32), instance=ids.astype(jnp.int32),
                             valid=valid | sel, overflow=jnp.sum(det) > D)


def noisy_attributes(key, attr: Int[Array, "... 4"], quality, params: PerceptionParams) -> Int[Array, "... 4"]:
    """Per KINDS at view quality `quality` [...] (`attribute_rates`): omit (-1), else replace with the
    wrong-report rate: a colour by a perceptually near colour (`colour_confusion`), the other kinds by a
    uniform other word. -1 (no such attribute) stays -1."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    nk = jnp.asarray(_NK)
    p_omit, p_wrong = attribute_rates(attr, quality, params)
    omit = jax.random.uniform(k1, attr.shape) < p_omit
    wrong = jax.random.uniform(k2, attr.shape) < p_wrong
    shift = jax.random.randint(k3, attr.shape, 1, 1 << 20) % (nk - 1) + 1
    other = (attr + shift) % nk
    q, _ = colour_confusion(params)
    row = q[jnp.clip(attr[..., 0], 0, q.shape[0] - 1)]
    near = jax.random.categorical(k4, jnp.where(row > 0, jnp.log(jnp.maximum(row, 1e-30)), -jnp.inf))
    other = other.at[..., 0].set(near)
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

    def __call__(self, key, raw: RawDetections, image: Image, truth: Truth, params: PerceptionParams):
        k_attr, k_fp = jax.random.split(key)
        n = truth.valid.shape[0]
        inst = jnp.maximum(raw.instance, 0)
        gt = jnp.where((raw.instance >= 0)[:, None], truth.attr[inst], -1)
        # False positives get random words (then the same noise, at the worst view quality 0).
        rnd = jax.random.randint(k_fp, gt.shape, 0, 1 << 20) % jnp.asarray(_NK)
        gt = jnp.where((raw.instance < 0)[:, None], rnd, gt)
        _, _, vis = instance_visibility(image, n, params)
        q = view_quality(vis, occlusion(image, n, params), params)
        rep = noisy_attributes(k_attr, gt, jnp.where(raw.instance >= 0, q[inst], 0.0), params)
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
    emb, att = captioner(k2, raw, image, truth, params)
    return detections(raw, emb, att), raw


_FURNITURE = ~vocabulary.movable_table()      # the world's supports are furniture, objects never


@struct.dataclass
class SimVLM:
    max_nodes: int = struct.field(pytree_node=False, default=6)

    def __call__(self, key, candidate, image: Image, truth: Truth, params: PerceptionParams) -> LocalGraph:
        n, M = truth.valid.shape[0], self.max_nodes
        area, _, vis = instance_visibility(image, n, params)
        inst = jnp.where(candidate & (image.depth > 0), image.instance, -1).ravel()
        votes = jax.ops.segment_sum(jnp.ones_like(inst, jnp.float32), jnp.where(inst >= 0, inst, n), n + 1)[:n]
        c = jnp.argmax(votes)
        available = (votes[c] >= params.min_pixels) & truth.valid[c]
        visible = (area >= params.min_pixels) & truth.valid
        geo = visible_geometry(image, n, params)
        q = view_quality(vis, geo.occlusion, params)
        furniture = jnp.asarray(_FURNITURE)[jnp.clip(truth.category, 0, _FURNITURE.shape[0] - 1)]
        rel = visible_relations(geo, visible, furniture, image.pose.trans, image.camera.fy, params)
        linked = (rel[c].any(-1) | rel[:, c].any(-1)) & visible & (jnp.arange(n) != c)
        _, nb = jax.lax.top_k(jnp.where(linked, area, -1.0), M - 1)
        ids = jnp.concatenate([c[None], nb])
        valid = jnp.concatenate([available[None], linked[nb] & available])
        k_cat, k_attr, k_miss, k_false = jax.random.split(key, 4)
        cat = _confuse(k_cat, truth.category[ids], vis[ids], params)
        att = attribute_counts(noisy_attributes(k_attr, truth.attr[ids], q[ids], params))
        e = rel[ids][:, ids]
        qn = q[ids]
        p_miss, p_false = edge_rates(jnp.minimum(qn[:, None], qn[None, :]), params)
        e = e & (jax.random.uniform(k_miss, e.shape) >= p_miss[..., None])
        e = e | (jax.random.uniform(k_false, e.shape) < p_false[..., None])
        pair = valid[:, None] & valid[None, :] & ~jnp.eye(M, dtype=bool)
        return LocalGraph(category=jnp.where(valid, cat, -1), attributes=jnp.where(valid[:, None], att, 0.0),
                          valid=valid, edges=e & pair[..., None], n_obs=jnp.float32(0.0), available=available,
                          overflow=jnp.sum(linked) > M - 1)
