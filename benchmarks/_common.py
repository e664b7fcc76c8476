"""Shared helpers for the benchmark scripts: timing, machine description, Markdown output."""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
MOVINGAI = SHARED / "benchmarks" / "movingai" / "street"
DOCS = ROOT / "docs" / "benchmarks"


def timeit(fn, repeat: int = 21, warmup: int = 2) -> tuple[float, float, float, object]:
    """Run ``fn`` warmup + repeat times; return median, min, max seconds and the last value."""
    out = None
    for _ in range(warmup):
        out = fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), max(ts), out


def machine() -> str:
    import numba
    import numpy
    import scipy

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, "
        f"numpy {numpy.__version__}, scipy {scipy.__version__}, numba {numba.__version__}"
    )


def md_table(headers: list[str], rows: list[list]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def write_doc(name: str, title: str, command: str, body: str) -> Path:
    DOCS.mkdir(parents=True, exist_ok=True)
    p = DOCS / name
    p.write_text(
        f"# {title}\n\nRegenerate: `{command}`\n\nMachine: {machine()}\n\n{body}\n",
        encoding="utf-8",
    )
    return p
