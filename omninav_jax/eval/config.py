"""Experiment configs: YAML files plus `key=value` command-line overrides, validated against a schema.

    cfg = load("configs/objectnav.yaml", ["episodes=8", "params.search.lam=0.3",
                                           "methods=[omninav,nearest_frontier]"])

Files are read with yaml.safe_load (no code runs); an override's right-hand side is parsed the same way,
so `8` is an int, `0.3` a float, `[a,b]` a list, `null` None (the grammar, and the check of a dataclass
field's value from its annotation, are omninav_jax/overrides.py's, shared with `omninav map`). The result is a plain nested dict with every
default of `DEFAULTS` filled in. Unknown keys and wrong types are errors naming the dotted key and file.

Sections that name a factor's fields are checked against the dataclass's fields, and `methods` against
the method table `agent.methods.METHODS`, both read from their modules' source with `ast` (importing them
would import JAX: a config is checked in a fraction of a second, before JAX loads):
  memory           omninav_jax.memory.params.MemoryConfig (static sizes: changing one recompiles)
  params.memory    omninav_jax.memory.params.MemoryParams
  params.search    omninav_jax.search.params.SearchParams
  params.interact  omninav_jax.interact.params.InteractParams
  params.agent     omninav_jax.agent.params.NavParams
`agent` is a free-form mapping (`eval.run.agent_config` validates it). Value ranges of the params are the
params' own `check()`, run by `eval.run.check` once JAX is loaded.
"""
from __future__ import annotations

import ast
import copy
import functools
from pathlib import Path

import yaml

# apply_overrides and yaml_error_line are also this module's names (eval/sweep.py and tests use them)
from ..overrides import apply_overrides, check_section, is_int, is_num, yaml_error_line
from . import splits
from .metrics import LEVELS, TASKS

class _Marker:
    def __init__(self, name):
        self.name = name

    def __repr__(self):
        return f"<{self.name}>"


_REQUIRED = _Marker("required")
_FREE = _Marker("free-form mapping")  # a mapping whose keys are not checked here

# Defaults, our choices: 500 steps per subtask is the ObjectNav budget (DESIGN.md, Experiments); 64 x 48
# head depth the closed-loop benchmark's size; chunk_size is the episode pool's slots (rows stepped at once;
# also the rows per stored chunk), 64 keep one compiled batch a few minutes on CPU; pool_steps the steps
# between refills of the slots whose episode ended (a finished slot idles 12 steps on average at 25).
DEFAULTS: dict = {
    "name": None,  # the file stem
    "task": _REQUIRED,
    "methods": ["omninav"],
    "episodes": 64,
    "max_steps": 500,
    "chunk_size": 64,
    "pool_steps": 25,
    "seed": 0,
    "split": None,  # dev | test | null (eval/splits.py)
    "houses": {"count": 16, "seed": None, "min_rooms": 3, "max_rooms": 8},  # seed: the split's, else 0
    "world": {"head": [64, 48], "substeps": 5},  # substeps x 0.02 s: the control period (docs/regime.md)
    "memory": {},
    "agent": _FREE,
    "params": {"memory": {}, "search": {}, "interact": {}, "agent": {}},
    "levels": list(LEVELS),
    "episodes_file": None,  # a habitat-style episodes.json.gz to run instead of sampling (eval/habitat_episodes.py)
    "out": None,  # outputs/<name>
    "wandb": {"mode": "offline", "project": "omninav-jax", "group": None},
    "progress": True,
}

# Keys a config may set that are not filled in when absent (dotted key -> the value absence means), so the
# result store's hash (store.config_hash, of the filled config) of every config written before them stays.
# houses.layout: sim.houses.HouseConfig.layout; "corridor" is HouseConfig.corridor()'s houses (eval.run.
# house_config), whose 30 x 30 m world box the memory must cover (docs/houses.md).
# world.head_height: sim.world.WorldConfig.head_height, the head camera's mount height (m) in
# HEAD_HEIGHT_RANGE; absent or null is the MJCF's 0.35 m (docs/tasks.md, "The head camera").
OPTIONAL = {"houses.layout": "lattice", "world.head_height": None}
# m: sim.world.HEAD_HEIGHT_RANGE, restated here so that a config is checked before JAX loads (a test keeps
# the two equal).
HEAD_HEIGHT_RANGE = (0.2, 1.5)

# dataclass-backed sections: dotted key -> (module, class)
_DATACLASS_SECTIONS = {
    "memory": ("omninav_jax.memory.params", "MemoryConfig"),
    "params.memory": ("omninav_jax.memory.params", "MemoryParams"),
    "params.search": ("omninav_jax.search.params", "SearchParams"),
    "params.interact": ("omninav_jax.interact.params", "InteractParams"),
    "params.agent": ("omninav_jax.agent.params", "NavParams"),
}
_METHODS = ("omninav_jax.agent.methods", "METHODS")


def _pos_int(v):
    return is_int(v) and v > 0


def _str_list(v):
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, str) and x for x in v)


def _head(v):
    return isinstance(v, list) and len(v) == 2 and all(_pos_int(x) for x in v)


def _head_height(v):
    return v is None or (is_num(v) and HEAD_HEIGHT_RANGE[0] <= v <= HEAD_HEIGHT_RANGE[1])


def _levels(v):
    return isinstance(v, list) and len(v) > 0 and all(is_int(x) and x in LEVELS for x in v) \
        and len(set(v)) == len(v)


# leaf key -> (check, description of the expected type)
_LEAVES = {
    "name": (lambda v: isinstance(v, str) and v != "", "a non-empty string"),
    "task": (lambda v: v in TASKS, "one of " + "|".join(TASKS)),
    "methods": (lambda v: _str_list(v) and len(set(v)) == len(v), "a non-empty list of distinct strings"),
    "episodes": (_pos_int, "an int > 0"),
    "max_steps": (_pos_int, "an int > 0"),
    "chunk_size": (_pos_int, "an int > 0"),
    "pool_steps": (_pos_int, "an int > 0"),
    "seed": (is_int, "an int"),
    "houses.count": (_pos_int, "an int > 0"),
    "split": (lambda v: v is None or v in splits.SPLITS, "one of " + "|".join(splits.SPLITS) + " or null"),
    "houses.seed": (lambda v: v is None or is_int(v), "an int (or null: the split's)"),
    "houses.min_rooms": (_pos_int, "an int > 0"),
    "houses.max_rooms": (_pos_int, "an int > 0"),
    "houses.layout": (lambda v: v in ("lattice", "corridor"), "one of lattice|corridor"),
    "world.head": (_head, "[width, height], two ints > 0"),
    "world.head_height": (_head_height, "a number in [{:g}, {:g}] (m, the head camera's height above the "
                                        "floor) or null (the MJCF's 0.35 m)".format(*HEAD_HEIGHT_RANGE)),
    "world.substeps": (_pos_int, "an int > 0 (physics steps of 0.02 s per control step)"),
    "levels": (_levels, f"a non-empty list of distinct ints in {list(LEVELS)}"),
    "out": (lambda v: isinstance(v, str) and v != "", "a non-empty string (a folder)"),
    "episodes_file": (lambda v: v is None or (isinstance(v, str) and v != ""), "a path (a .json.gz) or null"),
    "wandb.mode": (lambda v: v in ("offline", "online", "disabled"), "one of offline|online|disabled"),
    "wandb.project": (lambda v: isinstance(v, str) and v != "", "a non-empty string"),
    "wandb.group": (lambda v: v is None or isinstance(v, str), "a string or null"),
    "progress": (lambda v: isinstance(v, bool), "a bool"),
}


def _source(module: str) -> tuple[str, ast.Module]:
    """(text, syntax tree) of a module of the package, read from its file (nothing is imported)."""
    path = Path(__file__).resolve().parents[2].joinpath(*module.split(".")).with_suffix(".py")
    text = path.read_text()
    return text, ast.parse(text, str(path))


@functools.cache
def _fields(section: str) -> dict[str, str]:
    """Field name -> annotation (its source text, as `dataclasses.fields` gives it under `from __future__
    import annotations`) of a dataclass section: the class body's annotated names."""
    mod, cls = _DATACLASS_SECTIONS[section]
    text, tree = _source(mod)
    body = next(n.body for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls)
    return {n.target.id: ast.get_source_segment(text, n.annotation) for n in body
            if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}


@functools.cache
def method_names() -> tuple[str, ...]:
    """The names of `agent.methods.METHODS` (the keys of its dict literal), in order."""
    mod, name = _METHODS
    _, tree = _source(mod)
    table = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and any(isinstance(t, ast.Name) and t.id == name for t in n.targets))
    return tuple(k.value for k in table.keys)


def _fail(where: str, msg: str):
    raise ValueError(f"{where}: {msg}")


def _validate(d, schema, where: str, prefix: str = ""):
    if not isinstance(d, dict):
        _fail(where, f"{prefix.rstrip('.') or 'the config'} must be a mapping, got {d!r}")
    for k, v in d.items():
        key = prefix + str(k)
        if not isinstance(k, str):
            _fail(where, f"key {key!r} must be a string")
        if key in OPTIONAL:
            check, want = _LEAVES[key]
            if not check(v):
                _fail(where, f"{key} must be {want}, got {v!r}")
            continue
        if k not in schema:
            _fail(where, f"unknown key {key!r}")
        sub = schema[k]
        if key in _DATACLASS_SECTIONS:
            check_section(key, v, _fields(key), _DATACLASS_SECTIONS[key][1], where)
        elif sub is _FREE:
            if not isinstance(v, dict):
                _fail(where, f"{key} must be a mapping, got {v!r}")
        elif isinstance(sub, dict):
            _validate(v, sub, where, key + ".")
        else:
            check, want = _LEAVES[key]
            if not check(v):
                _fail(where, f"{key} must be {want}, got {v!r}")


def _fill(d: dict, defaults: dict) -> dict:
    out = {}
    for k, dv in defaults.items():
        if k in d:
            out[k] = _fill(d[k], dv) if isinstance(dv, dict) and dv and isinstance(d[k], dict) else d[k]
        elif dv is _FREE:
            out[k] = {}
        elif isinstance(dv, dict):
            out[k] = _fill({}, dv)
        else:
            out[k] = copy.deepcopy(dv)
    return out


def validate(d: dict, where: str = "config") -> dict:
    """Check keys and types of a raw config (before defaults), fill defaults, check cross-field rules.
    `where` names the source in errors (the file and overrides)."""
    _validate(d, DEFAULTS, where)
    if "task" not in d:
        _fail(where, "missing required key 'task' (" + "|".join(TASKS) + ")")
    unknown = [m for m in d.get("methods", ()) if m not in method_names()]
    if unknown:
        _fail(where, f"unknown method(s) {', '.join(map(repr, unknown))} in methods; expected some of "
                     + ", ".join(method_names()))
    if "levels" in d and d["task"] != "pickplace":
        _fail(where, f"levels applies to task pickplace only (task is {d['task']})")
    cfg = _fill(d, DEFAULTS)
    for key in OPTIONAL:                 # kept where given (never filled in)
        *path, leaf = key.split(".")
        src, dst = d, cfg
        for p in path:
            src, dst = src.get(p) or {}, dst[p]
        if leaf in src:
            dst[leaf] = copy.deepcopy(src[leaf])
    if cfg["name"] is None:
        _fail(where, "missing 'name' (load() takes it from the file name)")
    h = cfg["houses"]
    splits.resolve(cfg, lambda msg: _fail(where, msg))
    if h["min_rooms"] > h["max_rooms"]:
        _fail(where, f"houses.min_rooms ({h['min_rooms']}) > houses.max_rooms ({h['max_rooms']})")
    if cfg["out"] is None:
        cfg["out"] = f"outputs/{cfg['name']}"
    return cfg


def source(path, overrides=()) -> str:
    """How errors name a config: its file, and the overrides if any."""
    overrides = list(overrides)
    return str(path) + (f" (with overrides {' '.join(overrides)})" if overrides else "")


def load(path, overrides=()) -> dict:
    """Read a YAML config, apply `overrides` (["key=value", ...]), validate and fill defaults.
    `name` defaults to the file's stem and `out` to outputs/<name>."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"{path}: cannot read config ({e.strerror or e})") from e
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: YAML syntax error: {yaml_error_line(e)}") from e
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: a config must be a YAML mapping (key: value), got {type(raw).__name__}")
    raw = apply_overrides(raw, overrides, example="episodes=8")
    raw.setdefault("name", path.stem)
    return validate(raw, source(path, overrides))
