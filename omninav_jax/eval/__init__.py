"""Evaluation: experiment configs, the batched rollout, a resumable result store, metrics, reports, wandb.

Host-side modules (NumPy only, except where noted):
  config    YAML experiment configs with `key=value` overrides, validated against a schema
  store     ResultStore: manifest + atomically written, sha256-checked result chunks (resume after a crash; one writer)
  metrics   results-table SCHEMA, SPL, SR, step-wise SR, recovery rate with 95% intervals
  report    Markdown / CSV tables and matplotlib figures in the paper's form
  logging   wandb logging (offline by default)
  startup   how a command that compiles starts: quiet imports, the compile cache, stage lines
  sweep     `omninav sweep`'s grid grammar and runs (JAX from its first run)

Submodules load on first attribute access (`omninav_jax.eval.metrics`), so importing the package pulls
in neither jax, matplotlib nor wandb.
"""
from .. import _lazy_getattr

__all__ = ["config", "store", "metrics", "report", "logging", "startup", "sweep", "tasks", "rollout", "run"]

__getattr__ = _lazy_getattr(__name__, {})   # any submodule, including the rollout's, resolves this way
