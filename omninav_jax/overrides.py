"""The `key=value` override grammar of the command line, one for every command that takes overrides
(`omninav run` / `sweep`: eval/config.py; `omninav map`: data/map_cli.py):

    apply_overrides({}, ["memory.max_instances=128", "params.memory.tau_death=0.2"])
      -> {"memory": {"max_instances": 128}, "params": {"memory": {"tau_death": 0.2}}}

A dotted key and a value parsed by yaml.safe_load (`8` an int, `0.3` a float, `[a,b]` a list, `null`
None), and the check of a dataclass field's value from its annotation's source text (`field_check`, as
`dataclasses.fields` gives it under `from __future__ import annotations`). Errors are one-line ValueErrors.

Imports no package of omninav_jax and no JAX (plain yaml): both `eval` and `data` use it, and `data` may
not import `eval` (docs/architecture.md); overrides are checked before JAX loads.
"""
from __future__ import annotations

import copy
import numbers

import yaml


def is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def is_num(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _nested_nums(v) -> bool:
    if isinstance(v, list):
        return len(v) > 0 and all(_nested_nums(x) for x in v)
    return is_num(v) or isinstance(v, bool)


def yaml_error_line(e: yaml.YAMLError) -> str:
    """A YAML error as one line: its problem and where (PyYAML writes them on several lines)."""
    mark = getattr(e, "problem_mark", None)
    problem = getattr(e, "problem", None) or str(e).splitlines()[0]
    context = getattr(e, "context", None)
    at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{at}" + (f" ({context})" if context else "")


def apply_overrides(d: dict, overrides=(), example: str | None = None) -> dict:
    """A copy of `d` with each "dotted.key=value" set (value parsed by yaml.safe_load); intermediate
    mappings are created as needed. Keys are the caller's to check. `example` is a well-formed override
    that the error of a malformed one shows."""
    out = copy.deepcopy(d)
    for item in overrides:
        key, sep, text = str(item).partition("=")
        if not sep or not key.strip():
            raise ValueError(f"override {item!r}: expected key=value" + (f", e.g. {example}" if example else ""))
        try:
            value = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError as e:
            raise ValueError(f"override {item!r}: value is not valid YAML ({yaml_error_line(e)})") from e
        node = out
        parts = key.strip().split(".")
        for i, p in enumerate(parts[:-1]):
            nxt = node.get(p)
            if nxt is None:
                nxt = node[p] = {}
            elif not isinstance(nxt, dict):
                raise ValueError(f"override {item!r}: {'.'.join(parts[:i + 1])} is not a mapping")
            node = nxt
        node[parts[-1]] = value
    return out


def field_check(annotation: str):
    """(check, description) from a field's annotation: the kinds of value YAML can give it."""
    a = annotation.replace(" ", "")
    if a.startswith("Bool[Array,\"\"]") or a.startswith("Bool[Array,''"):
        return (lambda v: isinstance(v, bool)), "a bool"
    if a.startswith(("Float[Array,\"\"]", "Float[Array,''", "Int[Array,\"\"]", "Int[Array,''")):
        return is_num, "a number"
    if a.startswith(("Bool[", "Float[", "Int[")):
        return _nested_nums, "a (nested) list of numbers / bools"
    if a == "int":
        return is_int, "an int"
    if a == "float":
        return is_num, "a number"
    if a == "bool":
        return (lambda v: isinstance(v, bool)), "a bool"
    if a == "str":
        return (lambda v: isinstance(v, str)), "a string"
    if a.startswith("tuple[") and a.endswith("]"):
        parts = a[len("tuple["):-1].split(",")
        if "..." not in parts:
            return (lambda v: isinstance(v, list) and len(v) == len(parts) and all(is_num(x) for x in v)), \
                f"a list of {len(parts)} numbers"
    return (lambda v: True), annotation  # an annotation we do not model: the dataclass checks it


def check_section(section: str, values, fields: dict[str, str], cls: str, where: str) -> None:
    """Check the mapping `values` of a dataclass-backed section (dotted key `section`) against the
    dataclass `cls`'s fields (name -> annotation source text): every key a field, every value of its
    field's kind. A mistake is a ValueError "<where>: ..." naming the dotted key."""
    if not isinstance(values, dict):
        raise ValueError(f"{where}: {section} must be a mapping of field: value, got {values!r}")
    for k, v in values.items():
        if k not in fields:
            raise ValueError(f"{where}: unknown key '{section}.{k}' (not a field of {cls})")
        check, want = field_check(fields[k])
        if not check(v):
            raise ValueError(f"{where}: {section}.{k} must be {want}, got {v!r}")
