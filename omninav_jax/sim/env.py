"""`WorldEnv`: brax's `Env` interface over the MJX world — pure `reset(rng)` and `step(state, action)`.

The env holds a bank of generated houses (a batched `House`, see `houses.generate_batch`) and, per house,
`starts_per_house` start cells of the doorway-connected free space with `robot_radius` clearance (chosen
on the host from the inflated occupancy grid). `reset` draws a house and a start cell and yaw from its
key, writes the house into the per-episode model fields (`world.episode_fields`) and renders; everything
the episode needs lives in `State.info["world"]` (a `WorldState`), so `reset` / `step` are pure and vmap
over episodes. `State.pipeline_state` is the `mjx.Data`.

Action [10]: vx, vy (m/s, base frame), wz (rad/s), six arm joint targets (rad, clipped to the joint
ranges), grip in [0, 1] (0 open, 1 closed; finger opening 0.044 (1 - grip) m). The base velocity is
rotated to the world-frame planar actuators at the start of each control step; `substeps` physics steps
follow. Grasping is a state write: when grip > 0.5 and nothing is held, the present object whose centre
is nearest the point between the fingers, within `grasp_radius`, is attached (it follows link 6, the
gripper's body, rigidly); grip < 0.5 releases it onto the highest furniture top under it (or the floor).

The finger encoder (obs["gripper"] [1], m: the finger joint's opening, 0 closed, GRIP_MAX open) is a
sensor model (`finger_opening`): the physics does not simulate the fingers against a held object (the
finger-collision proxies leave it out), so while an object is held the encoder reads where its surface
stops the fingers; otherwise the physical finger joint. The agent decides from it whether it holds
something (`agent.gripper`); obs["held"], the slot id, is ground truth for the task layer and traces.

Reward is 0 and done False: tasks and success belong to the evaluation code, which advances
`WorldState.subtask`, sets `WorldState.target` and writes an `events.Schedule`.
"""
from __future__ import annotations

import copy
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_base
from flax import struct
from jaxtyping import Array, Bool, Float, Int
from mujoco import mjx
from scipy import ndimage

from .. import geometry
from . import camera as cam
from . import events, house_grid, houses, world
from .houses import House
from ..robot.constants import GRIP_CLOSED
from ..types import f32_field as _f32
from ..xla import f32_dots, matmul


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static env settings. head / wrist: image (width, height); wrist None renders no wrist view.
    ray_caps: candidate geoms per kind (box, sphere, capsule, ellipsoid) that a camera tests per image,
    nearest first among those whose bounding sphere meets its frustum (`camera.cast_culled`); None tests
    every group-0 geom with `mjx.ray`. 48 boxes cover a room's walls and furniture with a neighbour's;
    a pool that runs out sets obs / metrics["ray_overflow"]."""

    world: world.WorldConfig = world.WorldConfig()
    head: tuple[int, int] = (64, 48)
    wrist: tuple[int, int] | None = None
    rgb: bool = True
    starts_per_house: int = 64
    max_events: int = 4
    ray_caps: tuple[int, int, int, int] | None = (48, 4, 12, 8)


@struct.dataclass
class WorldParams:
    """Every number of the simulated world that an experiment may sweep (float32 leaves)."""

    head: cam.CameraParams = struct.field(default_factory=cam.CameraParams)
    wrist: cam.CameraParams = struct.field(default_factory=cam.CameraParams)
    events: events.EventParams = struct.field(default_factory=events.EventParams)
    grasp_radius: Float[Array, ""] = _f32(0.06)     # m, object centre to the point between the fingers


@struct.dataclass
class WorldState:
    house: House                      # unbatched, jnp leaves
    fields: world.ModelFields
    present: Bool[Array, "o"]
    held: Int[Array, ""]              # object slot in the gripper, -1 none
    held_offset: Float[Array, "3"]    # object centre in the link-6 body frame, fixed at attachment
    schedule: events.Schedule
    subtask: Int[Array, ""]
    target: Int[Array, ""]            # object slot disturbed during manipulation, -1 none
    house_index: Int[Array, ""]
    t: Int[Array, ""]
    params: WorldParams


def start_cells(house: House, config: houses.HouseConfig, n: int, seed: int) -> np.ndarray:
    """[n, 2] xy of free-cell centres (robot_radius clearance) connected to the house's start cell."""
    lab, _ = ndimage.label(houses.free_space(house, config), house_grid.FOUR)
    ij0 = house_grid.cell(house.start[:2], config.world_origin, config.cell_size)
    comp = lab == lab[tuple(ij0)]
    cells = np.argwhere(comp)
    pick = cells[np.random.default_rng(seed).integers(len(cells), size=n)]
    return (np.asarray(config.world_origin) + (pick + 0.5) * config.cell_size).astype(np.float32)


def finger_opening(q_finger, held, obj_half, obj_kind, closing_axis, inset, stroke):
    """The finger encoder's reading (m): max(q_finger, the opening a held object leaves), else q_finger.

    The held object leaves its half extent along the closing axis (unit [3], world) minus the fingers'
    inset (the pad's inner face sits `inset` m off the joint's zero), clipped to [0, stroke]: a box's
    support Σ|u_i|·h_i, a round kind's (sphere, capsule, ellipsoid) ellipsoid norm √Σ(u_i·h_i)². Fingers
    close onto the object's surface and stop there (max), as a real parallel gripper's would; a slip or a
    release (held -1) leaves the physical joint, which closes to ~0 on nothing. obj_half [O, 3], obj_kind
    [O] (houses.GEOMS index), held: slot or -1."""
    h = obj_half[jnp.clip(held, 0, obj_half.shape[0] - 1)]
    k = obj_kind[jnp.clip(held, 0, obj_kind.shape[0] - 1)]
    u = jnp.abs(closing_axis)
    box = jnp.sum(u * h)
    rnd = jnp.sqrt(jnp.sum((u * h) ** 2))
    w = jnp.where(k == houses.GEOMS.index("box"), box, rnd)
    obj = jnp.clip(w - inset, 0.0, stroke)
    return jnp.where(held >= 0, jnp.maximum(q_finger, obj), q_finger)


def yaw_rot(yaw):
    return geometry.rot_z(yaw)


class WorldEnv(brax_base.Env):
    """MJX world env over a bank of houses. `houses_bank`: a batched House (NumPy or jnp)."""

    def __init__(self, houses_bank: House, config: EnvConfig = EnvConfig(), params: WorldParams | None = None):
        self.config = config
        self.template = world.build_template(config.world)
        bank = jax.tree.map(np.asarray, houses_bank)
        if bank.wall_mask.ndim != 2:
            raise ValueError("WorldEnv needs a batch of houses (houses.generate_batch)")
        self.num_houses = bank.wall_mask.shape[0]
        hc = config.world.house
        self._starts = jnp.asarray(np.stack([
            start_cells(jax.tree.map(lambda x: x[i], bank), hc, config.starts_per_house, i)
            for i in range(self.num_houses)]))
        self._bank = jax.tree.map(jnp.asarray, bank)
        self.params = params if params is not None else WorldParams()
        self.head_camera = cam.head_camera(*config.head)
        self.wrist_camera = cam.wrist_camera(*config.wrist) if config.wrist else None
        tpl = self.template
        m = tpl.mj_model
        self._ctrl_lo = jnp.asarray(m.actuator_ctrlrange[:, 0], jnp.float32)
        self._ctrl_hi = jnp.asarray(m.actuator_ctrlrange[:, 1], jnp.float32)
        self._data0 = mjx.make_data(tpl.model)
        # the finger pad's inner face off the joint's zero (m): the pad box's offset minus its half width
        fg = int(tpl.fingers[0])
        self._finger_inset = float(abs(m.geom_pos[fg, 1]) - m.geom_size[fg, 1])
        self._obj_kind = jnp.asarray(config.world.house.object_layout, jnp.int32)
        types = [int(world._GEOM_TYPE[k]) for k in houses.GEOMS]
        self._caps = None if config.ray_caps is None else dict(zip(types, config.ray_caps))

    # ---- what callers read (no caller touches an underscore name)
    @property
    def bank(self) -> House:
        """The house bank (batched House [H, ...], jnp leaves)."""
        return self._bank

    @property
    def starts(self) -> Float[Array, "h k 2"]:
        """Start cells per house: xy of free cells of the start's connected free space (`start_cells`)."""
        return self._starts

    @property
    def arm_home(self) -> Float[Array, "6"]:
        """The arm's joint positions at reset (the MJCF's qpos0): its rest pose."""
        return self._data0.qpos[jnp.asarray(self.template.qpos_arm)]

    @property
    def finger_inset(self) -> float:
        """m: how far a finger pad's inner face sits off the finger joint's zero (`finger_opening`)."""
        return self._finger_inset

    def placed(self, sharding) -> "WorldEnv":
        """A copy of this env whose constant arrays (house bank, starts, cameras, initial data, control
        ranges, world params and the template's MJX model) are placed with `jax.device_put(..., sharding)`,
        e.g. replicated over a device mesh for a sharded program; this env is left as it is."""
        new = copy.copy(self)
        for name, val in vars(self).items():
            setattr(new, name, _placed(val, sharding))
        new.template = dataclasses.replace(self.template, model=_placed(self.template.model, sharding))
        return new

    # ---- brax interface
    @property
    def observation_size(self):
        w, h = self.config.head
        out = {"depth": (h, w), "instance": (h, w), "category": (h, w), "base": (3,), "arm_qpos": (6,),
               "gripper": (1,)}
        if self.config.rgb:
            out["rgb"] = (h, w, 3)
        if self.wrist_camera is not None:
            ww, wh = self.config.wrist
            out.update(wrist_depth=(wh, ww), wrist_instance=(wh, ww))
        return out

    @property
    def action_size(self) -> int:
        return 10

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.config.world.control_dt

    # ---- helpers
    def model(self, ws: WorldState) -> mjx.Model:
        return world.apply(self.template, ws.fields)

    def base_pose(self, d: mjx.Data):
        return d.qpos[jnp.asarray(self.template.qpos_base)]

    def grasp_point(self, d: mjx.Data):
        return d.geom_xpos[jnp.asarray(self.template.fingers)].mean(0)

    def object_positions(self, d: mjx.Data):
        return d.mocap_pos[jnp.asarray(self.template.object_mocap)]

    def with_objects(self, state: brax_base.State, obj_pos=None, present=None) -> brax_base.State:
        """Write object positions [O, 3] and / or presence [O] (relocation, removal) between steps; the
        next `step` (which recomputes kinematics) renders them."""
        ws, d = state.info["world"], state.pipeline_state
        tpl = self.template
        obj_pos = self.object_positions(d) if obj_pos is None else obj_pos
        present = ws.present if present is None else present
        mocap = d.mocap_pos.at[jnp.asarray(tpl.object_mocap)].set(
            jnp.where(present[:, None], obj_pos, jnp.array([0.0, 0.0, world.FAR])))
        return state.replace(pipeline_state=d.replace(mocap_pos=mocap), info={**state.info, "world": ws.replace(present=present)})

    # ---- reset / step
    def reset(self, rng: jax.Array) -> brax_base.State:
        """A random episode: house, start cell and yaw drawn from `rng`."""
        k_house, k_start, k_yaw, k_rest = jax.random.split(rng, 4)
        i = jax.random.randint(k_house, (), 0, self.num_houses)
        xy = self._starts[i, jax.random.randint(k_start, (), 0, self.config.starts_per_house)]
        yaw = jax.random.uniform(k_yaw, minval=-jnp.pi, maxval=jnp.pi)
        return self.reset_to(k_rest, i, jnp.concatenate([xy, yaw[None]]))

    @f32_dots
    def reset_to(self, rng: jax.Array, house_index, start: Float[Array, "3"], obj_pos=None,
                 schedule: events.Schedule | None = None) -> brax_base.State:
        """A given episode: house `house_index` of the bank, base at `start` = (x, y, yaw); optionally the
        objects at `obj_pos` [O, 3] instead of the house's placement, and a scene-event schedule (its
        capacity must be `config.max_events`). Pure and vmap-able over all arguments."""
        tpl = self.template
        k_obs, k_next = jax.random.split(rng)
        i = jnp.asarray(house_index, jnp.int32)
        house = jax.tree.map(lambda x: x[i], self._bank)
        start = jnp.asarray(start, jnp.float32)
        xy, yaw = start[:2], start[2]
        if obj_pos is not None:
            house = house.replace(obj_pos=jnp.asarray(obj_pos, jnp.float32))
        if schedule is None:
            schedule = events.Schedule.empty(self.config.max_events)
        fields, obj_mocap = world.episode_fields(tpl, house)
        d = self._data0
        qpos = d.qpos.at[jnp.asarray(tpl.qpos_base)].set(jnp.array([xy[0], xy[1], yaw]))
        ctrl = jnp.zeros_like(d.ctrl).at[3:9].set(qpos[jnp.asarray(tpl.qpos_arm)])
        mocap = d.mocap_pos.at[jnp.asarray(tpl.object_mocap)].set(obj_mocap)
        ws = WorldState(house=house, fields=fields, present=house.obj_mask, held=jnp.int32(-1),
                        held_offset=jnp.zeros(3), schedule=schedule,
                        subtask=jnp.int32(0), target=jnp.int32(-1), house_index=i,
                        t=jnp.int32(0), params=self.params)
        ws = ws.replace(fields=world.house_proxies(tpl, fields, house, xy))
        d = mjx.forward(self.model(ws), d.replace(qpos=qpos, ctrl=ctrl, mocap_pos=mocap))
        obs = self._observe(ws, d, k_obs)
        metrics = {"contacts": jnp.float32(0.0), "overflow": house.overflow.astype(jnp.float32),
                   "ray_overflow": obs["ray_overflow"].astype(jnp.float32)}
        return brax_base.State(pipeline_state=d, obs=obs, reward=jnp.float32(0.0), done=jnp.float32(0.0),
                               metrics=metrics, info={"world": ws, "rng": k_next, "events": self._no_events()})

    @f32_dots
    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        tpl = self.template
        ws, d = state.info["world"], state.pipeline_state
        p = ws.params
        k_slip, k_dist, k_obs, k_next = jax.random.split(state.info["rng"], 4)
        action = jnp.asarray(action, jnp.float32)
        yaw = d.qpos[tpl.qpos_base[2]]
        vw = matmul(yaw_rot(yaw)[:2, :2], action[:2])
        grip = jnp.clip(action[9], 0.0, 1.0)
        ctrl = jnp.concatenate([vw, action[2:3], action[3:9], (world.GRIP_MAX * (1.0 - grip))[None]])
        ctrl = jnp.clip(ctrl, self._ctrl_lo, self._ctrl_hi)

        fields = world.house_proxies(tpl, ws.fields, ws.house, d.qpos[tpl.qpos_base[:2]])
        fields, mocap = world.object_proxies(tpl, fields, d.mocap_pos, ws.house, ws.present, ws.held,
                                             self.grasp_point(d))
        m = world.apply(tpl, fields)
        d = d.replace(ctrl=ctrl, mocap_pos=mocap)
        with jax.named_scope("physics"):
            d = jax.lax.fori_loop(0, self.config.world.substeps, lambda _, x: mjx.step(m, x), d)
        ncon = jnp.sum(world.contact_dist(d) < 0)
        # mjx.step leaves positions of the state before its integration: refresh them for the gripper.
        d = mjx.kinematics(m, d)

        # Objects: grasp / release, slips, disturbance, scheduled changes.
        obj = self.object_positions(d)
        gp = self.grasp_point(d)
        rot6 = d.xmat[tpl.link6_body]
        held, offset = ws.held, ws.held_offset
        held, slipped = events.slip(k_slip, held, p.events)
        released = ((grip < GRIP_CLOSED) | slipped) & (ws.held >= 0)
        dist = jnp.where(ws.present, jnp.linalg.norm(obj - gp, axis=-1), jnp.inf)
        cand = jnp.argmin(dist)
        attach = (grip > GRIP_CLOSED) & (ws.held < 0) & (dist[cand] <= p.grasp_radius)
        held = jnp.where(attach, cand, jnp.where(released, -1, held)).astype(jnp.int32)
        x6 = d.xpos[tpl.link6_body]
        offset = jnp.where(attach, matmul(rot6.T, obj[cand] - x6), offset)
        h = jnp.clip(held, 0, obj.shape[0] - 1)
        obj = jnp.where(held >= 0, obj.at[h].set(x6 + matmul(rot6, offset)), obj)
        r = jnp.clip(ws.held, 0, obj.shape[0] - 1)
        obj = jnp.where(released, obj.at[r].set(self._drop(ws.house, obj[r], ws.house.obj_half[r])), obj)
        obj, disturbed = events.disturb(k_dist, obj, ws.target, held, gp, p.events)
        schedule, obj, present, held, fired = events.apply_schedule(ws.schedule, obj, ws.present, held,
                                                                    d.qpos[tpl.qpos_base[:2]], ws.subtask)
        mocap = d.mocap_pos.at[jnp.asarray(tpl.object_mocap)].set(
            jnp.where(present[:, None], obj, jnp.array([0.0, 0.0, world.FAR])))
        d = mjx.camlight(m, mjx.kinematics(m, d.replace(mocap_pos=mocap)))
        ws = ws.replace(fields=fields, present=present, held=held, held_offset=offset, schedule=schedule,
                        t=ws.t + 1)
        obs = self._observe(ws, d, k_obs)
        metrics = {"contacts": ncon.astype(jnp.float32), "overflow": ws.house.overflow.astype(jnp.float32),
                   "ray_overflow": obs["ray_overflow"].astype(jnp.float32)}
        info = {**state.info, "world": ws, "rng": k_next,
                "events": {"attached": attach, "released": released, "slipped": slipped,
                           "disturbed": disturbed, "fired": fired}}
        return state.replace(pipeline_state=d, obs=obs, metrics=metrics, info=info)

    def _no_events(self):
        f = jnp.bool_(False)
        return {"attached": f, "released": f, "slipped": f, "disturbed": f,
                "fired": jnp.zeros(self.config.max_events, bool)}

    def _drop(self, house: House, pos, half):
        """Rest an object at xy on the highest furniture top not above its bottom (else the floor)."""
        inside = ((pos[:2] >= house.furn_lo[:, :2]) & (pos[:2] <= house.furn_hi[:, :2])).all(-1)
        ok = house.furn_mask & inside & (house.furn_hi[:, 2] <= pos[2] - half[2] + 0.02)
        top = jnp.max(jnp.where(ok, house.furn_hi[:, 2], 0.0))
        return pos.at[2].set(top + half[2])

    def _observe(self, ws: WorldState, d: mjx.Data, key):
        tpl, m = self.template, self.model(ws)
        k1, k2 = jax.random.split(key)
        head = cam.render(m, d, tpl, ws.house, tpl.head_cam, self.head_camera, k1, ws.params.head,
                          rgb=self.config.rgb, caps=self._caps)
        fingers = d.qpos[jnp.asarray(tpl.qpos_finger)]
        axis = d.xmat[tpl.link6_body][:, 1]             # the fingers close along link 6's y axis
        opening = finger_opening(fingers[0], ws.held, ws.house.obj_half, self._obj_kind, axis, self._finger_inset,
                                 world.GRIP_MAX)
        obs = {"depth": head.depth, "instance": head.instance, "category": head.category,
               "camera": head.pose, "base": self.base_pose(d), "arm_qpos": d.qpos[jnp.asarray(tpl.qpos_arm)],
               "gripper": opening[None], "held": ws.held, "ray_overflow": head.overflow}
        if self.config.rgb:
            obs["rgb"] = head.rgb
        if self.wrist_camera is not None:
            wr = cam.render(m, d, tpl, ws.house, tpl.wrist_cam, self.wrist_camera, k2, ws.params.wrist, rgb=False,
                            caps=self._caps)
            obs.update(wrist_depth=wr.depth, wrist_instance=wr.instance, wrist_camera=wr.pose)
            obs["ray_overflow"] = obs["ray_overflow"] | wr.overflow
        return obs


def _placed(tree, sharding):
    """`tree` with its jax.Array leaves put on `sharding` (other leaves as they are)."""
    return jax.tree.map(lambda x: jax.device_put(x, sharding) if isinstance(x, jax.Array) else x, tree)

