"""InteractParams / InteractConfig: float32 leaves (no retrace across sweeps), presets, validation."""
import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from omninav_jax.agent.methods import get as method_params
from omninav_jax.interact import base_pose as bp
from omninav_jax.interact.params import InteractConfig, InteractParams


def test_leaves_are_float32_or_bool_arrays():
    for k, v in vars(InteractParams()).items():
        assert isinstance(v, jax.Array), k
        assert v.dtype in (jnp.float32, jnp.bool_), (k, v.dtype)


def test_sweeping_values_does_not_retrace():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def f(p):
        return bp.j_collision(jnp.ones((4, 3)), jnp.ones(4, bool), p.r_b, p.delta_safe) + p.w_align
    chex.clear_trace_counter()
    for r in (0.3, 0.4, 0.5):
        f(InteractParams().replace(r_b=jnp.float32(r)))
    f(method_params("okrobot_star").interact)


def test_methods_are_values():
    om, ok = method_params("omninav").interact, method_params("okrobot_star").interact
    assert bool(om.base_alignment) and bool(om.recovery)
    assert not bool(ok.base_alignment) and not bool(ok.recovery)
    assert bool(method_params("without_recovery").interact.base_alignment)
    assert not bool(method_params("without_base_alignment").interact.base_alignment)
    stacked = jax.tree.map(lambda *x: jnp.stack(x), om, ok)
    assert stacked.recovery.shape == (2,)
    with pytest.raises(ValueError, match="unknown method"):
        method_params("nope")


def test_check_rejects_bad_values():
    InteractParams().check()
    with pytest.raises(ValueError, match="w_align"):
        InteractParams(w_align=jnp.float32(-1)).check()
    with pytest.raises(ValueError, match="must not all be 0"):
        InteractParams(w_align=jnp.float32(0), w_reach=jnp.float32(0), w_collision=jnp.float32(0)).check()
    with pytest.raises(ValueError, match="manip_retries"):
        InteractParams(manip_retries=jnp.float32(1.5)).check()
    for k, bad in (("inertia", -0.1), ("okrobot_w_obs", -1.0), ("okrobot_ideal", 0.0)):
        with pytest.raises(ValueError, match=k):
            InteractParams(**{k: jnp.float32(bad)}).check()
    with pytest.raises(ValueError, match="particles"):
        InteractConfig(particles=0)
    np.testing.assert_allclose(float(InteractParams().inertia), 0.7298, rtol=1e-6)
