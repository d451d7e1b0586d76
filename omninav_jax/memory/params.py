"""Parameters of the scene-memory factor.

`MemoryConfig` holds static sizes (capacities, grid geometry): changing one recompiles.
`MemoryParams` holds float/bool/int leaves: ablations and sweeps vmap over them without recompiling.
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float

from ..text import lexicon, vocabulary
from ..types import f32_field as _f32, bool_field as _bool
from ..xla import on_cpu


@dataclasses.dataclass(frozen=True)
class MemoryConfig:
    """Static capacities and grid geometry (hashable, so it can be a jit static argument)."""

    max_instances: int = 64          # N: instance slots (padded, with a valid mask)
    max_points: int = 256            # P: surface points kept per instance (uniform reservoir subsample)
    max_voxels: int = 16384          # V: occupied voxels in the sparse voxel map
    voxel_slots: int = 4             # L: instance ids kept per voxel (its truncated ID distribution)
    max_regions: int = 32            # R: region nodes
    max_new_per_frame: int = 8       # instances created in one frame (= detections per frame)
    num_categories: int = vocabulary.NUM_CATEGORIES
    embed_dim: int = 384             # MiniLM-L6 sentence embeddings
    num_attributes: int = lexicon.NUM_ATTRIBUTES
    # m. Not 5 cm: at 64 x 48 depth a pixel spans ~7 cm at 3 m, so 5 cm voxels rarely overlap between views
    # and each view of an object starts an instance (docs/parameters.md).
    voxel_size: float = 0.1
    # The world box covered by the voxel keys and the 2D grid: corner (x, y, z) and extent in metres.
    world_origin: tuple[float, float, float] = (-10.0, -10.0, -0.5)
    world_extent: tuple[float, float, float] = (20.0, 20.0, 3.5)
    cell_size: float = 0.1           # m; 2D progress / occupancy grid
    max_footprint_cells: int = 40    # cells per axis of an instance footprint in the cell -> region map
    # Gridline crossings per valid ray, on average over a frame, that the progress map packs into one flat
    # budget (progress_map.integrate); a frame needing more takes the every-slot traversal: same map.
    ray_crossings: int = 32
    # How the sorted voxel map takes a frame's new voxels and drops freed ones (instances.py; same results):
    # "sort" by one argsort of V + H*W keys (the faster on the CPU), "scatter" by searchsorted merges and
    # cumsum compaction (no sort: for accelerators, where batched sorts dominate), "auto" = "sort" on the
    # CPU backend, "scatter" otherwise (chosen when traced).
    voxel_merge: str = "auto"
    # Pixels a frame's detections may cover, as a fraction of the frame, for fusion over those pixels alone
    # (instances.fuse: every other pixel's voxel is only read and written back unchanged); a frame whose
    # masks cover more is fused over all its pixels. Same map either way (up to float summation order).
    # 0.5: few frames' masks cover more than half the frame (docs/parameters.md).
    detection_pixels: float = 0.5

    def __post_init__(self):
        for f in ("max_instances", "max_points", "max_voxels", "voxel_slots", "max_regions",
                  "max_new_per_frame", "num_categories", "embed_dim", "num_attributes", "max_footprint_cells",
                  "ray_crossings"):
            v = getattr(self, f)
            if not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"MemoryConfig.{f} must be a positive int, got {v!r}")
        if self.voxel_merge not in ("auto", "sort", "scatter"):
            raise ValueError(f"MemoryConfig.voxel_merge must be auto|sort|scatter, got {self.voxel_merge!r}")
        if self.voxel_size <= 0 or self.cell_size <= 0:
            raise ValueError("MemoryConfig.voxel_size and cell_size must be positive")
        if not 0 < self.detection_pixels <= 1:
            raise ValueError(f"MemoryConfig.detection_pixels must be in (0, 1], got {self.detection_pixels!r}")
        if len(self.world_origin) != 3 or len(self.world_extent) != 3 or min(self.world_extent) <= 0:
            raise ValueError("MemoryConfig.world_origin / world_extent must be 3 numbers, extent > 0")
        if int(np.prod(self.voxel_dims)) >= 2**31 - 1:
            raise ValueError(f"voxel grid {self.voxel_dims} too large for int32 keys; raise voxel_size")

    @property
    def merge_by_scatter(self) -> bool:
        if self.voxel_merge == "auto":
            return not on_cpu()
        return self.voxel_merge == "scatter"

    @property
    def voxel_dims(self) -> tuple[int, int, int]:
        return tuple(int(np.ceil(e / self.voxel_size)) for e in self.world_extent)

    @property
    def grid_shape(self) -> tuple[int, int]:
        return tuple(int(np.ceil(e / self.cell_size)) for e in self.world_extent[:2])


@struct.dataclass
class MemoryParams:
    """Every number of the memory factor. Defaults are the paper's where it gives one, else our choice;
    why each has its value: docs/parameters.md, MemoryParams.

    Persistence filter (Eqs. hmm_trans, obs_model, filter_update, death_rule):
      epsilon      ε, P(valid -> invalid) between two checks. 0.01: an instance survives ~100 checks
                   without evidence.
      phi_s_pos    φ_s⁺, P(support | valid).       phi_s_neg  φ_s⁻, P(support | invalid): small, noise.
      phi_o        φ_o, P(occluded), shared by both states, so occlusion is neutral evidence.
                   φ_e⁺ = 1 − φ_s⁺ − φ_o and φ_e⁻ = 1 − φ_s⁻ − φ_o complete the two multinomials.
      tau0, kappa  depth tolerance τ_d(d̂) = τ0 + κ d̂² (m, 1/m): 5 cm plus a quadratic term that is
                   ~14 cm at 3 m, the usual growth of a stereo / ToF sensor's error.
      empty_margin δ (m): a point reads EMPTY only if every pixel within δ of it laterally reads a valid
                   depth beyond d̂ + τ_d, not just the pixel it projects to (`persistence`: surface points
                   are voxel centres, so the one-pixel test reads an edge as free space). 0: the paper's
                   one-pixel test. 5 cm: half a voxel.
      tau_death    τ_death: remove the instance when b < τ_death.
      min_points   the filter runs only with enough informative (support + empty) points ("sufficient
                   valid projected surface points"): at least min_points, or for an instance that stores
                   fewer than min_points / min_point_fraction points, min_point_fraction of them (at least
                   1), so a small object that stores few points is checked at all.
      min_point_fraction  the fraction above, in (0, 1].
      check_period K: structural (non-movable) categories are checked every K frames.
      movable      [num_categories] bool, the category -> schedule-class table.
      dynamic      False disables the persistence update (the OmniNav* ablation: stale instances stay).
    Fusion (Static Fusion Backbone):
      assoc_threshold  a detection joins the map instance of highest likelihood (mean ID probability
                   over its voxels) if that is at least this; otherwise it starts a new instance.
      min_detection_points  detections with fewer valid depth pixels are ignored.
      assoc_same_class  a detection may join only an instance whose category (majority vote) is of the
                   detection's mobility class (`movable`), so an object on a support is not merged into
                   the support's instance: a coarse form of the semantic term of OmniMap's backbone
                   (OpenVox, Deng et al. 2025, arXiv:2502.16528). False: geometry alone (the paper's
                   sentence taken literally).
    Scene graph (Section SGSM): tau_region (m), edge tolerances on_tol, near_dist (m).
    Progress map (Section 2D_Exploration_map): central_fov_deg (paper: 50), obstacle band heights (m)
      and r_max, the radius within which a cell is assigned to the nearest region centroid.
      explore_range (m, camera z): a central ray's endpoint becomes EXPLORED only this near (farther
      rays still make their cells OBSERVED). Default inf: the paper states no range. An EXPLORED cell is
      negative evidence (Eq. ee_posterior), so explore_range = the agent's fuse_range makes it hold only
      where a target would have been detected.
      obstacle_range (m, camera z): a ray's endpoint marks its cell occupied (obstacle band) only this
      near; farther rays still make their cells OBSERVED. Default 3 m (RESULTS_VERSION 7; inf, the
      paper's reading, before): chosen on the dev houses by a rule fixed before the sweeps
      (results/README.md, range_dev; docs/parameters.md). Why a range: depth noise grows as d²
      (sim.camera, 5 mm + 0.4% d²: 0.1 m std at 5 m), so far endpoints of walls and furniture land in
      free space, and an occupied cell is never cleared; ROS's costmap_2d marks obstacles within its
      `obstacle_range` (2.5 m by default) for the same reason.
    """

    epsilon: Float[Array, ""] = _f32(0.01)
    phi_s_pos: Float[Array, ""] = _f32(0.6)
    phi_s_neg: Float[Array, ""] = _f32(0.05)
    phi_o: Float[Array, ""] = _f32(0.25)
    tau0: Float[Array, ""] = _f32(0.05)
    kappa: Float[Array, ""] = _f32(0.01)
    empty_margin: Float[Array, ""] = _f32(0.05)
    tau_death: Float[Array, ""] = _f32(0.1)
    min_points: Float[Array, ""] = _f32(10.0)
    min_point_fraction: Float[Array, ""] = _f32(0.5)
    check_period: Float[Array, ""] = _f32(10.0)
    movable: Bool[Array, "k"] = struct.field(default_factory=lambda: jnp.asarray(vocabulary.movable_table()))
    dynamic: Bool[Array, ""] = _bool(True)
    assoc_threshold: Float[Array, ""] = _f32(0.2)
    min_detection_points: Float[Array, ""] = _f32(8.0)
    assoc_same_class: Bool[Array, ""] = _bool(True)
    tau_region: Float[Array, ""] = _f32(2.0)
    on_tol: Float[Array, ""] = _f32(0.05)
    near_dist: Float[Array, ""] = _f32(0.5)
    central_fov_deg: Float[Array, ""] = _f32(50.0)
    obstacle_min_height: Float[Array, ""] = _f32(0.1)
    obstacle_max_height: Float[Array, ""] = _f32(1.5)
    r_max: Float[Array, ""] = _f32(2.5)
    explore_range: Float[Array, ""] = _f32(float("inf"))
    obstacle_range: Float[Array, ""] = _f32(3.0)

    @property
    def phi_e_pos(self):
        return 1.0 - self.phi_s_pos - self.phi_o

    @property
    def phi_e_neg(self):
        return 1.0 - self.phi_s_neg - self.phi_o

    def check(self) -> "MemoryParams":
        """Raise a clear error for values outside their domain (on concrete, unbatched params)."""
        v = {k: np.asarray(getattr(self, k)) for k in self.__dataclass_fields__}
        def need(cond, msg):
            if not np.all(cond):
                raise ValueError(f"MemoryParams: {msg}")
        need((v["epsilon"] >= 0) & (v["epsilon"] < 1), "epsilon must be in [0, 1)")
        for k in ("phi_s_pos", "phi_s_neg", "phi_o"):
            need((v[k] > 0) & (v[k] < 1), f"{k} must be in (0, 1)")
        need(1 - v["phi_s_pos"] - v["phi_o"] > 0, "phi_s_pos + phi_o must be < 1 (phi_e_pos > 0)")
        need(1 - v["phi_s_neg"] - v["phi_o"] > 0, "phi_s_neg + phi_o must be < 1 (phi_e_neg > 0)")
        need(v["tau0"] >= 0, "tau0 must be >= 0")
        need((v["min_point_fraction"] > 0) & (v["min_point_fraction"] <= 1), "min_point_fraction must be in (0, 1]")
        need(v["kappa"] >= 0, "kappa must be >= 0")
        need(v["empty_margin"] >= 0, "empty_margin must be >= 0 (0: the paper's one-pixel test)")
        need((v["tau_death"] >= 0) & (v["tau_death"] < 1), "tau_death must be in [0, 1)")
        need(v["check_period"] >= 1, "check_period must be >= 1")
        need((v["assoc_threshold"] > 0) & (v["assoc_threshold"] <= 1), "assoc_threshold must be in (0, 1]")
        need((v["central_fov_deg"] > 0) & (v["central_fov_deg"] <= 180), "central_fov_deg in (0, 180]")
        need(v["obstacle_max_height"] > v["obstacle_min_height"], "obstacle band must have positive height")
        need(v["explore_range"] > 0, "explore_range must be > 0 (inf: no limit)")
        need(v["obstacle_range"] > 0, "obstacle_range must be > 0 (inf: no limit)")
        for k in ("min_points", "min_detection_points", "on_tol", "near_dist"):
            need(v[k] >= 0, f"{k} must be >= 0")
        for k in ("tau_region", "r_max"):
            need(v[k] > 0, f"{k} must be > 0")
        return self
