"""Start-up cost: a fresh Python process to a reset environment, against panda-gym's PandaReach.

Each case is a new interpreter that imports Gymnasium and the package, makes the env and
resets it once (what every vector-env worker, sweep job and test process pays). The cases
run interleaved, ``--repeats`` rounds, and we report the median wall-clock seconds and the
median CPU seconds (user + system of the child: less sensitive to a loaded machine), and
their ratios to PandaReach-v3 in the same run. ``KukaPolishing`` is timed with a warm
reference cache (the usual case after a machine's first run) and with a cold one (an empty
``SPIL_CACHE_DIR``, so the sphere GMM is fitted). ``imports`` lists the slowest top-level
imports of a polishing process from ``python -X importtime``.

The experiment is :func:`run` (a :class:`Config` -> a dict); the command line is
``scripts/benchmark_startup.py``::

    python scripts/benchmark_startup.py [--repeats 5] [--json PATH]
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
    "import gymnasium as gym, spil.envs; env = gym.make({env_id!r}); env.reset(seed=0); env.close()"
)
PANDA_CASE = (
    "import gymnasium as gym, panda_gym; env = gym.make('PandaReach-v3'); env.reset(seed=0);"
    "env.close()"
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
    """``repeats``: interleaved rounds (median)."""

    repeats: int = 5

    def __post_init__(self) -> None:
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats must be an int >= 1, got {self.repeats!r}")


def run(config: Config) -> dict:
    """``{"startup", "polishing_imports", "settings"}`` (the module docstring)."""
    base = dict(os.environ)
    with tempfile.TemporaryDirectory(prefix="spil-startup-") as tmp:
        warm = {**base, "SPIL_CACHE_DIR": os.path.join(tmp, "warm")}
        polishing = SPIL_CASE.format(env_id="spil/KukaPolishing-v0")
        writing = SPIL_CASE.format(env_id="spil/KukaWriting-v0")
        run_case(polishing, warm)  # fills the warm cache
        run_case(writing, warm)
        cases = {
            "panda_reach": (PANDA_CASE, base),
            "kuka_polishing": (polishing, warm),
            "kuka_writing": (writing, warm),
            "kuka_polishing_cold_cache": (polishing, None),
        }
        samples = {name: [] for name in cases}
        for round_ in range(config.repeats):
            for name, (code, env) in cases.items():
                if env is None:  # a new empty cache directory every round
                    env = {**base, "SPIL_CACHE_DIR": os.path.join(tmp, f"cold{round_}")}
                samples[name].append(run_case(code, env))
        imports = slowest_imports(polishing, warm)

    result = {}
    for name, runs in samples.items():
        result[name] = {
            "wall_s": statistics.median(w for w, _ in runs),
            "cpu_s": statistics.median(c for _, c in runs),
        }
    ref = result["panda_reach"]
    for name in cases:
        result[name]["wall_vs_panda_reach"] = result[name]["wall_s"] / ref["wall_s"]
        result[name]["cpu_vs_panda_reach"] = result[name]["cpu_s"] / ref["cpu_s"]
    return {
        "startup": result,
        "polishing_imports": imports,
        "settings": {"repeats": config.repeats, **_bench.machine_notes()},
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
