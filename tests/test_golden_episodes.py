"""Moving code moves no result: fixed traced episodes of every navigation task (tests/golden.py's "nav"
program) give the per-step actions and records stored in tests/golden/episodes.npz, bit for bit on the CPU
model that wrote it. The "pick" program's arrays are compared by tests/eval/test_pickplace_sampled.py, which
checks the same run's rows (one run of the manipulation program in the suite).

On another CPU model or vector level (`golden.cpu_model`: "AMD EPYC (avx2)") XLA and NumPy may emit other
vector code, so floats there are held to 1e-4 relative + 1e-5 absolute, and every integer and boolean
(modes, subtasks, goals, candidates, stops, success) still exactly. Measured: an AVX-512 AMD EPYC gives the
AVX2 host's arrays bit for bit, since the samplers' angles and the reachability shell stopped depending on
the host (golden.cpu_model's docstring); before that, a 1-ulp start yaw and a per-machine shell moved them."""
import types

import numpy as np
import pytest

import golden
from record_checks import assert_stop_reasons_agree

STORED = np.load(golden.PATH, allow_pickle=False)
SAME_CPU = str(STORED["_cpu"]) == golden.cpu_model()


NAV = sorted(k for k in STORED.files if k.startswith("nav/"))


@pytest.fixture(scope="module")
def now():
    """The current code's navigation arrays (golden.run("nav"): compiled and run), once for the module. Not
    at import: every test worker imports every module to collect it, so each of scripts/test.sh's two
    workers compiled and ran the program before its first test (~200 s each on a cold compile cache)."""
    return golden.run("nav")


# arrays the current code records that the stored file predates (new record fields that move nothing):
# every stored array must still be recorded and equal; only these may be extra
ADDED_SINCE = {f"nav/record/{f}"                 # TaskRecord.end_xy (issue 35), the stop fields (issue 34)
               for f in ("end_xy", "stop_reason", "stop_category", "stop_dist")}


def test_the_same_arrays_are_recorded(now):
    stored = set(NAV)
    assert stored <= set(now), sorted(stored - set(now))
    assert set(now) - stored == ADDED_SINCE - stored


def test_the_episodes_exercise_every_task_and_ending():
    """The fixed set is worth comparing: agents moved, subtasks ended by stops, the manipulation skill ran."""
    for prog in ("nav", "pick"):
        steps = STORED[f"{prog}/step/base"]      # every row travelled (path length: a row may end near its start)
        assert np.all(np.linalg.norm(np.diff(steps[:, :, :2], axis=1), axis=-1).sum(-1) > 0.1), prog
    assert STORED["nav/record/stopped"].any() and STORED["nav/record/ended"][:, 1:].any()
    assert (STORED["pick/step/manip_phase"] >= 0).any()


@pytest.mark.parametrize("name", NAV)
def test_identical_to_the_stored_episodes(now, name):
    golden.assert_same(name, STORED[name], now[name], SAME_CPU)


def test_every_navigation_row_ends_for_a_recorded_reason(now):
    """Every row of the fixed episodes (ObjectNav, InstanceNav, dynamic; two methods each) ends each real
    subtask with a stop reason that agrees with its record (record_checks)."""
    fields = ("stop_reason", "success", "stopped", "ended", "steps", "stop_category", "stop_dist")
    n = np.asarray(golden.nav_setup().rows[0].num_subtasks)
    for t in ("objectnav", "instancenav", "dynamic"):
        rows = [i for i, (task, _) in enumerate(golden.NAV_ROWS) if task == t]
        rec = types.SimpleNamespace(**{f: now[f"nav/record/{f}"][rows] for f in fields})
        assert_stop_reasons_agree(rec, n[rows], golden.NAV_STEPS, t)
