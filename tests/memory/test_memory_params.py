"""Malformed configs and parameters give clear errors; defaults are float32 leaves (no retracing)."""
import jax
import jax.numpy as jnp
import pytest

from omninav_jax.memory.params import MemoryConfig, MemoryParams


@pytest.mark.parametrize("kw, msg", [
    (dict(max_instances=0), "max_instances"), (dict(max_points=2.5), "max_points"),
    (dict(voxel_size=0.0), "voxel_size"), (dict(world_extent=(1.0, 1.0)), "world_origin"),
    (dict(voxel_size=0.0001), "too large for int32"),
])
def test_bad_config(kw, msg):
    with pytest.raises(ValueError, match=msg):
        MemoryConfig(**kw)


def test_config_is_static_and_hashable():
    assert hash(MemoryConfig()) == hash(MemoryConfig())
    assert MemoryConfig().grid_shape == (200, 200)


def test_param_leaves_are_float32_arrays_and_vmap():
    leaves = jax.tree.leaves(MemoryParams())
    assert all(isinstance(x, jax.Array) and not getattr(x, "weak_type", False) for x in leaves)
    sweep = MemoryParams(epsilon=jnp.linspace(0.0, 0.1, 3))          # one leaf batched, the rest shared
    axes = jax.tree.map(lambda _: None, MemoryParams()).replace(epsilon=0)
    out = jax.vmap(lambda p: p.phi_e_pos * (1 - p.epsilon), in_axes=(axes,))(sweep)
    assert out.shape == (3,) and float(out[0]) == pytest.approx(0.15)


@pytest.mark.parametrize("kw, msg", [(dict(tau_death=1.0), "tau_death"), (dict(check_period=0.0), "check_period"),
                                     (dict(phi_s_neg=0.0), "phi_s_neg"), (dict(obstacle_max_height=0.0), "obstacle"),
                                     (dict(explore_range=jnp.float32(0.0)), "explore_range"),
                                     (dict(obstacle_range=jnp.float32(0.0)), "obstacle_range"),
                                     (dict(min_points=-1.0), "min_points"), (dict(tau_region=0.0), "tau_region"),
                                     (dict(r_max=0.0), "r_max"), (dict(near_dist=-0.5), "near_dist")])
def test_bad_params(kw, msg):
    with pytest.raises(ValueError, match=msg):
        MemoryParams(**kw).check()
