"""A resumable on-disk results store: one folder per experiment run.

Layout:
  manifest.json      {"config": <the run's config>, "config_hash": config_hash(config)}
  chunk_00000.npz    one results table (metrics.SCHEMA) of finished rows (any rows), np.savez, no pickles
  ...

Every file is written to a temporary file in the same folder and renamed (os.replace is atomic on one
file system), so a crash leaves either the old file or the new one, never half of one. Temporary files a
crash leaves behind are named `.<target>.<random>.tmp`: they are never read and are deleted on open.

A folder belongs to one config: opening it with a config whose hash differs is an error (the old chunks
would silently mix with results of other settings), unless `fresh=True` clears them. The hash covers the
config, not the code: a code change that moves any episode's record (a default, a kernel's result) must
bump RESULTS_VERSION, which enters the hash, so stores written before it stop resuming instead of mixing
two codes' rows.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from . import metrics

# config keys that do not change any result (where they go, how they are shown, how rows are batched:
# a row's record is the same in any pool slot, pool size or split into calls)
NON_RESULT_KEYS = ("out", "wandb", "progress", "chunk_size", "pool_steps")
# keys of the `agent.search` mapping that do not either: how the geodesic compiles (its forms are bit-equal)
NON_RESULT_SEARCH_KEYS = ("sweep_loop", "sweep_unroll")
# Bump when a code change moves results (module docstring). 0 left the hash as it was before the
# version existed; 1 (2026-12-20): the dynamic task's 4th target and 1st subtask changed (eval/tasks/dynamic.py);
# 2 (2026-12-21): association gated by mobility class (memory.assoc_same_class), every task's results move;
# 3 (2026-12-21): the persistence gate scales with a small instance's stored points (memory.persistence.
# sufficient_points), and fusion runs over the detections' pixels (float sums in another order);
# 4 (2026-12-22): a point reads EMPTY only with its lateral margin seen through (memory.empty_margin);
# 5 (2026-12-22): every float dot product at full float32 (xla.matmul / einsum / f32_dots around MJX): on
# GPUs they ran in TF32, so GPU results move; CPU results do not.
RESULTS_VERSION = 5
MANIFEST = "manifest.json"
_CHUNK = re.compile(r"^chunk_(\d{5,})\.npz$")
_TMP = re.compile(r"^\.(chunk_\d{5,}\.npz|manifest\.json)\..+\.tmp$")  # what _atomic_write names


def config_hash(config: dict) -> str:
    """sha256 (hex) of the canonical JSON (sorted keys, no whitespace) of `config` without
    NON_RESULT_KEYS (top level) and NON_RESULT_SEARCH_KEYS (in `agent.search`, which is left out when
    nothing else remains in it), with RESULTS_VERSION (when > 0) as the key "_results_version"."""
    d = {k: v for k, v in config.items() if k not in NON_RESULT_KEYS}
    agent = d.get("agent")
    if isinstance(agent, dict) and isinstance(agent.get("search"), dict):
        search = {k: v for k, v in agent["search"].items() if k not in NON_RESULT_SEARCH_KEYS}
        d["agent"] = {k: v for k, v in agent.items() if k != "search"} | ({"search": search} if search else {})
    if RESULTS_VERSION:
        d["_results_version"] = RESULTS_VERSION
    try:
        text = json.dumps(d, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"config is not plain JSON data (str, number, bool, null, list, dict): {e}") from e
    return hashlib.sha256(text.encode()).hexdigest()


def _atomic_write(path: Path, write) -> None:
    """Call write(file) on a temporary file beside `path`, flush it to disk, rename it onto `path`."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class ResultStore:
    """Chunked results of one run in `out_dir` (created if needed).

    ResultStore(out_dir, config, fresh=False):
      config  the run's config (a JSON-serialisable dict); its hash must match an existing manifest.
      fresh   delete existing chunks and manifest first (start the run over).
    """

    def __init__(self, out_dir, config: dict, fresh: bool = False):
        self.dir = Path(out_dir)
        self.config = config
        self.hash = config_hash(config)
        self.dir.mkdir(parents=True, exist_ok=True)
        for p in self.dir.iterdir():
            if _TMP.match(p.name) and p.is_file():
                p.unlink(missing_ok=True)  # left by a crash mid-write: never complete, never read
        manifest = self.dir / MANIFEST
        if fresh:
            for i in self.done():
                self._chunk_path(i).unlink()
            manifest.unlink(missing_ok=True)
        if manifest.exists():
            old = self._read_manifest(manifest)
            if old != self.hash:
                raise ValueError(
                    f"{self.dir} holds results of a different config (manifest hash {old[:12]}…, this "
                    f"config {self.hash[:12]}…): pick another `out` or pass --fresh to delete them")
        elif self.done():
            raise ValueError(f"{self.dir} has result chunks but no {MANIFEST}: their config is unknown; "
                             "pick another `out` or pass --fresh to delete them")
        else:
            body = json.dumps({"config": config, "config_hash": self.hash}, indent=2, sort_keys=True)
            _atomic_write(manifest, lambda f: f.write(body.encode()))

    @staticmethod
    def _read_manifest(path: Path) -> str:
        try:
            h = json.loads(path.read_text())["config_hash"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: unreadable manifest ({e}); pass --fresh to start over") from e
        if not isinstance(h, str):
            raise ValueError(f"{path}: field 'config_hash' is not a string")
        return h

    def _chunk_path(self, i: int) -> Path:
        return self.dir / f"chunk_{i:05d}.npz"

    def done(self) -> list[int]:
        """Sorted indices of the chunks present (complete files only: writes are atomic)."""
        return sorted(int(m.group(1)) for p in self.dir.iterdir() if (m := _CHUNK.match(p.name)))

    def write(self, i: int, results: dict) -> Path:
        """Validate `results` against metrics.SCHEMA and write it as chunk i (replacing any old one)."""
        if not isinstance(i, (int, np.integer)) or i < 0:
            raise ValueError(f"chunk index must be an int >= 0, got {i!r}")
        metrics.validate(results, num_methods=len(self.config.get("methods", [])) or None)
        arrays = {k: np.asarray(v) for k, v in results.items()}
        for k, a in arrays.items():
            if a.dtype.kind not in "biuf":  # anything else would need pickles to load back
                raise ValueError(f"results[{k!r}]: dtype {a.dtype} cannot be stored (bool/int/float only)")
        path = self._chunk_path(int(i))
        _atomic_write(path, lambda f: np.savez(f, **arrays))
        return path

    def read(self, i: int) -> dict:
        """Chunk i as a dict of arrays; a truncated or corrupt file raises ValueError naming it."""
        path = self._chunk_path(i)
        try:
            with np.load(path, allow_pickle=False) as z:
                out = {k: z[k] for k in z.files}  # indexing reads (and CRC-checks) each member now
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise ValueError(f"{path}: corrupt or truncated result chunk ({type(e).__name__}: {e}); "
                             "delete it and resume to recompute it") from e
        try:
            metrics.validate(out)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from e
        return out

    def next_index(self) -> int:
        """The index the next chunk is written under."""
        idx = self.done()
        return idx[-1] + 1 if idx else 0

    def rows_done(self, num_methods: int) -> np.ndarray:
        """Sorted rows (episode * num_methods + method) that some chunk holds."""
        if not self.done():
            return np.zeros(0, np.int64)
        r = self.load()
        return np.unique(np.asarray(r["episode"], np.int64) * num_methods + r["method"])

    def load(self) -> dict:
        """All chunks' rows, sorted by (episode, method): the order does not depend on how rows fell into
        chunks (the episode pool writes rows in the order they finish)."""
        idx = self.done()
        if not idx:
            raise ValueError(f"{self.dir}: no result chunks yet")
        chunks = [self.read(i) for i in idx]
        keys = [k for k in chunks[0] if all(k in c for c in chunks)]
        out = {k: np.concatenate([c[k] for c in chunks], axis=0) for k in keys}
        order = np.lexsort((out["method"], out["episode"]))
        return {k: v[order] for k, v in out.items()}
