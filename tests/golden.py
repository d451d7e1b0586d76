"""Fixed traced episodes whose per-step actions and records must not move when code moves (issue 33).

Two compiled programs on the CPU: the navigation agent over ObjectNav, InstanceNav and dynamic episodes
(two each, of several methods, in one vmapped batch; tests/test_golden_episodes.py compares it) and the
manipulation agent over two sampled level-1 pick-and-place episodes (`pick_setup`; tests/eval/
test_pickplace_sampled.py compares it, and checks its rows, in the one run). Every step keeps the action, the base pose, the agent's mode / subtask /
goal / waypoint / candidate, its stop flags, the number of detections and instances and every instance
belief; every episode keeps its whole record.

`python tests/golden.py --write [nav] [pick]` (with the suite's XLA flags, see conftest.py) rewrites
`tests/golden/episodes.npz` from the current code, the named programs only (default both; the others keep
their stored arrays): only for a change that is meant to move results, stated in its commit.
"""
from __future__ import annotations

import dataclasses
import functools
import os
import platform
import sys
import types
from pathlib import Path

PATH = Path(__file__).resolve().parent / "golden" / "episodes.npz"

# The step outputs kept (names of the traced rollout's per-step dict).
STEP_KEYS = ("action", "base", "subtask", "mode", "goal", "waypoint", "cand", "stopped", "ended", "s_best",
             "detections", "instances", "manip_phase", "held", "inst_belief")
NAV_ROWS = (("objectnav", "omninav"), ("objectnav", "without_dpa"), ("instancenav", "omninav"),
            ("instancenav", "without_vlm"), ("dynamic", "omninav"), ("dynamic", "omninav_star"))
NAV_STEPS = 90
# (episode, method) rows of the pick program: episodes 0, 1 are the first two level-1 episodes sampled,
# 2 and 3 the first level-2 and level-3 ones (a second draw); OmniNav on each, every ablation on episode 0
PICK_EPISODES, PICK_SEEDS = 2, (11, 12)
PICK_LEVELS = (1, 1, 2, 3)                       # the level of each episode index
PICK_ROWS = ((0, "omninav"), (1, "omninav"), (0, "okrobot_star"), (2, "omninav"), (3, "omninav"),
             (0, "without_base_alignment"), (0, "without_recovery"))
PICK_STEPS, PICK_NUM_STEPS = 200, 250


def cpu_model() -> str:
    """The CPU the file was written on, with its vector level: floats are compared bit for bit only where
    both match. The model name alone is not enough: "AMD EPYC" names hosts with and without AVX-512. Two
    host dependences were found and removed (2026-12-25): NumPy's AVX-512 arctan2 (a start's yaw moved by an
    ulp; the samplers now use `tasks.geometry.atan2`) and the reachability shell built per machine under
    whichever XLA flags ran first (now shipped: `interact.shell_store`). Since then the AVX2 host's files
    are reproduced bit for bit on an AVX-512 AMD EPYC (nav, pick and the sampled episodes)."""
    info = {}                                     # the first CPU's "model name" and "flags"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            info.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    model, flags = info.get("model name") or platform.processor() or "unknown", set(info.get("flags", "").split())
    level = "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "no avx2" if flags else "?"
    return f"{model} ({level})"


@functools.cache
def _imports():
    """The modules the programs use, imported when first needed (`cpu_model` and `main`'s usage line load no
    JAX)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from omninav_jax.agent import methods, policy
    from omninav_jax.agent.params import AgentConfig
    from omninav_jax.eval import tasks
    from omninav_jax.eval.rollout import Rollout
    from omninav_jax.interact import robot, shell_store
    from omninav_jax.memory.params import MemoryConfig
    from omninav_jax.search import cooccurrence
    from omninav_jax.sim import env as wenv
    from omninav_jax.sim import houses, perception as per, world
    from stand_ins import fake_encode
    return types.SimpleNamespace(jax=jax, jnp=jnp, np=np, methods=methods, policy=policy, AgentConfig=AgentConfig,
                                 tasks=tasks, Rollout=Rollout, robot=robot, shell_store=shell_store,
                                 MemoryConfig=MemoryConfig, cooccurrence=cooccurrence, wenv=wenv, houses=houses,
                                 per=per, world=world, fake_encode=fake_encode)


MEMORY = dict(max_instances=64, max_voxels=8192, max_points=128, max_regions=16, voxel_size=0.1)


def _rollout(hc, seeds, world_config, head, cfg, steps, num_steps, ctx_extra):
    """(bank, env, Rollout with trace) of houses `seeds` of generator `hc`."""
    m = _imports()
    bank, _ = m.houses.generate_batch(seeds, hc)
    env = m.wenv.WorldEnv(bank, m.wenv.EnvConfig(world=world_config, head=head, rgb=False, starts_per_house=32))
    ctx = m.policy.Context(cooccurrence=m.jnp.asarray(m.cooccurrence.default_table()), arm_home=env.arm_home,
                           **ctx_extra)
    ro = m.Rollout(env=env, config=cfg, ctx=ctx, perception=m.per.PerceptionParams(),
                   captions=m.per.CaptionTable.build(m.fake_encode), max_steps=steps, num_steps=num_steps,
                   trace=True)
    return bank, env, ro


def program(ro):
    """jit(vmap) of the whole traced episode: (Record, {STEP_KEYS: [T, ...]}) per row."""
    jax = _imports().jax

    def one(ep, params, key):
        slot = ro.start(ep, params, key)

        def body(s, _):
            s, out = ro.step(s, ep, params)
            return s, {k: out[k] for k in STEP_KEYS}

        slot, tr = jax.lax.scan(body, slot, None, length=ro.num_steps)
        return ro.finish(slot, ep), tr

    return jax.jit(jax.vmap(one))


@functools.cache
def nav_setup():
    """The navigation program's world and rows: two sampled episodes of each navigation task in generated
    2-3 room houses (seeds 21, 22), 32 x 24 head depth, NAV_STEPS per subtask."""
    m = _imports()
    hc = m.houses.HouseConfig(min_rooms=2, max_rooms=3)
    bank, env, ro = _rollout(hc, (21, 22), m.world.WorldConfig(house=hc), (32, 24),
                             m.AgentConfig(memory=m.MemoryConfig(**MEMORY)), NAV_STEPS, 4 * NAV_STEPS, {})

    def episodes(task):
        eps, _ = m.tasks.sample(task, bank, m.np.asarray(env.starts), 2, 3, config=hc)
        return [m.jax.tree.map(lambda x: x[i], eps) for i in range(2)]

    by_task = {t: episodes(t) for t in ("objectnav", "instancenav", "dynamic")}
    rows = [by_task[t][i % 2] for i, (t, _) in enumerate(NAV_ROWS)]
    ep = m.jax.tree.map(lambda *x: m.jnp.stack(x), *rows)
    keys = m.jnp.stack([m.jax.random.PRNGKey(100 + i) for i in range(len(rows))])
    return types.SimpleNamespace(rollout=ro, rows=(ep, m.methods.stack([n for _, n in NAV_ROWS]), keys))


@functools.cache
def pick_setup():
    """The manipulation program's world and rows (tests/eval/test_pickplace_sampled.py checks them): the
    first PICK_EPISODES level-1 pick-and-place episodes sampled (seed 0) in generated 2-3 room houses
    (seeds PICK_SEEDS), then the first level-2 and level-3 episodes of a second draw (seed 0, levels (2, 3);
    the level-1 draw stays the one the first rows were stored with), the configs' 0.88 m mast at 64 x 48,
    16 detections a frame; rows PICK_ROWS with
    common random numbers per episode (key = PRNGKey(episode)). PICK_STEPS per subtask and
    PICK_NUM_STEPS for the whole episode (a level-1 pick and place takes ~200 steps when it works)."""
    m = _imports()
    hc = m.houses.HouseConfig(min_rooms=2, max_rooms=3)
    wc = m.world.WorldConfig(house=hc, head_height=0.88)
    head = (64, 48)
    cfg = m.AgentConfig(memory=m.MemoryConfig(**MEMORY, max_new_per_frame=16), manipulation=True)
    bank, env, ro = _rollout(hc, PICK_SEEDS, wc, head, cfg, PICK_STEPS, PICK_NUM_STEPS,
                             dict(chain=m.robot.chain_for(), shell=m.shell_store.get_shell()))
    camera = m.tasks.ViewCamera.of(wc, head)
    eps1, infos1 = m.tasks.sample("pickplace", bank, m.np.asarray(env.starts), PICK_EPISODES, 0, levels=(1,),
                                  config=hc, camera=camera)
    eps23, infos23 = m.tasks.sample("pickplace", bank, m.np.asarray(env.starts), 2, 0, levels=(2, 3), config=hc,
                                    camera=camera)
    eps = m.jax.tree.map(lambda a, b: m.np.concatenate([m.np.asarray(a), m.np.asarray(b)]), eps1, eps23)
    infos = list(infos1) + list(infos23)
    e_idx = m.np.array([e for e, _ in PICK_ROWS])
    names = tuple(dict.fromkeys(n for _, n in PICK_ROWS))
    params = m.methods.stack(names)
    p_idx = m.np.array([names.index(n) for _, n in PICK_ROWS])
    rows = (m.jax.tree.map(lambda x: x[e_idx], eps), m.jax.tree.map(lambda x: x[p_idx], params),
            m.jax.vmap(m.jax.random.PRNGKey)(m.jnp.asarray(e_idx)))
    return types.SimpleNamespace(house_config=hc, bank=bank, rollout=ro, camera=camera, episodes=eps, infos=infos,
                                 names=names, e_idx=e_idx, p_idx=p_idx, rows=rows)


SETUPS = {"nav": nav_setup, "pick": pick_setup}


@functools.cache
def outputs(name: str):
    """(Record, trace) of program `name` ("nav" | "pick") over its rows, as NumPy (computed once)."""
    jax = _imports().jax
    setup = SETUPS[name]()
    rec, tr = program(setup.rollout)(*setup.rows)
    return jax.tree.map(_imports().np.asarray, (rec, tr))


def run(name: str) -> dict:
    """{name: array}: `{name}/step/{key}` [rows, T, ...] and `{name}/record/{field}` [rows, ...]."""
    rec, tr = outputs(name)
    out = {f"{name}/step/{k}": v for k, v in tr.items()}
    out.update({f"{name}/record/{f.name}": getattr(rec, f.name) for f in dataclasses.fields(rec)})
    return out


def run_all() -> dict:
    return {k: v for name in SETUPS for k, v in run(name).items()}


def assert_same(name: str, want, got, same_cpu: bool):
    """The stored array `want` and the current `got`: bit for bit on the CPU that wrote the file (and for
    every integer and boolean), else floats to 1e-4 relative + 1e-5 absolute (test_golden_episodes.py)."""
    import numpy as np

    assert got.shape == want.shape and got.dtype == want.dtype, (got.shape, want.shape, got.dtype, want.dtype)
    if same_cpu or not np.issubdtype(want.dtype, np.floating):
        np.testing.assert_array_equal(got, want, err_msg=name)
    else:
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5, err_msg=name)


def main(argv) -> int:
    names = argv[1:] or list(SETUPS)
    if not argv or argv[0] != "--write" or not set(names) <= set(SETUPS):
        print("usage: python tests/golden.py --write [nav] [pick]", file=sys.stderr)
        return 2
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import conftest  # noqa: F401  (the suite's environment: XLA flags, offline models)
    import numpy as np

    kept = {}
    if PATH.exists():        # the programs not named keep their stored arrays
        with np.load(PATH, allow_pickle=False) as old:
            kept = {k: old[k] for k in old.files if k != "_cpu" and k.split("/")[0] not in names}
    data = dict(kept, **{k: v for name in names for k, v in run(name).items()})
    PATH.parent.mkdir(exist_ok=True)
    tmp = PATH.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, _cpu=np.asarray(cpu_model()), **data)
    os.replace(tmp, PATH)
    print(f"wrote {PATH} ({len(data)} arrays; {', '.join(names)} from this code) on {cpu_model()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
