"""Workarounds for how XLA compiles our kernels on a given backend."""
from __future__ import annotations

import jax


def on_cpu() -> bool:
    """The default backend is the CPU (read when traced: kernels choose a CPU or an accelerator form)."""
    return jax.default_backend() == "cpu"


def cpu_fusion_barrier(x):
    """`x` materialised on the CPU backend (an optimization barrier), unchanged elsewhere.

    XLA's CPU backend fuses an elementwise producer into the index computation of a gather or scatter, or
    into a later reduction over slots, and such fused loops run unvectorised: measured on 2 cores, the
    persistence projection before its depth gather 2.6 -> 1.4 ms and the progress map's ray traversal
    61 -> 47 ms (batch 8) once split there. On accelerators the fusion is cheap and the barrier would only
    add memory traffic and footprint, so it is left out (decided when traced)."""
    return jax.lax.optimization_barrier(x) if on_cpu() else x
