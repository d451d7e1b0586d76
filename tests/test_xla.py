"""`xla.cpu_fusion_barrier`: values pass through unchanged (jit, vmap, grad), and on the CPU backend the
compiled program has two fusions where it would have one."""
import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax.xla import cpu_fusion_barrier


def test_values_pass_through_jit_vmap_and_grad():
    x = jnp.arange(6.0).reshape(2, 3)
    f = jax.jit(jax.vmap(lambda r: cpu_fusion_barrier((r * 2.0, r.astype(jnp.int32)))))
    a, b = f(x)
    np.testing.assert_array_equal(np.asarray(a), 2 * np.arange(6.0).reshape(2, 3))
    np.testing.assert_array_equal(np.asarray(b), np.arange(6).reshape(2, 3))
    g = jax.grad(lambda r: jnp.sum(cpu_fusion_barrier(r * r)))(x)
    np.testing.assert_array_equal(np.asarray(g), 2 * np.asarray(x))


def test_the_cpu_program_splits_the_fusion_there():
    assert jax.default_backend() == "cpu"

    def fusions(f):
        hlo = jax.jit(f).lower(jnp.ones(4)).compile().as_text()
        return sum(line.startswith("%fused_computation") for line in hlo.splitlines())   # definitions

    assert fusions(lambda r: (r + 1.0) * 2.0) == 1
    assert fusions(lambda r: cpu_fusion_barrier(r + 1.0) * 2.0) == 2
