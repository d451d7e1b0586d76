"""A resumable on-disk results store: one folder per experiment run.

Layout (format 2):
  manifest.json      {"format": 2, "config": <the last writer's config>, "config_hash": config_hash(config),
                      "versions": {"jax", "mujoco", "mujoco-mjx": version or null} of the writer that made it,
                      "chunks": {"chunk_00000.npz": {"sha256": hex, "bytes": int, "rows": int, "versions": {...},
                                                     "device": "gpu: NVIDIA H100 80GB HBM3" | "cpu: cpu" | null}}}
  chunk_00000.npz    one results table (metrics.SCHEMA) of finished rows (any rows), np.savez, no pickles
  ...
  .writer.lock       flock'ed by the one writer that has the folder open; holds "<pid> <host>"

Rules:
- Every file is written to a temporary file `.<target>.<pid>.<random>.tmp` beside it and renamed (os.replace is
  atomic on one file system), so a crash leaves the old file or the new one, never half of one. A chunk's
  manifest entry is written before the chunk is renamed into place: a crash leaves at most an entry without
  its file (the next writer drops it with a note and recomputes its rows), never a file without an entry.
- A chunk is read only if its size and sha256 match its entry, and (episode, method) is unique over the
  store: a changed, truncated or unlisted chunk, or a row held twice, is a StoreError naming the file(s),
  never accepted and never skipped (it would count rows twice or hide them).
- One writer per folder (flock, held until close()): a second one, in any process, gets a StoreError naming
  the holder's pid. Opening deletes only temp files whose writer pid is gone. Readers
  (`ResultStore(path)`, no config) take no lock, create nothing and write nothing.
- A folder belongs to one config: opening it under another hash is a StoreError (the old chunks would mix
  with results of other settings). The hash leaves out `episodes`: rows are episode-major and episode i's
  record does not depend on how many episodes there are (tasks.sample draws episode i from one stream in
  order; its key is fold_in(seed, i)), so more episodes extend a store and fewer read its first ones.
- Nothing is deleted: `fresh=True` moves the old folder aside to `<out>.old-<timestamp>/`.
- The hash covers the config, not the code: a code change that moves any episode's record (a default, a
  kernel's result) must bump RESULTS_VERSION, which enters the hash, so stores written before it stop
  resuming instead of mixing two codes' rows.
- Format 1 (legacy: no "format", no chunk hashes, a hash that includes `episodes`) reads unverified with a
  one-line note; the first writer to open one records its chunks' hashes as they are then (format 2).
History of the format: docs/store.md.
"""
from __future__ import annotations

import errno
import fcntl
import hashlib
import importlib.metadata
import io
import json
import math
import os
import re
import socket
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from . import metrics

# config keys that do not change any result (where they go, how they are shown, how rows are batched:
# a row's record is the same in any pool slot, pool size or split into calls)
NON_RESULT_KEYS = ("out", "wandb", "progress", "chunk_size", "pool_steps")
# config keys that say how many rows there are, not what any row holds (rows are episode-major)
ROW_COUNT_KEYS = ("episodes",)
# keys of the `agent.search` mapping that do not either: how the geodesic compiles (its forms are bit-equal)
NON_RESULT_SEARCH_KEYS = ("sweep_loop", "sweep_unroll")
# Bump when a code change moves results (module docstring); 0 leaves the hash without a version. What
# each version changed: docs/store.md.
RESULTS_VERSION = 7
FORMAT = 2
MANIFEST = "manifest.json"
LOCK = ".writer.lock"
VERSIONED = ("jax", "mujoco", "mujoco-mjx")  # the packages whose versions a manifest records
FILE_MODE, DIR_MODE = 0o644, 0o755            # readable by the group (mkstemp alone makes 0600)
_CHUNK = re.compile(r"^chunk_(\d{5,})\.npz$")
_TMP = re.compile(r"^\.(chunk_\d{5,}\.npz|manifest\.json)\.(\d+)\.[^.]+\.tmp$")  # what _atomic_write names


class StoreError(ValueError):
    """A store that cannot be opened, read or written as asked; the message is one line for the user."""


def config_hash(config: dict, drop=NON_RESULT_KEYS + ROW_COUNT_KEYS) -> str:
    """sha256 (hex) of the canonical JSON (sorted keys, no whitespace) of `config` without the top-level
    keys `drop` and NON_RESULT_SEARCH_KEYS (in `agent.search`, which is left out when nothing else remains
    in it), with RESULTS_VERSION (when > 0) as the key "_results_version". Format 1's hash:
    drop=NON_RESULT_KEYS (it kept `episodes`)."""
    d = {k: v for k, v in config.items() if k not in drop}
    agent = d.get("agent")
    if isinstance(agent, dict) and isinstance(agent.get("search"), dict):
        search = {k: v for k, v in agent["search"].items() if k not in NON_RESULT_SEARCH_KEYS}
        d["agent"] = {k: v for k, v in agent.items() if k != "search"} | ({"search": search} if search else {})
    if RESULTS_VERSION:
        d["_results_version"] = RESULTS_VERSION
    try:
        text = json.dumps(_finite(d), sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise StoreError(f"config is not plain JSON data (str, number, bool, null, list, dict): {e}") from e
    return hashlib.sha256(text.encode()).hexdigest()


def _finite(x):
    """`x` with every inf / -inf / nan float as the string "float:inf" / "float:-inf" / "float:nan": a
    config may hold them (obstacle_range .inf), strict JSON cannot."""
    if isinstance(x, float) and not math.isfinite(x):
        return f"float:{x}"
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def versions() -> dict:
    """{package: installed version or None} of VERSIONED (what the manifest records)."""
    out = {}
    for name in VERSIONED:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def device() -> str | None:
    """"<platform>: <device kind>" of JAX's first device (the one a chunk's rows ran on; a GPU result names
    its card), or None when JAX is not imported (a reader never computes rows)."""
    jax = sys.modules.get("jax")
    if jax is None:
        return None
    d = jax.devices()[0]
    return f"{d.platform}: {d.device_kind}"


def resolve_out(path, allow_outside: bool = False, cwd=None) -> Path:
    """`path` resolved against `cwd` (default: the working directory; `..` and links resolved). A StoreError
    if it is `cwd` or a folder above it (moving a store aside would move the working tree), or, unless
    `allow_outside`, not under `cwd`: a typo such as name=../../x must not write where nobody looks."""
    base = Path(cwd or os.getcwd()).resolve()
    p = (base / Path(path).expanduser()).resolve()
    if p == base or p in base.parents:
        raise StoreError(f"out={path} resolves to {p}, the working directory or a folder above it: "
                         "give the results a folder of their own")
    if not allow_outside and base not in p.parents:
        raise StoreError(f"out={path} resolves to {p}, outside the working directory {base}: "
                         "pick a folder under it, or pass --allow-outside to write there")
    return p


def _stderr(msg: str) -> None:
    print(f"omninav store: {msg}", file=sys.stderr)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:       # someone else's live process
        return True
    return True


def _atomic_write(path: Path, data: bytes) -> None:
    """Write `data` to a temporary file beside `path` (mode FILE_MODE), flush it to disk, rename it onto
    `path`."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), FILE_MODE)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _lock(folder: Path) -> int:
    """An fd holding an exclusive flock on folder/LOCK, with this process's pid written in it; StoreError
    naming the holder if another writer has it (locks are per open file, so also one in this process)."""
    fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, FILE_MODE)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        holder = os.pread(fd, 200, 0).decode(errors="replace").split()
        os.close(fd)
        if e.errno not in (errno.EWOULDBLOCK, errno.EACCES):
            raise
        who = f"pid {holder[0]} on {holder[1]}" if len(holder) >= 2 else "pid unknown"
        raise StoreError(f"{folder} is open by another writer ({who}): wait for it to finish, "
                         "or pick another `out`") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
    return fd


def _unlock(fd: int | None) -> None:
    if fd is not None:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


class ResultStore:
    """Chunked results of one run in `out_dir`.

    ResultStore(out_dir, config, fresh=False, warn=None): a writer (the folder is created if needed and
      locked until close(); use it as a context manager).
      config  the run's config (a JSON-serialisable dict); its hash must match an existing manifest.
      fresh   move an existing store aside to `<out_dir>.old-<timestamp>/` first (start the run over).
      warn    where one-line notes go (legacy store, other package versions, moved aside); default stderr.
    ResultStore(out_dir): a reader of an existing store (the manifest's config; no lock, writes nothing).
    """

    def __init__(self, out_dir, config: dict | None = None, fresh: bool = False, warn=None):
        self.dir = Path(out_dir)
        self.warn = warn or _stderr
        self._fd = None
        self.moved_to = None
        if config is None:
            if fresh:
                raise StoreError("fresh=True needs the run's config (a reader moves nothing)")
            self._open_reader()
        else:
            self.config, self.hash = config, config_hash(config)
            self._open_writer(fresh)

    # --- opening ---------------------------------------------------------------------------------------

    def _open_reader(self) -> None:
        if not self.dir.is_dir():
            raise StoreError(f"{self.dir}: no such result store (the folder does not exist)")
        if not (self.dir / MANIFEST).is_file():
            raise StoreError(f"{self.dir}: not a result store (no {MANIFEST})")
        self.manifest = self._read_manifest()
        self.config, self.hash = self.manifest["config"], self.manifest["config_hash"]
        if self.legacy:
            self.warn(f"{self.dir}: legacy store (format 1, no chunk hashes): its chunks are read unverified; "
                      "resuming it records their hashes")

    def _open_writer(self, fresh: bool) -> None:
        if self.dir.exists() and not self.dir.is_dir():
            raise StoreError(f"{self.dir} is a file, not a folder: pick another `out`")
        try:
            self.dir.mkdir(parents=True, exist_ok=True, mode=DIR_MODE)
            self._fd = _lock(self.dir)
        except PermissionError as e:
            raise StoreError(f"{self.dir}: cannot write there ({e.strerror}): a writer needs a folder it may "
                             "write; pick another `out`") from None
        try:
            if fresh:
                self._move_aside()
            for p in self.dir.iterdir():        # a dead writer's half files: never complete, never read
                m = _TMP.match(p.name)
                if m and p.is_file() and not _pid_alive(int(m.group(2))):
                    p.unlink(missing_ok=True)
            self._open_manifest()
        except BaseException:
            self.close()
            raise

    def _move_aside(self) -> None:
        """Rename a store in self.dir (a manifest or chunks) to `<dir>.old-<timestamp>[-k]` and lock a new,
        empty self.dir (the old lock is held until the new one is)."""
        if not ((self.dir / MANIFEST).exists() or self.done()):
            return
        stamp = time.strftime("%Y%m%d-%H%M%S")
        aside, k = self.dir.with_name(f"{self.dir.name}.old-{stamp}"), 1
        while aside.exists():
            k += 1
            aside = self.dir.with_name(f"{self.dir.name}.old-{stamp}-{k}")
        os.rename(self.dir, aside)
        self.dir.mkdir(mode=DIR_MODE)
        old, self._fd = self._fd, _lock(self.dir)
        _unlock(old)
        self.moved_to = aside
        self.warn(f"{self.dir}: moved the old store aside to {aside}")

    def _open_manifest(self) -> None:
        path = self.dir / MANIFEST
        if not path.exists():
            if self.done():
                raise StoreError(f"{self.dir} has result chunks but no {MANIFEST}: their config is unknown; "
                                 f"pick another `out`, or pass --fresh to move them aside to "
                                 f"{self.dir}.old-<timestamp>/")
            self.manifest = {"format": FORMAT, "versions": versions(), "chunks": {}}
        else:
            old = self._read_manifest()
            if old.get("format", 1) == 1:     # its hash kept `episodes`: recompute it from its own config
                same = (old["config_hash"] == config_hash(old["config"], drop=NON_RESULT_KEYS)
                        and config_hash(old["config"]) == self.hash)
            else:
                same = old["config_hash"] == self.hash
            if not same:
                raise StoreError(
                    f"{self.dir} holds results of another config or RESULTS_VERSION (manifest hash "
                    f"{old['config_hash'][:12]}…, this run's {self.hash[:12]}…): pick another `out`, or pass "
                    f"--fresh to move them aside to {self.dir}.old-<timestamp>/")
            self.manifest = old
            if self.legacy:
                self._adopt_legacy()
            elif old.get("versions") and old["versions"] != versions():
                self.warn(f"{self.dir}: made with {_fmt(old['versions'])}, resumed with {_fmt(versions())}: "
                          "its rows may mix both")
            for name in self._missing():
                self.warn(f"{self.dir / name}: listed in {MANIFEST} but missing (a write cut short, or moved "
                          "out): its rows are computed again")
                del self.manifest["chunks"][name]
        self.manifest.update(format=FORMAT, config=self.config, config_hash=self.hash)
        self._save_manifest()

    def _adopt_legacy(self) -> None:
        """Format 1 -> 2: record the hashes of the chunks as they are now (they were never verified)."""
        files = self._chunk_files()
        self.manifest["versions"] = None      # unknown: format 1 did not record them
        self.manifest["chunks"] = {p.name: self._entry(p.read_bytes(), None, None) for p in files}
        self.warn(f"{self.dir}: legacy store (format 1): recorded the sha256 of its {len(files)} chunks as they "
                  "are now (unverified before)")

    @property
    def legacy(self) -> bool:
        return self.manifest.get("format", 1) == 1

    def _read_manifest(self) -> dict:
        path = self.dir / MANIFEST
        try:
            m = json.loads(path.read_text())
            if not isinstance(m, dict):
                raise ValueError(f"a JSON {type(m).__name__}, not an object")
            if not isinstance(m.get("config_hash"), str) or not isinstance(m.get("config"), dict):
                raise ValueError("no string 'config_hash' or no object 'config'")
            fmt = m.get("format", 1)
            if fmt not in (1, FORMAT):
                raise ValueError(f"format {fmt!r}, this code reads 1 and {FORMAT}")
            if fmt == FORMAT and not (isinstance(m.get("chunks"), dict) and all(
                    isinstance(e, dict) and isinstance(e.get("sha256"), str) and isinstance(e.get("bytes"), int)
                    for e in m["chunks"].values())):
                raise ValueError("'chunks' is not {name: {sha256, bytes, ...}}")
        except (OSError, ValueError) as e:
            raise StoreError(
                f"{path}: unreadable manifest ({e}): the config and hashes of the chunks beside it are unknown, "
                f"so nothing there can be resumed or verified; nothing was changed. Move the folder aside "
                f"(mv {self.dir} {self.dir}.bad) or pass --fresh to move it to {self.dir}.old-<timestamp>/, "
                "then run again") from None
        return m

    def _save_manifest(self) -> None:
        _atomic_write(self.dir / MANIFEST, json.dumps(self.manifest, indent=2, sort_keys=True).encode())

    def close(self) -> None:
        """Release the writer's lock (a reader holds none); the store cannot be written afterwards."""
        fd, self._fd = self._fd, None
        _unlock(fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: the OS releases the lock with the fd
            pass

    # --- chunks ----------------------------------------------------------------------------------------

    def _chunk_path(self, i: int) -> Path:
        return self.dir / f"chunk_{i:05d}.npz"

    def _chunk_files(self) -> list[Path]:
        return sorted(p for p in self.dir.iterdir() if _CHUNK.match(p.name))

    @staticmethod
    def _entry(data: bytes, rows, made_with, made_on=None) -> dict:
        return {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data), "rows": rows, "versions": made_with,
                "device": made_on}

    def made_on(self) -> dict[str, int]:
        """Rows per device over the chunks present ({"gpu: NVIDIA H100 80GB HBM3": 2721, ...}; "unknown" for
        chunks written before devices were recorded)."""
        out: dict[str, int] = {}
        for p in self._chunk_files():
            e = (self.manifest.get("chunks") or {}).get(p.name) or {}
            name = e.get("device") or "unknown"
            out[name] = out.get(name, 0) + int(e.get("rows") or 0)
        return out

    def _missing(self) -> list[str]:
        """Chunk names the manifest lists without their file (a write cut short, or a file moved out)."""
        return sorted(set(self.manifest.get("chunks") or {}) - {p.name for p in self._chunk_files()})

    def done(self) -> list[int]:
        """Sorted indices of the chunk files present (complete files only: writes are atomic)."""
        return [int(_CHUNK.match(p.name).group(1)) for p in self._chunk_files()]

    def write(self, i: int, results: dict) -> Path:
        """Validate `results` against metrics.SCHEMA and write it as chunk i (replacing any old one), its
        manifest entry first (module docstring)."""
        if self._fd is None:
            raise StoreError(f"{self.dir}: opened for reading (or closed); a writer needs the run's config")
        if not isinstance(i, (int, np.integer)) or i < 0:
            raise ValueError(f"chunk index must be an int >= 0, got {i!r}")
        metrics.validate(results, num_methods=len(self.config.get("methods", [])) or None)
        arrays = {k: np.asarray(v) for k, v in results.items()}
        for k, a in arrays.items():
            if a.dtype.kind not in "biuf":  # anything else would need pickles to load back
                raise ValueError(f"results[{k!r}]: dtype {a.dtype} cannot be stored (bool/int/float only)")
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        data, path = buf.getvalue(), self._chunk_path(int(i))
        chunks = self.manifest["chunks"]
        before = chunks.get(path.name)
        chunks[path.name] = self._entry(data, len(arrays["method"]), versions(), device())
        self._save_manifest()
        try:
            _atomic_write(path, data)
        except BaseException:
            if before is None:
                chunks.pop(path.name)
            else:
                chunks[path.name] = before
            self._save_manifest()
            raise
        return path

    def read(self, i: int) -> dict:
        """Chunk i as a dict of arrays, after checking its bytes against its manifest entry (format 1: none);
        a changed, truncated, unlisted or corrupt file raises StoreError naming it. A chunk written before
        a field of metrics.NEW_FIELDS existed (d_end, soft_spl, stopped, stop_reason, stop_category,
        stop_dist, house) loads with that field filled in memory: NaN for floats (not recorded: SoftSPL leaves
        it out), False for bools, -1 (unknown) for the stop codes and the house (left out of house-clustered
        intervals); the file and its hash are unchanged (the check is on the bytes as written)."""
        path = self._chunk_path(i)
        again = "move it out of the folder and resume to compute its rows again"
        entry = None if self.legacy else self.manifest["chunks"].get(path.name)
        if not self.legacy and entry is None:
            raise StoreError(f"{path}: not in {MANIFEST}, so this store did not write it (a copy, or another "
                             f"run's file): {again}")
        try:
            data = path.read_bytes()
        except OSError as e:
            raise StoreError(f"{path}: unreadable result chunk ({e})") from None
        if entry is not None and len(data) != entry["bytes"]:
            raise StoreError(f"{path}: {len(data)} bytes, but it was written with {entry['bytes']}: truncated or "
                             f"changed since it was written; {again}")
        if entry is not None and hashlib.sha256(data).hexdigest() != entry["sha256"]:
            raise StoreError(f"{path}: its content changed since it was written (sha256 differs from {MANIFEST}'s);"
                             f" {again}")
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                out = {k: z[k] for k in z.files}  # indexing reads (and CRC-checks) each member now
            _fill_new_fields(out)
            metrics.validate(out)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise StoreError(f"{path}: corrupt or truncated result chunk ({type(e).__name__}: {e}): "
                             f"{again}") from None
        return out

    def next_index(self) -> int:
        """The index the next chunk is written under (after every chunk present or listed)."""
        idx = self.done() + [int(_CHUNK.match(n).group(1)) for n in self.manifest.get("chunks") or {}]
        return max(idx) + 1 if idx else 0

    def rows_done(self, num_methods: int) -> np.ndarray:
        """Sorted rows (episode * num_methods + method) that some chunk holds, of the first `episodes`."""
        if not self.done():
            return np.zeros(0, np.int64)
        r = self.load()
        return np.sort(np.asarray(r["episode"], np.int64) * num_methods + r["method"])

    def load(self, episodes: int | None = None) -> dict:
        """The rows of episodes < `episodes` (default: the config's `episodes`; all if it has none), sorted
        by (episode, method): the order does not depend on how rows fell into chunks (the episode pool
        writes rows in the order they finish). Every chunk is read and checked (`read`), and a row held
        twice is a StoreError naming both files (it would count twice in every table). A chunk older than
        a field of metrics.NEW_FIELDS (d_end, soft_spl, stopped, stop_*, house) gives that field as NaN (floats)
        / False (bools) / -1 (the stop codes, the house) in its rows (`read`), so old stores and stores resumed
        across the change still load."""
        for name in self._missing():
            self.warn(f"{self.dir / name}: listed in {MANIFEST} but missing: its rows are not in what is read")
        idx = self.done()
        if not idx:
            raise StoreError(f"{self.dir}: no result chunks yet")
        chunks = [self.read(i) for i in idx]
        keys = [k for k in chunks[0] if all(k in c for c in chunks)]
        out = {k: np.concatenate([c[k] for c in chunks], axis=0) for k in keys}
        src = np.repeat(idx, [len(c["method"]) for c in chunks])
        self._check_unique(out["episode"], out["method"], src)
        n = self.config.get("episodes") if episodes is None else episodes
        keep = np.ones(len(src), bool) if n is None else out["episode"] < n
        order = np.lexsort((out["method"][keep], out["episode"][keep]))
        return {k: v[keep][order] for k, v in out.items()}

    def _check_unique(self, episode, method, src) -> None:
        order = np.lexsort((src, method, episode))
        e, m, s = episode[order], method[order], src[order]
        dup = np.flatnonzero((e[1:] == e[:-1]) & (m[1:] == m[:-1]))
        if len(dup):
            j = dup[0]
            a, b = self._chunk_path(int(s[j])).name, self._chunk_path(int(s[j + 1])).name
            where = f"twice in {a}" if a == b else f"in both {a} and {b}"
            raise StoreError(f"{self.dir}: (episode {int(e[j])}, method {int(m[j])}) is {where} "
                             f"({len(dup)} duplicated rows in all): a row must be stored once or it counts twice; "
                             "move the copied chunk out of the folder")


def _fill_new_fields(out: dict) -> None:
    """Add each missing metrics.NEW_FIELDS field to a chunk's arrays, in place: NEW_FIELDS' value (NaN
    for floats, False for bools, STOP_UNKNOWN / -1 for the stop codes) in the schema's shape, so old
    stores keep loading (ResultStore.read)."""
    if "method" not in out:
        return                      # not a results table: validate names what is missing
    rows = np.asarray(out["method"]).shape[0]
    for name, fill in metrics.NEW_FIELDS.items():
        if name not in out:
            dtype, trail = metrics.SCHEMA[name]
            out[name] = np.full((rows, *trail), fill, dtype)


def _fmt(v: dict | None) -> str:
    return ", ".join(f"{k} {x}" for k, x in (v or {}).items()) or "unknown versions"
