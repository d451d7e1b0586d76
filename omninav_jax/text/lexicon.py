"""Attribute lexicon: caption words -> (colour, material, shape, size) attribute ids.

The paper extracts node attributes from captions "using lightweight lexicon matching and aggregated by
occurrence counts" (Section SGSM). Attribute ids index one flat vector of length NUM_ATTRIBUTES, grouped by
kind; `caption_attributes` returns a count vector that the memory adds to an instance's attribute counts.
"""
from __future__ import annotations

import re

import numpy as np

COLOURS = ("white", "black", "grey", "red", "orange", "yellow", "green", "blue", "purple", "pink",
           "brown", "beige")
MATERIALS = ("wood", "metal", "plastic", "glass", "fabric", "leather", "ceramic", "paper", "stone")
SHAPES = ("round", "square", "rectangular", "cylindrical", "spherical", "flat", "tall")
SIZES = ("small", "medium", "large")

KINDS: dict[str, tuple[str, ...]] = {"colour": COLOURS, "material": MATERIALS, "shape": SHAPES,
                                     "size": SIZES}
ATTRIBUTES: tuple[str, ...] = COLOURS + MATERIALS + SHAPES + SIZES
NUM_ATTRIBUTES: int = len(ATTRIBUTES)
_OFFSET = {}
_o = 0
for _k, _v in KINDS.items():
    _OFFSET[_k] = _o
    _o += len(_v)

# Surface forms -> canonical attribute word.
_SYNONYMS = {
    "gray": "grey", "wooden": "wood", "timber": "wood", "metallic": "metal", "steel": "metal",
    "iron": "metal", "aluminium": "metal", "aluminum": "metal", "glassy": "glass", "cloth": "fabric",
    "cotton": "fabric", "woolen": "fabric", "porcelain": "ceramic", "clay": "ceramic", "cardboard": "paper",
    "marble": "stone", "circular": "round", "cylinder": "cylindrical", "ball": "spherical",
    "rectangle": "rectangular", "boxy": "rectangular", "tiny": "small", "little": "small", "big": "large",
    "huge": "large", "mid-sized": "medium", "tan": "beige", "violet": "purple", "cream": "beige",
}
_INDEX = {w: i for i, w in enumerate(ATTRIBUTES)}


def attribute_id(kind: str, word: str) -> int:
    if kind not in KINDS:
        raise KeyError(f"unknown attribute kind {kind!r}; kinds are {', '.join(KINDS)}")
    word = _SYNONYMS.get(word, word)
    if word not in KINDS[kind]:
        raise KeyError(f"unknown {kind} {word!r}; known: {', '.join(KINDS[kind])}")
    return _OFFSET[kind] + KINDS[kind].index(word)


def kind_slice(kind: str) -> slice:
    return slice(_OFFSET[kind], _OFFSET[kind] + len(KINDS[kind]))


def caption_attributes(caption: str) -> np.ndarray:
    """Count vector [NUM_ATTRIBUTES] of the lexicon words a caption mentions (unknown words are ignored)."""
    out = np.zeros(NUM_ATTRIBUTES, np.float32)
    for tok in re.findall(r"[a-z]+(?:-[a-z]+)?", caption.lower()):
        tok = _SYNONYMS.get(tok, tok)
        if tok in _INDEX:
            out[_INDEX[tok]] += 1.0
    return out
