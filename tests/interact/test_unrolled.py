"""The unrolled 3x3 algebra (nested lists, trace-time constant folding) against NumPy, and the IK built on
it against a NumPy DLS written from MuJoCo's FK and Jacobian."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from hypothesis import given, settings, strategies as st

from omninav_jax.interact import ik, robot, unrolled as U
from reference import interact as ref

M = robot.load_model()
CHAIN = robot.ArmChain.from_model(M)


def _mixed(rng, shape, batch):
    """A nested list whose entries are random arrays [batch] or Python floats among 0, 1, −1, 0.5."""
    if len(shape) > 1:
        return [_mixed(rng, shape[1:], batch) for _ in range(shape[0])]
    out = []
    for _ in range(shape[0]):
        if rng.random() < 0.5:
            out.append(float(rng.choice([0.0, 1.0, -1.0, 0.5])))
        else:
            out.append(jnp.asarray(rng.normal(size=batch), jnp.float32))
    return out


def _np(x, batch):
    return np.stack([_np(e, batch) for e in x], -1) if isinstance(x, list) else np.broadcast_to(np.asarray(x), batch)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_algebra_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    b = (4,)
    a, m, u, v = _mixed(rng, (3, 3), b), _mixed(rng, (3, 3), b), _mixed(rng, (3,), b), _mixed(rng, (3,), b)
    A = np.stack([_np(row, b) for row in a], -2)                       # [b, 3, 3], rows stacked
    Mm = np.stack([_np(row, b) for row in m], -2)
    Uu, V = _np(u, b), _np(v, b)

    def close(x, y):
        np.testing.assert_allclose(_np(x, b), y, rtol=1e-5, atol=1e-5)

    np.testing.assert_allclose(np.stack([_np(row, b) for row in U.matmul(a, m)], -2), A @ Mm, rtol=1e-5, atol=1e-5)
    close(U.matvec(a, u), np.einsum("bij,bj->bi", A, Uu))
    close(U.cross(u, v), np.cross(Uu, V))
    close(U.dot(u, v), np.sum(Uu * V, -1))
    close(U.vsub(u, v), Uu - V)
    close(U.trace_ab_t(a, m), np.einsum("bij,bij->b", A, Mm))
    close(U.trace_ab_t(a, m, (1, 2)), np.einsum("bij,bij->b", A[..., 1:], Mm[..., 1:]))


@settings(max_examples=20, deadline=None)
@given(st.floats(-np.pi, np.pi), st.integers(0, 2))
def test_axis_angle_matches_numpy(angle, k):
    axis = [0.0, 0.0, 0.0]
    axis[k] = 1.0
    got = U.axis_angle(axis, jnp.cos(jnp.float32(angle)), jnp.sin(jnp.float32(angle)))
    got = np.array([[float(np.asarray(e)) for e in row] for row in got])
    np.testing.assert_allclose(got, ref.axis_angle_matrix(axis, angle), atol=1e-6)


def test_ik_iterations_match_numpy_dls():
    """A few DLS iterations from random seeds, plain and with the symmetric gripper, equal the NumPy DLS on
    MuJoCo's FK and Jacobian; the batch may have any leading shape."""
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(CHAIN.lower), np.asarray(CHAIN.upper)
    q_goal = rng.uniform(lo, hi, (2, 4, 6)).astype(np.float32)
    p, r = robot.ee_pose(CHAIN, jnp.asarray(q_goal))
    q0 = np.clip(q_goal + rng.normal(0, 0.3, q_goal.shape), lo, hi).astype(np.float32)
    d = mujoco.MjData(M)
    site = M.site(robot.EE_SITE).id
    qi, di = robot.arm_qpos_index(M), robot.arm_dof_index(M)
    for sym in (False, True):
        rg = np.asarray(r) @ ik.HALF_TURN if sym else np.asarray(r)          # the twin goal: equivalent when symmetric
        q, pe, re_ = ik.solve_ik(CHAIN, p, jnp.asarray(rg), jnp.asarray(q0), 3, 0.005, 0.3, 1.0, symmetric=sym)
        assert q.shape == (2, 4, 6) and pe.shape == re_.shape == (2, 4)
        for i in np.ndindex(2, 4):
            want = ref.dls_ik(M, d, site, qi, di, lo, hi, np.asarray(p[i], float), rg[i].astype(float),
                              q0[i], 3, 0.005, 0.3, 1.0, sym)
            np.testing.assert_allclose(np.asarray(q[i]), want, atol=2e-4)
            d.qpos[:] = 0
            d.qpos[qi] = want
            mujoco.mj_kinematics(M, d)
            assert abs(float(pe[i]) - np.linalg.norm(d.site_xpos[site] - np.asarray(p[i]))) < 1e-4
            rr = d.site_xmat[site].reshape(3, 3)
            tr = np.trace(rg[i] @ rr.T)
            if sym:
                tr = max(tr, np.trace(rg[i] @ ik.HALF_TURN @ rr.T))
            assert abs(float(re_[i]) - np.arccos(np.clip((tr - 1) / 2, -1, 1))) < 2e-3
