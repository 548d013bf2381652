"""Shared helpers for the benchmark scripts: BLAS pinning, timing, environment notes.

Import this module *before* numpy in a benchmark script so that the BLAS thread pins take
effect (on a 2-core machine thread oversubscription makes timings swing by 10x).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402


def median_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median wall-clock seconds of ``fn()`` over ``repeats`` runs (after ``warmup`` runs)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def median_cpu_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median CPU seconds of this process (``time.process_time``) over ``repeats`` runs of
    ``fn()``: unlike wall time it does not count the time other processes hold the cores,
    so it is the steadier figure on a loaded machine."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        times.append(time.process_time() - start)
    return statistics.median(times)


def machine_notes() -> dict:
    """What the timings were measured on."""
    return {
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "timing": "median of repeats, time.perf_counter",
    }
