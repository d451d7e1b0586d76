"""`tasks.geometry.atan2`, the sampler's angle: NumPy's arctan2 dtype rule, within two ulps of the exact
value, the IEEE special cases, and the only arctan2 the samplers call (NumPy's own differs between
AVX-512 and AVX2 hosts in the last bit, which moved a start's yaw; geometry.atan2's docstring)."""
import inspect
import math
from pathlib import Path

import numpy as np
from hypothesis import example, given, strategies as st

from omninav_jax.eval.tasks import geometry

finite32 = st.floats(-1e4, 1e4, width=32)


@given(st.lists(st.tuples(finite32, finite32), min_size=1, max_size=40))
@example([(6676.68408203125, 9706.3916015625)])
def test_float32_within_two_ulps_of_the_exact_angle(pairs):
    """glibc's atan2f is not correctly rounded: the example is 1.04 ulps from the exact angle (found by
    this test in CI, 2026-12-25), so the bound is two ulps."""
    y, x = (np.array(v, np.float32) for v in zip(*pairs))
    got = geometry.atan2(y, x)
    assert got.dtype == np.float32 and got.shape == y.shape
    exact = np.array([math.atan2(float(b), float(a)) for b, a in pairs])     # float64, then compared in ulps
    assert np.all(np.abs(got.astype(np.float64) - exact) <= 2 * np.spacing(np.abs(exact).astype(np.float32)))
    assert np.all((got >= -np.float32(np.pi)) & (got <= np.float32(np.pi)))


@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6))
def test_float64_is_the_c_library_atan2(y, x):
    got = geometry.atan2(np.float64(y), np.float64(x))
    assert got.dtype == np.float64 and got.shape == () and float(got) == math.atan2(y, x)


def test_special_cases_and_broadcasting():
    z = np.float32(0.0)
    assert geometry.atan2(z, np.float32(-1)) == np.float32(np.pi)
    assert geometry.atan2(-z, np.float32(-1)) == -np.float32(np.pi)
    assert geometry.atan2(z, z) == 0 and geometry.atan2(np.float32(1), z) == np.float32(np.pi / 2)
    got = geometry.atan2(np.ones((2, 1), np.float32), np.array([1, -1, 0], np.float32))
    assert got.shape == (2, 3)
    np.testing.assert_array_equal(got[0], np.float32([np.pi / 4, 3 * np.pi / 4, np.pi / 2]))
    assert geometry.atan2(np.int32(1), np.int32(1)).dtype == np.float64        # NumPy's rule for integers


def test_the_samplers_call_no_numpy_arctan2():
    """Outside geometry.atan2 (whose fallback, without a C math library, is NumPy's)."""
    root = Path(geometry.__file__).resolve().parent
    own = sum(inspect.getsource(f).count("np.arctan2(") for f in (geometry.atan2, geometry._c_atan2f))
    uses = {p.name: p.read_text().count("np.arctan2(") for p in root.glob("*.py")}
    uses["geometry.py"] -= own
    assert not any(uses.values()), uses
