"""Scene memory P(M_t | Y_1:t) (paper Section 3SM): instances, persistence, scene graph, progress map.

Entry points:
  init(config) -> MemoryState                     an empty memory of static capacities `MemoryConfig`
  update(state, frame, detections, key, params, config)   one memory step on a posed RGB-D frame (Eq. memory_decomposition)
  persistence.update(belief, active, points, ...)  counts, gated Bayesian filter, death rule for one map (Eqs. obs_model ... death_rule)
  persistence.filter_update(belief, counts, p)    the filter alone on counts n = (n_s, n_e, n_o) (Eqs. persistence_prediction, filter_update)
  persistence.count_observations(points, ...)     support / empty / occluded counts per instance against a depth frame
  instances.fuse(omap, detections, frame, ...)    probabilistic voxel fusion of one frame's detections
  scene_graph.update(graph, ...)                  regions (τ_region + line of sight) and on/near/above/below edges
  progress_map.integrate(pm, frame, ...)          Unknown / Observed / Explored grid from a depth frame (central 50° FOV)
  progress_map.region_cell_counts(state, ...)     (N_Explored^r, N_Observed^r) per region for Eq. expl_prog
  MemoryConfig, MemoryParams                      static sizes; every number of the factor (documented defaults)
"""
from .params import MemoryConfig, MemoryParams
from .step import MemoryState, init, update
from .. import _lazy_getattr

__all__ = ["MemoryConfig", "MemoryParams", "MemoryState", "init", "update",
           "instances", "persistence", "scene_graph", "progress_map", "step", "params"]

__getattr__ = _lazy_getattr(__name__, {})
