"""Stand-ins shared by tests that need consistent but not meaningful inputs."""
import copy
import os

from omninav_jax.text.embedding import hash_encode as fake_encode  # noqa: F401  (no sentence model load)

# A tiny experiment (16 x 12 depth, 20 steps, small memory) for tests of the runner, sweeps and sharding.
# notebooks/ablations_objectnav.ipynb's small size is this world with pool_steps=7 (TINY_RUN below), so its
# kernel can load that compiled pool from the persistent cache.
TINY_CONFIG = {"name": "tiny", "task": "objectnav", "methods": ["omninav", "nearest_frontier"], "episodes": 2, "max_steps": 20,
       "chunk_size": 2, "seed": 3, "houses": {"count": 2, "seed": 5, "min_rooms": 2, "max_rooms": 2},
       "world": {"head": [16, 12]}, "progress": False, "wandb": {"mode": "offline"},
       "memory": {"max_instances": 16, "max_voxels": 2048, "max_points": 64, "max_regions": 8, "voxel_size": 0.1}}

# The tiny run of tests/eval/test_run_resume.py and test_pool_equals_episode.py: 2 episodes x 2 methods on
# an episode pool of 2 slots refilled every 7 steps (episodes end mid-call; rows start in slots another left).
TINY_RUN = dict(copy.deepcopy(TINY_CONFIG), pool_steps=7)


def quiet(*_):
    """A `log` that prints nothing."""


def tiny_run_config(tmp_path, name, **kw) -> dict:
    """TINY_RUN validated, writing to tmp_path/name, with `kw` set."""
    from omninav_jax.eval import config

    return config.validate(dict(copy.deepcopy(TINY_RUN), out=str(tmp_path / name), **kw))


def stand_in_caption_table():
    """The caption table of `fake_encode`'s embeddings (consistent, no sentence model load), for
    `eval.run.caption_table`."""
    from omninav_jax.sim import perception

    return perception.CaptionTable.build(fake_encode)


def tiny_full_run(tmp_path_factory):
    """The uninterrupted tiny run with stand-in captions, for a module-scoped fixture to yield from:
    yields (config, run's result)."""
    import pytest

    from omninav_jax.eval import run

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(run, "caption_table", stand_in_caption_table)
        cfg = tiny_run_config(tmp_path_factory.mktemp("run"), "full")
        yield cfg, run.run(cfg, log=quiet)


def cpu_devices_env(n: int) -> dict:
    """The environment of a subprocess that sees `n` forced CPU devices (XLA fixes the count at start-up),
    keeping the suite's own XLA_FLAGS (tests/conftest.py)."""
    flags = (os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n}").strip()
    return dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")


def tiny_pickplace(max_steps: int = 5):
    """A tiny pick-and-place world (one 2-room house, 16 x 12 depth, small memory) and its first level-1
    episode: (Rollout of the manipulation agent, Episode). For tests that trace, not run, the closed loop."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from omninav_jax.agent import policy
    from omninav_jax.agent.params import AgentConfig
    from omninav_jax.eval import tasks
    from omninav_jax.eval.rollout import Rollout
    from omninav_jax.interact import robot, shell_store
    from omninav_jax.memory.params import MemoryConfig
    from omninav_jax.search import cooccurrence
    from omninav_jax.sim import env as wenv
    from omninav_jax.sim import houses, perception as per, world

    hc = houses.HouseConfig(min_rooms=2, max_rooms=2)
    bank, _ = houses.generate_batch((11,), hc)
    env = wenv.WorldEnv(bank, wenv.EnvConfig(world=world.WorldConfig(house=hc), head=(16, 12), rgb=False,
                                             starts_per_house=4))
    cfg = AgentConfig(memory=MemoryConfig(max_instances=16, max_voxels=2048, max_points=64, max_regions=8,
                                          voxel_size=0.1), manipulation=True)
    ro = Rollout(env=env, config=cfg,
                 ctx=policy.Context(cooccurrence=jnp.asarray(cooccurrence.default_table()), arm_home=env.arm_home,
                                    chain=robot.chain_for(), shell=shell_store.get_shell()),
                 perception=per.PerceptionParams(), captions=per.CaptionTable.build(fake_encode), max_steps=max_steps,
                 num_steps=2 * max_steps)
    eps, _ = tasks.sample("pickplace", bank, np.asarray(env.starts), 1, 0, levels=(1,), config=hc)
    return ro, jax.tree.map(lambda x: x[0], eps)
