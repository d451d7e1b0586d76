"""The closed-form IK against MuJoCo's FK: every configuration within the limits is among the branches of
its own EE pose, every branch called solvable reaches the pose, the symmetric twin is reached, poses out of
reach have no solvable branch; and the shell build's restart k takes the k-th qualifying branch."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from hypothesis import given, settings, strategies as st

from omninav_jax.interact import analytic_ik, reachability as R, robot

M = robot.load_model()
CHAIN = robot.ArmChain.from_model(M)
LO, HI = np.asarray(CHAIN.lower), np.asarray(CHAIN.upper)
SITE = M.site(robot.EE_SITE).id
QI = robot.arm_qpos_index(M)
_branches = jax.jit(lambda p, r: analytic_ik.branches(CHAIN, p, r))
_branches_sym = jax.jit(lambda p, r: analytic_ik.branches(CHAIN, p, r, symmetric=True))
_pick = jax.jit(lambda p, r, k: R.closed_form_ik(CHAIN, p, r, k))


def _mj_pose(q):
    d = mujoco.MjData(M)
    d.qpos[QI] = q
    mujoco.mj_kinematics(M, d)
    return d.site_xpos[SITE].copy(), d.site_xmat[SITE].reshape(3, 3).copy()


def _wrap(a):
    return np.angle(np.exp(1j * a))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_every_configuration_is_a_branch_of_its_pose(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(LO, HI, (16, 6)).astype(np.float32)
    p, r = map(np.asarray, zip(*[_mj_pose(x) for x in q]))
    qb, ok = map(np.asarray, _branches(jnp.asarray(p, jnp.float32), jnp.asarray(r, jnp.float32)))
    assert qb.shape == (16, 8, 6) and ok.shape == (16, 8)
    dist = np.abs(_wrap(qb - q[:, None])).max(-1)                        # [16, 8]
    assert np.all(dist.min(1) < 2e-3), dist.min(1)
    assert np.all(ok[np.arange(16), dist.argmin(1)])
    for i, k in zip(*np.nonzero(ok)):
        pk, rk = _mj_pose(qb[i, k])
        assert np.linalg.norm(pk - p[i]) < 1e-4
        assert np.arccos(np.clip((np.trace(rk @ r[i].T) - 1) / 2, -1, 1)) < 2e-3


def test_symmetric_twin_and_out_of_reach():
    rng = np.random.default_rng(5)
    q = rng.uniform(LO, HI, (32, 6)).astype(np.float32)
    p, r = robot.ee_pose(CHAIN, jnp.asarray(q))
    twin = r @ R._FLIP                                                   # the same grasp, the gripper turned
    qb, ok = map(np.asarray, _branches_sym(p, twin))
    assert qb.shape == (32, 16, 6)
    # the original configuration reaches the twin's half turn: it is among the second 8 branches
    dist = np.abs(_wrap(qb[:, 8:] - q[:, None])).max(-1)
    assert np.all(dist.min(1) < 2e-3)
    far = np.asarray(p) + np.array([0.0, 0.0, 2.0], np.float32)
    _, ok_far = _branches(jnp.asarray(far), r)
    assert not np.any(np.asarray(ok_far))
    _, pe, re_ = _pick(jnp.asarray(far), r, jnp.int32(0))
    assert np.all(np.isinf(np.asarray(pe))) and np.all(np.isinf(np.asarray(re_)))


def test_restart_k_is_the_kth_qualifying_branch():
    rng = np.random.default_rng(7)
    q = rng.uniform(LO, HI, (64, 6)).astype(np.float32)
    p, r = robot.ee_pose(CHAIN, jnp.asarray(q))
    qb, ok = map(np.asarray, _branches(p, r))
    qual = ok & np.all((qb >= LO - 1e-6) & (qb <= HI + 1e-6), -1)
    for k in range(3):
        qk, pe, re_ = map(np.asarray, _pick(p, r, jnp.int32(k)))
        for i in range(64):
            idx = np.nonzero(qual[i])[0]
            if len(idx) > k:
                np.testing.assert_allclose(qk[i], qb[i, idx[k]], atol=1e-6)
                assert pe[i] < 1e-4 and re_[i] < 2e-3
            else:
                assert np.isinf(pe[i]) and np.isinf(re_[i])
    # restart 0 solves every pose of a configuration within the limits
    _, pe0, re0 = map(np.asarray, _pick(p, r, jnp.int32(0)))
    assert np.all((pe0 < 1e-4) & (re0 < 2e-3))
