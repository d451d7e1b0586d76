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


# scripts/test.sh's `--dist loadfile` hands a whole file to the worker that asks next (a worker asks when 2 of
# its tests are left), by default the files with the most tests first: long files of few tests (the notebooks,
# pool = episode) started late and the suite's end waited for them. Instead these files go first, and a file
# that loads a program another one compiles (the persistent cache above) comes after it, so that the program
# is on disk when it asks: test_pool_equals_episode after test_run_resume (the tiny pool), the notebooks after
# test_rollout (dynamic_memory's relocation episode) and test_run_resume (ablations' tiny pool). Cold-cache
# seconds on 2 workers: run_resume ~200, golden ~220, pool = episode ~240, rollout ~120, notebooks ~150,
# world ~110, instances ~75, progress_map ~60, manipulate ~60; the data files (world round trip ~80,
# detectors ~55 (MiniLM), map end to end ~60) from a loaded machine. A fresh clone's whole suite beside a
# helper's tests (2026-12-24, --durations): golden 1,120 s (then nav + pick: 204 + 342 s idle, pick now in
# test_pickplace_sampled), pool = episode 884, run_resume 545, pickplace_sampled 355, notebooks 330,
# rollout ~390, the hand-picked pick episode 206 (now gone: golden's pick rows are the sampled test's).
# The other files follow in xdist's order.
HEAVY_FIRST = (
    "tests/eval/test_pickplace_sampled.py",           # ~300 s: 3 rows x 250 steps, golden's "pick" program
    "tests/eval/test_run_resume.py",
    "tests/test_golden_episodes.py",
    "tests/eval/test_pool_equals_episode.py",
    "tests/eval/test_rollout.py",
    "tests/sim/test_world.py",
    "tests/memory/test_instances.py",
    "tests/test_notebooks.py",        # after test_rollout has compiled dynamic_memory's episode program
    "tests/memory/test_progress_map.py",
    "tests/agent/test_manipulate.py",
    "tests/data/test_world_roundtrip.py",
    "tests/data/test_detectors.py",
    "tests/data/test_map_end_to_end.py",
)


def pytest_xdist_make_scheduler(config, log):
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class HeavyFirst(LoadFileScheduling):
        def _assign_work_unit(self, node):
            for scope in HEAVY_FIRST:            # (workqueue: scope -> tests, in the order xdist hands them out)
                if scope in self.workqueue:
                    self.workqueue.move_to_end(scope, last=False)
                    break
            super()._assign_work_unit(node)

    return HeavyFirst(config, log)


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
