"""The offline co-occurrence prior q(k_i, k_j) = P(k_j | k_i) (paper Section EE, "Offline Object
Co-occurrence Priors").

`build` counts image-level co-occurrence in annotations of Visual Genome's objects format (objects.json:
a list of images, each {"image_id": ..., "objects": [{"names": ["coffee mug"], ...}, ...]}; older dumps
use "name": "..."): names are normalised onto our vocabulary (`names.normalise`), each image becomes the
*set* of categories it contains, and

    q[i, j] = #images containing both k_i and k_j / #images containing k_i,

so q[i, i] = 1 for every category seen and row i is all 0 for a category never seen (no evidence, not a
guess). Names outside the vocabulary are dropped (and counted).

The default table (`default_table`) is built by this same builder from `data/commonsense_objects.json`,
which is NOT Visual Genome (nothing is downloaded here): it is a synthetic annotation set in VG's objects
format, sampled by `commonsense.generate` from hand-written room templates that state our commonsense
about which indoor objects appear together, with varied names and aliases. It is the agent's
commonsense, informative but written independently of the simulated world's placement rules, so it is
not an oracle. `data/cooccurrence_default.npz` is the built table; a test rebuilds it bit for bit.

Command line (`omninav cooccur build`): `main(["--annotations", FILE, "--out", OUT])`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..text import vocabulary
from . import names

DATA = Path(__file__).resolve().parent / "data"
DEFAULT_ANNOTATIONS = DATA / "commonsense_objects.json"
DEFAULT_TABLE = DATA / "cooccurrence_default.npz"


def image_categories(images, source: str = "<annotations>") -> tuple[list[set[int]], int]:
    """Per image, the set of category ids it contains; plus the number of names dropped as unknown.
    Malformed input: ValueError naming `source` and the offending field."""
    if not isinstance(images, list):
        raise ValueError(f"{source}: top level must be a list of images, got {type(images).__name__}")
    out, dropped = [], 0
    for i, img in enumerate(images):
        if not isinstance(img, dict) or "objects" not in img:
            raise ValueError(f"{source}: images[{i}] must be an object with an 'objects' field")
        objs = img["objects"]
        if not isinstance(objs, list):
            raise ValueError(f"{source}: images[{i}].objects must be a list")
        cats = set()
        for j, obj in enumerate(objs):
            if not isinstance(obj, dict):
                raise ValueError(f"{source}: images[{i}].objects[{j}] must be an object")
            if "names" in obj:
                nm = obj["names"]
                if not isinstance(nm, list) or not all(isinstance(s, str) for s in nm):
                    raise ValueError(f"{source}: images[{i}].objects[{j}].names must be a list of strings")
            elif "name" in obj:
                if not isinstance(obj["name"], str):
                    raise ValueError(f"{source}: images[{i}].objects[{j}].name must be a string")
                nm = [obj["name"]]
            else:
                raise ValueError(f"{source}: images[{i}].objects[{j}] has neither 'names' nor 'name'")
            for s in nm:
                c = names.normalise(s)
                if c is None:
                    dropped += 1
                else:
                    cats.add(vocabulary.category_id(c))
        out.append(cats)
    return out, dropped


def build(images, source: str = "<annotations>") -> dict:
    """Co-occurrence table from a parsed objects.json. Returns {"q": float32 [K, K], "count": int64 [K]
    images per category, "joint": int64 [K, K], "images": int, "dropped": int}."""
    sets, dropped = image_categories(images, source)
    k = vocabulary.NUM_CATEGORIES
    present = np.zeros((len(sets), k), np.int64)
    for i, s in enumerate(sets):
        present[i, sorted(s)] = 1
    joint = present.T @ present
    count = np.diag(joint).copy()
    q = np.where(count[:, None] > 0, joint / np.maximum(count, 1)[:, None], 0.0).astype(np.float32)
    return {"q": q, "count": count, "joint": joint, "images": len(sets), "dropped": dropped}


def load_annotations(path) -> list:
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text ({e.reason})") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror})") from None


def build_file(path) -> dict:
    return build(load_annotations(path), source=str(path))


def save(table: dict, path) -> None:
    """Write q, counts and the category names as .npz, atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
    os.close(fd)
    try:
        np.savez(tmp, q=table["q"], count=table["count"], joint=table["joint"],
                 categories=np.array(vocabulary.CATEGORIES))
        os.chmod(tmp, 0o644)          # mkstemp makes it private; a table is shared data
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load(path) -> np.ndarray:
    """q [K, K] float32 from a saved table; checks that its categories are our vocabulary, in order."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            q, cats = np.asarray(z["q"], np.float32), [str(c) for c in z["categories"]]
    except KeyError as e:
        raise ValueError(f"{path}: missing field {e}") from None
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a co-occurrence table ({e})") from None
    k = vocabulary.NUM_CATEGORIES
    if tuple(cats) != vocabulary.CATEGORIES:
        raise ValueError(f"{path}: field 'categories' does not match the vocabulary")
    if q.shape != (k, k) or not np.all(np.isfinite(q)) or q.min() < 0 or q.max() > 1:
        raise ValueError(f"{path}: field 'q' must be a [{k}, {k}] table of probabilities")
    return q


def default_table() -> np.ndarray:
    """The shipped commonsense table (see module docstring)."""
    return load(DEFAULT_TABLE)


def main(argv=None) -> int:
    """`omninav cooccur build --annotations FILE [--out FILE]`: build and save a table; prints the time.
    Returns 0, or 2 with a one-line error on stderr for an unreadable or malformed annotation file."""
    ap = argparse.ArgumentParser(prog="omninav cooccur build", description="Build q(k_i, k_j) = "
                                 "P(k_j | k_i) from Visual Genome objects-format annotations.")
    ap.add_argument("--annotations", required=True, help="objects.json-style file")
    ap.add_argument("--out", default="cooccurrence.npz", help="output .npz (default: %(default)s)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        table = build_file(a.annotations)
        save(table, a.out)
    except (ValueError, OSError) as e:
        print(f"omninav cooccur build: error: {e}", file=sys.stderr)
        return 2
    dt = time.perf_counter() - t0
    seen = int((table["count"] > 0).sum())
    print(f"co-occurrence table: {table['images']} images, {seen}/{vocabulary.NUM_CATEGORIES} categories "
          f"seen, {table['dropped']} names outside the vocabulary; wrote {a.out} in {dt:.3f} s")
    return 0
