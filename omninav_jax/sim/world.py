"""The template model: the robot plus a fixed pool of house geoms, compiled once; per-episode model fields.

`build_template` loads the robot MJCF (`robot/go2_x5.xml`) with `mujoco.MjSpec` and appends:
- `max_walls` + `max_furniture` static world boxes (group 0, visual only: contype = conaffinity = 0);
- one mocap body per object slot of `HouseConfig.object_layout`, each with one geom of its slot's kind
  (box / sphere / capsule / ellipsoid; group 0, visual only), so relocation, removal and grasp attachment
  are writes of `mocap_pos`;
- collision proxies (group 5, alpha 0, never rendered): `house_proxies` static world boxes
  (contype 2, conaffinity 1) that each control step mirror the walls / furniture nearest the base, and
  three mocap proxies (contype 8, conaffinity 4) mirroring the nearest box-or-ellipsoid, sphere and
  capsule object to the gripper (MJX 3.17 has no ellipsoid-box collider, so an ellipsoid collides as its
  bounding box). MJX fixes its contact pairs when the model is traced and runs every pair's narrow phase
  each substep; mirroring a few nearest boxes keeps that set small and static instead of
  robot geoms x 88 house boxes (the broad phase of `max_geom_pairs` ranks pairs by bounding spheres,
  which for 5 m walls is nearly uninformative);
- a base bumper: one box over the Go2's home-pose footprint (0.715 x 0.324 m, DESIGN.md), in the `base`
  body, which replaces the trunk / head / leg geoms for contacts (those keep their shapes but get
  contype = conaffinity = 0 here; the robot file itself is unchanged). The arm links collide with the
  house proxies only if `WorldConfig.arm_contacts`.

Unused slots have alpha 0 (mjx.ray skips a material-less geom of alpha 0), a tiny size and sit 100 m
below the floor. House geoms carry no material, so their per-episode `geom_rgba` is what rays and the
RGB image see; the template keeps the robot file's materials (mjx.ray needs at least one).

Per episode, `episode_fields` writes geom_size / geom_pos / geom_rgba / geom_rbound (MJX's broad phase
reads geom_rbound; mjx.ray and the colliders read geom_size; boxes build their convex hull from
geom_size at collision time) and returns the object mocap positions. Everything after `build_template`
is pure JAX on an unbatched `House` of jnp arrays: vmap it over episodes.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from jaxtyping import Array, Float, Int
from mujoco import mjx

from .. import geometry
from ..robot import constants as robot
from .houses import GEOMS, House, HouseConfig

MODEL_PATH = robot.MODEL_PATH
FAR = -100.0                     # z of parked geoms / bodies (m)
_TINY = 1e-3                     # size of unused slots (MuJoCo rejects zero sizes at compile)
BASE_GEOMS, ARM_JOINTS = robot.BASE_GEOMS, robot.ARM_JOINTS
BUMPER_POS, BUMPER_HALF = robot.BUMPER_POS, robot.BUMPER_HALF     # the base's contact box
GRIP_MAX = robot.GRIP_MAX        # finger stroke (m)
PROXY_KINDS = ("box", "sphere", "capsule")     # object proxies; ellipsoids use the box proxy
RAY_GROUPS = (1, 0, 0, 0, 0, 0)  # rays see group 0 only: floor, house, objects (no robot, no proxies)

# m: the heights a head camera may be mounted at (`WorldConfig.head_height`; eval/config.py checks a
# config's against the same range): below 0.2 m it looks through the floor's clutter, above 1.5 m over a
# person's head; Habitat's ObjectNav / InstanceNav agent carries its camera at 0.88 m.
HEAD_HEIGHT_RANGE = (0.2, 1.5)

# What a geom id shows (`Template.geom_kind`).
KIND_NONE, KIND_FLOOR, KIND_WALL, KIND_FURNITURE, KIND_OBJECT = range(5)


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """Static world settings (hashable: a jit static argument).

    timestep x substeps is the control period: 0.02 s x 5 = 0.1 s (10 Hz, a navigation policy's rate).
    With implicitfast integration the base velocity servos (kv 190 at 18.7 kg: 0.1 s time constant) and
    the arm's kp 100 position servos are stable at 0.02 s (checked in the tests by the base reaching its
    commanded velocity and the arm its targets). solver_iterations / ls_iterations: DESIGN.md's fast
    settings (4). max_contact_points caps the contacts passed to the solver (the deepest are kept).
    head_height: the head camera's height above the floor (m, within HEAD_HEIGHT_RANGE), a mast on the
    quadruped; None keeps the MJCF's 0.35 m (`head_camera_pos`)."""

    house: HouseConfig = HouseConfig()
    timestep: float = robot.TIMESTEP
    substeps: int = robot.SUBSTEPS
    solver_iterations: int = 4
    ls_iterations: int = 4
    house_proxies: int = 4
    arm_contacts: bool = False
    max_contact_points: int = 12
    object_proxy_radius: float = 0.3      # m from the grasp point; farther objects are not mirrored
    head_height: float | None = None

    def __post_init__(self):
        lo, hi = HEAD_HEIGHT_RANGE
        if self.head_height is not None and not lo <= self.head_height <= hi:
            raise ValueError(f"WorldConfig.head_height must be in [{lo:g}, {hi:g}] m, got {self.head_height!r}")
        if self.timestep <= 0 or self.substeps < 1 or self.house_proxies < 1 or self.max_contact_points < 1:
            raise ValueError("WorldConfig: timestep > 0, substeps >= 1, house_proxies >= 1 and "
                             "max_contact_points >= 1 are required")
        if self.house_proxies > self.house.max_walls + self.house.max_furniture:
            raise ValueError("WorldConfig.house_proxies exceeds the number of house boxes")

    @property
    def control_dt(self) -> float:
        return self.timestep * self.substeps


def head_camera_pos(config: WorldConfig = WorldConfig()) -> tuple[float, float, float]:
    """The head camera's position in the base frame (m; forward, left, up): the MJCF's, its height replaced
    by `config.head_height` when set. The base body sits on the floor, so "up" is the height above it."""
    x, y, z = robot.HEAD_CAMERA_POS
    return (x, y, z if config.head_height is None else float(config.head_height))


@dataclasses.dataclass(frozen=True, eq=False)
class Template:
    """The compiled template and its static index tables (NumPy; hashed by identity)."""

    config: WorldConfig
    mj_model: mujoco.MjModel
    model: mjx.Model
    floor: int
    walls: np.ndarray            # [W] geom ids
    furniture: np.ndarray        # [F]
    objects: np.ndarray          # [O]
    object_mocap: np.ndarray     # [O] mocap ids
    house_proxy: np.ndarray      # [K] geom ids
    object_proxy: np.ndarray     # [3] geom ids (PROXY_KINDS)
    object_proxy_mocap: np.ndarray
    bumper: int
    fingers: np.ndarray          # [2] geom ids (left, right)
    geom_kind: np.ndarray        # [G] KIND_*
    geom_slot: np.ndarray        # [G] wall / furniture / object slot, -1 otherwise
    qpos_base: np.ndarray        # qpos addresses of base_x, base_y, base_yaw
    qpos_arm: np.ndarray         # [6]
    qpos_finger: np.ndarray      # [2] left, right
    dof_base: np.ndarray
    head_cam: int
    wrist_cam: int
    ee_site: int
    link6_body: int

    @property
    def ngeom(self) -> int:
        return self.mj_model.ngeom

    @property
    def instance_of_geom(self) -> np.ndarray:
        """[G] instance id of each geom: furniture slot f -> f, object slot o -> max_furniture + o, else -1."""
        f = self.config.house.max_furniture
        out = np.full(self.ngeom, -1, np.int32)
        out[self.furniture] = np.arange(len(self.furniture))
        out[self.objects] = f + np.arange(len(self.objects))
        return out


_GEOM_TYPE = {"box": mujoco.mjtGeom.mjGEOM_BOX, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
              "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID}


def _geom(parent, name, kind, pos, size, contype, conaffinity, group, rgba=(0, 0, 0, 0)):
    g = parent.add_geom()
    g.name, g.type = name, _GEOM_TYPE[kind]
    g.size = list(size) + [0.0] * (3 - len(size))
    g.pos, g.rgba = list(pos), list(rgba)
    g.contype, g.conaffinity, g.group = contype, conaffinity, group
    g.condim, g.mass, g.material = 3, 0.0, ""
    return g


@functools.lru_cache(maxsize=8)
def build_template(config: WorldConfig = WorldConfig()) -> Template:
    """Compile the template for `config` (cached: one model per config)."""
    hc = config.house
    spec = mujoco.MjSpec.from_file(str(MODEL_PATH))
    spec.option.timestep = config.timestep
    spec.option.iterations = config.solver_iterations
    spec.option.ls_iterations = config.ls_iterations
    spec.add_numeric(name="max_contact_points", data=[float(config.max_contact_points)])
    for name in BASE_GEOMS:
        g = spec.geom(name)
        g.contype = g.conaffinity = 0
    if not config.arm_contacts:
        for g in spec.geoms:
            if g.contype == 1 and g.name not in BASE_GEOMS:
                g.contype = g.conaffinity = 0
    _geom(spec.body("base"), "bumper", "box", BUMPER_POS, BUMPER_HALF, 1, 2, 1)
    if config.head_height is not None:          # the mast: only the height moves, the camera stays level
        spec.camera(robot.HEAD_CAMERA_NAME).pos = list(head_camera_pos(config))
    wb = spec.worldbody
    far = (0.0, 0.0, FAR)
    tiny = (_TINY,) * 3
    for i in range(hc.max_walls):
        _geom(wb, f"wall{i}", "box", far, tiny, 0, 0, 0)
    for i in range(hc.max_furniture):
        _geom(wb, f"furn{i}", "box", far, tiny, 0, 0, 0)
    for i, k in enumerate(hc.object_layout):
        b = wb.add_body()
        b.name, b.mocap, b.pos = f"obj{i}", True, list(far)
        _geom(b, f"obj{i}", GEOMS[k], (0, 0, 0), tiny, 0, 0, 0)
    for i in range(config.house_proxies):
        _geom(wb, f"house_proxy{i}", "box", far, tiny, 2, 1, 5)
    for k in PROXY_KINDS:
        b = wb.add_body()
        b.name, b.mocap, b.pos = f"obj_proxy_{k}", True, list(far)
        _geom(b, f"obj_proxy_{k}", k, (0, 0, 0), tiny, 8, 4, 5)
    mj = spec.compile()

    gid = lambda n: mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, n)
    bid = lambda n: mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, n)
    jnt = lambda n: mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, n)
    walls = np.array([gid(f"wall{i}") for i in range(hc.max_walls)])
    furn = np.array([gid(f"furn{i}") for i in range(hc.max_furniture)])
    objs = np.array([gid(f"obj{i}") for i in range(hc.max_objects)])
    kind = np.zeros(mj.ngeom, np.int32)
    slot = np.full(mj.ngeom, -1, np.int32)
    floor = gid("floor")
    kind[floor] = KIND_FLOOR
    for ids, k in ((walls, KIND_WALL), (furn, KIND_FURNITURE), (objs, KIND_OBJECT)):
        kind[ids], slot[ids] = k, np.arange(len(ids))
    # mjx.ray treats geoms of non-zero alpha or with a material as visible; house geoms must have none.
    assert (mj.geom_matid[np.concatenate([walls, furn, objs])] == -1).all()
    return Template(
        config=config, mj_model=mj, model=mjx.put_model(mj), floor=floor, walls=walls, furniture=furn,
        objects=objs, object_mocap=np.array([mj.body_mocapid[bid(f"obj{i}")] for i in range(hc.max_objects)]),
        house_proxy=np.array([gid(f"house_proxy{i}") for i in range(config.house_proxies)]),
        object_proxy=np.array([gid(f"obj_proxy_{k}") for k in PROXY_KINDS]),
        object_proxy_mocap=np.array([mj.body_mocapid[bid(f"obj_proxy_{k}")] for k in PROXY_KINDS]),
        bumper=gid("bumper"), fingers=np.array([gid("finger_left"), gid("finger_right")]), geom_kind=kind, geom_slot=slot,
        qpos_base=np.array([mj.jnt_qposadr[jnt(n)] for n in ("base_x", "base_y", "base_yaw")]),
        qpos_arm=np.array([mj.jnt_qposadr[jnt(n)] for n in ARM_JOINTS]),
        qpos_finger=np.array([mj.jnt_qposadr[jnt(n)] for n in ("finger_left", "finger_right")]),
        dof_base=np.array([mj.jnt_dofadr[jnt(n)] for n in ("base_x", "base_y", "base_yaw")]),
        head_cam=mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_CAMERA, "head"),
        wrist_cam=mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_CAMERA, "wrist"),
        ee_site=mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, "ee"), link6_body=bid("link6"))


# ------------------------------------------------------------------------------------- per-episode fields

@struct.dataclass
class ModelFields:
    """The per-episode part of the model (batch it; `apply` writes it into the shared mjx.Model)."""

    geom_size: Float[Array, "g 3"]
    geom_pos: Float[Array, "g 3"]
    geom_rgba: Float[Array, "g 4"]
    geom_rbound: Float[Array, "g"]


def apply(tpl: Template, fields: ModelFields) -> mjx.Model:
    return tpl.model.replace(geom_size=fields.geom_size, geom_pos=fields.geom_pos,
                             geom_rgba=fields.geom_rgba, geom_rbound=fields.geom_rbound)


def object_geom_size(half: Float[Array, "o 3"], kind: Int[Array, "o"]) -> Float[Array, "o 3"]:
    """jnp twin of `houses.geom_size`: box / ellipsoid (hx, hy, hz), sphere (r, 0, 0), capsule (r, hz - r, 0)."""
    z = jnp.zeros_like(half[:, 0])
    sphere = jnp.stack([half[:, 0], z, z], -1)
    capsule = jnp.stack([half[:, 0], half[:, 2] - half[:, 0], z], -1)
    k = kind[:, None]
    return jnp.where(k == GEOMS.index("sphere"), sphere, jnp.where(k == GEOMS.index("capsule"), capsule, half))


def rbound(size: Float[Array, "n 3"], kind: Int[Array, "n"]) -> Float[Array, "n"]:
    """Bounding-sphere radius as MuJoCo computes it, per GEOMS kind."""
    box = jnp.linalg.norm(size, axis=-1)
    return jnp.select([kind == GEOMS.index("sphere"), kind == GEOMS.index("capsule"),
                       kind == GEOMS.index("ellipsoid")],
                      [size[:, 0], size[:, 0] + size[:, 1], jnp.max(size, -1)], box)


def _boxes(lo, hi, rgb, mask):
    pos = jnp.where(mask[:, None], (lo + hi) / 2, jnp.array([0.0, 0.0, FAR]))
    size = jnp.where(mask[:, None], jnp.maximum((hi - lo) / 2, _TINY), _TINY)
    rgba = jnp.concatenate([rgb, mask[:, None].astype(jnp.float32)], -1)
    return pos, size, rgba


def episode_fields(tpl: Template, house: House) -> tuple[ModelFields, Float[Array, "o 3"]]:
    """Model fields and object mocap positions [O, 3] for one house (jnp leaves; vmap over houses)."""
    m = tpl.model
    kinds = jnp.asarray(tpl.config.house.object_layout)
    size, pos, rgba = m.geom_size, m.geom_pos, m.geom_rgba
    rb = m.geom_rbound
    for ids, (p, s, c) in ((tpl.walls, _boxes(house.wall_lo, house.wall_hi, house.wall_rgb, house.wall_mask)),
                           (tpl.furniture, _boxes(house.furn_lo, house.furn_hi, house.furn_rgb, house.furn_mask))):
        pos, size, rgba = pos.at[ids].set(p), size.at[ids].set(s), rgba.at[ids].set(c)
        rb = rb.at[ids].set(jnp.linalg.norm(s, axis=-1))
    om = house.obj_mask
    osize = jnp.where(om[:, None], object_geom_size(house.obj_half, kinds), _TINY)
    size = size.at[tpl.objects].set(osize)
    rgba = rgba.at[tpl.objects].set(jnp.concatenate([house.obj_rgb, om[:, None].astype(jnp.float32)], -1))
    rb = rb.at[tpl.objects].set(rbound(osize, kinds))
    mocap = jnp.where(om[:, None], house.obj_pos, jnp.array([0.0, 0.0, FAR]))
    return ModelFields(geom_size=size, geom_pos=pos, geom_rgba=rgba, geom_rbound=rb), mocap


# ------------------------------------------------------------------------------------- collision proxies

def house_proxies(tpl: Template, fields: ModelFields, house: House, base_xy) -> ModelFields:
    """Mirror the `house_proxies` walls / furniture nearest the base into the proxy geoms."""
    lo = jnp.concatenate([house.wall_lo, house.furn_lo])
    hi = jnp.concatenate([house.wall_hi, house.furn_hi])
    mask = jnp.concatenate([house.wall_mask, house.furn_mask])
    d = jnp.where(mask, geometry.box_distance(base_xy, lo[:, :2], hi[:, :2]), jnp.inf)
    _, idx = jax.lax.top_k(-d, tpl.config.house_proxies)
    ok = mask[idx]
    pos = jnp.where(ok[:, None], (lo[idx] + hi[idx]) / 2, jnp.array([0.0, 0.0, FAR]))
    size = jnp.where(ok[:, None], jnp.maximum((hi[idx] - lo[idx]) / 2, _TINY), _TINY)
    ids = tpl.house_proxy
    return fields.replace(geom_pos=fields.geom_pos.at[ids].set(pos), geom_size=fields.geom_size.at[ids].set(size),
                          geom_rbound=fields.geom_rbound.at[ids].set(jnp.linalg.norm(size, axis=-1)))


def object_proxies(tpl: Template, fields: ModelFields, mocap_pos, house: House, present, held, grasp_point):
    """Mirror, per proxy kind, the present, not-held object nearest `grasp_point` (within
    `object_proxy_radius`) into the finger-collision proxies. Returns (fields, mocap_pos)."""
    kinds = jnp.asarray(tpl.config.house.object_layout)
    opos = mocap_pos[tpl.object_mocap]
    half = house.obj_half
    d = jnp.linalg.norm(opos - grasp_point, axis=-1) - jnp.max(half, -1)
    ok = present & (jnp.arange(half.shape[0]) != held) & (d < tpl.config.object_proxy_radius)
    proxy_of = jnp.where(kinds == GEOMS.index("ellipsoid"), 0, kinds)      # ellipsoid -> box proxy
    size, rb = fields.geom_size, fields.geom_rbound
    for k, name in enumerate(PROXY_KINDS):
        dk = jnp.where(ok & (proxy_of == k), d, jnp.inf)
        i = jnp.argmin(dk)
        use = jnp.isfinite(dk[i])
        g = GEOMS.index(name)
        s = object_geom_size(half[i][None], jnp.array([g]))[0]
        s = jnp.where(use, s, _TINY)
        mocap_pos = mocap_pos.at[tpl.object_proxy_mocap[k]].set(jnp.where(use, opos[i], jnp.array([0.0, 0.0, FAR])))
        size = size.at[tpl.object_proxy[k]].set(s)
        rb = rb.at[tpl.object_proxy[k]].set(rbound(s[None], jnp.array([g]))[0])
    return fields.replace(geom_size=size, geom_rbound=rb), mocap_pos


def contact_dist(d: mjx.Data) -> jax.Array:
    """Signed distances of the contacts MJX found [ncon] (negative: penetration). MJX (3.x to 4.2) has no
    public accessor for the JAX backend's contacts (`Data.impl` is the backend's name), so this one
    function reads `Data._impl.contact`; nothing else touches MJX internals."""
    return d._impl.contact.dist
