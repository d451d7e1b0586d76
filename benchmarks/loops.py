"""The while loops of the compiled closed loop (one control step of `omninav run`'s episode program), per
stage: which have a trip count XLA knows when it compiles and which have one it reads at run time.

On a GPU a while loop of unknown trip count copies its predicate to the host after every trip (the host
decides whether to launch the next one), so a loop of many trips with a small body costs that round trip
per trip (~10 us) beside its kernels; loops of known trip count run without it. This lists them from the
compiled program's HLO, without running it, so it can be read on the CPU:

    python benchmarks/loops.py [--config configs/objectnav.yaml] [--rows 4] [--cpu-forms] [--record]

By default the program is traced with the accelerators' forms (`xla.on_cpu` answering False: their chunk
sizes and loop unrolls; the geodesic in its "scan" form, since its GPU kernel does not lower here and has
no host-visible loop), and compiled for this machine. `--cpu-forms` lists the CPU's own program.
Random-number loops (threefry's rounds, trip count known) are counted under "(random bits)".
"""
from __future__ import annotations

import argparse
import collections
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, record, table  # noqa: E402
from profile_loop import stage_of  # noqa: E402

import omninav_jax  # noqa: E402
from omninav_jax import xla  # noqa: E402
from omninav_jax.eval import config as cfg_mod  # noqa: E402
from omninav_jax.eval import run as run_mod  # noqa: E402
from omninav_jax.sim import perception as per  # noqa: E402
from omninav_jax.text.embedding import hash_encode  # noqa: E402

_RANDOM = ("threefry", "_uniform", "_randint", "_normal", "_gumbel")


def accelerator_forms():
    """Make every module of the package trace its accelerator form (`on_cpu()` False)."""
    off = lambda: False
    for name, mod in list(sys.modules.items()):
        if name.startswith(omninav_jax.__name__) and getattr(mod, "on_cpu", None) is xla.on_cpu:
            mod.on_cpu = off
    xla.on_cpu = off


def while_loops(hlo_text: str):
    """(stage, known trip count or None) of every while instruction of a compiled HLO module."""
    out = []
    for line in hlo_text.split("\n"):
        if " while(" not in line:
            continue
        trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
        op = re.search(r'op_name="([^"]*)"', line)
        name = op.group(1) if op else ""
        random = any(r in name for r in _RANDOM)
        stage = "(random bits)" if random else stage_of(name)
        last = stage.split(" > ")[-1]                     # the loop's path inside its innermost stage
        tail = "" if random else name[name.rfind(last) + len(last):] if last in name else name
        out.append((stage, tail.strip("/"), int(trips.group(1)) if trips else None))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/objectnav.yaml")
    ap.add_argument("--rows", type=int, default=4)
    ap.add_argument("--cpu-forms", action="store_true", help="the CPU's own forms (default: the accelerators')")
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args(argv)
    over = [] if a.cpu_forms else ["agent.search.sweep_loop=scan"]
    if not a.cpu_forms:
        accelerator_forms()
    config = cfg_mod.load(a.config, ["episodes=1", f"chunk_size={a.rows}", "max_steps=10", "progress=false", *over])
    exp = run_mod.build(config, captions=per.CaptionTable.build(hash_encode))
    rows = min(a.rows, exp.num_rows)
    hlo = exp.rollout.compiled(rows).lower(*exp.rows(np.arange(rows))[:3]).compile().as_text()
    counts = collections.Counter(while_loops(hlo))
    body = [[stage, f"`{where or '-'}`", "read each trip" if n is None else f"known: {n}", str(c)]
            for (stage, where, n), c in sorted(counts.items(), key=lambda x: (x[0][2] is not None, x[0][0], x[0][1]))]
    forms = "CPU forms" if a.cpu_forms else "accelerator forms, geodesic as scan"
    text = table([f"stage ({config['task']}, {rows} rows, {forms})", "loop (JAX path inside the stage)",
                  "trip count", "loops"], body)
    dynamic = sum(c for (_, _, n), c in counts.items() if n is None)
    text += f"\n\n{sum(counts.values())} while loops, {dynamic} of them with a trip count read at run time."
    print(machine())
    print(text, flush=True)
    if a.record:
        record("While loops of the closed loop (benchmarks/loops.py)", text)


if __name__ == "__main__":
    main()
