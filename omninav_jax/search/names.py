"""Object-name normalisation onto the category vocabulary (text.vocabulary), shared by the
co-occurrence builder and the query grammar.

A name is lower-cased, stripped of punctuation and extra spaces, looked up directly, then in the alias
table, then (for plurals) with "ves" -> "f" or a trailing "es" / "s" removed. Names that match nothing return None:
annotation files name thousands of things outside an indoor vocabulary.
"""
from __future__ import annotations

import functools
import re

from ..text import vocabulary

# Surface forms -> category. Multi-word forms are matched whole.
ALIASES: dict[str, str] = {
    "dining table": "table", "coffee table": "table", "side table": "table", "kitchen table": "table",
    "end table": "table", "writing desk": "desk", "office desk": "desk", "computer desk": "desk",
    "office chair": "chair", "dining chair": "chair", "stool": "chair", "seat": "chair",
    "shelves": "shelf", "bookshelf": "shelf", "bookcase": "shelf", "shelving": "shelf",
    "cupboard": "cabinet", "kitchen cabinet": "cabinet", "filing cabinet": "cabinet",
    "couch": "sofa", "settee": "sofa", "loveseat": "sofa", "kitchen counter": "counter",
    "countertop": "counter", "worktop": "counter", "toilet bowl": "toilet", "washbasin": "sink",
    "basin": "sink", "television": "tv", "tv set": "tv", "monitor": "tv", "fridge": "refrigerator",
    "oven": "stove", "cooker": "stove", "range": "stove", "bath": "bathtub", "tub": "bathtub",
    "bedside table": "nightstand", "night stand": "nightstand", "chest of drawers": "dresser",
    "closet": "wardrobe", "easy chair": "armchair", "recliner": "armchair", "windows": "window",
    "doorway": "door", "coffee mug": "mug", "teacup": "cup", "tea cup": "cup", "glass": "cup",
    "novel": "book", "books": "book", "water bottle": "bottle", "wine bottle": "bottle",
    "tissue box": "tissue_box", "tissues": "tissue_box", "kleenex": "tissue_box",
    "potted plant": "plant", "houseplant": "plant", "house plant": "plant", "flower pot": "plant",
    "notebook computer": "laptop", "cushion": "pillow", "remote control": "remote",
    "tv remote": "remote", "dish": "plate", "flower vase": "vase", "table lamp": "lamp",
    "floor lamp": "lamp", "desk lamp": "lamp", "wall clock": "clock", "alarm clock": "clock",
    "bath towel": "towel", "hand towel": "towel", "computer keyboard": "keyboard",
    "cell phone": "phone", "cellphone": "phone", "mobile phone": "phone", "smartphone": "phone",
    "telephone": "phone", "teddy bear": "toy", "stuffed animal": "toy", "cardboard box": "box",
    "carton": "box", "bag": "backpack", "rucksack": "backpack", "sofa bed": "sofa",
}


def clean(name: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"[^a-z0-9_ ]+", " ", name.lower().replace("-", " "))).strip()


@functools.lru_cache(maxsize=65536)          # annotation files repeat a few thousand names millions of times
def normalise(name: str) -> str | None:
    """Category name for a free-form object name, or None if it is outside the vocabulary."""
    n = clean(name)
    for cand in (n, n.replace(" ", "_")):
        if cand in vocabulary.CATEGORIES:
            return cand
        if cand in ALIASES:
            return ALIASES[cand]
    for suffix, repl in (("ves", "f"), ("es", ""), ("s", "")):
        if n.endswith(suffix) and len(n) > len(suffix) + 1:
            stem = n[: -len(suffix)] + repl
            for cand in (stem, stem.replace(" ", "_")):
                if cand in vocabulary.CATEGORIES:
                    return cand
                if cand in ALIASES:
                    return ALIASES[cand]
    return None


def surface_forms() -> dict[str, str]:
    """Every known surface form (category names with spaces, aliases) -> category."""
    out = {c.replace("_", " "): c for c in vocabulary.CATEGORIES}
    out.update(ALIASES)
    return out
