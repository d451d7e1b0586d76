"""Stand-ins shared by tests that need consistent but not meaningful inputs."""
import os

from omninav_jax.text.embedding import hash_encode as fake_encode  # noqa: F401  (no sentence model load)

# A tiny experiment (16 x 12 depth, 20 steps, small memory) for tests of the runner, sweeps and sharding.
# notebooks/ablations_objectnav.ipynb's small size is this world with pool_steps=7 (tests/eval/test_run_resume),
# so its kernel can load that compiled pool from the persistent cache.
TINY_CONFIG = {"name": "tiny", "task": "objectnav", "methods": ["omninav", "nearest_frontier"], "episodes": 2, "max_steps": 20,
       "chunk_size": 2, "seed": 3, "houses": {"count": 2, "seed": 5, "min_rooms": 2, "max_rooms": 2},
       "world": {"head": [16, 12]}, "progress": False, "wandb": {"mode": "offline"},
       "memory": {"max_instances": 16, "max_voxels": 2048, "max_points": 64, "max_regions": 8, "voxel_size": 0.1}}


def cpu_devices_env(n: int) -> dict:
    """The environment of a subprocess that sees `n` forced CPU devices (XLA fixes the count at start-up),
    keeping the suite's own XLA_FLAGS (tests/conftest.py)."""
    flags = (os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n}").strip()
    return dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
