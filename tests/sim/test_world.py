"""The MJX world: template facts, mjx.ray against mujoco.mj_ray, determinism (same seed; batch of 1 vs 64),
relocation renders at the new place, the base stops at walls, grasping, starts reachable on the grid.

Compiled programs (2 CPU cores: ~1 min each): one jitted reset, one jitted step, one jitted ray cast, one
vmapped step at batch 64, all at 16 x 12 images. Everything else reuses them."""
import copy
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from omninav_jax.agent import gripper
from omninav_jax.sim import camera, env as wenv, events, houses, world
from reference import houses as ref

SEEDS = (11, 12, 13)
BANK, _ = houses.generate_batch(SEEDS)
CFG = wenv.EnvConfig(head=(16, 12), wrist=(8, 6), starts_per_house=16)
ENV = wenv.WorldEnv(BANK, CFG)
TPL = ENV.template
RESET = jax.jit(ENV.reset)
STEP = jax.jit(ENV.step)
CAST = jax.jit(camera.cast)
CULLED = jax.jit(lambda m, d, pose, cam: camera.cast_culled(m, d, TPL, pose, cam, ENV._caps))
STILL = jnp.zeros(10)


def ws(s):
    return s.info["world"]


@functools.lru_cache(maxsize=None)
def reset(seed):
    return RESET(jax.random.PRNGKey(seed))


def run(state, actions):
    out = [state]
    for a in actions:
        out.append(STEP(out[-1], a))
    return out


def mj_copy(state):
    """A mujoco.MjModel / MjData pair with the episode's fields and state written in."""
    m = copy.copy(TPL.mj_model)
    f = ws(state).fields
    m.geom_size[:] = np.asarray(f.geom_size)
    m.geom_pos[:] = np.asarray(f.geom_pos)
    m.geom_rgba[:] = np.asarray(f.geom_rgba)
    m.geom_rbound[:] = np.asarray(f.geom_rbound)
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(state.pipeline_state.qpos)
    d.mocap_pos[:] = np.asarray(state.pipeline_state.mocap_pos)
    mujoco.mj_forward(m, d)
    return m, d


def facing_open_space(min_depth=2.0):
    """A reset state whose head camera sees at least `min_depth` m of free space at the image centre."""
    for seed in range(40):
        s = reset(seed)
        w, h = CFG.head
        if float(s.obs["depth"][h // 2, w // 2]) > min_depth and int(ws(s).held) < 0:
            return s
    raise AssertionError("no start faces open space")


# ------------------------------------------------------------------------------------------- template

def test_template_geoms_contacts_and_materials():
    mj = TPL.mj_model
    hc = CFG.world.house
    assert len(TPL.walls) == hc.max_walls and len(TPL.furniture) == hc.max_furniture
    assert len(TPL.objects) == hc.max_objects == mj.nmocap - len(world.PROXY_KINDS)
    assert not (mj.geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER).any()
    assert mj.nmat >= 1
    kinds = [world.GEOMS.index(k) for k in ("box", "sphere", "capsule", "ellipsoid")]
    want = {0: mujoco.mjtGeom.mjGEOM_BOX, 1: mujoco.mjtGeom.mjGEOM_SPHERE, 2: mujoco.mjtGeom.mjGEOM_CAPSULE,
            3: mujoco.mjtGeom.mjGEOM_ELLIPSOID}
    assert [int(want[k]) for k in hc.object_layout] == [int(t) for t in mj.geom_type[TPL.objects]]
    assert kinds == [0, 1, 2, 3]
    # Every collision pair joins the bumper or a finger with a proxy; nothing else collides.
    from mujoco.mjx._src import collision_driver
    pairs = [(g1, g2) for g1, g2, _ in collision_driver.geom_pairs(mj)]
    robot = {TPL.bumper, *TPL.fingers}
    proxies = {*TPL.house_proxy, *TPL.object_proxy}
    assert pairs and all(len({a, b} & robot) == 1 and len({a, b} & proxies) == 1 for a, b in pairs)
    assert sum(1 for a, b in pairs if TPL.bumper in (a, b)) == CFG.world.house_proxies
    assert mj.opt.iterations == CFG.world.solver_iterations
    # Rays see group 0 only: the house and objects, never the robot or the proxies.
    assert (mj.geom_group[np.r_[TPL.walls, TPL.furniture, TPL.objects]] == 0).all()
    assert (mj.geom_group[np.r_[TPL.house_proxy, TPL.object_proxy]] == 5).all()
    robot_geoms = np.flatnonzero(mj.geom_bodyid > 0)
    robot_geoms = robot_geoms[mj.body_mocapid[mj.geom_bodyid[robot_geoms]] < 0]
    assert (mj.geom_group[robot_geoms] > 0).all()


def test_episode_fields_write_the_house():
    s = reset(0)
    f, house = ws(s).fields, ws(s).house
    m = np.asarray(house.wall_mask)
    lo, hi = np.asarray(house.wall_lo)[m], np.asarray(house.wall_hi)[m]
    np.testing.assert_allclose(np.asarray(f.geom_pos)[TPL.walls[m]], (lo + hi) / 2, atol=1e-6)
    np.testing.assert_allclose(np.asarray(f.geom_size)[TPL.walls[m]], (hi - lo) / 2, atol=1e-6)
    assert (np.asarray(f.geom_rgba)[TPL.walls[~m], 3] == 0).all()
    om = np.asarray(house.obj_mask)
    hb = jax.tree.map(np.asarray, house)
    np.testing.assert_allclose(np.asarray(f.geom_size)[TPL.objects[om]], houses.geom_size(hb)[om], atol=1e-6)
    mocap = np.asarray(s.pipeline_state.mocap_pos)[TPL.object_mocap]
    np.testing.assert_allclose(mocap[om], np.asarray(house.obj_pos)[om], atol=1e-6)
    # MuJoCo's own bounding radii for the written sizes.
    mj, _ = mj_copy(s)
    probe = copy.copy(mj)
    mujoco.mj_setConst(probe, mujoco.MjData(probe))
    used = np.r_[TPL.walls[m], TPL.objects[om]]
    np.testing.assert_allclose(np.asarray(f.geom_rbound)[used], probe.geom_rbound[used], rtol=1e-5, atol=1e-6)


# ------------------------------------------------------------------------------------------- rendering

@pytest.mark.parametrize("seed", [0, 1])
def test_mjx_ray_equals_mj_ray(seed):
    s = reset(seed)
    d = s.pipeline_state
    pose = camera.camera_pose(d, TPL.head_cam)
    cam = ENV.head_camera
    dist, gid = (np.asarray(x) for x in CAST(ENV.model(ws(s)), d, pose, cam))
    m, md = mj_copy(s)
    vec = np.asarray(camera.geometry.pixel_rays(cam)).reshape(-1, 3) @ np.asarray(pose.rot).T
    grp = np.array(world.RAY_GROUPS, np.uint8)
    out = np.zeros(1, np.int32)
    want_d, want_g = [], []
    for v in vec.astype(np.float64):
        want_d.append(mujoco.mj_ray(m, md, np.asarray(pose.trans, np.float64), v, grp, 1, -1, out))
        want_g.append(out[0])
    want_d, want_g = np.array(want_d).reshape(dist.shape), np.array(want_g).reshape(dist.shape)
    assert (gid == want_g).all()
    np.testing.assert_allclose(dist, want_d, atol=1e-4)
    # The culled cast (the env's default) agrees within the camera's range, without overflow.
    cd, cg, over = (np.asarray(x) for x in CULLED(ENV.model(ws(s)), d, pose, cam))
    near = (want_d >= 0) & (want_d <= cam.max_depth)
    assert not over and (cg[near] == want_g[near]).all()
    np.testing.assert_allclose(cd[near], want_d[near], atol=1e-4)
    assert (want_g >= 0).mean() > 0.5                        # houses have no ceiling: rays above walls miss
    assert ((dist > 0) == (want_g >= 0)).all()
    # Instance / category images follow the geom ids where the depth is in range.
    inst_of = TPL.instance_of_geom
    rng_ok = (dist >= cam.min_depth) & (dist <= cam.max_depth)
    want_inst = np.where(rng_ok, inst_of[want_g], -1)
    assert (np.asarray(s.obs["instance"]) == want_inst).all()
    # The camera pose is MuJoCo's camera (OpenCV axes): it looks along the base heading.
    yaw = float(d.qpos[TPL.qpos_base[2]])
    np.testing.assert_allclose(np.asarray(pose.rot)[:2, 2], [np.cos(yaw), np.sin(yaw)], atol=1e-5)


def test_relocated_object_renders_at_new_place_and_not_at_old():
    s = facing_open_space()
    house = ws(s).house
    slot = int(np.flatnonzero(np.asarray(house.obj_mask) & (np.asarray(TPL.config.house.object_layout) == 0))[0])
    x, y, yaw = (float(v) for v in s.obs["base"])
    ahead = np.array([x + 1.3 * np.cos(yaw), y + 1.3 * np.sin(yaw), 0.35])
    behind = np.array([x - 1.0 * np.cos(yaw), y - 1.0 * np.sin(yaw), 0.35])
    inst = TPL.config.house.max_furniture + slot
    # A 0.3 m cube, so that a 16 x 12 image (~0.1 m per pixel at 1 m) cannot miss it.
    f = ws(s).fields
    s = s.replace(info={**s.info, "world": ws(s).replace(
        fields=f.replace(geom_size=f.geom_size.at[TPL.objects[slot]].set(0.15)))})
    # Relocation by the event schedule (subtask 0 fires at once): in front of the camera.
    sched = ws(s).schedule.add(0, slot, after_subtask=0, new_pos=ahead)
    s1 = s.replace(info={**s.info, "world": ws(s).replace(schedule=sched)})
    s1 = run(s1, [STILL, STILL])[-1]
    assert bool(ws(s1).schedule.fired[0])
    np.testing.assert_allclose(np.asarray(ENV.object_positions(s1.pipeline_state))[slot], ahead, atol=1e-6)
    seen = (np.asarray(s1.obs["instance"]) == inst) & (np.asarray(s1.obs["depth"]) > 0)   # not dropped out
    assert seen.sum() >= 1
    assert (np.abs(np.asarray(s1.obs["depth"])[seen] - 1.3 + 0.335) < 0.35).all()
    # Moved behind the robot: gone from the view.
    obj = ENV.object_positions(s1.pipeline_state).at[slot].set(jnp.asarray(behind))
    s2 = run(ENV.with_objects(s1, obj_pos=obj), [STILL])[-1]
    assert not (np.asarray(s2.obs["instance"]) == inst).any()
    # Back in front, then removed: gone as well.
    s3 = run(ENV.with_objects(s2, obj_pos=obj.at[slot].set(jnp.asarray(ahead))), [STILL])[-1]
    assert (np.asarray(s3.obs["instance"]) == inst).any()
    s4 = run(ENV.with_objects(s3, present=ws(s3).present.at[slot].set(False)), [STILL])[-1]
    assert not (np.asarray(s4.obs["instance"]) == inst).any()


def test_rgb_and_wrist_views():
    s = reset(0)
    rgb = np.asarray(s.obs["rgb"])
    assert rgb.shape == (12, 16, 3) and np.isfinite(rgb).all() and (rgb >= 0).all() and (rgb <= 1).all()
    assert rgb.std() > 0.01
    assert s.obs["wrist_depth"].shape == (6, 8)
    v = np.asarray(s.obs["wrist_depth"])
    assert ((v == 0) | ((v >= 0.07) & (v <= 1.5))).all()


# ------------------------------------------------------------------------------------------- physics

def _bumper_corners(base):
    x, y, yaw = base
    cx, cy = world.BUMPER_POS[:2]
    hx, hy = world.BUMPER_HALF[:2]
    c, s = np.cos(yaw), np.sin(yaw)
    pts = np.array([[cx + a * hx, cy + b * hy] for a in (-1, 1) for b in (-1, 1)])
    return np.stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]], -1)


def _penetration(base, house):
    """Deepest penetration (m, xy) of a bumper corner into a wall box (0 if none)."""
    m = np.asarray(house.wall_mask)
    lo, hi = np.asarray(house.wall_lo)[m, :2], np.asarray(house.wall_hi)[m, :2]
    p = _bumper_corners(base)[:, None]
    depth = np.minimum(np.minimum(p - lo, hi - p).min(-1), 10)
    return max(0.0, float(depth.max()))


def test_base_follows_commands_and_stops_at_a_wall():
    s = facing_open_space()
    house = ws(s).house
    # Drive straight ahead at 1 m/s for 8 s: whatever it meets, it must not pass through walls.
    traj = run(s, [jnp.array([1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0])] * 80)
    bases = np.array([np.asarray(t.obs["base"]) for t in traj])
    assert max(_penetration(b, house) for b in bases) < 0.03
    speeds = np.linalg.norm(np.diff(bases[:, :2], axis=0), axis=1) / CFG.world.control_dt
    assert speeds[3:6].max() > 0.8                     # it reached the commanded speed first
    assert speeds[-5:].max() < 0.05                    # and was stopped by the house
    assert max(float(t.metrics["contacts"]) for t in traj[-5:]) > 0
    # The observed camera pose is that of the final base pose (head camera 0.335 m ahead, 0.35 m up).
    x, y, yaw = bases[-1]
    np.testing.assert_allclose(np.asarray(traj[-1].obs["camera"].trans),
                               [x + 0.335 * np.cos(yaw), y + 0.335 * np.sin(yaw), 0.35], atol=1e-4)


def test_arm_reaches_targets():
    s = reset(1)
    q = jnp.array([0.3, 0.8, 0.9, 0.2, -0.3, 0.4])
    out = run(s, [jnp.concatenate([jnp.zeros(3), q, jnp.zeros(1)])] * 15)[-1]
    # kp 100 position servos sag under gravity (~0.05 rad at joint 3 here): a P controller's offset.
    np.testing.assert_allclose(np.asarray(out.obs["arm_qpos"]), np.asarray(q), atol=0.08)


def test_grasp_attach_follow_and_release():
    s = facing_open_space()
    d = s.pipeline_state
    gp = np.asarray(ENV.grasp_point(d))
    house = ws(s).house
    slot = int(np.flatnonzero(np.asarray(house.obj_mask))[0])
    obj = ENV.object_positions(d).at[slot].set(jnp.asarray(gp))
    s = ENV.with_objects(s, obj_pos=obj)
    close = jnp.zeros(10).at[9].set(1.0)
    s1 = STEP(s, close)
    assert int(ws(s1).held) == slot and bool(s1.info["events"]["attached"])
    gap = lambda st: np.linalg.norm(np.asarray(ENV.object_positions(st.pipeline_state))[slot]
                                    - np.asarray(ENV.grasp_point(st.pipeline_state)))
    assert gap(s1) <= float(ENV.params.grasp_radius)
    moved = run(s1, [close.at[4].set(0.6)] * 5)[-1]
    link6 = lambda st: np.linalg.norm(np.asarray(ENV.object_positions(st.pipeline_state))[slot]
                                      - np.asarray(st.pipeline_state.xpos[TPL.link6_body]))
    assert abs(link6(moved) - link6(s1)) < 1e-4          # rigidly attached to the gripper body
    assert np.linalg.norm(np.asarray(ENV.grasp_point(moved.pipeline_state)) - gp) > 0.05
    # the finger encoder reads the opening the held object leaves (the physics closes through it), and a
    # slip lets the fingers shut: the agent senses both (agent.gripper)
    axis = moved.pipeline_state.xmat[TPL.link6_body][:, 1]
    want = wenv.finger_opening(jnp.float32(0.0), jnp.int32(slot), house.obj_half, jnp.asarray(
        ENV.config.world.house.object_layout), axis, ENV.finger_inset, world.GRIP_MAX)
    q_phys = float(moved.pipeline_state.qpos[TPL.qpos_finger[0]])
    assert q_phys < 1e-3 and float(moved.obs["gripper"][0]) == pytest.approx(float(want), abs=1e-6)
    assert float(moved.obs["gripper"][0]) > gripper.HOLD_MIN_OPENING
    w = ws(moved)
    slippy = moved.replace(info={**moved.info, "world": w.replace(params=w.params.replace(
        events=w.params.events.replace(slip_prob=jnp.float32(1.0))))})
    slid = STEP(slippy, close.at[4].set(0.6))
    assert bool(slid.info["events"]["slipped"]) and int(ws(slid).held) == -1
    assert float(slid.obs["gripper"][0]) < 1e-3 and not bool(gripper.holds(slid.obs["gripper"], 10))
    dropped = STEP(moved, jnp.zeros(10).at[4].set(0.6))
    assert int(ws(dropped).held) == -1 and bool(dropped.info["events"]["released"])
    p = np.asarray(ENV.object_positions(dropped.pipeline_state))[slot]
    half = np.asarray(house.obj_half)[slot]
    furn_tops = np.r_[0.0, np.asarray(house.furn_hi)[np.asarray(house.furn_mask), 2]]
    assert np.isclose(p[2] - half[2], furn_tops, atol=1e-5).any()


# ------------------------------------------------------------------------------------------- determinism

def test_same_seed_same_house_and_rollout():
    h1, _ = houses.generate_batch(SEEDS)
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(h1), jax.tree.leaves(BANK)))
    acts = [jnp.array([0.5, 0.1, 0.3, 0.1, 0.5, 0.5, 0, 0, 0, 0])] * 3
    a = run(RESET(jax.random.PRNGKey(5)), acts)[-1]
    b = run(RESET(jax.random.PRNGKey(5)), acts)[-1]
    for x, y in zip(jax.tree.leaves((a.obs, a.pipeline_state.qpos)), jax.tree.leaves((b.obs, b.pipeline_state.qpos))):
        assert np.array_equal(np.asarray(x), np.asarray(y))
    c = RESET(jax.random.PRNGKey(6))
    assert not np.array_equal(np.asarray(c.obs["base"]), np.asarray(RESET(jax.random.PRNGKey(5)).obs["base"]))


def test_episode_same_in_batch_of_1_and_64():
    keys = jax.random.split(jax.random.PRNGKey(9), 64)
    states = [RESET(k) for k in keys]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *states)
    vstep = jax.jit(jax.vmap(ENV.step))
    act = jnp.tile(jnp.array([0.6, -0.2, 0.4, 0.2, 0.6, 0.7, 0.1, 0, 0, 1.0]), (64, 1))
    act = act * jnp.linspace(0.5, 1.0, 64)[:, None]
    for _ in range(3):
        batch = vstep(batch, act)
    for i in (0, 37):
        one = run(states[i], [act[i]] * 3)[-1]
        for x, y in zip(jax.tree.leaves((one.obs, one.pipeline_state.qpos)),
                        jax.tree.leaves((batch.obs, batch.pipeline_state.qpos))):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y)[i], atol=1e-5, rtol=1e-5)


# ------------------------------------------------------------------------------------------- validity

def test_start_cells_free_and_objects_reachable_on_the_grid():
    hc = CFG.world.house
    shape = (200, 200)
    for i in range(len(SEEDS)):
        h = jax.tree.map(lambda x: x[i], BANK)
        free = ~ref.occupancy(h, hc.world_origin, hc.cell_size, shape, hc.robot_radius)
        start = tuple(np.floor((h.start[:2] - np.asarray(hc.world_origin)) / hc.cell_size).astype(int))
        reach = ref.bfs(free, start)
        cells = np.floor((np.asarray(ENV.starts[i]) - np.asarray(hc.world_origin)) / hc.cell_size).astype(int)
        assert reach[cells[:, 0], cells[:, 1]].all()
        # Every object (a possible target) has a reachable cell within approach_dist of its footprint.
        cx = hc.world_origin[0] + (np.arange(shape[0]) + 0.5) * hc.cell_size
        cy = hc.world_origin[1] + (np.arange(shape[1]) + 0.5) * hc.cell_size
        for o in np.flatnonzero(h.obj_mask):
            lo, hi = h.obj_pos[o, :2] - h.obj_half[o, :2], h.obj_pos[o, :2] + h.obj_half[o, :2]
            dx = np.maximum(np.maximum(lo[0] - cx, cx - hi[0]), 0)
            dy = np.maximum(np.maximum(lo[1] - cy, cy - hi[1]), 0)
            near = np.add.outer(dx ** 2, dy ** 2) <= hc.approach_dist ** 2 + 1e-9
            assert (near & reach).any(), f"house {SEEDS[i]} object {o} unreachable"


def test_bad_bank_is_a_clear_error():
    one, _ = houses.generate(1)
    with pytest.raises(ValueError, match="batch of houses"):
        wenv.WorldEnv(one, CFG)
    with pytest.raises(ValueError, match="WorldConfig"):
        world.WorldConfig(substeps=0)
