"""The culled camera's ray-geom tests (`camera._ray_boxes`, `camera._ray_round`: one array per axis) against
MJX's own ray functions, on random geoms and rays: rotated and axis-aligned geoms, rays from outside and
inside, directions with zero components, grazing rays."""
import jax
import mujoco
import numpy as np
from hypothesis import given, settings, strategies as st
from mujoco.mjx._src.ray import _ray_box
from mujoco.mjx._src.ray import _ray_capsule as ray_capsule
from mujoco.mjx._src.ray import _ray_ellipsoid as ray_ellipsoid
from mujoco.mjx._src.ray import _ray_sphere as ray_sphere

from omninav_jax.sim import camera

K, N = 12, 256
SLAB = jax.jit(camera._ray_boxes)
# MJX per (ray, box), on the ray expressed in the box's frame, as mjx.ray calls it.
MJX = jax.jit(jax.vmap(jax.vmap(_ray_box, (0, 0, 0)), (None, None, 0)))


def _rotations(rng, k):
    q = np.linalg.qr(rng.normal(size=(k, 3, 3)))[0]
    axis_aligned = rng.random(k) < 0.3                     # some boxes unrotated: zero direction components
    q[axis_aligned] = np.eye(3)
    return q.astype(np.float32)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_slab_matches_mjx_ray_box(seed):
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.05, 1.0, (K, 3)).astype(np.float32)
    xmat = _rotations(rng, K)
    centre = rng.uniform(-2, 2, (K, 3)).astype(np.float32)
    origin = rng.uniform(-2, 2, 3).astype(np.float32)
    inside = rng.random(K) < 0.2                           # some boxes contain the ray origin
    centre[inside] = origin + rng.uniform(-0.04, 0.04, (inside.sum(), 3))
    vec = rng.normal(size=(N, 3)).astype(np.float32)
    vec[: N // 8, rng.integers(0, 3)] = 0.0                # world directions with a zero component
    vec[N // 8: N // 4] = np.eye(3, dtype=np.float32)[rng.integers(0, 3, N // 8)]
    lp = np.einsum("kji,kj->ki", xmat, origin - centre)    # ray origin in each box's frame
    lv = np.einsum("kji,nj->nki", xmat, vec)
    got = np.asarray(SLAB(size, lp, xmat, vec))
    want = np.asarray(MJX(size, lp, lv))
    assert got.shape == (N, K)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    hit = np.isfinite(want)
    np.testing.assert_allclose(got[hit], want[hit], rtol=1e-5, atol=1e-5)
    # From inside a box every ray hits it (the exit face), at a distance within the box's diagonal.
    sel = np.flatnonzero(inside & np.all(np.abs(lp) < size, -1))
    assert np.isfinite(got[:, sel]).all()
    assert (got[:, sel] <= 2 * np.linalg.norm(size[sel], axis=-1) / np.linalg.norm(vec, axis=-1)[:, None] + 1e-5).all()


ROUND = {int(mujoco.mjtGeom.mjGEOM_SPHERE): ray_sphere, int(mujoco.mjtGeom.mjGEOM_CAPSULE): ray_capsule,
         int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): ray_ellipsoid}
ROUND_CAST = jax.jit(camera._ray_round, static_argnums=0)
MJX_ROUND = {t: jax.jit(jax.vmap(jax.vmap(f, (0, 0, 0)), (None, None, 0))) for t, f in ROUND.items()}


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(sorted(ROUND)))
def test_round_geoms_match_mjx(seed, geom_type):
    """Spheres, capsules and ellipsoids on one array per axis (`camera._ray_round`) against MJX's functions."""
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.05, 1.0, (K, 3)).astype(np.float32)
    xmat = _rotations(rng, K)
    centre = rng.uniform(-2, 2, (K, 3)).astype(np.float32)
    origin = rng.uniform(-2, 2, 3).astype(np.float32)
    inside = rng.random(K) < 0.2
    centre[inside] = origin + rng.uniform(-0.02, 0.02, (inside.sum(), 3))
    # Rays aimed near the geoms' centres, so that most hit and many graze.
    idx = rng.integers(0, K, N)
    aim = centre[idx] + rng.normal(0, 0.7, (N, 3)) * size[idx, :1]       # within ~ a radius of the centre
    vec = (aim - origin).astype(np.float32)
    vec[: N // 8] = np.eye(3, dtype=np.float32)[rng.integers(0, 3, N // 8)]
    lp = np.einsum("kji,kj->ki", xmat, origin - centre)
    lv = np.einsum("kji,nj->nki", xmat, vec)
    got = np.asarray(ROUND_CAST(geom_type, size, lp, xmat, vec))
    want = np.asarray(MJX_ROUND[geom_type](size, lp, lv))
    assert np.isfinite(want).any(1).mean() > 0.3           # not vacuous: most rays hit the geom they aim at
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    hit = np.isfinite(want)
    np.testing.assert_allclose(got[hit], want[hit], rtol=1e-4, atol=1e-4)
