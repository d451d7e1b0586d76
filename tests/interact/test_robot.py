"""The robot MJCF (figures, world constraints) and the arm kinematics: the fast chain against MuJoCo,
MJX (`mjx.kinematics`, `mjx.jac`), pytorch-kinematics (through the generated URDF) and the URDF reference."""
import xml.etree.ElementTree as ET

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import torch
from mujoco import mjx

from omninav_jax.interact import robot
from reference import interact as ref

M = robot.load_model()
CHAIN = robot.ArmChain.from_model(M)
QI = robot.arm_qpos_index(M)
DI = robot.arm_dof_index(M)
SITE = M.site(robot.EE_SITE).id
LINK6 = M.body("link6").id


def _random_q(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(np.asarray(CHAIN.lower), np.asarray(CHAIN.upper), (n, 6))


def _base_aabb():
    """Axis-aligned bounds of the base body's geoms (legs, trunk, head) at the zero pose."""
    d = mujoco.MjData(M)
    mujoco.mj_forward(M, d)
    base = M.body("base").id
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in range(M.ngeom):
        if M.geom_bodyid[g] != base:
            continue
        c, R, s = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), M.geom_size[g]
        t = M.geom_type[g]
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            ext = np.abs(R) @ s
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            ext = np.abs(R[:, 2]) * s[1] + s[0]
        else:
            ext = np.full(3, s[0])
        lo, hi = np.minimum(lo, c - ext), np.maximum(hi, c + ext)
    return lo, hi


def test_public_figures():
    # Go2 15.2 kg (Menagerie go2) + X5 3.52 kg (arx5-sdk X5.urdf).
    assert M.body_subtreemass[M.body("base").id] == pytest.approx(15.2 + 3.52, abs=1e-6)
    assert M.body_subtreemass[M.body("arm_base").id] == pytest.approx(3.52, abs=1e-6)
    lo, hi = _base_aabb()
    size = hi - lo
    # Menagerie's home-pose bounding box: 0.715 x 0.324 x 0.377 m; the issue: about 0.70 x 0.31 x 0.40.
    np.testing.assert_allclose(size, [0.715, 0.324, 0.38], atol=0.01)
    assert lo[2] == pytest.approx(0.0, abs=1e-6)
    # X5 joint limits from its URDF (joint 1 has no stop there; ±π here).
    np.testing.assert_allclose(np.asarray(CHAIN.lower), [-np.pi, 0, 0, -1.5708, -1.67, -1.57], atol=1e-5)
    np.testing.assert_allclose(np.asarray(CHAIN.upper), [np.pi, 3.14, 3.14, 1.5708, 1.67, 1.57], atol=1e-5)


def test_world_constraints():
    """What the MJX world relies on: primitive geoms only (no cylinders), a material, planar base with
    velocity actuators, arm position actuators, a gripper, the two cameras, the EE site, the bits."""
    allowed = {mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE,
               mujoco.mjtGeom.mjGEOM_ELLIPSOID, mujoco.mjtGeom.mjGEOM_PLANE}
    assert set(M.geom_type.tolist()) <= allowed
    assert M.nmat >= 1
    assert [int(M.joint(n).type[0]) for n in robot.BASE_JOINTS] == \
        [mujoco.mjtJoint.mjJNT_SLIDE] * 2 + [mujoco.mjtJoint.mjJNT_HINGE]
    root = ET.parse(robot.MODEL_PATH).getroot()
    act = root.find("actuator")
    vel = {e.get("joint") for e in act.findall("velocity")}
    pos = {e.get("joint") for e in act.findall("position")}
    assert vel == set(robot.BASE_JOINTS)
    assert set(robot.ARM_JOINTS) | {"finger_left"} <= pos
    head = M.camera("head")
    # 79° horizontal at 4:3.
    assert 2 * np.degrees(np.arctan(np.tan(np.radians(head.fovy[0] / 2)) * 4 / 3)) == pytest.approx(79.0, abs=0.05)
    M.camera("wrist")
    assert M.site_bodyid[SITE] == LINK6
    # Contact bits: the robot never with itself, fingers only with objects (bit 8), body with house (bit 2).
    for g in range(M.ngeom):
        name = M.geom(g).name
        if name == "floor":
            assert M.geom_contype[g] == 0 and M.geom_conaffinity[g] == 0
        elif name.startswith("finger"):
            assert (M.geom_contype[g], M.geom_conaffinity[g]) == (4, 8)
        else:
            assert (M.geom_contype[g], M.geom_conaffinity[g]) == (1, 2)
    mjx.put_model(M)


def test_fk_and_jacobian_match_mujoco():
    d = mujoco.MjData(M)
    fk = jax.jit(jax.vmap(lambda q: robot.ee_pose(CHAIN, q)))
    jac = jax.jit(jax.vmap(lambda q: robot.jacobian(CHAIN, q)))
    qs = _random_q(32, 0)
    p, r = fk(jnp.asarray(qs, jnp.float32))
    J = jac(jnp.asarray(qs, jnp.float32))
    for k, q in enumerate(qs):
        d.qpos[:] = 0
        d.qpos[QI] = q
        mujoco.mj_forward(M, d)
        jp, jr = np.zeros((3, M.nv)), np.zeros((3, M.nv))
        mujoco.mj_jacSite(M, d, jp, jr, SITE)
        np.testing.assert_allclose(np.asarray(p[k]), d.site_xpos[SITE], atol=1e-5)
        np.testing.assert_allclose(np.asarray(r[k]), d.site_xmat[SITE].reshape(3, 3), atol=1e-5)
        np.testing.assert_allclose(np.asarray(J[k, :3]), jp[:, DI], atol=1e-5)
        np.testing.assert_allclose(np.asarray(J[k, 3:]), jr[:, DI], atol=1e-5)


def test_fk_and_jacobian_match_mjx():
    mx = mjx.put_model(M)
    qs = _random_q(16, 1)
    qpos = np.zeros((16, M.nq), np.float32)
    qpos[:, QI] = qs
    # A non-zero base pose too: MJX works in the world frame, the chain in the base frame.
    qpos[:, 0], qpos[:, 1], qpos[:, 2] = 0.7, -0.3, 0.4

    @jax.jit
    def both(qp):
        return jax.vmap(lambda x: (robot.mjx_site_pose(mx, x, SITE), robot.mjx_site_jacobian(mx, x, SITE, LINK6)))(qp)

    (p_w, r_w), (jp_w, jr_w) = both(jnp.asarray(qpos))
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    t = np.array([0.7, -0.3, 0.0])
    p, r = jax.vmap(lambda q: robot.ee_pose(CHAIN, q))(jnp.asarray(qs, jnp.float32))
    J = jax.vmap(lambda q: robot.jacobian(CHAIN, q))(jnp.asarray(qs, jnp.float32))
    np.testing.assert_allclose(np.asarray(p) @ R.T + t, np.asarray(p_w), atol=1e-5)
    np.testing.assert_allclose(np.einsum("ij,njk->nik", R, np.asarray(r)), np.asarray(r_w), atol=1e-5)
    # mjx.jac returns [nv, 3]; the arm's columns, rotated into the world.
    np.testing.assert_allclose(np.einsum("ij,njk->nik", R, np.asarray(J[:, :3])),
                               np.swapaxes(np.asarray(jp_w), 1, 2)[:, :, DI], atol=1e-5)
    np.testing.assert_allclose(np.einsum("ij,njk->nik", R, np.asarray(J[:, 3:])),
                               np.swapaxes(np.asarray(jr_w), 1, 2)[:, :, DI], atol=1e-5)


def _urdf_joints(text):
    root = ET.fromstring(text)
    joints, ee = [], None
    for j in root.findall("joint"):
        o = j.find("origin")
        xyz = [float(v) for v in o.get("xyz").split()]
        rpy = [float(v) for v in o.get("rpy").split()]
        if j.get("type") == "revolute":
            joints.append((xyz, rpy, [float(v) for v in j.find("axis").get("xyz").split()]))
        else:
            ee = (xyz, rpy)
    return joints, ee


def test_fk_matches_pytorch_kinematics_and_urdf_reference():
    import pytorch_kinematics as pk

    text = robot.urdf_text(M)
    chain = pk.build_serial_chain_from_urdf(text, "ee").to(dtype=torch.float64)
    qs = _random_q(64, 2)
    T = chain.forward_kinematics(torch.as_tensor(qs)).get_matrix().numpy()
    p, r = jax.vmap(lambda q: robot.ee_pose(CHAIN, q))(jnp.asarray(qs, jnp.float32))
    np.testing.assert_allclose(T[:, :3, 3], np.asarray(p), atol=1e-5)
    np.testing.assert_allclose(T[:, :3, :3], np.asarray(r), atol=1e-5)
    joints, ee = _urdf_joints(text)
    for k in range(8):
        Tr = ref.urdf_fk(joints, ee, qs[k])
        np.testing.assert_allclose(Tr[:3, 3], np.asarray(p[k]), atol=1e-5)
        np.testing.assert_allclose(Tr[:3, :3], np.asarray(r[k]), atol=1e-5)


def test_model_hash_tracks_the_text(tmp_path):
    src = robot.MODEL_PATH.read_text()
    a, b = tmp_path / "a.xml", tmp_path / "b.xml"
    a.write_text(src)
    b.write_text(src.replace('mass="6.9"', 'mass="7.0"'))
    assert robot.model_hash(a) == robot.model_hash()
    assert robot.model_hash(b) != robot.model_hash()
    with pytest.raises(FileNotFoundError, match="nope.xml"):
        robot.load_model(tmp_path / "nope.xml")
