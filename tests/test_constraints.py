"""constraints.txt, the lock file scripts/env.sh installs with (README, "Pinned versions").

It parses (every line a comment or `name==version`, each name once), it pins the packages the results
depend on and every dependency pyproject.toml names, and the interpreter running the suite has the pinned
versions of jax, jaxlib, mujoco, mujoco-mjx and numpy: CI fails when the lock and the install drift apart
(upgrade with scripts/lock.sh, then run the suite). No network, nothing imported but importlib.metadata.
"""
import re
import tomllib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "constraints.txt"
PIN = re.compile(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9][A-Za-z0-9.+!_-]*)")
MUST_PIN = ["jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "torch", "sentence-transformers"]
MUST_MATCH = ["jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy"]


def _norm(name: str) -> str:
    """PEP 503 normalized name: `pytorch_kinematics` and `PyTorch-Kinematics` are one package."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins() -> dict[str, str]:
    pins = {}
    for n, line in enumerate(LOCK.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        m = PIN.fullmatch(line)
        assert m, f"constraints.txt:{n}: not `name==version`: {line!r}"
        name = _norm(m[1])
        assert name not in pins, f"constraints.txt:{n}: {m[1]} pinned twice"
        pins[name] = m[2]
    return pins


def test_lock_parses_and_pins_the_core_packages():
    pins = _pins()
    assert len(pins) > 50, "constraints.txt should pin the whole environment, not a handful"
    missing = [p for p in MUST_PIN if _norm(p) not in pins]
    assert not missing, f"constraints.txt does not pin {missing}"


def test_lock_header_says_how_it_was_made():
    header = "\n".join(l for l in LOCK.read_text().splitlines() if l.startswith("#"))
    assert re.search(r"Python 3\.\d+\.\d+", header) and "scripts/lock.sh" in header


def test_every_declared_dependency_is_pinned():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in ("test", "bench"):
        reqs += project["optional-dependencies"][extra]
    names = {_norm(re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", r)[0]) for r in reqs}
    missing = sorted(names - set(_pins()))
    assert not missing, f"pyproject.toml names {missing}, constraints.txt does not pin them (scripts/lock.sh)"


@pytest.mark.parametrize("name", MUST_MATCH)
def test_installed_version_is_the_pinned_one(name):
    pinned = _pins()[_norm(name)]
    try:
        installed = version(name)
    except PackageNotFoundError:
        pytest.fail(f"{name} is pinned ({pinned}) but not installed")
    assert installed == pinned, (
        f"{name} {installed} is installed, constraints.txt pins {pinned}: reinstall (scripts/env.sh) or "
        f"upgrade the lock (scripts/lock.sh) and rerun the suite")
