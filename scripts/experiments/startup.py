"""Start-up cost: a fresh Python process to its first ``step``, against panda-gym's PandaReach.

Each case is a new interpreter that imports Gymnasium and the package, makes the env,
resets it and takes one step (what every vector-env worker, sweep job and test process
pays before its first transition; the compiled tick kernels load at the first step). The
cases run interleaved, ``--repeats`` rounds, and we report the median wall-clock seconds
and the median CPU seconds (user + system of the child: less sensitive to a loaded
machine), and their ratios to PandaReach-v3 in the same run. The KUKA ids are timed with a
warm reference cache and a warm numba cache (the usual case after a machine's first run,
both in folders of this run); ``kuka_polishing_cold_cache`` with an empty
``SPIL_CACHE_DIR`` (the sphere GMM is fitted) and ``kuka_polishing_cold_numba`` with an
empty ``NUMBA_CACHE_DIR`` (every kernel is compiled: the first process of an
installation), in ``--cold-repeats`` of the rounds. ``imports`` lists the slowest
top-level imports of a polishing process from ``python -X importtime``.

The experiment is :func:`run` (a :class:`Config` -> a dict); the command line is
``scripts/benchmark_startup.py``::

    python scripts/benchmark_startup.py [--repeats 5] [--cold-repeats 2] [--json PATH]
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

import _bench

SPIL_CASE = (
    "import gymnasium as gym, spil.envs; env = gym.make({env_id!r}); env.reset(seed=0);"
    "env.step(env.action_space.sample()); env.close()"
)
PANDA_CASE = (
    "import gymnasium as gym, panda_gym; env = gym.make('PandaReach-v3'); env.reset(seed=0);"
    "env.step(env.action_space.sample()); env.close()"
)


def run_case(code: str, env: dict) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of one fresh interpreter running ``code``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def slowest_imports(code: str, env: dict, top: int = 8) -> list[dict]:
    """The ``top`` top-level imports with the largest cumulative time (``-X importtime``)."""
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", code],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    rows = []
    for line in out.stderr.splitlines():
        parts = line.removeprefix("import time:").split("|")
        if not line.startswith("import time:") or len(parts) != 3:
            continue
        try:
            cumulative_us = int(parts[1])
        except ValueError:  # the header line
            continue
        name = parts[2]
        if name.startswith("   "):  # nested imports are indented by two more spaces
            continue
        rows.append({"module": name.strip(), "cumulative_s": cumulative_us / 1e6})
    rows.sort(key=lambda r: -r["cumulative_s"])
    return rows[:top]


@dataclass(frozen=True)
class Config:
    """``repeats``: interleaved rounds (median); ``cold_repeats``: how many of them also
    run the cold numba cache case (each compiles every kernel, tens of seconds)."""

    repeats: int = 5
    cold_repeats: int = 2

    def __post_init__(self) -> None:
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats must be an int >= 1, got {self.repeats!r}")
        if not isinstance(self.cold_repeats, int) or not 0 <= self.cold_repeats <= self.repeats:
            raise ValueError(
                f"cold_repeats must be an int in [0, repeats], got {self.cold_repeats!r}"
            )


def run(config: Config) -> dict:
    """``{"startup", "polishing_imports", "settings"}`` (the module docstring)."""
    base = dict(os.environ)
    with tempfile.TemporaryDirectory(prefix="spil-startup-") as tmp:
        warm = {
            **base,
            "SPIL_CACHE_DIR": os.path.join(tmp, "warm"),
            "NUMBA_CACHE_DIR": os.path.join(tmp, "numba-warm"),
        }
        polishing = SPIL_CASE.format(env_id="spil/KukaPolishing-v0")
        writing = SPIL_CASE.format(env_id="spil/KukaWriting-v0")
        run_case(polishing, warm)  # fills the warm caches
        run_case(writing, warm)
        # (code, environment; a key of `fresh` is a folder made empty for every run)
        cases: dict[str, tuple[str, dict, str | None]] = {
            "panda_reach": (PANDA_CASE, base, None),
            "kuka_polishing": (polishing, warm, None),
            "kuka_writing": (writing, warm, None),
            "kuka_polishing_cold_cache": (polishing, warm, "SPIL_CACHE_DIR"),
            "kuka_polishing_cold_numba": (polishing, warm, "NUMBA_CACHE_DIR"),
        }
        samples: dict[str, list] = {name: [] for name in cases}
        for round_ in range(config.repeats):
            for name, (code, env, fresh) in cases.items():
                if fresh == "NUMBA_CACHE_DIR" and round_ >= config.cold_repeats:
                    continue
                if fresh is not None:
                    env = {**env, fresh: os.path.join(tmp, f"{name}{round_}")}
                samples[name].append(run_case(code, env))
        imports = slowest_imports(polishing, warm)

    result = {}
    for name, runs in samples.items():
        if runs:
            result[name] = {
                "wall_s": statistics.median(w for w, _ in runs),
                "cpu_s": statistics.median(c for _, c in runs),
                "runs": len(runs),
            }
    ref = result["panda_reach"]
    for entry in result.values():
        entry["wall_vs_panda_reach"] = entry["wall_s"] / ref["wall_s"]
        entry["cpu_vs_panda_reach"] = entry["cpu_s"] / ref["cpu_s"]
    return {
        "startup": result,
        "until": "the first step",
        "polishing_imports": imports,
        "settings": {
            "repeats": config.repeats,
            "cold_repeats": config.cold_repeats,
            **_bench.machine_notes(),
        },
    }


def plot(result: dict, out) -> list:
    """No figure: the benchmark is a table of ratios."""
    return []


def report(result: dict) -> str:
    return "\n".join(
        f"{name:27s} wall {r['wall_s']:.2f} s ({r['wall_vs_panda_reach']:.2f}x PandaReach)"
        f"  cpu {r['cpu_s']:.2f} s ({r['cpu_vs_panda_reach']:.2f}x)"
        for name, r in result["startup"].items()
    )
