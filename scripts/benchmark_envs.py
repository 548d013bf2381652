"""Throughput of the spil environments, with panda-gym's PandaReach-v3 measured beside them.

For every registered id (``spil.envs.ENV_IDS``) and for ``PandaReach-v3`` (panda-gym 3.0.7, a
bench-only dependency imported here only), all through ``gymnasium.make`` with the
default wrappers:

* ``steps_per_s``: env steps per second with uniformly random actions, timing only the
  ``step`` calls (resets on truncation/termination are excluded and timed separately);
* ``steps_per_s_incl_resets``: the same loop including its resets;
* ``reset_s``: median ``reset()`` time; for the KUKA ids also ``reset_via_points_s``, a
  reset that adapts the prior to two via-points (estimator refit + phase-grid evaluation);
* ``make_s``: construction time (one measurement; includes the first GMR fit).

Rounds alternate between the environments so that load changes on a shared machine hit
all of them alike; each figure is the median over ``--repeats`` rounds of ``--steps``
steps. The comparison is ``ratio_vs_panda_reach[id] = steps_per_s[id] /
steps_per_s[PandaReach-v3]`` (target >= 2 for the KUKA ids). ``OPENBLAS_NUM_THREADS=1``
is set before numpy loads (``_bench``).

Per-id benchmark functions live in :data:`BENCHMARKS`; an id without an entry gets
:func:`benchmark_generic`. Add an entry there to measure an environment differently
(for instance the iCub's rollout-cost timings).

Usage::

    python scripts/benchmark_envs.py [--json PATH] [--steps N] [--repeats R] [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import gymnasium as gym
import numpy as np

import spil.envs
from spil.imitation.io import save_json

PANDA_ID = "PandaReach-v3"


class _Runner:
    """One environment under benchmark: keeps it alive across rounds."""

    def __init__(self, env_id: str, make: Callable[[], gym.Env], seed: int) -> None:
        self.env_id = env_id
        start = time.perf_counter()
        self.env = make()
        self.make_s = time.perf_counter() - start
        self.env.action_space.seed(seed)
        self.env.reset(seed=seed)
        self.rates, self.rates_incl, self.resets = [], [], []

    def round(self, n_steps: int) -> None:
        env = self.env
        step_time = 0.0
        start_all = time.perf_counter()
        for _ in range(n_steps):
            action = env.action_space.sample()
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            step_time += time.perf_counter() - t0
            if terminated or truncated:
                t0 = time.perf_counter()
                env.reset()
                self.resets.append(time.perf_counter() - t0)
        total = time.perf_counter() - start_all
        self.rates.append(n_steps / step_time)
        self.rates_incl.append(n_steps / total)
        t0 = time.perf_counter()
        env.reset()
        self.resets.append(time.perf_counter() - t0)

    def summary(self) -> dict:
        return {
            "steps_per_s": statistics.median(self.rates),
            "steps_per_s_incl_resets": statistics.median(self.rates_incl),
            "reset_s": statistics.median(self.resets),
            "make_s": self.make_s,
        }

    def close(self) -> None:
        self.env.close()


def benchmark_generic(env_id: str, runner: _Runner) -> dict:
    """Extra figures for an id without a dedicated benchmark: none."""
    return {}


def benchmark_kuka(env_id: str, runner: _Runner, repeats: int = 7) -> dict:
    """Reset time with two via-points (prior adaptation at reset)."""
    env = runner.env
    track = env.unwrapped.track
    n = len(track.times) - 1
    via = [
        (track.times[int(0.3 * n)], track.means[int(0.3 * n)] + np.array([0.0, 0.01, 0.0])),
        (track.times[int(0.7 * n)], track.means[int(0.7 * n)] + np.array([0.01, 0.0, 0.0])),
    ]
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        env.reset(options={"via_points": via})
        times.append(time.perf_counter() - t0)
    env.reset()
    return {"reset_via_points_s": statistics.median(times[1:])}


def benchmark_icub_episode(env_id: str, runner: _Runner) -> dict:
    """Whole-episode timings of the iCub sequencing env (``scripts/benchmark_icub_episode.py``)."""
    from benchmark_icub_episode import benchmark_icub

    return benchmark_icub()


# Per-id extra benchmarks: id -> callable(env_id, runner) -> dict of additional figures.
BENCHMARKS: dict[str, Callable[[str, _Runner], dict]] = {
    "spil/KukaWriting-v0": benchmark_kuka,
    "spil/KukaPolishing-v0": benchmark_kuka,
    "spil/ICubSequencing-v0": benchmark_icub_episode,
}


def _make_panda() -> gym.Env:
    import panda_gym  # noqa: F401  (bench-only dependency: registers PandaReach-v3)

    from spil.envs.core.sim import silenced_c_output

    with silenced_c_output():  # panda-gym's client prints its argv from C
        return gym.make(PANDA_ID)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", default="results/benchmark_envs.json")
    parser.add_argument("--steps", type=int, default=2000, help="steps per round")
    parser.add_argument("--repeats", type=int, default=5, help="rounds")
    parser.add_argument("--ids", default="", help="comma-separated subset of the spil ids")
    parser.add_argument("--no-panda", action="store_true", help="skip PandaReach-v3")
    parser.add_argument("--quick", action="store_true", help="300 steps x 3 rounds")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.quick:
        args.steps, args.repeats = 300, 3
    ids = [i for i in args.ids.split(",") if i] or list(spil.envs.ENV_IDS)
    unknown = set(ids) - set(spil.envs.ENV_IDS)
    if unknown:
        parser.error(f"unknown ids {sorted(unknown)}; registered: {spil.envs.ENV_IDS}")

    runners = [_Runner(i, lambda i=i: gym.make(i), args.seed) for i in ids]
    if not args.no_panda:
        runners.append(_Runner(PANDA_ID, _make_panda, args.seed))
    try:
        for r in range(args.repeats):
            for runner in runners:
                runner.round(args.steps)
            print(
                f"round {r + 1}/{args.repeats}: "
                + ", ".join(f"{x.env_id} {x.rates[-1]:.0f}/s" for x in runners),
                flush=True,
            )
        results = {}
        for runner in runners:
            entry = runner.summary()
            extra = BENCHMARKS.get(runner.env_id, benchmark_generic)
            if runner.env_id != PANDA_ID:
                entry.update(extra(runner.env_id, runner))
            results[runner.env_id] = entry
    finally:
        for runner in runners:
            runner.close()

    out = {
        "envs": {k: v for k, v in results.items() if k != PANDA_ID},
        "steps_per_round": args.steps,
        "rounds": args.repeats,
        "machine": _bench.machine_notes(),
        "note": (
            "steps_per_s times step() calls only, random actions, gymnasium.make wrappers; "
            "median over alternating rounds"
        ),
    }
    if PANDA_ID in results:
        panda = results[PANDA_ID]
        out[PANDA_ID] = panda
        out["ratio_vs_panda_reach"] = {
            k: v["steps_per_s"] / panda["steps_per_s"] for k, v in out["envs"].items()
        }
        kuka = [v for k, v in out["ratio_vs_panda_reach"].items() if "Kuka" in k]
        if kuka:
            out["min_kuka_ratio_vs_panda_reach"] = min(kuka)
    for k, v in results.items():
        ratio = out.get("ratio_vs_panda_reach", {}).get(k)
        tail = f"  ({ratio:.2f}x PandaReach-v3)" if ratio is not None else ""
        print(f"{k:28s} {v['steps_per_s']:8.0f} steps/s   reset {1e3 * v['reset_s']:6.2f} ms{tail}")
    if args.json:
        save_json(args.json, out)  # makes the parent folders
    return out


if __name__ == "__main__":
    main()
