"""The closed-form IK against MuJoCo's FK: every configuration within the limits (away from the wrist
singularity, where a pose has a continuum of them) is among the branches of its own EE pose, every branch
called solvable reaches the pose within the IK tolerances (singular wrists included), the symmetric twin
is reached, poses out of reach have no solvable branch; and the shell build's restart k takes the k-th
qualifying branch."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from hypothesis import given, settings, strategies as st

from omninav_jax.interact import analytic_ik, ik, robot
from omninav_jax.interact.reachability import ShellConfig

M = robot.load_model()
CHAIN = robot.ArmChain.from_model(M)
LO, HI = np.asarray(CHAIN.lower), np.asarray(CHAIN.upper)
SITE = M.site(robot.EE_SITE).id
QI = robot.arm_qpos_index(M)
_branches = jax.jit(lambda p, r: analytic_ik.branches(CHAIN, p, r))
_branches_sym = jax.jit(lambda p, r: analytic_ik.branches(CHAIN, p, r, symmetric=True))
_pick = jax.jit(lambda p, r, k: ik.closed_form_ik(CHAIN, p, r, k))
POS_TOL, ROT_TOL = ShellConfig.pos_tol, ShellConfig.rot_tol               # 1 mm, 0.01 rad


def _mj_pose(q):
    d = mujoco.MjData(M)
    d.qpos[QI] = q
    mujoco.mj_kinematics(M, d)
    return d.site_xpos[SITE].copy(), d.site_xmat[SITE].reshape(3, 3).copy()


def _wrap(a):
    return np.angle(np.exp(1j * a))


def _reaches(q, p, r):
    pk, rk = _mj_pose(q)
    rot = np.arccos(np.clip((np.trace(rk @ r.T) - 1) / 2, -1, 1))
    return np.linalg.norm(pk - p) <= POS_TOL and rot <= ROT_TOL


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_every_configuration_is_a_branch_of_its_pose(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(LO, HI, (16, 6)).astype(np.float32)
    p, r = map(np.asarray, zip(*[_mj_pose(x) for x in q]))
    qb, ok = map(np.asarray, _branches(jnp.asarray(p, jnp.float32), jnp.asarray(r, jnp.float32)))
    assert qb.shape == (16, 8, 6) and ok.shape == (16, 8)
    dist = np.abs(_wrap(qb - q[:, None])).max(-1)                        # [16, 8]
    regular = np.abs(np.cos(q[:, 4])) > 0.05                             # wrist away from its singularity
    assert np.all(dist.min(1)[regular] < 2e-3), dist.min(1)
    assert np.all(ok[np.arange(16), dist.argmin(1)][regular])
    for i, k in zip(*np.nonzero(ok)):
        assert _reaches(qb[i, k], p[i], r[i]), (q[i], qb[i, k])


def test_singular_wrist():
    """cos q5 = 0: the pitch joints and joint 6 turn about one axis and a pose has a continuum of
    configurations; the closed form tries its members q6 = ±1.2. Every qualifying branch reaches the pose,
    and one of them is within the limits for most such poses (measured: 94% of 4,000 random ones)."""
    rng = np.random.default_rng(11)
    q = rng.uniform(LO, HI, (64, 6)).astype(np.float32)
    q[:, 4] = np.where(np.arange(64) % 2 == 0, np.pi / 2, -np.pi / 2)
    p, r = map(np.asarray, zip(*[_mj_pose(x) for x in q]))
    qk, pe, re_ = map(np.asarray, _pick(jnp.asarray(p, jnp.float32), jnp.asarray(r, jnp.float32), jnp.int32(0)))
    found = np.isfinite(pe)
    assert found.mean() >= 0.85, found.mean()
    for i in np.nonzero(found)[0]:
        assert pe[i] <= POS_TOL and re_[i] <= ROT_TOL
        assert _reaches(qk[i], p[i], r[i])
        assert np.all(qk[i] >= LO - 1e-6) and np.all(qk[i] <= HI + 1e-6)


def test_symmetric_twin_and_out_of_reach():
    rng = np.random.default_rng(5)
    q = rng.uniform(LO, HI, (32, 6)).astype(np.float32)
    p, r = robot.ee_pose(CHAIN, jnp.asarray(q))
    twin = r @ ik.HALF_TURN                                                   # the same grasp, the gripper turned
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
                np.testing.assert_allclose(qk[i], qb[i, idx[k]], atol=1e-4)     # two programs' float32
                assert pe[i] <= POS_TOL and re_[i] <= ROT_TOL
            else:
                assert np.isinf(pe[i]) and np.isinf(re_[i])
    # restart 0 solves every pose of a configuration within the limits
    _, pe0, re0 = map(np.asarray, _pick(p, r, jnp.int32(0)))
    assert np.all((pe0 <= POS_TOL) & (re0 <= ROT_TOL))
