"""Shared pytrees: a pinhole camera, an SE(3) pose, a posed depth frame, detections and a local graph.

Conventions used by every factor:
- World frame: z up, metres. Camera frame: OpenCV (x right, y down, z forward).
- A `Pose` maps its frame into the parent frame: p_parent = R @ p + t. A camera pose is camera-to-world.
- Pixel (row i, column j) covers image coordinates u in [j, j+1), v in [i, i+1); its centre is
  (j + 0.5, i + 0.5). Projection: u = fx x / z + cx, v = fy y / z + cy.
- Depth images hold the z coordinate in the camera frame (not the ray length), 0 / NaN / inf for no return.
"""
from __future__ import annotations

import math

import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Bool, Float, Int


@struct.dataclass
class Camera:
    """Pinhole intrinsics and the sensor's valid depth range [min_depth, max_depth] in metres."""

    fx: Float[Array, ""]
    fy: Float[Array, ""]
    cx: Float[Array, ""]
    cy: Float[Array, ""]
    min_depth: Float[Array, ""]
    max_depth: Float[Array, ""]
    width: int = struct.field(pytree_node=False)
    height: int = struct.field(pytree_node=False)

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float = 79.0, min_depth: float = 0.5,
                 max_depth: float = 5.0) -> "Camera":
        """Square pixels and a centred principal point from the horizontal field of view.

        Defaults are the head camera of DESIGN.md (79 deg, 0.5-5 m, Habitat's ObjectNav agent)."""
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
        if not 0.0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(fx=jnp.float32(f), fy=jnp.float32(f), cx=jnp.float32(width / 2.0),
                   cy=jnp.float32(height / 2.0), min_depth=jnp.float32(min_depth),
                   max_depth=jnp.float32(max_depth), width=width, height=height)


@struct.dataclass
class Pose:
    """SE(3) transform: rotation `rot` (3x3, orthonormal) and translation `trans` (3,)."""

    rot: Float[Array, "... 3 3"]
    trans: Float[Array, "... 3"]

    @classmethod
    def identity(cls) -> "Pose":
        return cls(rot=jnp.eye(3, dtype=jnp.float32), trans=jnp.zeros(3, jnp.float32))


@struct.dataclass
class DepthFrame:
    """A depth image with the pose of the camera that took it and a per-pixel validity mask.

    `valid` is False where the depth is NaN, inf, <= 0 or outside the camera's range; use
    `DepthFrame.create`, which computes it, rather than building one by hand."""

    depth: Float[Array, "h w"]
    valid: Bool[Array, "h w"]
    pose: Pose
    camera: Camera

    @classmethod
    def create(cls, depth, pose: Pose, camera: Camera) -> "DepthFrame":
        depth = jnp.asarray(depth, jnp.float32)
        if depth.shape != (camera.height, camera.width):
            raise ValueError(f"depth image has shape {depth.shape}, camera expects "
                             f"{(camera.height, camera.width)}")
        valid = (jnp.isfinite(depth) & (depth > 0) & (depth >= camera.min_depth)
                 & (depth <= camera.max_depth))
        # Invalid pixels hold 0 so that no NaN reaches arithmetic downstream.
        return cls(depth=jnp.where(valid, depth, 0.0), valid=valid, pose=pose, camera=camera)


@struct.dataclass
class Detections:
    """What a detector + captioner + sentence encoder report for one frame, padded to D detections.

    mask: per-detection pixel mask on the depth image's grid. category: vocabulary id (ids outside the
    vocabulary make the detection ignored). embedding: the caption's sentence embedding (SBERT).
    attributes: lexicon counts of the caption (`text.lexicon.caption_attributes`). valid: padding mask."""

    mask: Bool[Array, "d h w"]
    category: Int[Array, "d"]
    embedding: Float[Array, "d e"]
    attributes: Float[Array, "d a"]
    valid: Bool[Array, "d"]

    @classmethod
    def empty(cls, d: int, height: int, width: int, embed_dim: int, num_attributes: int) -> "Detections":
        return cls(mask=jnp.zeros((d, height, width), bool), category=jnp.zeros(d, jnp.int32),
                   embedding=jnp.zeros((d, embed_dim), jnp.float32),
                   attributes=jnp.zeros((d, num_attributes), jnp.float32), valid=jnp.zeros(d, bool))


# The scene graph's spatial predicates, in the order of every edge tensor's last axis.
PREDICATES = ("on", "near", "above", "below")


@struct.dataclass
class LocalGraph:
    """A candidate's local scene graph as one source of confirmation evidence sees it (the memory's
    subgraph, or a VLM's reading of the current view): M nodes, node 0 the candidate.

    category [M] int (-1 none), attributes [M, A] (colour, material, shape, size word weights), valid
    [M], edges [M, M, 4] bool in PREDICATES order, n_obs: N_obs of the candidate (memory source only),
    available: the source has evidence about this candidate at all, overflow: nodes were cut."""

    category: Int[Array, "m"]
    attributes: Float[Array, "m a"]
    valid: Bool[Array, "m"]
    edges: Bool[Array, "m m 4"]
    n_obs: Float[Array, ""]
    available: Bool[Array, ""]
    overflow: Bool[Array, ""] = struct.field(default_factory=lambda: jnp.bool_(False))


def f32_field(x):
    """A float32 array default for a params pytree field. Python-float defaults are weakly typed: mixing
    them with explicit arrays (a sweep's values) silently retraces every jitted kernel."""
    return struct.field(default_factory=lambda: jnp.float32(x))


def bool_field(x):
    return struct.field(default_factory=lambda: jnp.bool_(x))
