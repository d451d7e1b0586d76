"""The reachability shell's file and cache: built once per model and settings (ψ on the grid → W → the
fit), saved as a plain npz (no pickle) named and keyed by `shell_key`, checked field by field on load.

`get_shell()` is the entry point: this robot's shell as shipped beside its MJCF (`PACKAGED_DIR`), else from
the cache (`$OMNINAV_CACHE/shells`, default ~/.cache/omninav_jax/shells), built (~16 s) where missing. The
key hashes the MJCF bytes, so editing the model invalidates every stored shell, the shipped one included
(rebuild it with `XLA_FLAGS=--xla_backend_optimization_level=0 omninav shell build --out omninav_jax/robot
--no-plot`, the test suite's XLA setting, in a change that says it moves results).

Why a shipped file: a build is reproducible only under the same XLA settings. The fit's 300 Adam steps
amplify float reduction order, which XLA's CPU backend picks by its flags: builds on one CPU at optimisation
level 0 (the test suite's), at the default level, and without XLA's YNNPACK kernels gave E_out entries that
differ in the third digit (ψ equal bit for bit), and a pick episode's base alignment parted from step 13.
The cache kept whichever build ran first on a machine (a test, a run, a GPU job), so the same code planned
with different shells on different machines. The shipped file is the level-0 build the test suite has always
made: the stored golden episodes (tests/golden/) are unchanged by it (2026-12-25).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import time
import zipfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from . import reachability, robot, shell_fit
from .reachability import ShellConfig
from .shell import Shell

FORMAT_VERSION = 2
PACKAGED_DIR = robot.MODEL_PATH.parent        # the shipped shell of the default model and settings


def shell_key(cfg: ShellConfig, model_path=None) -> str:
    """sha256 of the MJCF bytes, the build settings (sorted JSON) and FORMAT_VERSION: the file's identity."""
    h = hashlib.sha256()
    h.update(Path(model_path or robot.MODEL_PATH).read_bytes())
    h.update(json.dumps(dataclasses.asdict(cfg), sort_keys=True).encode())
    h.update(str(FORMAT_VERSION).encode())
    return h.hexdigest()


def default_cache_dir() -> Path:
    """$OMNINAV_CACHE/shells (default ~/.cache/omninav_jax/shells)."""
    return Path(os.environ.get("OMNINAV_CACHE", Path.home() / ".cache" / "omninav_jax")) / "shells"


def shell_path(cfg: ShellConfig, out_dir=None, model_path=None) -> Path:
    """out_dir (default `default_cache_dir()`) / shell-<first 16 hex digits of the key>.npz."""
    return Path(out_dir or default_cache_dir()) / f"shell-{shell_key(cfg, model_path)[:16]}.npz"


def build_shell(cfg: ShellConfig = ShellConfig(), out_dir=None, model_path=None, progress=None) -> tuple[Shell, dict, Path]:
    """Sample ψ on the grid, threshold into W, fit the shell, save it. Returns (shell, info, path)."""
    t0 = time.perf_counter()
    chain = robot.chain_for(model_path)
    sc = reachability.reachability_scores(cfg, chain, progress=progress)
    in_w = sc["psi"] >= cfg.psi_th                           # Eq. high_reachability
    shell, met = shell_fit.fit_shell(sc["points"], in_w, cfg.fit_steps, cfg.fit_sharpness)
    info = dict(met, problems=sc["problems"], ik_seconds=sc["ik_seconds"], solved_per_round=sc["solved_per_round"],
                build_seconds=time.perf_counter() - t0, built_with=_build_host())
    path = shell_path(cfg, out_dir, model_path)
    save_shell(path, shell, sc["points"], sc["psi"], cfg, info, model_path)
    return shell, info, path


def _build_host() -> str:
    """Where a shell was built (its bits depend on it): JAX version, backend, CPU, XLA_FLAGS."""
    import jax

    return (f"jax {jax.__version__} on {jax.default_backend()}, {platform.machine()} {platform.processor()}, "
            f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")


def save_shell(path, shell: Shell, points, psi, cfg: ShellConfig, info: dict, model_path=None) -> None:
    """npz without pickled objects; written to a temporary file, then renamed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(format_version=FORMAT_VERSION, key=shell_key(cfg, model_path),
                model_sha256=robot.model_hash(model_path), config=dataclasses.asdict(cfg),
                info={k: v for k, v in info.items()})
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, c_out=np.asarray(shell.c_out), E_out=np.asarray(shell.E_out), c_in=np.asarray(shell.c_in),
             E_in=np.asarray(shell.E_in), points=np.asarray(points, np.float32), psi=np.asarray(psi, np.float32),
             meta=np.array(json.dumps(meta)))
    os.replace(tmp, path)


class ShellFileError(ValueError):
    """A shell file that is missing, truncated, malformed, or not a shell of this model."""


_SHAPES = dict(c_out=(3,), E_out=(3, 3), c_in=(3,), E_in=(3, 3))


def load_shell(path, expect_key: str | None = None) -> tuple[Shell, dict]:
    """Read a shell file written by `save_shell`. Raises ShellFileError naming the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise ShellFileError(f"{path}: no such shell file")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise ShellFileError(f"{path}: not a readable shell file (truncated or corrupt): {e}") from None
    for k, shp in list(_SHAPES.items()) + [("meta", ())]:
        if k not in data:
            raise ShellFileError(f"{path}: field '{k}' missing")
        if data[k].shape != shp:
            raise ShellFileError(f"{path}: field '{k}' has shape {data[k].shape}, expected {shp}")
    try:
        meta = json.loads(str(data["meta"]))
    except json.JSONDecodeError as e:
        raise ShellFileError(f"{path}: field 'meta' is not JSON: {e}") from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise ShellFileError(f"{path}: field 'meta.format_version' is {meta.get('format_version')}, expected {FORMAT_VERSION}")
    if expect_key is not None and meta.get("key") != expect_key:
        raise ShellFileError(f"{path}: field 'meta.key' does not match this model and settings")
    for k in _SHAPES:
        if not np.all(np.isfinite(data[k])):
            raise ShellFileError(f"{path}: field '{k}' has non-finite values")
    for k in ("E_out", "E_in"):
        e = data[k]
        if not np.allclose(e, e.T, atol=1e-5) or np.linalg.eigvalsh(0.5 * (e + e.T)).min() <= 0:
            raise ShellFileError(f"{path}: field '{k}' is not symmetric positive definite")
    shell = Shell(**{k: jnp.asarray(data[k], jnp.float32) for k in _SHAPES})
    extra = dict(meta=meta, points=data.get("points"), psi=data.get("psi"))
    return shell, extra


def get_shell(cfg: ShellConfig = ShellConfig(), cache_dir=None, model_path=None, progress=None) -> Shell:
    """The shell for this model and settings: the shipped file (`PACKAGED_DIR`) where one matches the key, else
    loaded from the cache (`cache_dir`, default `default_cache_dir()`), else built and cached."""
    shipped = shell_path(cfg, PACKAGED_DIR, model_path)
    if shipped.is_file():
        return load_shell(shipped, expect_key=shell_key(cfg, model_path))[0]
    path = shell_path(cfg, cache_dir, model_path)
    if path.is_file():
        return load_shell(path, expect_key=shell_key(cfg, model_path))[0]
    return build_shell(cfg, cache_dir, model_path, progress)[0]
