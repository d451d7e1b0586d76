"""What `omninav map` and `omninav query` do (cli.py only wires them: parsers, the start, the error line).

    omninav map SEQUENCE [--format tum|scannet|npz] [--every K] [--skip-bad] [--out DIR] [key=value ...]
        reads a posed RGB-D sequence (`data.open_sequence`), runs the memory factor over its frames
        (`data.mapping.map_sequence`), writes DIR/map.npz (docs/map_file.md) and its two pictures
        (`data.map_pictures`), and prints a summary: frames, instances, skipped frames, any capacity that ran
        out. key=value sets a MemoryConfig field (memory.max_instances=128, memory.voxel_size=0.05) or a
        MemoryParams field (params.memory.tau_death=0.2), the dotted keys of `omninav run`'s configs.
    omninav query MAPFILE "the red mug on the table" [--backend grammar|openai] [--top K] [key=value ...]
        parses the query (`query_parser_for(backend, settings)`: `search.backends.make_parser`, key=value
        the backend's settings, e.g. base_url=... model=... for openai), and ranks the map's instances of the target category
        by the confirmation kernel (`search.confirm.confirm_score`) on the saved memory: each instance's
        memory subgraph, the VLM source unavailable (it has no view of a saved map), so its constraints are
        neutral and S_confirm = alpha(N_obs) S_mem + (1 - alpha(N_obs)) * neutral.

Every mistake in the input is a ValueError raised here or by the module that finds it (a missing folder,
an unknown format, a bad key=value, a missing or damaged map file, a query outside the grammar): one line
`omninav: error: ...`, exit code 2.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ..overrides import apply_overrides, check_section

FORMATS = ("tum", "scannet", "npz")
EXAMPLE = "memory.max_instances=128"  # a well-formed override, shown by the error of a malformed one
BACKENDS = ("grammar", "openai")
TOP = 5


# ------------------------------------------------------------------------------------------------ map

def map_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="omninav map",
        description="Build the scene memory (instances, persistence beliefs, scene graph, progress map) of a "
                    "recorded posed RGB-D sequence; write DIR/map.npz (docs/map_file.md), DIR/map_topdown.png "
                    "and DIR/map_belief.png, and print a summary.",
        epilog="Overrides: memory.<MemoryConfig field>=V (capacities, voxel_size, world_origin=[x,y,z], ...) and "
               "params.memory.<MemoryParams field>=V (tau_death, assoc_threshold, ...); values are YAML. "
               "Example: omninav map data/fr1_desk --format tum --every 2 memory.max_instances=128")
    ap.add_argument("sequence", help="the sequence: a folder (TUM RGB-D, ScanNet / Replica-style) or an .npz file")
    ap.add_argument("--format", default=None, metavar="|".join(FORMATS),
                    help="the sequence's layout (default: recognised from the folder's contents)")
    ap.add_argument("--every", type=int, default=1, metavar="K", help="integrate every K-th frame (default 1)")
    ap.add_argument("--skip-bad", action="store_true",
                    help="leave out frames that cannot be read (counted and listed in the map's header) "
                         "instead of stopping at the first")
    ap.add_argument("--up", default="z", choices=("z", "y", "-y"),
                    help="the up axis of the sequence's world (default z); y / -y worlds are rotated to z up")
    ap.add_argument("--out", default=None, metavar="DIR", help="output folder (default outputs/map_<sequence name>)")
    ap.add_argument("overrides", nargs="*", metavar="key=value",
                    help="memory.<MemoryConfig field>=V or params.memory.<MemoryParams field>=V")
    return ap


def check_map_args(a) -> None:
    """The checks that need nothing loaded: the sequence exists, the format is known, K >= 1, the
    overrides are key=value with YAML values (their keys and types: `memory_settings`)."""
    if not Path(a.sequence).exists():
        raise ValueError(f"{a.sequence}: no such sequence folder or file")
    if a.format is not None and a.format not in FORMATS:
        raise ValueError(f"--format {a.format!r}: unknown format; known: {', '.join(FORMATS)}")
    if a.every < 1:
        raise ValueError(f"--every {a.every}: must be >= 1")
    if a.out is not None and Path(a.out).exists() and not Path(a.out).is_dir():
        raise ValueError(f"--out {a.out}: exists and is not a folder")
    apply_overrides({}, a.overrides, example=EXAMPLE)       # the key=value shape and the YAML values


def _annotations(cls) -> dict[str, str]:
    """Field name -> annotation source text of a dataclass (strings: `from __future__ import annotations`)."""
    return {f.name: str(f.type) for f in dataclasses.fields(cls)}


def _sections(tree: dict, where: str):
    """(memory, params.memory) mappings of parsed overrides; any other key is a ValueError."""
    memory, params = tree.get("memory", {}), tree.get("params", {})
    others = [k for k in tree if k not in ("memory", "params")]
    others += [f"params.{k}" for k in params if k != "memory"] if isinstance(params, dict) else ["params"]
    if others:
        raise ValueError(f"{where}: unknown key {others[0]!r}; omninav map takes memory.<MemoryConfig field>=V "
                         "and params.memory.<MemoryParams field>=V")
    return memory, params.get("memory", {})


def _config_value(annotation: str, v):
    """A checked MemoryConfig value as the field holds it: a tuple for a tuple field, a float for a float."""
    if annotation.startswith("tuple["):
        return tuple(float(x) for x in v)
    return float(v) if annotation == "float" else v


def _params_value(name: str, default, v, where: str):
    """A checked MemoryParams value as an array of its default's dtype and shape."""
    import jax.numpy as jnp
    import numpy as np

    try:
        a = np.asarray(v, np.asarray(default).dtype)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != np.shape(default):
        raise ValueError(f"{where}: params.memory.{name} must have shape {list(np.shape(default))}, got {v!r}")
    return jnp.asarray(a)


def memory_settings(overrides=()):
    """(MemoryConfig, MemoryParams) with "memory.<field>=V" / "params.memory.<field>=V" overrides (the
    grammar of `overrides.apply_overrides`, values YAML) applied and checked against the fields'
    annotations (`overrides.check_section`): an unknown key, a wrong type or a value out of range is a
    one-line ValueError naming the override."""
    from ..memory.params import MemoryConfig, MemoryParams

    cfg_fields, par_fields = _annotations(MemoryConfig), _annotations(MemoryParams)
    defaults = MemoryParams()
    cfg, par = {}, {}
    for item in overrides:
        where = f"override {item!r}"
        memory, params = _sections(apply_overrides({}, [item], example=EXAMPLE), where)
        check_section("memory", memory, cfg_fields, "MemoryConfig", where)
        check_section("params.memory", params, par_fields, "MemoryParams", where)
        cfg.update({k: _config_value(cfg_fields[k], v) for k, v in memory.items()})
        par.update({k: _params_value(k, getattr(defaults, k), v, where) for k, v in params.items()})
    try:
        config = MemoryConfig(**cfg)
    except ValueError as e:
        raise ValueError(f"overrides {' '.join(overrides)}: {e}") from None
    return config, defaults.replace(**par).check()


def capacity_lines(cap: dict, config) -> list[str]:
    """What ran out, in words, from a map's capacity record (empty: nothing did)."""
    out = []
    if cap.get("overflow_instances"):
        out.append(f"instance slots ran out (memory.max_instances={config.max_instances})")
    if cap.get("overflow_voxels"):
        out.append(f"voxels ran out (memory.max_voxels={config.max_voxels})")
    if cap.get("overflow_regions"):
        out.append(f"region slots ran out (memory.max_regions={config.max_regions})")
    if cap.get("overflow_ray"):
        out.append("a depth ray was longer than the progress map's traversal bound")
    if cap.get("dropped_capacity"):
        out.append(f"{cap['dropped_capacity']} detections dropped for want of an instance slot or voxel")
    if cap.get("dropped_outside"):
        out.append(f"{cap['dropped_outside']} detections dropped: wholly outside the world box "
                   f"(memory.world_origin={list(config.world_origin)}, memory.world_extent={list(config.world_extent)})")
    return out


def summary(m, sequence_frames: int | None = None, every: int = 1) -> list[str]:
    """The lines `omninav map` prints about a written map `m` (a `mapfile.MapFile`)."""
    from collections import Counter

    h = m.header
    lines = [f"{h.get('sequence')}: {h['frames_used']} frames integrated"
             + (f" of {sequence_frames} (every {every})" if sequence_frames is not None else "")
             + f", {len(h['skipped'])} skipped"]
    for i, msg in h["skipped"][:5]:
        lines.append(f"  skipped frame {i}: {msg}")
    if len(h["skipped"]) > 5:
        lines.append(f"  ... and {len(h['skipped']) - 5} more (the map's header lists them all)")
    cats = Counter(m.category_names)
    regions = int(m["graph.region_valid"].sum())
    what = ", ".join(f"{c} x{k}" if k > 1 else c for c, k in cats.most_common(12)) + (" ..." if len(cats) > 12 else "")
    lines.append(f"{m.n} instance{'s' if m.n != 1 else ''} in {regions} region{'s' if regions != 1 else ''}"
                 + (f": {what}" if cats else ""))
    ran_out = capacity_lines(m.capacity, m.memory_config())
    lines.append("capacity: " + ("; ".join(ran_out) if ran_out else "none ran out"))
    return lines


def detector_for(seq, config):
    """The detector `omninav map` runs on a sequence: its own instance masks (label images and the label
    table), config.max_new_per_frame of them per frame (`detectors.LabelDetector`)."""
    from .detectors import LabelDetector

    if seq.labels is None:
        raise ValueError(f"{seq.name}: the sequence has no instance masks (label images and a label table); "
                         "`omninav map` needs them (data/detectors.py: how to plug a detector)")
    return LabelDetector(config.max_new_per_frame)


def frames_used(count: int, every: int, skipped, rows: int):
    """The sequence frame index of each of `rows` history rows: every `every`-th frame, less the skipped."""
    gone = {int(i) for i, _ in skipped}
    idx = [i for i in range(0, count, every) if i not in gone]
    return idx if len(idx) == rows else None


def run_map(a, log=print, code_version: str | None = None) -> Path:
    """`omninav map` after `check_map_args` and the start: the map file and pictures; returns the file."""
    from . import map_pictures, mapfile

    config, params = memory_settings(a.overrides)
    from . import open_sequence
    from .mapping import map_sequence

    seq = open_sequence(a.sequence, format=a.format, up=a.up)
    detector = detector_for(seq, config)
    state, history = map_sequence(seq, params, config, detector, every=a.every, skip_bad=a.skip_bad)
    skipped = list(seq.skipped)
    belief = mapfile.history_field(history, "belief")
    rows = 0 if belief is None else len(belief)
    # the record's own frame indices where it has them, else every K-th frame less the skipped
    has_index = mapfile.history_field(history, "index") is not None
    frames = None if has_index else frames_used(len(seq), a.every, skipped, rows)
    out = Path(a.out or f"outputs/map_{seq.name}")
    path = mapfile.save(out / "map.npz", state, config, params, history=history, sequence=seq.name,
                        frames=frames, skipped=skipped,
                        code_version=code_version,
                        extra=dict(source=str(a.sequence), format=a.format, every=a.every, skip_bad=a.skip_bad))
    m = mapfile.load(path)
    pictures = map_pictures.write(m, out)
    for line in summary(m, len(seq), a.every):
        log(line)
    log(f"wrote {path}, {', '.join(p.name for p in pictures)}")
    return path


# ---------------------------------------------------------------------------------------------- query

def query_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="omninav query",
        description="Rank a map's instances of the query's target category by the confirmation kernel on the "
                    "saved memory (attributes and relations of each instance's scene-graph neighbourhood; no "
                    "VLM view of a saved map, so that source is neutral).",
        epilog='Examples: omninav query outputs/map_fr1_desk/map.npz "the red mug on the table" --top 3; '
               'omninav query map.npz "the red mug" --backend openai base_url=http://127.0.0.1:8000/v1 model=qwen')
    ap.add_argument("mapfile", help="a map file written by `omninav map` (map.npz)")
    ap.add_argument("query", help='the query, one argument: "the red mug on the table"')
    ap.add_argument("settings", nargs="*", metavar="key=value",
                    help="the backend's settings (openai: base_url, model, api_key, timeout_s, retries, backoff_s, "
                         "cache_dir, fallback=grammar; base_url / model / api_key default to $OMNINAV_LLM_BASE_URL "
                         "/ $OMNINAV_LLM_MODEL / $OMNINAV_LLM_API_KEY; docs/backends.md)")
    ap.add_argument("--backend", default="grammar", metavar="|".join(BACKENDS),
                    help="the query parser: grammar (offline, the default) or openai (an OpenAI-compatible server)")
    ap.add_argument("--top", type=int, default=TOP, metavar="K", help=f"print the best K candidates (default {TOP})")
    return ap


def check_query_args(a) -> None:
    if a.backend not in BACKENDS:
        raise ValueError(f"--backend {a.backend!r}: unknown backend; known: {', '.join(BACKENDS)}")
    if a.top < 1:
        raise ValueError(f"--top {a.top}: must be >= 1")
    if not Path(a.mapfile).exists():
        raise ValueError(f"{a.mapfile}: no such map file")
    backend_settings(a.settings)


def backend_settings(items) -> dict:
    """key=value backend settings as a dict of strings (the client converts and checks them)."""
    out = {}
    for item in items:
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise ValueError(f"backend setting {item!r}: expected key=value, e.g. model=qwen2.5")
        out[key.strip()] = value
    return out


def query_parser_for(backend: str, settings=None):
    """The query parser of a backend name and its settings (`search.backends.make_parser`: grammar, the
    offline default, or openai, an OpenAI-compatible chat endpoint)."""
    from ..search.backends import make_parser

    if backend not in BACKENDS:
        raise ValueError(f"--backend {backend!r}: unknown backend; known: {', '.join(BACKENDS)}")
    return make_parser(backend, settings or {})


def describe(qg) -> str:
    """A parsed query in words: the target, its attributes, its relations."""
    import numpy as np

    from ..search.query import ATTR_KINDS
    from ..text import lexicon, vocabulary
    from ..types import PREDICATES

    cat, valid, attr = np.asarray(qg.category), np.asarray(qg.node_valid), np.asarray(qg.attr)

    def node(j):
        words = [lexicon.KINDS[k][attr[j, i]] for i, k in enumerate(ATTR_KINDS) if attr[j, i] >= 0]
        return " ".join(words + [vocabulary.CATEGORIES[cat[j]]])

    rel = [f"{PREDICATES[p]} {node(o)}" for s, o, p, ok in zip(np.asarray(qg.edge_src), np.asarray(qg.edge_dst),
                                                                 np.asarray(qg.edge_pred), np.asarray(qg.edge_valid))
           if ok and s == 0]
    return node(0) + "".join(f", {r}" for r in rel) if valid[0] else "(nothing)"


def rank(m, qg, sp=None, sc=None) -> list[dict]:
    """The map's instances of the query's target category, best first: S_confirm (Eq. score_fusion) with
    the memory subgraph of each instance (`confirm.memory_subgraph` over the saved edges) and no VLM view
    (an unavailable source: every constraint neutral), then belief, then slot. Each row: rank, row (index
    into the map's instances), slot, uid, score, s_mem, category, centroid, belief, n_obs."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ..search import confirm
    from ..search.params import SearchConfig, SearchParams
    from ..text import lexicon, vocabulary
    from ..types import LocalGraph

    sp = sp or SearchParams()
    sc = sc or SearchConfig()
    h = m.header
    if h["attributes"] != list(lexicon.ATTRIBUTES) or h["categories"] != list(vocabulary.CATEGORIES)[:len(h["categories"])]:
        raise ValueError(f"{m.path}: the map's category vocabulary or attribute lexicon differs from this "
                         "omninav's (write the map again with `omninav map`)")
    n = m.n
    cat = np.asarray(m["instances.category"])
    target = int(np.asarray(qg.category)[0])
    cand = np.flatnonzero(cat == target)
    if cand.size == 0:
        return []
    k = sc.max_subgraph
    vlm = LocalGraph(category=jnp.full(k, -1, jnp.int32),
                     attributes=jnp.zeros((k, m["instances.attributes"].shape[1]), jnp.float32),
                     valid=jnp.zeros(k, bool), edges=jnp.zeros((k, k, 4), bool), n_obs=jnp.float32(0.0),
                     available=jnp.bool_(False))
    valid, cat_j = jnp.ones(n, bool), jnp.asarray(cat, jnp.int32)
    att, n_obs = jnp.asarray(m["instances.attributes"]), jnp.asarray(m["instances.n_obs"])
    edges = jnp.asarray(m["graph.edges"])

    @jax.jit
    def scores(ids):
        def one(i):
            g = confirm.memory_subgraph(i, valid, cat_j, att, n_obs, edges, k)
            s, s_mem, _ = confirm.confirm_score(qg, g, vlm, sp)
            return s, s_mem
        return jax.vmap(one)(ids)

    s, s_mem = (np.asarray(x) for x in scores(jnp.asarray(cand, jnp.int32)))
    belief = np.asarray(m["instances.belief"])[cand]
    slot = np.asarray(m["instances.slot"])[cand]
    order = np.lexsort((slot, -belief, -np.where(np.isfinite(s), s, -1.0)))
    names, cen = m.category_names, np.asarray(m["instances.centroid"])
    return [dict(rank=r + 1, row=int(cand[j]), slot=int(slot[j]), uid=int(m["instances.uid"][cand[j]]),
                 score=float(s[j]), s_mem=float(s_mem[j]), category=names[cand[j]],
                 centroid=[float(x) for x in cen[cand[j]]], belief=float(belief[j]),
                 n_obs=int(m["instances.n_obs"][cand[j]])) for r, j in enumerate(order)]


def run_query(a, log=print) -> list[dict]:
    """`omninav query` after `check_query_args` and the start: prints the ranking, returns its rows."""
    from . import mapfile

    from ..search.backends.client import LLMRequestError

    m = mapfile.load(a.mapfile)
    try:
        qg = query_parser_for(a.backend, backend_settings(a.settings)).parse(a.query)
    except LLMRequestError as e:                      # the server's fault or its settings': one line
        raise ValueError(f"--backend {a.backend}: {e}") from None
    rows = rank(m, qg)
    target = describe(qg)
    log(f"query {a.query!r} -> {target}: {len(rows)} candidate{'s' if len(rows) != 1 else ''} among {m.n} "
        "instances (memory evidence; no VLM view of a saved map)")
    if not rows:
        return rows
    log(f"{'rank':>4}  {'score':>5}  {'S_mem':>5}  {'category':<12} {'x (m)':>7} {'y (m)':>7} {'z (m)':>7}  "
        f"{'belief':>6}  {'N_obs':>5}  {'uid':>4}")
    for r in rows[:a.top]:
        x, y, z = r["centroid"]
        log(f"{r['rank']:>4}  {r['score']:5.3f}  {r['s_mem']:5.3f}  {r['category']:<12} {x:7.2f} {y:7.2f} {z:7.2f}  "
            f"{r['belief']:6.3f}  {r['n_obs']:>5}  {r['uid']:>4}")
    if len(rows) > a.top:
        log(f"... {len(rows) - a.top} more (--top {len(rows)} to list them)")
    return rows
