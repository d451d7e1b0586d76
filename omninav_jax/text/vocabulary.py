"""The category vocabulary K shared by perception, memory and search.

Each category is `movable` (checked by the persistence filter whenever observable) or structural
(checked every K frames): the paper's asymmetric-mobility schedule (Section PIMSSE). The split follows the
paper's examples: mugs, books, tissues are movable; tables, shelves, cabinets are structural.
"""
from __future__ import annotations

import numpy as np

# (name, movable). Order fixes the category ids; append only, never reorder.
_CATEGORIES: tuple[tuple[str, bool], ...] = (
    # furniture and fixtures: structural
    ("table", False), ("desk", False), ("chair", False), ("shelf", False), ("cabinet", False),
    ("bed", False), ("sofa", False), ("counter", False), ("toilet", False), ("sink", False),
    ("tv", False), ("refrigerator", False), ("stove", False), ("bathtub", False), ("nightstand", False),
    ("dresser", False), ("wardrobe", False), ("armchair", False), ("window", False), ("door", False),
    # everyday objects: movable
    ("mug", True), ("cup", True), ("book", True), ("bottle", True), ("tissue_box", True),
    ("plant", True), ("laptop", True), ("pillow", True), ("remote", True), ("bowl", True),
    ("plate", True), ("vase", True), ("lamp", True), ("clock", True), ("towel", True),
    ("keyboard", True), ("phone", True), ("toy", True), ("box", True), ("backpack", True),
)

CATEGORIES: tuple[str, ...] = tuple(name for name, _ in _CATEGORIES)
NUM_CATEGORIES: int = len(CATEGORIES)
_INDEX = {name: i for i, name in enumerate(CATEGORIES)}


def category_id(name: str) -> int:
    """Id of a category name; a clear error for names outside the vocabulary."""
    try:
        return _INDEX[name]
    except KeyError:
        raise KeyError(f"unknown category {name!r}; the vocabulary is {', '.join(CATEGORIES)}") from None


def movable_table() -> np.ndarray:
    """Boolean [K] table: True for movable categories (the default schedule classes)."""
    return np.array([m for _, m in _CATEGORIES], dtype=bool)
