"""Shared helpers for benchmarks: timing, the machine's description, and BENCHMARKS.md records."""
from __future__ import annotations

import datetime
import os
import platform
import time
from pathlib import Path

import jax

ROOT = Path(__file__).resolve().parents[1]


def machine() -> str:
    dev = jax.devices()[0]
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    kind = dev.device_kind if dev.platform != "cpu" else f"CPU, {os.cpu_count()} cores ({cpu})"
    return f"{kind}; jax {jax.__version__}"


def best_of(fn, repeats: int = 5, number: int = 1) -> float:
    """Best wall time (s) of `number` calls, over `repeats` rounds; fn must block until done."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def table(headers: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def record(section: str, text: str) -> None:
    """Add a dated entry at the top of `## section` in BENCHMARKS.md (the section is created if missing).
    Earlier entries stay below it: a section is a history, newest first, with what each run meant."""
    path = ROOT / "BENCHMARKS.md"
    body = path.read_text() if path.exists() else "# Benchmarks\n\nNumbers measured by `benchmarks/*.py`; each script adds a dated entry at the top of its section.\n"
    stamp = datetime.date.today().isoformat()
    head = f"## {section}\n\n"
    entry = f"{stamp}, {machine()}\n\n{text.strip()}\n\n"
    if head in body:
        at = body.index(head) + len(head)
        body = body[:at] + entry + body[at:]
    else:
        body = body.rstrip("\n") + "\n\n" + head + entry.rstrip("\n") + "\n"
    path.write_text(body)
