"""`omninav` command line: one entry point, subcommands delegate to the module that owns the work."""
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
    co = sub.add_parser("cooccur", help="the offline co-occurrence prior q(k_i, k_j)")
    co.add_argument("action", choices=["build"])
    co.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of `cooccur build` (see --help)")
    sh = sub.add_parser("shell", help="the offline reachability shell of the arm")
    sh.add_argument("action", choices=["build"])
    sh.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of `shell build` (see --help)")
    sub.add_parser("run", help="run an experiment config: tables, plots, wandb (resumable); "
                   "`omninav run --help` for its arguments")
    sub.add_parser("viz", help="top-down video + summary PNG of one episode of a config; "
                   "`omninav viz --help` for its arguments")
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["run"]:                     # its own parser, so `run --help` and overrides pass through
        from .eval import run as run_mod

        return int(run_mod.main(argv[1:]) or 0)
    if argv[:1] == ["viz"]:
        from .eval import viz

        return int(viz.main(argv[1:]) or 0)
    a = ap.parse_args(argv)
    if a.cmd == "demo":
        from . import demo as demo_mod

        demo_mod.run(a.out, frames=a.frames)
        return 0
    if a.cmd == "cooccur":
        from .search import cooccurrence

        return int(cooccurrence.main(a.rest) or 0)
    if a.cmd == "shell":
        from .interact import shell_cli

        return int(shell_cli.main([a.action, *a.rest]) or 0)
    return 2


if __name__ == "__main__":
    sys.exit(main())
