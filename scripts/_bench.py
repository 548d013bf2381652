"""The one bootstrap of the scripts in ``scripts/``: BLAS pinning, import path, timing,
``key=value`` option parsing, and writing results (JSON only to ``--json``, figures only
to ``--out``).

Import this module *before* numpy in every script (``import _bench``) so that the BLAS
thread pins take effect (on a 2-core machine thread oversubscription makes timings swing by
10x). Importing it also puts ``scripts/`` on ``sys.path``, so a script loaded by file path
(tests, ``reproduce.py``) can import its sibling modules and the ``experiments`` package.
"""

from __future__ import annotations

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
# JAX (scripts/benchmark_sbx.py): the CPU backend on one thread, like BLAS
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
)

import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Mapping  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

SCRIPTS = Path(__file__).resolve().parent
if str(SCRIPTS) not in sys.path:
    sys.path.insert(0, str(SCRIPTS))


def repeat_times(
    fn: Callable[[], object],
    repeats: int = 5,
    warmup: int = 1,
    clock: Callable[[], float] = time.perf_counter,
) -> list[float]:
    """Seconds of ``clock`` (default wall clock) each of ``repeats`` runs of ``fn()`` took
    (after ``warmup`` runs)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = clock()
        fn()
        times.append(clock() - start)
    return times


def median_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median wall-clock seconds of ``fn()`` over ``repeats`` runs (after ``warmup`` runs)."""
    return statistics.median(repeat_times(fn, repeats, warmup))


def median_cpu_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median CPU seconds of this process (``time.process_time``) over ``repeats`` runs of
    ``fn()``: unlike wall time it does not count the time other processes hold the cores,
    so it is the steadier figure on a loaded machine."""
    return statistics.median(repeat_times(fn, repeats, warmup, clock=time.process_time))


def check_counts(config: object, *names: str) -> None:
    """Raise ValueError unless every field ``names`` of ``config`` (an experiment's Config)
    is an int >= 1 (a bool is refused); the message names the field."""
    for name in names:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")


def machine_notes() -> dict:
    """What the timings were measured on."""
    return {
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "timing": "median of repeats, time.perf_counter",
    }


def parse_kwargs(text: str) -> dict[str, Any]:
    """``"a=1,b=0.5,c=x,d=True"`` -> ``{"a": 1, "b": 0.5, "c": "x", "d": True}``.

    A value with a ``.`` or an ``e`` is read as a float, other numbers as ints, ``True`` /
    ``False`` as booleans, anything else stays a string; empty items are skipped. An item
    without ``=`` is an error naming it (it used to become the empty string).
    """
    out: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"option {item!r} is not of the form key=value (in {text!r})")
        value = value.strip()
        if value in ("True", "False"):
            out[key] = value == "True"
            continue
        try:
            out[key] = float(value) if any(c in value for c in ".e") else int(value)
        except ValueError:
            out[key] = value
    return out


def json_part(result: Mapping[str, Any]) -> dict[str, Any]:
    """``result`` without its in-memory entries (top-level keys starting with ``_``: arrays
    and models an experiment hands to its ``plot``, never written)."""
    return {k: v for k, v in result.items() if not str(k).startswith("_")}


def write_json(path: str | os.PathLike | None, result: Mapping[str, Any]) -> Path | None:
    """Write :func:`json_part` of ``result`` to ``path`` (atomic, with the format version,
    parent folders made); nothing when ``path`` is ``None``. Returns the path written."""
    if path is None:
        return None
    from spil.io import save_json

    return save_json(path, json_part(result))


def run_experiment(
    parser: Any,
    experiment: Any,
    config: Mapping[str, Any],
    json_path: str | os.PathLike | None,
    out: str | os.PathLike | None,
    report: Callable[[dict], str] | None = None,
) -> dict:
    """The command line of an experiment of ``scripts/experiments/``, after parsing.

    Builds ``experiment.Config(**config)`` (a bad setting becomes ``parser.error`` naming
    it), runs it, writes the JSON to ``json_path`` only and the figures to ``out`` only
    (``experiment.plot``), prints ``report(result)`` (default ``experiment.report``) and
    returns the JSON part of the result.
    """
    try:
        settings = experiment.Config(**config)
    except ValueError as exc:
        parser.error(str(exc))
    result = experiment.run(settings)
    write_json(json_path, result)
    if out is not None:
        experiment.plot(result, out)
    print((report or experiment.report)(result))
    return json_part(result)


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (scripts never open windows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_plot(fig, path: str | os.PathLike, dpi: int = 100, **savefig_kwargs: Any) -> Path:
    """Save ``fig`` atomically to ``path`` (parent folders made) and close it."""
    from spil.io import save_figure

    try:
        return save_figure(fig, path, dpi=dpi, **savefig_kwargs)
    finally:
        pyplot().close(fig)
