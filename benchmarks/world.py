"""MJX world throughput: env steps/s of vmap(WorldEnv.step) (physics substeps + proxies + grasp/events +
head-camera depth / ids by vmapped mjx.ray), rolled out with lax.scan, at several batch sizes.

    python benchmarks/world.py [--batch 1,64,1024] [--steps 20] [--width 64 --height 48] [--rgb]
                               [--parts] [--record]

--parts also times physics only (the same step without rendering) and rendering only (one head image per
env), at each batch size. The bar (DESIGN.md / issue 4): >= 50,000 env-steps/s with 64 x 48 depth at
batch 4096 on one H100 (`--batch 4096 --steps 50`).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import best_of, machine, record, table  # noqa: E402

from omninav_jax.sim import camera, houses  # noqa: E402
from omninav_jax.sim.env import EnvConfig, WorldEnv  # noqa: E402


class _NoRender(WorldEnv):
    """The same env with an empty observation: physics + proxies + grasp / events only."""

    def _observe(self, ws, d, key):
        return {"base": self.base_pose(d), "ray_overflow": jnp.bool_(False)}


def _rollout(env, batch, steps):
    vstep = jax.vmap(env.step)

    @jax.jit
    def roll(s, a):
        return jax.lax.scan(lambda c, _: (vstep(c, a), None), s, None, length=steps)[0]

    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    s0 = jax.jit(jax.vmap(env.reset))(keys)
    rng = np.random.default_rng(0)
    a = np.zeros((batch, 10), np.float32)
    a[:, 0] = rng.uniform(-0.5, 1.0, batch)
    a[:, 2] = rng.uniform(-1.0, 1.0, batch)
    a[:, 3:9] = rng.uniform(0.0, 1.0, (batch, 6))
    a = jnp.asarray(a)
    t0 = time.perf_counter()
    out = roll(s0, a)
    jax.block_until_ready(out)
    compile_s = time.perf_counter() - t0
    t = best_of(lambda: jax.block_until_ready(roll(s0, a)), repeats=3)
    return t, compile_s, out


def _render_only(env, batch):
    tpl = env.template
    s0 = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), batch))

    @jax.jit
    def draw(s):
        def one(st):
            ws = st.info["world"]
            img = camera.render(env.model(ws), st.pipeline_state, tpl, ws.house, tpl.head_cam, env.head_camera,
                                st.info["rng"], ws.params.head, rgb=env.config.rgb)
            return img.depth, img.instance
        return jax.vmap(one)(s)

    jax.block_until_ready(draw(s0))
    return best_of(lambda: jax.block_until_ready(draw(s0)), repeats=3)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batch", default="1,64,1024", help="comma-separated batch sizes")
    ap.add_argument("--steps", type=int, default=20, help="control steps per timed rollout")
    ap.add_argument("--houses", type=int, default=8, help="houses in the env's bank")
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--height", type=int, default=48)
    ap.add_argument("--rgb", action="store_true", help="also shade an RGB image")
    ap.add_argument("--parts", action="store_true", help="also time physics only and rendering only")
    ap.add_argument("--record", action="store_true", help="write the result into BENCHMARKS.md")
    a = ap.parse_args(argv)
    batches = [int(b) for b in a.batch.split(",")]
    bank, _ = houses.generate_batch(range(a.houses))
    cfg = EnvConfig(head=(a.width, a.height), rgb=a.rgb)
    env = WorldEnv(bank, cfg)
    tpl = env.template
    rows = []
    for b in batches:
        t, c, _ = _rollout(env, b, a.steps)
        row = [b, f"{b * a.steps / t:,.0f}", f"{t / a.steps * 1e3:.2f}", f"{c:.0f}"]
        if a.parts:
            tp, _, _ = _rollout(_NoRender(bank, cfg), b, a.steps)
            tr = _render_only(env, b)
            row += [f"{b * a.steps / tp:,.0f}", f"{b / tr:,.0f}"]
        rows.append(row)
        print(rows[-1], flush=True)
    head = ["batch", "env-steps/s", "ms / batched step", "compile s"]
    if a.parts:
        head += ["physics-only steps/s", "head images/s"]
    mj = tpl.mj_model
    txt = (f"`python benchmarks/world.py --batch {a.batch} --steps {a.steps}`: vmap(WorldEnv.step) in a "
           f"lax.scan of {a.steps} control steps; each step = {cfg.world.substeps} mjx.step substeps "
           f"(dt {cfg.world.timestep} s, solver iterations {cfg.world.solver_iterations}, "
           f"{cfg.world.max_contact_points} contact slots) + collision proxies + grasp / events + head camera "
           f"{a.width} x {a.height} depth / instance / category{' / RGB' if a.rgb else ''} by MJX's ray-geom "
           f"functions vmapped over pixels and frustum-culled candidates (`camera.cast_culled`, caps "
           f"{cfg.ray_caps} per box / sphere / capsule / ellipsoid; ngeom {mj.ngeom}). {a.houses} houses in the "
           f"bank; machine otherwise idle unless stated. Bar: >= 50,000 env-steps/s at batch 4096 on "
           f"one H100.\n\n" + table(head, rows))
    print(txt)
    if a.record:
        record(f"MJX world (sim), {machine().split(';')[0]}", txt)


if __name__ == "__main__":
    main()
