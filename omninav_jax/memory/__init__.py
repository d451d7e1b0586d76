"""Scene memory P(M_t | Y_1:t) (paper Section 3SM): instances, persistence, scene graph, progress map."""
from .params import MemoryConfig, MemoryParams
from .step import MemoryState, init, update

__all__ = ["MemoryConfig", "MemoryParams", "MemoryState", "init", "update"]
