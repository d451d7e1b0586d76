"""An analytic scene for tests and the memory demo: axis-aligned boxes on a floor, rendered exactly.

No simulator: each pixel's ray is intersected with every box by the slab method and with the floor z = 0.
Used by the memory demo (`omninav demo memory`) and by the memory scene tests.
"""
from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from . import geometry
from .types import Camera, Pose
from .xla import einsum

FLOOR, NOTHING = -1, -2


def ray_box(origin: Float[Array, "3"], direction: Float[Array, "... 3"], lo: Float[Array, "b 3"],
            hi: Float[Array, "b 3"]) -> Float[Array, "... b"]:
    """Ray parameter of the first hit of each box (inf for a miss or a box behind the origin)."""
    inv = 1.0 / jnp.where(jnp.abs(direction) < 1e-12, 1e-12, direction)
    t1 = (lo - origin) * inv[..., None, :]
    t2 = (hi - origin) * inv[..., None, :]
    t_near = jnp.max(jnp.minimum(t1, t2), -1)
    t_far = jnp.min(jnp.maximum(t1, t2), -1)
    hit = (t_far >= jnp.maximum(t_near, 0.0))
    t = jnp.where(t_near > 0, t_near, t_far)           # origin inside a box: its exit face
    return jnp.where(hit & (t > 0), t, jnp.inf)


def render(camera: Camera, pose: Pose, box_lo: Float[Array, "b 3"], box_hi: Float[Array, "b 3"],
           box_present: Bool[Array, "b"]):
    """Depth (camera z, m; 0 where nothing is hit within max_depth) and the id image (box index,
    FLOOR or NOTHING)."""
    rays_cam = geometry.pixel_rays(camera)                          # z component 1, so t == depth
    rays = einsum("ij,hwj->hwi", pose.rot, rays_cam)
    o = pose.trans
    tb = ray_box(o, rays, box_lo, box_hi)
    tb = jnp.where(box_present, tb, jnp.inf)
    t_floor = jnp.where(rays[..., 2] < -1e-9, -o[2] / jnp.where(rays[..., 2] < -1e-9, rays[..., 2], -1.0), jnp.inf)
    t_all = jnp.concatenate([tb, t_floor[..., None]], -1)
    idx = jnp.argmin(t_all, -1)
    t = jnp.min(t_all, -1)
    seen = jnp.isfinite(t) & (t <= camera.max_depth)
    ids = jnp.where(seen, jnp.where(idx == box_lo.shape[0], FLOOR, idx), NOTHING).astype(jnp.int32)
    return jnp.where(seen, t, 0.0), ids


def detections_from_ids(ids, instance_category, embeddings, attributes, max_detections: int,
                        min_pixels: int = 1):
    """Perfect perception for the analytic scene: one detection per box visible in the id image.

    ids [h, w] from `render`; instance_category [b] vocabulary ids; embeddings [b, e]; attributes [b, a].
    Boxes beyond `max_detections` are dropped (in index order)."""
    from .types import Detections  # local: keeps this module's import surface small

    b = instance_category.shape[0]
    masks = ids[None] == jnp.arange(b)[:, None, None]
    visible = masks.sum((1, 2)) >= min_pixels
    d = max_detections
    pad = max(0, d - b)
    take = lambda x: jnp.concatenate([x, jnp.zeros((pad,) + x.shape[1:], x.dtype)])[:d]
    return Detections(mask=take(masks), category=take(instance_category.astype(jnp.int32)),
                      embedding=take(embeddings.astype(jnp.float32)),
                      attributes=take(attributes.astype(jnp.float32)), valid=take(visible))
