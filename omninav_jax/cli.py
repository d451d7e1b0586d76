"""`omninav` command line."""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="omninav", description="OmniNav in JAX: memory, search, interaction.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    demo = sub.add_parser("demo", help="run a demo")
    demo.add_argument("which", choices=["memory"], help="memory: the persistence filter on an analytic scene")
    demo.add_argument("--out", default="outputs/memory_demo", help="folder for the plot")
    demo.add_argument("--frames", type=int, default=16)
    a = ap.parse_args(argv)
    if a.cmd == "demo" and a.which == "memory":
        from . import demo as demo_mod

        demo_mod.run(a.out, frames=a.frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
