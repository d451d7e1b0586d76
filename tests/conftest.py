import gc
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "offline")
# JAX's persistent compilation cache, in the checkout (git-ignored; a clean clone starts empty): a program
# compiled by one test module is loaded, not recompiled, by another module, a subprocess or a notebook kernel
# that builds the same program (tests/test_notebooks.py's notebooks reuse the rollouts of tests/eval/ when
# those modules ran first, in either of scripts/test.sh's two workers). The environment variable reaches
# subprocesses and kernels; compiles under 1 s are not stored. A half-written entry read by the other worker
# fails to load and is compiled instead (JAX warns).
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".jax_cache"))
# XLA's CPU backend at LLVM optimisation level 0: the suite's time is mostly XLA compiles of programs that then
# run a few tiny steps, and level 0 compiles the agent's pool ~25% faster (jit(advance) of the tiny run:
# 75 s against 101 s, measured on this 2-core machine). The same programs and, but for one case, the same
# results (XLA never enables fast-math here): the progress map's two traversal forms, bit-equal at the
# default level, can break an exact lattice-corner tie differently at level 0, so that property runs in a
# subprocess at the default level (test_progress_map.py). Speed is measured in benchmarks/, at the default
# level. Subprocesses inherit the flag (they append to XLA_FLAGS).
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import pytest
from hypothesis import HealthCheck, settings

# jit compiles dominate on 2 cores: keep example counts moderate and never time individual examples.
settings.register_profile("ci", max_examples=40, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci")


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """After each test module, drop JAX's in-memory caches: a long session otherwise keeps every compiled
    program (and its JIT code mappings) alive, and the suite's last modules failed to link code ("LLVM
    compilation error: Cannot allocate memory", measured). Programs needed again come from the persistent
    cache above."""
    yield
    import jax

    jax.clear_caches()
    gc.collect()
