"""The package's layers: who may import whom (the table of docs/architecture.md), and no private names
across a seam.

Read from the source with `ast` (nothing is imported): every `import` / `from ... import` of every module
of `omninav_jax`, resolved to the top-level package it reaches (`memory`, `search`, `interact`, `sim`,
`agent`, `eval`, ...), and every attribute access of a private name of `sim` (a `_name` that `sim` defines)
outside `sim`, in the package, the experiments, the benchmarks and the notebooks.
"""
import ast
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "omninav_jax"


def _allowed() -> dict[str, set[str]]:
    """The table "Who may import whom" of docs/architecture.md: {package: packages it may import}."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text.split("## Who may import whom", 1)[1].split("\n## ", 1)[0]
    out = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 2 and cells[0].startswith("`"):
            out[cells[0].strip("`")] = {c.strip().strip("`") for c in cells[1].split(",") if c.strip()}
    return out


ALLOWED = _allowed()


def _unit(path: Path) -> str:
    """The top-level unit of the package a file belongs to ("memory", "types", "__init__", ...)."""
    rel = path.relative_to(PKG).with_suffix("")
    return rel.parts[0]


def _module(path: Path) -> list[str]:
    rel = path.relative_to(PKG).with_suffix("")
    parts = ["omninav_jax", *rel.parts]
    return parts[:-1] if parts[-1] == "__init__" else parts


def _imports(path: Path, src: str | None = None) -> set[str]:
    """Fully qualified omninav_jax modules / names that `path` (or `src` as if it were `path`) imports."""
    tree = ast.parse(path.read_text() if src is None else src, str(path))
    mod = _module(path)
    pkg = mod if path.name == "__init__.py" else mod[:-1]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("omninav_jax")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("omninav_jax"):
                out |= {f"{name}.{a.name}" for a in node.names}
    return out


UNITS = {p.stem for p in PKG.glob("*.py")} | {p.name for p in PKG.iterdir() if (p / "__init__.py").is_file()}


def _target_unit(name: str) -> str:
    """The unit an import reaches; a name of the package's own __init__ (`from .. import x`) is "__init__"."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in UNITS else "__init__"


FILES = sorted(PKG.rglob("*.py"))


def test_every_package_is_in_the_table():
    """docs/architecture.md's table names every package of the code, and only those."""
    units = {_unit(p) for p in FILES} - {"__init__"}
    assert units == set(ALLOWED), (sorted(units - set(ALLOWED)), sorted(set(ALLOWED) - units))
    assert ALLOWED["sim"] == {"types", "geometry", "xla", "text", "robot"}      # the table was read


def _violations(path: Path, src: str | None = None) -> list[str]:
    unit = _unit(path)
    if unit == "__init__":
        return []
    return sorted(n for n in _imports(path, src) if (t := _target_unit(n)) not in (unit, "__init__") and t not in ALLOWED[unit])


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(PKG)))
def test_imports_follow_the_layers(path):
    bad = _violations(path)
    assert not bad, f"{path.relative_to(ROOT)} ({_unit(path)}) may not import {bad}"


@pytest.mark.parametrize("unit, src, bad", [
    ("sim", "from ..search.confirm import LocalGraph\n", ["omninav_jax.search.confirm.LocalGraph"]),
    ("memory", "from ..search import frontier\n", ["omninav_jax.search.frontier"]),
    ("agent", "import omninav_jax.eval.run\n", ["omninav_jax.eval.run"]),
    ("search", "from .. import sim\n", ["omninav_jax.sim"]),
    ("sim", "from ..types import LocalGraph\nfrom . import world\n", []),
    ("data", "from ..overrides import apply_overrides\n", []),             # the grammar eval and data share
    ("overrides", "from ..eval import config\n", ["omninav_jax.eval.config"]),
])
def test_the_layer_rule_sees_a_violation(unit, src, bad):
    assert _violations(PKG / unit / "probe.py", src) == bad


def _sim_private_names() -> set[str]:
    """Private names `sim` defines: module-level functions / classes / constants, methods and attributes
    set on `self`."""
    names = set()
    for path in (PKG / "sim").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.name.startswith("_"):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and node.attr.startswith("_"):
                names.add(node.attr)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store) and node.id.startswith("_"):
                names.add(node.id)
    return {n for n in names if not (n.startswith("__") and n.endswith("__"))}


def _sources():
    """(label, source text) of every module outside `sim` that a user or the package runs."""
    for path in FILES:
        if _unit(path) != "sim":
            yield str(path.relative_to(ROOT)), path.read_text()
    for folder in ("experiments", "benchmarks", "scripts"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            yield str(path.relative_to(ROOT)), path.read_text()
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
        yield str(nb.relative_to(ROOT)), "\n".join(l for l in code.splitlines() if not l.lstrip().startswith(("%", "!")))


def test_no_private_name_of_sim_is_used_outside_it():
    private = _sim_private_names()
    assert {"_observe", "_drop"} <= private       # the scan sees the env's private methods
    bad = []
    for label, src in _sources():
        tree = ast.parse(src, label)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in private and not (
                    isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                bad.append(f"{label}:{node.lineno} .{node.attr}")
            elif isinstance(node, ast.ImportFrom) and node.module and ".sim" in f".{node.module}":
                bad += [f"{label}:{node.lineno} import {a.name}" for a in node.names if a.name in private]
    assert not bad, "private names of sim used outside it:\n" + "\n".join(bad)
