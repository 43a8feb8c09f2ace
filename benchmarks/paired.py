"""Timing two loops against each other on a shared machine: interleaved blocks, one ratio per pair.

Two loops timed one after the other meet different loads (another job starts, the CPU clocks down),
so their ratio says as much about the machine's minute as about the loops: two runs of the same
comparison a minute apart gave 0.72 and 1.39. Here short blocks of A and B alternate, in the order
A B, B A, A B, ... (flipped every pair, so a load that rises or falls steadily favours neither), each
pair gives one ratio, and the report is the median ratio with its interquartile range and the
number of pairs. A load that hits one block spoils one pair, not the comparison.

Used by ``bench_world.py``, ``bench_deploy.py`` and ``bench_viz.py``.
"""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


def block_seconds(fn: Callable[[], object], calls: int) -> float:
    """Seconds per call of ``fn`` over one block of ``calls`` calls (garbage collection held off)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        return (time.perf_counter() - t0) / calls
    finally:
        if enabled:
            gc.enable()


def quartiles(values: list[float]) -> tuple[float, float, float]:
    """25th, 50th and 75th percentiles (linear interpolation; a single value is all three)."""
    if len(values) == 1:
        return values[0], values[0], values[0]
    q1, q2, q3 = statistics.quantiles(values, n=4, method="inclusive")
    return q1, q2, q3


@dataclass
class Paired:
    """Per pair, seconds per call of A and of B; ``ratios`` are B / A."""

    a: list[float] = field(default_factory=list)
    b: list[float] = field(default_factory=list)

    @property
    def ratios(self) -> list[float]:
        return [tb / ta for ta, tb in zip(self.a, self.b, strict=True)]

    def ratio_summary(self, digits: int = 3) -> dict[str, Any]:
        """The median ratio B / A, its interquartile range and range, and the number of pairs."""
        r = self.ratios
        q1, q2, q3 = quartiles(r)
        return {"median": round(q2, digits), "iqr": [round(q1, digits), round(q3, digits)],
                "min": round(min(r), digits), "max": round(max(r), digits), "pairs": len(r)}

    def median_ms(self, which: str, digits: int = 3) -> float:
        """The median over blocks of ``which`` ("a" or "b"), in ms per call."""
        return round(1e3 * statistics.median(self.a if which == "a" else self.b), digits)


def interleaved(a: Callable[[], object], b: Callable[[], object], pairs: int, block: int,
                warmup: int = 3) -> Paired:
    """Time ``pairs`` pairs of blocks of ``block`` calls each of ``a`` and ``b``, alternating
    A B, B A, A B, ... after ``warmup`` calls of each."""
    for _ in range(warmup):
        a()
        b()
    out = Paired()
    for i in range(pairs):
        if i % 2 == 0:
            out.a.append(block_seconds(a, block))
            out.b.append(block_seconds(b, block))
        else:
            out.b.append(block_seconds(b, block))
            out.a.append(block_seconds(a, block))
    return out


def describe(name: str, summary: dict[str, Any]) -> str:
    """One line for the terminal: ``name: 0.91 (IQR 0.88-0.94, range 0.80-1.02, 40 pairs)``."""
    lo, hi = summary["iqr"]
    return (f"{name}: {summary['median']} (IQR {lo}-{hi}, range {summary['min']}-{summary['max']}, "
            f"{summary['pairs']} pairs)")
