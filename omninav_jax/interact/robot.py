"""The Go2 + X5 robot: its MJCF, the arm chain extracted from the compiled model, and kinematics.

Two kinematics paths over the same model:
- `mjx_site_pose` / `mjx_site_jacobian`: MJX (`mjx.kinematics`, `mjx.com_pos`, `mjx.jac`) on the full
  model. Authoritative, but a full tree pass per call; used to check the fast path and by the world.
- `fk` / `ee_pose` / `jacobian`: a product of transforms over the 6 arm joints with an analytic geometric
  Jacobian, built from the compiled model's body_pos / body_quat / jnt_axis (`ArmChain.from_model`).
  This is the IK hot loop of the reachability shell: ~40x fewer flops than a full MJX pass.

Frames: everything is in the robot base frame (the `base` body: on the floor under the trunk centre,
x forward, z up), which equals MJX's world frame when the planar base joints are zero.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from jaxtyping import Array, Float

from ..robot import constants
from ..xla import f32_dots, matmul
from . import unrolled as U

MODEL_PATH = constants.MODEL_PATH
ARM_JOINTS, BASE_JOINTS = constants.ARM_JOINTS, constants.BASE_JOINTS
EE_SITE, BASE_BODY = constants.EE_SITE, constants.BASE_BODY


def load_model(path: str | Path | None = None) -> mujoco.MjModel:
    path = Path(path) if path is not None else MODEL_PATH
    if not path.is_file():
        raise FileNotFoundError(f"robot model not found: {path}")
    return mujoco.MjModel.from_xml_path(str(path))


def model_hash(path: str | Path | None = None) -> str:
    """sha256 of the MJCF text: the key of everything derived from the model (e.g. the shell file)."""
    path = Path(path) if path is not None else MODEL_PATH
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _quat_to_mat(q) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64))
    return m.reshape(3, 3)


def _tf(pos, rot) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


def _body_tf(m: mujoco.MjModel, b: int) -> np.ndarray:
    return _tf(m.body_pos[b], _quat_to_mat(m.body_quat[b]))


@struct.dataclass
class ArmChain:
    """The arm as 6 revolute joints. Joint i's frame = parent frame ∘ offset_i ∘ Rot(axis_i, q_i);
    link 0 is the base frame itself; the end effector is link 6 ∘ ee_offset.

    Capsules (for the self-collision check) are segments (a, b) with radius r, each attached to a link
    index in 0..6 (0: fixed to the base); `base_boxes` are the base's boxes (centre, rotation, half-sizes)."""

    offset_pos: Float[Array, "6 3"]
    offset_rot: Float[Array, "6 3 3"]
    axis: Float[Array, "6 3"]
    lower: Float[Array, "6"]
    upper: Float[Array, "6"]
    ee_pos: Float[Array, "3"]
    ee_rot: Float[Array, "3 3"]
    cap_a: Float[Array, "c 3"]
    cap_b: Float[Array, "c 3"]
    cap_r: Float[Array, "c"]
    cap_link: tuple = struct.field(pytree_node=False)
    cap_names: tuple = struct.field(pytree_node=False)
    box_pos: Float[Array, "k 3"]
    box_rot: Float[Array, "k 3 3"]
    box_half: Float[Array, "k 3"]
    box_names: tuple = struct.field(pytree_node=False)

    @classmethod
    def from_model(cls, m: mujoco.MjModel) -> "ArmChain":
        base = m.body(BASE_BODY).id
        jids = [m.joint(n).id for n in ARM_JOINTS]
        jbodies = [int(m.jnt_bodyid[j]) for j in jids]
        for j in jids:
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or np.any(m.jnt_pos[j] != 0):
                raise ValueError(f"arm joint {m.joint(j).name}: expected a hinge at its body origin")
        # Offsets: compose every body from the previous joint body (or base) down to this joint body.
        offsets, prev = [], base
        for b in jbodies:
            chain, cur = [], b
            while cur != prev:
                chain.append(cur)
                cur = int(m.body_parentid[cur])
                if cur == 0:
                    raise ValueError("arm joint bodies are not a chain under the base body")
            t = np.eye(4)
            for c in reversed(chain):
                t = t @ _body_tf(m, c)
            offsets.append(t)
            prev = b
        site = m.site(EE_SITE).id
        if int(m.site_bodyid[site]) != jbodies[-1]:
            raise ValueError("the end-effector site must be on the last arm joint's body")
        link_of = {base: 0, **{b: i + 1 for i, b in enumerate(jbodies)}}
        # Body -> link index: fixed bodies belong to their nearest joint ancestor (or the base).
        def link_index(b):
            while b not in link_of:
                b = int(m.body_parentid[b])
                if b == 0:
                    return None
            return link_of[b]
        cap_a, cap_b, cap_r, cap_link, cap_names = [], [], [], [], []
        box_pos, box_rot, box_half, box_names = [], [], [], []
        for g in range(m.ngeom):
            li = link_index(int(m.geom_bodyid[g]))
            if li is None:
                continue
            # Geom pose in its link's frame (through any fixed bodies in between).
            t = np.eye(4)
            b = int(m.geom_bodyid[g])
            while b not in link_of:
                t = _body_tf(m, b) @ t
                b = int(m.body_parentid[b])
            tg = t @ _tf(m.geom_pos[g], _quat_to_mat(m.geom_quat[g]))
            size, gtype, name = m.geom_size[g], m.geom_type[g], m.geom(g).name
            if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
                half, r = size[1], size[0]
                ax = tg[:3, 2]
            elif gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
                half, r, ax = 0.0, size[0], tg[:3, 2]
            elif gtype == mujoco.mjtGeom.mjGEOM_BOX:
                if li == 0 and b == base:
                    box_pos.append(tg[:3, 3]); box_rot.append(tg[:3, :3]); box_half.append(size[:3])
                    box_names.append(name)
                    continue
                # A box on a moving link (a finger): its bounding capsule along the longest axis.
                k = int(np.argmax(size[:3]))
                others = [size[i] for i in range(3) if i != k]
                r = float(np.hypot(*others))
                half, ax = max(size[k] - r, 0.0), tg[:3, k]
            else:
                continue                  # planes etc. are not robot parts
            c = tg[:3, 3]
            cap_a.append(c - half * ax); cap_b.append(c + half * ax); cap_r.append(r)
            cap_link.append(li); cap_names.append(name)
        f = lambda x: jnp.asarray(np.asarray(x), jnp.float32)
        rng = m.jnt_range[jids]
        return cls(offset_pos=f([o[:3, 3] for o in offsets]), offset_rot=f([o[:3, :3] for o in offsets]),
                   axis=f(m.jnt_axis[jids]), lower=f(rng[:, 0]), upper=f(rng[:, 1]),
                   ee_pos=f(m.site_pos[site]), ee_rot=f(_quat_to_mat(m.site_quat[site])),
                   cap_a=f(cap_a), cap_b=f(cap_b), cap_r=f(cap_r), cap_link=tuple(cap_link),
                   cap_names=tuple(cap_names), box_pos=f(box_pos), box_rot=f(box_rot), box_half=f(box_half),
                   box_names=tuple(box_names))


_CHAINS: dict = {}


def chain_for(model_path=None) -> ArmChain:
    """The arm chain of a model file, cached by the file's hash (so compiled programs are reused)."""
    h = model_hash(model_path)
    if h not in _CHAINS:
        _CHAINS[h] = ArmChain.from_model(load_model(model_path))
    return _CHAINS[h]


def fk_lists(chain: ArmChain, qs):
    """`fk` on per-joint arrays: qs is a list of 6 arrays of one batch shape. Returns (pos, rot, axes,
    ee_p, ee_r) as nested lists (`unrolled`): pos / rot of links 0..6, the 6 joint axes, the EE pose.
    Everything is elementwise over the batch (the IK loop's form)."""
    off_p, off_r, ax = U.const(chain.offset_pos), U.const(chain.offset_rot), U.const(chain.axis)
    pos, rot, axes = [[0.0, 0.0, 0.0]], [U.IDENTITY], []
    for i in range(6):
        pos.append(U.vadd(pos[-1], U.matvec(rot[-1], off_p[i])))
        r = U.matmul(rot[-1], off_r[i])
        axes.append(U.matvec(r, ax[i]))
        rot.append(U.matmul(r, U.axis_angle(ax[i], jnp.cos(qs[i]), jnp.sin(qs[i]))))
    ee_p = U.vadd(pos[-1], U.matvec(rot[-1], U.const(chain.ee_pos)))
    ee_r = U.matmul(rot[-1], U.const(chain.ee_rot))
    return pos, rot, axes, ee_p, ee_r


def _axis_angle(axis, angle):
    """Rodrigues' rotation about a unit axis."""
    k = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * matmul(k, k)


def _fk_one(chain: ArmChain, q):
    pos, rot = [jnp.zeros(3)], [jnp.eye(3)]
    axes = []
    for i in range(6):
        p = pos[-1] + matmul(rot[-1], chain.offset_pos[i])
        r = matmul(rot[-1], chain.offset_rot[i])
        axes.append(matmul(r, chain.axis[i]))
        pos.append(p)
        rot.append(matmul(r, _axis_angle(chain.axis[i], q[i])))
    ee_p = pos[-1] + matmul(rot[-1], chain.ee_pos)
    ee_r = matmul(rot[-1], chain.ee_rot)
    return jnp.stack(pos), jnp.stack(rot), jnp.stack(axes), ee_p, ee_r


def fk(chain: ArmChain, q: Float[Array, "... 6"]):
    """Link frames in the base frame. Returns (pos [7, 3], rot [7, 3, 3]) for links 0..6 (0 = base),
    the joint axes in the base frame [6, 3], and the end-effector pose (pos [3], rot [3, 3]); leading
    batch axes of q are kept. (Matrix form: it compiles in a fraction of `fk_lists`' time, which is the
    form for the IK loops.)"""
    q = jnp.asarray(q)
    lead = q.shape[:-1]
    out = jax.vmap(lambda x: _fk_one(chain, x))(q.reshape(-1, 6))
    return tuple(o.reshape(lead + o.shape[1:]) for o in out)


def ee_pose(chain: ArmChain, q: Float[Array, "... 6"]):
    """End-effector (pos [3], rot [3, 3]) in the base frame."""
    return fk(chain, q)[3:]


def jacobian(chain: ArmChain, q: Float[Array, "6"]) -> Float[Array, "6 6"]:
    """Geometric Jacobian of the end-effector site: rows 0-2 linear (a_i × (p_ee − o_i)), 3-5 angular (a_i)."""
    pos, _, axes, ee_p, _ = fk(chain, q)
    jp = jnp.cross(axes, ee_p[None, :] - pos[1:])
    return jnp.concatenate([jp.T, axes.T], axis=0)


# --- The MJX path ---------------------------------------------------------------------------------

def arm_qpos_index(m: mujoco.MjModel) -> np.ndarray:
    return np.array([m.jnt_qposadr[m.joint(n).id] for n in ARM_JOINTS])


def arm_dof_index(m: mujoco.MjModel) -> np.ndarray:
    return np.array([m.jnt_dofadr[m.joint(n).id] for n in ARM_JOINTS])


@f32_dots
def mjx_site_pose(mx, qpos: Float[Array, "nq"], site_id: int):
    """(pos [3], rot [3, 3]) of a site by `mjx.kinematics` (world frame)."""
    from mujoco import mjx

    d = mjx.make_data(mx).replace(qpos=qpos)
    d = mjx.kinematics(mx, d)
    return d.site_xpos[site_id], d.site_xmat[site_id].reshape(3, 3)


@f32_dots
def mjx_site_jacobian(mx, qpos: Float[Array, "nq"], site_id: int, body_id: int):
    """(jacp [nv, 3], jacr [nv, 3]) of a site by `mjx.kinematics` + `mjx.com_pos` + `mjx.jac`."""
    from mujoco import mjx

    d = mjx.make_data(mx).replace(qpos=qpos)
    d = mjx.kinematics(mx, d)
    d = mjx.com_pos(mx, d)
    return mjx.jac(mx, d, d.site_xpos[site_id], body_id)


def urdf_text(m: mujoco.MjModel) -> str:
    """A URDF of the arm chain (base -> link6 -> ee), generated from the compiled model, for external
    kinematics libraries (pytorch-kinematics' MJCF loader does not take our multi-joint base)."""
    chain = ArmChain.from_model(m)
    def rpy(r):
        r = np.asarray(r, np.float64)
        # ZYX Euler angles (URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)).
        pitch = np.arcsin(-np.clip(r[2, 0], -1, 1))
        roll = np.arctan2(r[2, 1], r[2, 2])
        yaw = np.arctan2(r[1, 0], r[0, 0])
        return f"{roll:.17g} {pitch:.17g} {yaw:.17g}"
    def xyz(p):
        return " ".join(f"{v:.17g}" for v in np.asarray(p, np.float64))
    lines = ['<?xml version="1.0"?>', '<robot name="omninav_arm">', '  <link name="base"/>']
    parent = "base"
    for i, name in enumerate(ARM_JOINTS):
        child = f"link{i + 1}"
        lines += [f'  <link name="{child}"/>',
                  f'  <joint name="{name}" type="revolute">',
                  f'    <origin xyz="{xyz(chain.offset_pos[i])}" rpy="{rpy(chain.offset_rot[i])}"/>',
                  f'    <parent link="{parent}"/>', f'    <child link="{child}"/>',
                  f'    <axis xyz="{xyz(chain.axis[i])}"/>',
                  f'    <limit lower="{float(chain.lower[i])}" upper="{float(chain.upper[i])}" effort="10" velocity="1"/>',
                  '  </joint>']
        parent = child
    lines += ['  <link name="ee"/>', '  <joint name="ee_fixed" type="fixed">',
              f'    <origin xyz="{xyz(chain.ee_pos)}" rpy="{rpy(chain.ee_rot)}"/>',
              f'    <parent link="{parent}"/>', '    <child link="ee"/>', '  </joint>', '</robot>']
    return "\n".join(lines) + "\n"
