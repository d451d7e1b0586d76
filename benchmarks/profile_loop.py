"""Where the compiled closed loop spends device time: a profiler trace of the real `omninav run` program
(an experiment config's rollout, vmapped over rows), with every kernel attributed to the stage whose
`jax.named_scope` it was traced under (perceive, memory / fuse / scene_graph ..., geodesic, world_step /
physics / render ...).

    python benchmarks/profile_loop.py [--config configs/objectnav.yaml] [--rows 1024] [--steps 20]
                                      [--after K] [--trace DIR] [--record] [key=value overrides]

--after K profiles mid-episode states, as `omninav run` meets them: the episode pool (`Rollout.pool`,
`--steps` steps a call) is advanced K calls first, then one call is timed and one traced (without it:
the first `--steps` steps of fresh episodes, by the whole-episode program).

Prints, per stage: device time per scan step, its share, and kernels launched per step; plus the wall
time per step, so the gap between wall and kernel time (launch / loop-control overhead) shows. On the CPU
the thunks of one program overlap on the thread pool and nest (a while thunk contains its body), so the
shares are rough there; the table is meant for the GPU.
"""
from __future__ import annotations

import argparse
import collections
import glob
import re
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, record, table  # noqa: E402

from omninav_jax.eval import config as cfg_mod  # noqa: E402
from omninav_jax.eval import run as run_mod  # noqa: E402
from omninav_jax.sim import perception as per  # noqa: E402
from omninav_jax.text.embedding import hash_encode  # noqa: E402

# Our named scopes, outermost first; a kernel is charged to the chain of those found in its op_name.
SCOPES = ("perceive", "policy", "memory", "persistence", "remove", "fuse", "progress_map", "scene_graph",
          "planning", "geodesic", "region_posterior", "frontier", "confirm", "waypoint", "manipulation",
          "world_step", "physics", "render")
_OP = re.compile(r'%?([\w.\-]+) = [^\n]*?metadata=\{[^}\n]*?op_name="([^"]*)"')


def stage_of(op_name: str) -> str:
    parts = re.split(r"[/()]", op_name)
    chain = [p for p in parts if p in SCOPES]
    return " > ".join(dict.fromkeys(chain)) or "(outside any stage)"


def op_names(hlo_text: str) -> dict[str, str]:
    """HLO instruction name -> its op_name metadata (the JAX call path), from the compiled module."""
    return {m.group(1): m.group(2) for m in _OP.finditer(hlo_text)}


def kernel_events(xplane: str):
    """(hlo_op, duration ns) of every device kernel in a trace (the GPU planes; on the CPU, the XLA thunks)."""
    from jax._src.profiler import ProfileData

    pd = ProfileData.from_file(xplane)
    planes = [p for p in pd.planes if p.name.startswith("/device:GPU")]
    out = []
    for plane in planes or [p for p in pd.planes if p.name.startswith("/host:CPU")]:
        for line in plane.lines:
            for e in line.events:
                st = dict(e.stats)
                op = st.get("hlo_op")
                if op is not None:
                    out.append((str(op), float(e.duration_ns)))
    return out, bool(planes)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/objectnav.yaml")
    ap.add_argument("--rows", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=20, help="max_steps of the profiled episodes (--after: steps a pool call)")
    ap.add_argument("--trace", default=None, help="keep the trace here (default: a temporary folder)")
    ap.add_argument("--after", type=int, default=0, help="episode-pool calls before the profiled one")
    ap.add_argument("--record", action="store_true")
    ap.add_argument("--top", type=int, default=15, help="also list the N costliest HLO ops with their stage")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. memory.voxel_merge=sort")
    a = ap.parse_args(argv)
    methods = len(cfg_mod.load(a.config)["methods"])
    # the whole-episode program runs episodes of --steps steps; the pool keeps the config's episode length
    steps_over = [] if a.after else [f"max_steps={a.steps}"]
    config = cfg_mod.load(a.config, [f"episodes={-(-a.rows // methods)}", f"chunk_size={a.rows}",
                                     *steps_over, "progress=false", *a.overrides])
    exp = run_mod.build(config, captions=per.CaptionTable.build(hash_encode))
    rows = min(a.rows, exp.num_rows)
    args = exp.rows(np.arange(rows))[:3]
    if a.after:
        pool = exp.rollout.pool(rows, a.steps)
        fresh = np.ones(rows, bool)
        t0 = time.perf_counter()
        pool.advance(*args, fresh)
        first = time.perf_counter() - t0
        fresh[:] = False               # no refill: every slot goes on with its episode (or idles, ended)
        for _ in range(a.after - 1):
            pool.advance(*args, fresh)
        jax.block_until_ready(pool.slots)
        t0 = time.perf_counter()
        pool.advance(*args, fresh)
        wall = time.perf_counter() - t0
        call = lambda: jax.block_until_ready(pool.advance(*args, fresh))
        steps = a.steps
        lowered = pool.fn.lower(pool.slots, *args, fresh)
        done = float(np.mean(np.asarray(pool.slots.done)))
    else:
        fn = exp.rollout.compiled(rows)
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        wall = time.perf_counter() - t0
        call = lambda: jax.block_until_ready(fn(*args))
        steps = exp.rollout.num_steps
        lowered = fn.lower(*args)
    names = op_names(lowered.compile().as_text())
    stages = {op: stage_of(name) for op, name in names.items()}
    trace = a.trace or tempfile.mkdtemp(prefix="omninav_prof_")
    jax.profiler.start_trace(trace)
    call()
    jax.profiler.stop_trace()
    events, on_gpu = kernel_events(sorted(glob.glob(f"{trace}/**/*.xplane.pb", recursive=True))[-1])
    ns, cnt, per_op = collections.Counter(), collections.Counter(), collections.Counter()
    for op, dur in events:
        s = stages.get(op, "(unattributed)")
        ns[s] += dur
        cnt[s] += 1
        per_op[op] += dur
    total = sum(ns.values())
    body = [[s, f"{ns[s] / steps / 1e6:.3f}", f"{100 * ns[s] / max(total, 1):.1f}", f"{cnt[s] / steps:.0f}"]
            for s, _ in ns.most_common()]
    when = f"steps {a.after * steps}-{(a.after + 2) * steps} of the pool" if a.after else f"{steps} steps"
    text = table([f"stage ({rows} rows, {config['task']}, {when}{', ' if a.overrides else ''}{' '.join(a.overrides)})", "device ms / step", "%",
                  "kernels / step"], body)
    text += (f"\n\nWall {1e3 * wall / steps:.2f} ms per step ({rows * steps / wall:,.0f} agent-steps/s); kernels "
             f"{total / steps / 1e6:.2f} ms per step, {sum(cnt.values()) / steps:.0f} launches per step"
             f"{'' if on_gpu else ' (CPU thunks: nested and overlapping, rough)'}; first call {first:.0f} s"
             f"{f'; {100 * done:.0f}% of the episodes had ended (their slots idle)' if a.after else ''}.")
    stats = jax.local_devices()[0].memory_stats() or {}          # None on the CPU
    if "peak_bytes_in_use" in stats:
        text += (f" Device memory: peak {stats['peak_bytes_in_use'] / 2**30:.1f} GiB of "
                 f"{stats.get('bytes_limit', 0) / 2**30:.1f} GiB.")
    print(machine())
    print(text, flush=True)
    if a.top:
        tail = lambda op: "/".join(names.get(op, "").split("/")[-3:])      # the op's last JAX call-path steps
        print(table(["HLO op", "stage", "JAX op (end of its path)", "device ms / step"],
                    [[op, stages.get(op, "(unattributed)"), f"`{tail(op)}`", f"{t / steps / 1e6:.3f}"]
                     for op, t in per_op.most_common(a.top)]))
    if a.record:
        record(f"Closed-loop device profile (benchmarks/profile_loop.py, {jax.devices()[0].platform})", text)


if __name__ == "__main__":
    main()
