"""WordNet path similarity over the lexicon's material and shape words (paper Section FGTC).

WordNet's path similarity of two synsets is 1 / (1 + the length of the shortest hypernym path joining
them). Nothing may be downloaded at run time and nltk is not installed, so the hypernym chains are data
here: each word is mapped to a WordNet 3.0 noun synset and its hypernym path to `entity` is written out
(transcribed by hand from WordNet 3.0; adjectives such as "round" have no hypernyms in WordNet, so they
take the noun of the same shape: round -> circle, spherical -> sphere, flat -> flatness, tall -> tallness).
A test checks that each path ends at entity and that every chain is consistent where paths share a synset.
"""
from __future__ import annotations

import functools

import numpy as np

from ..text import lexicon

# word -> hypernym path, the word's synset first, `entity` last.
_SUBSTANCE = ("substance.n.01", "matter.n.03", "physical_entity.n.01", "entity.n.01")
_ARTIFACT = ("artifact.n.01", "whole.n.02", "object.n.01", "physical_entity.n.01", "entity.n.01")
_SHAPE = ("shape.n.02", "attribute.n.02", "abstraction.n.06", "entity.n.01")
_PLANE = ("plane_figure.n.01", "figure.n.06") + _SHAPE
_QUAD = ("parallelogram.n.01", "quadrilateral.n.01", "polygon.n.01") + _PLANE
HYPERNYM_PATHS: dict[str, tuple[str, ...]] = {
    # materials
    "wood": ("wood.n.01", "plant_material.n.01", "material.n.01") + _SUBSTANCE,
    "metal": ("metal.n.01", "material.n.01") + _SUBSTANCE,
    "paper": ("paper.n.01", "material.n.01") + _SUBSTANCE,
    "stone": ("rock.n.02", "material.n.01") + _SUBSTANCE,
    "plastic": ("plastic.n.01", "solid.n.01", "matter.n.03", "physical_entity.n.01", "entity.n.01"),
    "glass": ("glass.n.01", "solid.n.01", "matter.n.03", "physical_entity.n.01", "entity.n.01"),
    "fabric": ("fabric.n.01", "material.n.01") + _SUBSTANCE,
    "ceramic": ("ceramic.n.01",) + _ARTIFACT,
    "leather": ("leather.n.01", "animal_skin.n.01", "body_covering.n.01", "covering.n.01",
                "natural_object.n.01", "whole.n.02", "object.n.01", "physical_entity.n.01", "entity.n.01"),
    # shapes
    "round": ("circle.n.01", "ellipse.n.01", "conic_section.n.01") + _PLANE,
    "square": ("square.n.01", "rectangle.n.01") + _QUAD,
    "rectangular": ("rectangle.n.01",) + _QUAD,
    "cylindrical": ("cylinder.n.01", "round_shape.n.01") + _SHAPE,
    "spherical": ("sphere.n.01", "round_shape.n.01") + _SHAPE,
    "flat": ("flatness.n.01",) + _SHAPE,
    "tall": ("tallness.n.01", "height.n.01", "dimension.n.01", "magnitude.n.01", "property.n.02",
             "attribute.n.02", "abstraction.n.06", "entity.n.01"),
}


def path_similarity(a: str, b: str) -> float:
    """1 / (1 + shortest path a -> common hypernym -> b), over the paths above."""
    pa, pb = HYPERNYM_PATHS[a], HYPERNYM_PATHS[b]
    best = min(i + pb.index(s) for i, s in enumerate(pa) if s in pb)
    return 1.0 / (1.0 + best)


@functools.lru_cache(maxsize=None)
def similarity_table(kind: str) -> np.ndarray:
    """[n, n] path similarity between the words of lexicon.KINDS[kind] (material or shape)."""
    if kind not in ("material", "shape"):
        raise KeyError(f"WordNet similarity covers material and shape, not {kind!r}")
    words = lexicon.KINDS[kind]
    return np.array([[path_similarity(a, b) for b in words] for a in words], np.float32)
