"""Vector envs against one plain env: env steps per second of ``spil.envs.make_vec``.

For each id (default ``spil/KukaWriting-v0``), interleaved rounds of:

* ``plain``: one ``gymnasium.make`` env in this process, ``--steps`` steps of random
  actions (drawn before the round), resetting when an episode ends;
* ``make_vec``: ``--workers`` worker processes x ``--per-worker`` envs
  (:func:`spil.envs.make_vec`), ``--steps / n`` vector steps (each steps all ``n`` envs;
  its episode ends reset inside the workers);
* ``subproc``: SB3's ``SubprocVecEnv`` with one process per env, ``--workers`` envs (the
  vector env a user would reach for), as many env steps.

Each figure is env steps per wall second (the median over ``--repeats`` rounds);
``speedup_vs_plain`` is the median over rounds of the paired ratio ``make_vec / plain``
(target >= 1.6 with 2 workers x 8 envs on 2 cores). ``cpu_overhead_vs_plain`` is the
CPU time per env step of the vector env (this process and its workers, from ``/proc``)
over the plain env's: on an idle machine the speedup is about ``workers`` over it. One BLAS
thread in every process
(``_bench``); on a shared machine the other processes' load hits the vector envs more
than the plain env (they need both cores), so the ratio is a lower bound of what an idle
machine gives.

Usage::

    python scripts/benchmark_vec.py [--json PATH] [--ids ID,...] [--workers 2]
        [--per-worker 8] [--steps 4000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from pathlib import Path
from typing import Any

import _bench
import gymnasium as gym
import numpy as np

import spil.envs
from spil.io import save_json


def cpu_s(pids: list[int]) -> float:
    """CPU seconds (user + system) used so far by the processes ``pids`` (from ``/proc``;
    ``nan`` where it is not there)."""
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return math.nan
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def plain_round(env: gym.Env, actions: np.ndarray) -> tuple[float, float]:
    """(env steps per second, CPU seconds per env step) of one env over ``actions``
    (resets included)."""
    c0, t0 = time.process_time(), time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return len(actions) / wall, cpu / len(actions)


def vec_round(vec, actions: np.ndarray, pids: list[int]) -> tuple[float, float]:
    """(env steps per second, CPU seconds per env step of this process and the workers
    ``pids``) of a vector env over ``actions`` (vector steps, ``(T, n, ...)``)."""
    c0, w0, t0 = time.process_time(), cpu_s(pids), time.perf_counter()
    for a in actions:
        vec.step(a)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0 + cpu_s(pids) - w0
    steps = actions.shape[0] * actions.shape[1]
    return steps / wall, cpu / steps


def benchmark(env_id: str, workers: int, per_worker: int, steps: int, repeats: int) -> dict:
    """The rounds of one id (module docstring)."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    n = workers * per_worker
    rng = np.random.default_rng(0)
    plain = gym.make(env_id)
    plain.reset(seed=0)
    space: Any = plain.action_space  # a Box (the KUKA ids')
    start = time.perf_counter()
    vec = spil.envs.make_vec(env_id, n, workers=workers, seed=0)
    vec.reset()
    start_s = time.perf_counter() - start
    subproc = SubprocVecEnv([lambda: gym.make(env_id) for _ in range(workers)])
    subproc.seed(0)
    subproc.reset()
    names = ("plain", "make_vec", "subproc")
    rates: dict[str, list[float]] = {k: [] for k in names}
    cpu: dict[str, list[float]] = {k: [] for k in names}
    subproc_pids = [int(p.pid) for p in subproc.processes]

    def draw(*shape: int) -> np.ndarray:
        return rng.uniform(space.low, space.high, (*shape, *space.shape)).astype(space.dtype)

    try:
        # a warm-up round: each worker loads the compiled kernels at its first step
        plain_round(plain, draw(10))
        vec_round(vec, draw(10, n), vec.pids)
        vec_round(subproc, draw(10, workers), subproc_pids)
        for _ in range(repeats):
            for name, (rate, per_step) in (
                ("plain", plain_round(plain, draw(steps))),
                ("make_vec", vec_round(vec, draw(max(1, steps // n), n), vec.pids)),
                (
                    "subproc",
                    vec_round(subproc, draw(max(1, steps // workers), workers), subproc_pids),
                ),
            ):
                rates[name].append(rate)
                cpu[name].append(per_step)
    finally:
        plain.close()
        vec.close()
        subproc.close()
    medians = {k: statistics.median(v) for k, v in rates.items()}
    return {
        "n_envs": n,
        "workers": workers,
        "env_steps_per_s": medians,
        "rounds": rates,
        # CPU seconds per env step, all processes of each (the machine's load moves it
        # less than the wall clock): the vector env's overhead over the plain env
        "cpu_s_per_env_step": {k: statistics.median(v) for k, v in cpu.items()},
        "cpu_overhead_vs_plain": statistics.median(
            v / p for v, p in zip(cpu["make_vec"], cpu["plain"], strict=True)
        ),
        "speedup_vs_plain": statistics.median(
            v / p for v, p in zip(rates["make_vec"], rates["plain"], strict=True)
        ),
        "subproc_speedup_vs_plain": statistics.median(
            v / p for v, p in zip(rates["subproc"], rates["plain"], strict=True)
        ),
        "make_vec_start_s": start_s,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--json", default=None, help="write the results here")
    parser.add_argument("--ids", default="spil/KukaWriting-v0", help="comma-separated ids")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--per-worker", type=int, default=8)
    parser.add_argument("--steps", type=int, default=4000, help="env steps per round")
    parser.add_argument("--repeats", type=int, default=5, help="rounds")
    args = parser.parse_args(argv)
    ids = [i for i in args.ids.split(",") if i]
    registered = set(spil.envs.ENV_IDS) | set(spil.envs.RL_ENV_IDS)
    if not ids or set(ids) - registered:
        parser.error(f"--ids must name registered ids, got {args.ids!r}")
    for name in ("workers", "per_worker", "steps", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    out = {
        "envs": {
            i: benchmark(i, args.workers, args.per_worker, args.steps, args.repeats) for i in ids
        },
        "steps_per_round": args.steps,
        "machine": _bench.machine_notes(),
    }
    for env_id, r in out["envs"].items():
        rates = r["env_steps_per_s"]
        print(
            f"{env_id}: plain {rates['plain']:.0f}, make_vec {r['workers']}x"
            f"{r['n_envs'] // r['workers']} {rates['make_vec']:.0f} "
            f"({r['speedup_vs_plain']:.2f}x), SubprocVecEnv {r['workers']} "
            f"{rates['subproc']:.0f} ({r['subproc_speedup_vs_plain']:.2f}x) env steps/s"
        )
    if args.json:
        save_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
