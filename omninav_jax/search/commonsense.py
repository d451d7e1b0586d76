"""Our hand-written commonsense about which indoor objects appear together, as room-view templates, and
the seeded sampler that turns them into the synthetic annotation set `data/commonsense_objects.json`
(Visual Genome objects format) from which the default co-occurrence table is built.

Each template is a kind of view (a kitchen counter, a desk corner, ...); each entry is (probability that
the object is in such a view, surface names used for it). An "image" samples one template, each entry
independently, and one surface name per present object; names outside our vocabulary (floor, wall, rug)
are included as real annotations have them. These probabilities are our judgement, written without
looking at the simulator's placement rules: informative, not an oracle.

Regenerate with `python -m omninav_jax.search.commonsense` (deterministic: seed 0, 480 images).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

TEMPLATES: dict[str, list[tuple[float, tuple[str, ...]]]] = {
    "kitchen": [(0.9, ("counter", "countertop", "kitchen counter")), (0.6, ("stove", "oven", "cooker")),
                (0.6, ("refrigerator", "fridge")), (0.7, ("cabinet", "cupboard", "kitchen cabinet")),
                (0.6, ("sink",)), (0.4, ("mug", "coffee mug")), (0.3, ("cup", "teacup")),
                (0.5, ("bowl",)), (0.5, ("plate", "plates", "dish")), (0.5, ("bottle", "water bottle")),
                (0.2, ("table", "kitchen table")), (0.2, ("chair",)), (0.15, ("plant", "potted plant")),
                (0.2, ("clock", "wall clock")), (0.2, ("towel", "hand towel")), (0.3, ("window",)),
                (0.8, ("floor", "wall", "tile"))],
    "dining": [(0.95, ("table", "dining table")), (0.9, ("chair", "chairs", "dining chair")),
               (0.5, ("plate", "plates")), (0.4, ("bowl",)), (0.4, ("cup", "glass")),
               (0.3, ("bottle", "wine bottle")), (0.4, ("vase", "flower vase")), (0.3, ("lamp",)),
               (0.3, ("window", "windows")), (0.2, ("cabinet",)), (0.2, ("plant",)), (0.2, ("mug",)),
               (0.7, ("floor", "wall", "rug"))],
    "living": [(0.9, ("sofa", "couch")), (0.5, ("armchair", "easy chair")), (0.6, ("tv", "television")),
               (0.6, ("table", "coffee table")), (0.6, ("pillow", "cushion", "pillows")),
               (0.5, ("remote", "remote control")), (0.4, ("lamp", "floor lamp")),
               (0.4, ("plant", "potted plant", "houseplant")), (0.3, ("shelf", "bookshelf")),
               (0.3, ("book", "books")), (0.3, ("vase",)), (0.2, ("clock",)), (0.4, ("window",)),
               (0.2, ("cabinet",)), (0.2, ("mug",)), (0.15, ("toy", "teddy bear")),
               (0.15, ("tissue box", "tissues")), (0.8, ("floor", "rug", "curtain", "wall"))],
    "bedroom": [(0.95, ("bed",)), (0.8, ("pillow", "pillows")), (0.6, ("nightstand", "bedside table")),
                (0.5, ("lamp", "table lamp")), (0.4, ("dresser", "chest of drawers")),
                (0.4, ("wardrobe", "closet")), (0.3, ("clock", "alarm clock")), (0.3, ("book",)),
                (0.3, ("window",)), (0.2, ("phone", "cell phone")), (0.2, ("tissue box",)),
                (0.15, ("plant",)), (0.2, ("chair",)), (0.15, ("backpack", "bag")),
                (0.15, ("toy", "stuffed animal")), (0.1, ("tv",)), (0.8, ("blanket", "floor", "wall"))],
    "bathroom": [(0.85, ("toilet",)), (0.8, ("sink", "washbasin")), (0.5, ("bathtub", "bath", "tub")),
                 (0.6, ("towel", "towels", "bath towel")), (0.3, ("cabinet",)), (0.3, ("bottle",)),
                 (0.3, ("tissue box", "kleenex")), (0.15, ("plant",)), (0.2, ("window",)),
                 (0.2, ("door",)), (0.9, ("mirror", "tile", "wall"))],
    "office": [(0.9, ("desk", "office desk", "computer desk")), (0.85, ("chair", "office chair")),
               (0.6, ("laptop",)), (0.5, ("keyboard", "computer keyboard")), (0.4, ("tv", "monitor")),
               (0.5, ("book", "books")), (0.5, ("shelf", "bookcase", "shelves")), (0.4, ("lamp", "desk lamp")),
               (0.4, ("mug", "coffee mug")), (0.3, ("phone", "telephone")), (0.3, ("cabinet", "filing cabinet")),
               (0.2, ("plant",)), (0.2, ("bottle",)), (0.2, ("box", "cardboard box")), (0.3, ("window",)),
               (0.15, ("backpack",)), (0.2, ("clock",)), (0.7, ("paper", "wall", "floor"))],
    "study_corner": [(0.8, ("shelf", "bookshelf")), (0.9, ("book", "books", "novel")),
                     (0.4, ("armchair",)), (0.3, ("lamp",)), (0.3, ("table", "side table")),
                     (0.2, ("vase",)), (0.2, ("plant",)), (0.2, ("clock",)), (0.2, ("box",)),
                     (0.6, ("wall", "floor"))],
    "entrance": [(0.8, ("door", "doorway")), (0.3, ("cabinet",)), (0.3, ("shelf",)),
                 (0.3, ("backpack", "bag")), (0.2, ("box",)), (0.2, ("plant",)), (0.2, ("lamp",)),
                 (0.1, ("chair", "stool")), (0.1, ("clock",)), (0.8, ("floor", "coat", "shoe"))],
}
WEIGHTS = {"kitchen": 1.2, "dining": 0.8, "living": 1.3, "bedroom": 1.2, "bathroom": 0.9,
           "office": 1.0, "study_corner": 0.5, "entrance": 0.5}


def generate(seed: int = 0, num_images: int = 480) -> list[dict]:
    """The synthetic annotation set (VG objects format), deterministic in `seed`."""
    rng = np.random.default_rng(seed)
    kinds = sorted(TEMPLATES)
    w = np.array([WEIGHTS[k] for k in kinds])
    images, oid = [], 0
    for i in range(num_images):
        kind = kinds[rng.choice(len(kinds), p=w / w.sum())]
        objs = []
        for p, forms in TEMPLATES[kind]:
            if rng.random() < p:
                objs.append({"object_id": oid, "names": [forms[rng.integers(len(forms))]]})
                oid += 1
        images.append({"image_id": i, "objects": objs})
    return images


def write(path: Path | None = None) -> Path:
    from .cooccurrence import DEFAULT_ANNOTATIONS
    path = Path(path or DEFAULT_ANNOTATIONS)
    path.write_text(json.dumps(generate(), indent=None, separators=(",", ":")) + "\n")
    return path


if __name__ == "__main__":
    from . import cooccurrence
    p = write()
    cooccurrence.save(cooccurrence.build_file(p), cooccurrence.DEFAULT_TABLE)
    print(f"wrote {p} and {cooccurrence.DEFAULT_TABLE}")
