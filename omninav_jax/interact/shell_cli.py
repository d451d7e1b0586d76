"""`omninav shell build [--out DIR] [--grid-step M] [--no-plot]` (`main`): build the arm's reachability
shell (`shell_store.build_shell`), report the fit, and draw it (`plot_shell`) next to the file.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import jax.numpy as jnp
import numpy as np

from . import shell_store
from .reachability import ShellConfig
from .shell import Shell, d_in, d_out

DEFAULT_CONFIG = ShellConfig()        # the settings `main` builds with (`--grid-step` replaces grid_step)


def plot_shell(path_png, points, psi, shell: Shell, psi_th: float) -> None:
    """XY and XZ projections of the samples (W coloured by ψ) with the shell's cross-sections through the
    outer centre, as in the paper's figure."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts, psi = np.asarray(points), np.asarray(psi)
    w = psi >= psi_th
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
    c = np.asarray(shell.c_out)
    for ax, (i, j), name in zip(axs, [(0, 1), (0, 2)], ["XY", "XZ"]):
        k = 3 - i - j
        sl = np.abs(pts[:, k] - c[k]) <= 0.5 * 0.051 + np.abs(pts[:, k] - c[k]).min()
        ax.scatter(pts[~w & sl, i], pts[~w & sl, j], s=4, c="0.85", label="ψ < ψ_th")
        sc = ax.scatter(pts[w & sl, i], pts[w & sl, j], s=8, c=psi[w & sl], cmap="viridis", vmin=0, vmax=1,
                        label="W")
        g = np.linspace(pts[:, i].min(), pts[:, i].max(), 200)
        hgrid = np.linspace(pts[:, j].min(), pts[:, j].max(), 200)
        A, B = np.meshgrid(g, hgrid)
        q = np.zeros(A.shape + (3,))
        q[..., i], q[..., j], q[..., k] = A, B, c[k]
        ax.contour(A, B, np.asarray(d_out(shell, jnp.asarray(q, jnp.float32))), levels=[1.0], colors="r")
        ax.contour(A, B, np.asarray(d_in(shell, jnp.asarray(q, jnp.float32))), levels=[1.0], colors="b",
                   linestyles="--")
        ax.set_title(f"{name} slice through c_out (red: outer, blue: inner)")
        ax.set_xlabel("xyz"[i] + " (m)"); ax.set_ylabel("xyz"[j] + " (m)"); ax.set_aspect("equal")
    fig.colorbar(sc, ax=axs, label="ψ(p)")
    fig.savefig(path_png, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    """`omninav shell build [--out DIR] [--grid-step M] [--no-plot]`: build (or rebuild) the shell."""
    ap = argparse.ArgumentParser(prog="omninav shell", description="Offline reachability shell.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="sample IK reachability, fit the dual-ellipsoid shell, save it")
    b.add_argument("--out", default=None,
                   help=f"folder for the shell file (default {shell_store.default_cache_dir()})")
    b.add_argument("--grid-step", type=float, default=None,
                   help=f"grid resolution in metres (default {DEFAULT_CONFIG.grid_step})")
    b.add_argument("--no-plot", action="store_true")
    a = ap.parse_args(argv)
    cfg = DEFAULT_CONFIG if a.grid_step is None else dataclasses.replace(DEFAULT_CONFIG, grid_step=a.grid_step)
    state = {"t": time.perf_counter()}

    def progress(round_k, done, total):
        width = 30
        fill = int(width * done / max(total, 1))
        sys.stderr.write(f"\rIK restart {round_k + 1}/{cfg.seeds} [{'#' * fill}{'.' * (width - fill)}] "
                         f"{done}/{total} problems  {time.perf_counter() - state['t']:.1f}s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    shell, info, path = shell_store.build_shell(cfg, a.out, progress=progress)
    print(f"shell: {path}")
    print(f"  {info['problems']} IK problems in {info['ik_seconds']:.2f} s; build {info['build_seconds']:.2f} s")
    print(f"  |W| = {info['n_w']} of {len(cfg.grid())} samples; fit precision {info['precision']:.3f}, "
          f"recall {info['recall']:.3f}")
    if not a.no_plot:
        _, extra = shell_store.load_shell(path)
        png = path.with_suffix(".png")
        plot_shell(png, extra["points"], extra["psi"], shell, cfg.psi_th)
        print(f"  plot: {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
