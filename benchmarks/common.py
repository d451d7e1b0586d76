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
    """Replace (or append) `## section` in BENCHMARKS.md with a dated entry."""
    path = ROOT / "BENCHMARKS.md"
    body = path.read_text() if path.exists() else "# Benchmarks\n\nNumbers measured by `benchmarks/*.py`; each section is rewritten by its script.\n"
    stamp = datetime.date.today().isoformat()
    entry = f"## {section}\n\n{stamp}, {machine()}\n\n{text.strip()}\n"
    head = f"## {section}\n"
    if head in body:
        start = body.index(head)
        nxt = body.find("\n## ", start + len(head))
        body = body[:start] + entry + ("\n" + body[nxt + 1:] if nxt >= 0 else "")
    else:
        body = body.rstrip("\n") + "\n\n" + entry
    path.write_text(body)
