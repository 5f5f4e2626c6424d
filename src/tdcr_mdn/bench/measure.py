"""How every benchmark measures and reports: timing loops, the machine, a text table."""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import torch

R = TypeVar("R")


def time_per_call(fn: Callable[[], Any], *, min_seconds: float, repeats: int) -> float:
    """Best over ``repeats`` of the mean time of ``fn`` (seconds), each run >= min_seconds."""
    fn()
    start = time.perf_counter()
    n = 0
    while time.perf_counter() - start < min_seconds / 4 or n < 1:
        fn()
        n += 1
    calls = max(1, int(n * 4 * min_seconds / max(time.perf_counter() - start, 1e-9) / 4))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def best_of(fn: Callable[[], R], repeats: int) -> tuple[float, float, R]:
    """Call ``fn`` ``repeats`` (>= 1) times; the fastest wall and CPU seconds, last result.

    CPU time is this process's (``time.process_time``, all threads), which other jobs on a
    shared machine do not inflate.
    """
    best_wall = best_cpu = float("inf")
    for _ in range(max(int(repeats), 1)):
        cpu, wall = time.process_time(), time.perf_counter()
        result = fn()
        best_wall = min(best_wall, time.perf_counter() - wall)
        best_cpu = min(best_cpu, time.process_time() - cpu)
    return best_wall, best_cpu, result


def gemm_peaks(size: int = 1024, *, min_seconds: float = 0.2, repeats: int = 3) -> list[dict]:
    """This machine's measured fp32 and fp64 matrix-multiply rates (torch, square GEMM of
    ``size``): the hardware figure every benchmark's numbers can be judged against."""
    records = []
    for name, dtype in (("fp32", torch.float32), ("fp64", torch.float64)):
        g = torch.Generator().manual_seed(0)
        a = torch.randn(size, size, generator=g, dtype=dtype)
        b = torch.randn(size, size, generator=g, dtype=dtype)
        c = torch.empty(size, size, dtype=dtype)
        seconds = time_per_call(
            lambda a=a, b=b, c=c: torch.mm(a, b, out=c), min_seconds=min_seconds, repeats=repeats
        )
        records.append(
            {
                "case": "gemm_peak",
                "dtype": name,
                "size": size,
                "gflops": 2.0 * size**3 / seconds / 1e9,
            }
        )
    return records


def machine_info() -> dict[str, Any]:
    """What the figures were measured on (torch threads as set now)."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
    }


def _cell(value: Any) -> str:
    if isinstance(value, float):
        if value == 0 or math.isnan(value) or 1e-3 <= abs(value) < 1e6:
            return f"{value:.4g}"
        return f"{value:.3e}"
    return "" if value is None else str(value)


def format_table(records: Sequence[dict[str, Any]]) -> str:
    """Render records as a fixed-width text table (columns in first-seen order)."""
    if not records:
        return "(no records)"
    columns: list[str] = []
    for record in records:
        columns.extend(k for k in record if k not in columns)
    rows = [[_cell(r.get(c)) for c in columns] for r in records]
    widths = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines)
