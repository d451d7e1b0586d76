"""Rendering by ray casting: depth, geom-id, instance / category and shaded RGB images from `mjx.ray`.

One ray per pixel centre, vmapped over pixels. The ray direction in the camera frame is
(x/z, y/z, 1) (`geometry.pixel_rays`), so the distance `mjx.ray` returns along it is the camera-frame z,
i.e. the depth of `types` conventions, with no division. Rays see geom group 0 only (floor, walls,
furniture, objects; `world.RAY_GROUPS`): the robot's own geoms and the collision proxies are invisible.

MuJoCo cameras look along their -z with y up; our camera frame is OpenCV (x right, y down, z forward), so
R_cv = R_mj diag(1, -1, -1). Camera poses are camera-to-world (`types.Pose`).

Sensor model (`CameraParams`): Gaussian depth noise with std sigma0 + sigma2 d^2 (a stereo / ToF
sensor's quadratic growth), per-pixel dropout (depth 0), range [min_depth, max_depth] of the `Camera`.
RGB: the hit geom's colour times Lambert shading under a fixed sun plus ambient light; the floor takes the
colour of the room the hit point lies in.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from jaxtyping import Array, Float, Int
from mujoco import mjx

from .. import geometry
from ..types import Camera, DepthFrame, Pose, f32_field as _f32
from ..xla import einsum, f32_dots, matmul
from . import world
from .houses import House

_CV_FROM_MJ = np.diag([1.0, -1.0, -1.0]).astype(np.float32)
_SUN = np.array([0.3, 0.5, 0.81], np.float32) / np.linalg.norm([0.3, 0.5, 0.81])   # towards the light


@struct.dataclass
class CameraParams:
    """Depth sensor noise: std = depth_noise0 + depth_noise2 * d^2 (m); dropout: P(pixel has no depth).
    Defaults 5 mm + 0.4% at 1 m squared (a Realsense-class sensor); dropout 1%."""

    depth_noise0: Float[Array, ""] = _f32(0.005)
    depth_noise2: Float[Array, ""] = _f32(0.004)
    dropout: Float[Array, ""] = _f32(0.01)
    ambient: Float[Array, ""] = _f32(0.35)


def head_camera(width: int = 64, height: int = 48) -> Camera:
    """DESIGN.md's head camera: 79 deg horizontal FOV, 0.5-5 m (Habitat's ObjectNav agent)."""
    return Camera.from_fov(width, height, 79.0, 0.5, 5.0)


def wrist_camera(width: int = 32, height: int = 24) -> Camera:
    """Wrist camera: the MJCF's 60 deg vertical FOV, 0.07-1.5 m (a Realsense D405-class close-range range;
    our choice)."""
    hfov = 2 * math.degrees(math.atan(math.tan(math.radians(30.0)) * width / height))
    return Camera.from_fov(width, height, hfov, 0.07, 1.5)


def camera_pose(d: mjx.Data, cam_id: int) -> Pose:
    """Camera-to-world pose (OpenCV axes) of MJCF camera `cam_id`."""
    return Pose(rot=matmul(d.cam_xmat[cam_id], jnp.asarray(_CV_FROM_MJ)), trans=d.cam_xpos[cam_id])


@f32_dots
def cast(m: mjx.Model, d: mjx.Data, pose: Pose, camera: Camera):
    """(dist [h, w], geom id [h, w]) of one ray per pixel by `mjx.ray` over every group-0 geom: dist is the
    camera-frame depth, -1 / -1 on a miss."""
    vec = matmul(geometry.pixel_rays(camera).reshape(-1, 3), pose.rot.T)
    dist, gid = jax.vmap(lambda v: mjx.ray(m, d, pose.trans, v, world.RAY_GROUPS))(vec)
    return dist.reshape(camera.height, camera.width), gid.reshape(camera.height, camera.width)


def _pools(tpl: world.Template):
    """Static candidate pools of ray-visible geoms by type (floor excluded), as mjx.ray selects them."""
    mj = tpl.mj_model
    vis = (np.asarray(world.RAY_GROUPS, bool)[np.clip(mj.geom_group, 0, 5)]) & (np.arange(mj.ngeom) != tpl.floor)
    return {int(t): np.flatnonzero(vis & (mj.geom_type == t)) for t in np.unique(mj.geom_type[vis])}


def _axis_components(xmat, vec):
    """The world ray directions [rays, 3] along each axis of k geom frames (rotations [k, 3, 3]): three
    [rays, k] arrays."""
    return [matmul(vec, xmat[:, :, a].T) for a in range(3)]


def _ray_boxes(size, pnt, xmat, vec):
    """[rays, k] distance to k boxes (slab method; inf on a miss). size, pnt (the ray origin in each box's
    frame) [k, 3], xmat the boxes' rotations [k, 3, 3], vec the world ray directions [rays, 3]. Same result
    as MJX's `_ray_box` (nearest face hit at x >= 0, so the exit face from inside) without its per-face
    gathers; one [rays, k] array per axis, since XLA on CPU is slow on trailing axes of size 3."""
    near, far = -jnp.inf, jnp.inf
    for a, v in enumerate(_axis_components(xmat, vec)):
        p, s = pnt[:, a], size[:, a]
        zero = v == 0
        inv = 1.0 / jnp.where(zero, 1.0, v)
        t1, t2 = (-s - p) * inv, (s - p) * inv
        # A zero component: the slab holds for every t if the origin is within it, never otherwise.
        inside = jnp.abs(p) <= s
        near = jnp.maximum(near, jnp.where(zero, jnp.where(inside, -jnp.inf, jnp.inf), jnp.minimum(t1, t2)))
        far = jnp.minimum(far, jnp.where(zero, jnp.where(inside, jnp.inf, -jnp.inf), jnp.maximum(t1, t2)))
    ok = (near <= far) & (far >= 0)
    return jnp.where(ok, jnp.where(near >= 0, near, far), jnp.inf)


_ROUND = tuple(int(g) for g in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE,
                                 mujoco.mjtGeom.mjGEOM_ELLIPSOID))


def _safe(den):
    """A denominator as MJX's `math.safe_div` makes it: mjMINVAL where it is 0."""
    return den + mujoco.mjMINVAL * (den == 0)


def _quad(a, b, c):
    """Both roots of a x^2 + 2 b x + c = 0 that are >= 0, inf otherwise (MJX's `_ray_quad`)."""
    det = b * b - a * c
    det_2 = jnp.sqrt(jnp.maximum(det, 0.0))
    safe = _safe(a)
    none = det < mujoco.mjMINVAL
    x0, x1 = (-b - det_2) / safe, (-b + det_2) / safe
    return jnp.where(none | (x0 < 0), jnp.inf, x0), jnp.where(none | (x1 < 0), jnp.inf, x1)


def _ray_round(t: int, size, pnt, xmat, vec):
    """[rays, k] distance to k spheres, capsules or ellipsoids (type t), MJX's formulas (`_ray_sphere`,
    `_ray_capsule`, `_ray_ellipsoid`) on one [rays, k] array per axis of the geoms' frames."""
    v = _axis_components(xmat, vec)                          # ray direction in the geoms' frames
    p = [pnt[:, a] for a in range(3)]
    dot = lambda u, w, axes=(0, 1, 2): sum(u[a] * w[a] for a in axes)
    first = lambda x0, x1: jnp.where(jnp.isinf(x0), x1, x0)
    if t == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        return first(*_quad(dot(v, v), dot(v, p), dot(p, p) - size[:, 0] ** 2))
    if t == int(mujoco.mjtGeom.mjGEOM_ELLIPSOID):
        inv = [1.0 / _safe(size[:, a] ** 2) for a in range(3)]
        sv = [inv[a] * v[a] for a in range(3)]
        sp = [inv[a] * p[a] for a in range(3)]
        return first(*_quad(dot(sv, v), dot(sv, p), dot(sp, p) - 1.0))
    # capsule: the round side between the flat ends, then the two half-sphere caps
    r, h = size[:, 0], size[:, 1]
    x = first(*_quad(dot(v, v, (0, 1)), dot(v, p, (0, 1)), dot(p, p, (0, 1)) - r * r))
    x = jnp.where(jnp.abs(p[2] + x * v[2]) <= h, x, jnp.inf)
    vv = dot(v, v)
    for side in (1.0, -1.0):
        dif = [p[0], p[1], p[2] - side * h]
        x0, x1 = _quad(vv, dot(v, dif), dot(dif, dif) - r * r)
        for xi in (x0, x1):
            z = p[2] + xi * v[2]
            on_cap = z >= h if side > 0 else z <= -h
            x = jnp.where(on_cap & (xi < x), xi, x)
    return x


@f32_dots
def cast_culled(m: mjx.Model, d: mjx.Data, tpl: world.Template, pose: Pose, camera: Camera, caps: dict[int, int]):
    """`cast` over a culled candidate set: per geom type, the `caps[type]` nearest geoms whose bounding
    sphere meets the view frustum up to max_depth (plus the floor plane), tested with MJX's ray-geom
    formulas (what `mjx.ray` runs per geom): boxes by the equivalent slab test `_ray_boxes`, spheres,
    capsules and ellipsoids by `_ray_round`, both on one [rays, k] array per axis (faster than MJX's
    per-(ray, geom) functions on CPU: docs/implementation.md), other types by `mjx._src.ray.ray_geom`.
    Equal to `cast` / `mujoco.mj_ray` within max_depth whenever no pool overflows (tested). Returns (dist,
    geom id, overflow)."""
    from mujoco.mjx._src.ray import ray_geom
    rays = geometry.pixel_rays(camera).reshape(-1, 3)
    vec = matmul(rays, pose.rot.T)
    tx = (camera.width / 2) / camera.fx
    ty = (camera.height / 2) / camera.fy
    dists, ids, overflow = [], [], jnp.bool_(False)
    pools = {**_pools(tpl), int(mujoco.mjtGeom.mjGEOM_PLANE): np.array([tpl.floor])}
    for t, pool in pools.items():
        pool = jnp.asarray(pool)
        c = matmul(d.geom_xpos[pool] - pose.trans, pose.rot)   # centres in the camera frame
        r = m.geom_rbound[pool]
        vis = m.geom_rgba[pool, 3] != 0
        if t != int(mujoco.mjtGeom.mjGEOM_PLANE):
            vis &= (c[:, 2] > -r) & (c[:, 2] - r < camera.max_depth)
            vis &= (jnp.abs(c[:, 0]) <= c[:, 2] * tx + r * jnp.sqrt(1 + tx ** 2))
            vis &= (jnp.abs(c[:, 1]) <= c[:, 2] * ty + r * jnp.sqrt(1 + ty ** 2))
        k = min(caps.get(t, len(pool)), len(pool))
        score = jnp.where(vis, jnp.linalg.norm(c, axis=-1) - r, jnp.inf)
        neg, sel = jax.lax.top_k(-score, k)
        ok = jnp.isfinite(neg)
        overflow |= jnp.sum(vis) > k
        g = pool[sel]
        xmat, size = d.geom_xmat[g], m.geom_size[g]
        lp = einsum("kji,kj->ki", xmat, pose.trans - d.geom_xpos[g])           # ray origin, geom frames
        if t == int(mujoco.mjtGeom.mjGEOM_BOX):
            hit = _ray_boxes(size, lp, xmat, vec)
        elif t in _ROUND:
            hit = _ray_round(t, size, lp, xmat, vec)
        else:
            lv = einsum("kji,nj->nki", xmat, vec)                              # [rays, k, 3]
            hit = jax.vmap(jax.vmap(lambda s_, p_, v_: ray_geom(s_, p_, v_, t), (0, 0, 0)), (None, None, 0))(size, lp, lv)
        dists.append(jnp.where(ok[None], hit, jnp.inf))
        ids.append(jnp.broadcast_to(g, hit.shape))
    dist, gid = jnp.concatenate(dists, 1), jnp.concatenate(ids, 1)
    j = jnp.argmin(dist, 1)
    best = jnp.take_along_axis(dist, j[:, None], 1)[:, 0]
    miss = jnp.isinf(best)
    gid = jnp.where(miss, -1, jnp.take_along_axis(gid, j[:, None], 1)[:, 0])
    best = jnp.where(miss, -1.0, best)
    return best.reshape(camera.height, camera.width), gid.reshape(camera.height, camera.width), overflow


@struct.dataclass
class Image:
    """One rendered view. depth: 0 where invalid (miss, out of range, dropout); geom / instance /
    category: -1 where no geom or no instance; rgb in [0, 1] (zeros when not rendered)."""

    depth: Float[Array, "h w"]
    geom: Int[Array, "h w"]
    instance: Int[Array, "h w"]
    category: Int[Array, "h w"]
    rgb: Float[Array, "h w 3"]
    pose: Pose
    camera: Camera
    overflow: jax.Array = struct.field(default_factory=lambda: jnp.bool_(False))   # a culling pool ran out

    def frame(self) -> DepthFrame:
        return DepthFrame.create(self.depth, self.pose, self.camera)


def instance_tables(tpl: world.Template, house: House):
    """(instance of geom [G], category of instance [F + O]): furniture slot f is instance f, object slot o
    is instance max_furniture + o; walls, floor and robot are -1."""
    inst = jnp.asarray(tpl.instance_of_geom)
    cat = jnp.concatenate([jnp.where(house.furn_mask, house.furn_category, -1),
                           jnp.where(house.obj_mask, house.obj_category, -1)])
    return inst, cat


def _normals(m: mjx.Model, d: mjx.Data, gid, hit):
    """World-frame surface normal at `hit` on geom `gid` (box, sphere, capsule, ellipsoid, plane)."""
    g = jnp.maximum(gid, 0)
    rot, pos, size = d.geom_xmat[g], d.geom_xpos[g], m.geom_size[g]
    q = einsum("...ji,...j->...i", rot, hit - pos)
    gt = jnp.asarray(m.geom_type)[g][..., None]
    T = mujoco.mjtGeom
    ax = jnp.argmax(jnp.abs(q) / jnp.maximum(size, 1e-6), -1)
    box = jax.nn.one_hot(ax, 3) * jnp.sign(jnp.take_along_axis(q, ax[..., None], -1))
    cap = q - jnp.stack([0 * q[..., 0], 0 * q[..., 1], jnp.clip(q[..., 2], -size[..., 1], size[..., 1])], -1)
    n = jnp.select([gt == T.mjGEOM_BOX, gt == T.mjGEOM_SPHERE, gt == T.mjGEOM_CAPSULE, gt == T.mjGEOM_ELLIPSOID],
                   [box, q, cap, q / jnp.maximum(size, 1e-6) ** 2], jnp.array([0.0, 0.0, 1.0]))
    n = n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
    return einsum("...ij,...j->...i", rot, n)


def shade(m: mjx.Model, d: mjx.Data, tpl: world.Template, house: House, pose: Pose, camera: Camera,
          dist, gid, ambient):
    """RGB [h, w, 3]: geom colour x (ambient + (1 - ambient) max(0, n . sun)); sky-grey on a miss."""
    hitv = matmul(geometry.pixel_rays(camera), pose.rot.T)
    hit = pose.trans + hitv * dist[..., None]
    n = _normals(m, d, gid, hit)
    lam = ambient + (1.0 - ambient) * jnp.maximum(einsum("...i,i->...", n, jnp.asarray(_SUN)), 0.0)
    col = m.geom_rgba[jnp.maximum(gid, 0), :3]
    # Floor: the colour of the room containing the hit point.
    inr = ((hit[..., None, :2] >= house.room_lo) & (hit[..., None, :2] <= house.room_hi)).all(-1) & house.room_mask
    room_rgb = jnp.where(inr.any(-1)[..., None], house.room_floor_rgb[jnp.argmax(inr, -1)], col)
    col = jnp.where((gid == tpl.floor)[..., None], room_rgb, col)
    return jnp.where((gid >= 0)[..., None], col * lam[..., None], 0.7)


@jax.named_scope("render")
def render(m: mjx.Model, d: mjx.Data, tpl: world.Template, house: House, cam_id: int, camera: Camera,
           key: jax.Array, params: CameraParams, rgb: bool = True, caps: dict[int, int] | None = None) -> Image:
    """Render MJCF camera `cam_id` with the sensor model. Ids are kept where the depth is valid before
    noise (so a detector's masks cover what the sensor could range); dropout zeroes depth only.
    caps: per-geom-type candidate caps for `cast_culled`; None casts with plain `mjx.ray` (`cast`)."""
    pose = camera_pose(d, cam_id)
    if caps is None:
        dist, gid = cast(m, d, pose, camera)
        overflow = jnp.bool_(False)
    else:
        dist, gid, overflow = cast_culled(m, d, tpl, pose, camera, caps)
    in_range = (dist >= camera.min_depth) & (dist <= camera.max_depth)
    k1, k2 = jax.random.split(key)
    std = params.depth_noise0 + params.depth_noise2 * dist ** 2
    noisy = dist + std * jax.random.normal(k1, dist.shape)
    drop = jax.random.uniform(k2, dist.shape) < params.dropout
    ok = in_range & ~drop & (noisy >= camera.min_depth) & (noisy <= camera.max_depth)
    depth = jnp.where(ok, noisy, 0.0)
    raw = gid
    gid = jnp.where(in_range, gid, -1)
    inst_of, cat_of = instance_tables(tpl, house)
    inst = jnp.where(gid >= 0, inst_of[jnp.maximum(gid, 0)], -1)
    cat = jnp.where(inst >= 0, cat_of[jnp.maximum(inst, 0)], -1)
    image = (shade(m, d, tpl, house, pose, camera, jnp.where(dist > 0, dist, 0.0), raw,
                   params.ambient) if rgb else jnp.zeros(dist.shape + (3,), jnp.float32))
    return Image(depth=depth, geom=gid, instance=inst, category=cat, rgb=image, pose=pose, camera=camera,
                 overflow=overflow)
