"""How a command of `omninav` that compiles starts: a quiet start, JAX's persistent compilation cache, and a
line per long stage. Importing this module imports no JAX (the command checks its config first).

Quiet start (unless `--verbose` or OMNINAV_DEBUG=1):
  - mujoco-mjx 4.2 `print`s "Failed to import warp: ..." (and "... mujoco_warp: ...") to stdout when
    `mujoco.mjx` is imported without its optional GPU backend, NVIDIA Warp: the first import of
    `mujoco.mjx` runs with stdout captured, and every other line it printed is printed again;
  - XLA logs the "Very slow compile?" banner (slow_operation_alarm.cc: a compile still running after
    2 minutes, as the agent's rollout is on a CPU) through its C++ log at level ERROR: TF_CPP_MIN_LOG_LEVEL=3
    (set before JAX loads, unless the environment sets it) keeps only FATAL lines. XLA has no narrower
    switch; its errors that matter reach Python as exceptions.

Compile cache folder, the first that applies: `--no-compile-cache` (none), `--compile-cache DIR`,
JAX_COMPILATION_CACHE_DIR (tests/conftest.py sets it), $OMNINAV_CACHE/jax, ~/.cache/omninav_jax/jax.
Programs that compiled in at least MIN_COMPILE_S are written there, so a second `omninav run` of the same
config loads its episode pool instead of compiling it (BENCHMARKS.md: the quick run's cold and warm start).
"""
from __future__ import annotations

import contextlib
import io
import os
import sys
import time
from pathlib import Path

MIN_COMPILE_S = 1.0     # JAX's default: smaller programs recompile faster than a disk entry pays off
_MJX_NOISE = ("Failed to import warp:", "Failed to import mujoco_warp:")


def debug(environ=os.environ) -> bool:
    """OMNINAV_DEBUG set to anything but "", "0": tracebacks for user errors, and no quiet start."""
    return environ.get("OMNINAV_DEBUG", "") not in ("", "0")


def add_options(ap, compiles: bool = True):
    """The options every command that compiles takes (`start` reads them)."""
    ap.add_argument("--verbose", action="store_true",
                    help="keep the start's library noise (mujoco-mjx's warp line, XLA's slow-compile banner)")
    if compiles:
        ap.add_argument("--compile-cache", metavar="DIR", default=None,
                        help="JAX's persistent compilation cache folder (default: JAX_COMPILATION_CACHE_DIR, "
                             "else $OMNINAV_CACHE/jax, else ~/.cache/omninav_jax/jax)")
        ap.add_argument("--no-compile-cache", action="store_true", help="compile everything afresh, store nothing")


def cache_root(environ=os.environ) -> Path:
    """The user cache folder of omninav_jax: $OMNINAV_CACHE, else ~/.cache/omninav_jax."""
    return Path(environ.get("OMNINAV_CACHE") or Path.home() / ".cache" / "omninav_jax")


def compile_cache_dir(folder: str | None = None, off: bool = False, environ=os.environ) -> Path | None:
    """The persistent compilation cache folder (None: off), by the order of the module docstring."""
    if off:
        return None
    if folder:
        return Path(folder).expanduser()
    if environ.get("JAX_COMPILATION_CACHE_DIR"):
        return Path(environ["JAX_COMPILATION_CACHE_DIR"])
    return cache_root(environ) / "jax"


def quiet_env(environ=os.environ):
    """The environment half of the quiet start (before JAX is imported)."""
    environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def import_mjx_quietly():
    """Import `mujoco.mjx` with mujoco-mjx's missing-warp lines dropped (the other printed lines kept)."""
    if "mujoco.mjx" in sys.modules:
        return
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            import mujoco.mjx  # noqa: F401
    finally:
        kept = [line for line in buf.getvalue().splitlines(keepends=True) if not line.startswith(_MJX_NOISE)]
        sys.stdout.write("".join(kept))


def use_compile_cache(folder: Path | None):
    """Point JAX's persistent compilation cache at `folder` (None: off); before the first compile."""
    import jax

    if folder is None:
        jax.config.update("jax_enable_compilation_cache", False)
        return
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)


def start(a, mujoco: bool = True) -> Path | None:
    """Start a command from its parsed options (`add_options`): the quiet start unless verbose, then JAX
    with the compile cache; `mujoco`: the command simulates (imports `mujoco.mjx`). Returns the cache folder."""
    loud = getattr(a, "verbose", False) or debug()
    if not loud:
        quiet_env()
    if mujoco and not loud:
        import_mjx_quietly()
    folder = compile_cache_dir(getattr(a, "compile_cache", None), getattr(a, "no_compile_cache", False))
    use_compile_cache(folder)
    return folder


def say(*args):
    """print, flushed: a command's progress lines appear when written, also through a pipe."""
    print(*args, flush=True)


@contextlib.contextmanager
def stage(log, text: str, note: str = ""):
    """`text (note) ...` before a long stage and `text: N s` after it (nothing when `log` is None)."""
    if log is None:
        yield
        return
    log(f"{text}{f' ({note})' if note else ''} ...")
    t = time.perf_counter()
    yield
    log(f"{text}: {time.perf_counter() - t:.0f} s")
