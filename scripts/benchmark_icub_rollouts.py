"""Cost of iCub rollouts for policy search, with 200 PandaReach-v3 steps measured beside it.

One rollout is a whole 200-step episode of the sequencing task (IK loop plus the KL cost,
:mod:`spil.envs.icub.task`). Measured in alternating rounds (median over ``--repeats``):

* ``panda_200_steps_s``: 200 ``step`` calls of panda-gym's ``PandaReach-v3`` (random actions,
  resets excluded), the reference of the target;
* ``reference_rollout_s``: ``rollout_cost(theta)``, the per-step Python loop;
* ``numpy_batch_{L}_per_rollout_s``: ``rollout_costs`` on the numpy path for ``L`` rollouts,
  divided by ``L``;
* ``compiled_single_rollout_s`` / ``compiled_batch_{L}_per_rollout_s``: the compiled loops
  (numba) for one theta (what the runner's per-theta call costs) and for ``L`` at once;
* ``compiled_10000_rollouts_s``: 10,000 rollouts in batches of ``L = 5`` (the PI^BB
  population), measured once.

Ratios: ``ratio_single_rollout_vs_panda_200_steps = panda_200_steps_s /
compiled_single_rollout_s`` (target >= 20) and ``speedup_compiled_vs_reference``.
Targets: ``compiled_10000_rollouts_s <= 60``. Thetas are drawn with standard deviation 0.5
(actions partly saturated). ``OPENBLAS_NUM_THREADS=1`` (``_bench``).

Usage::

    python scripts/benchmark_icub_rollouts.py [--json PATH] [--repeats R]

The figures are printed; the JSON is written only to ``--json PATH`` (the committed run:
``--json results/benchmark_icub_rollouts.json``).
"""

from __future__ import annotations

import argparse
import statistics
import time

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from spil.envs.icub.task import _use_compiled, cached_task
from spil.io import save_json


def _panda_steps(env, n: int) -> float:
    total = 0.0
    for _ in range(n):
        action = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        total += time.perf_counter() - t0
        if terminated or truncated:
            env.reset()
    return total


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--json", default=None, help="write the results JSON here (none if omitted)"
    )
    parser.add_argument("--repeats", type=int, default=7, help="alternating rounds")
    parser.add_argument("--no-panda", action="store_true", help="skip PandaReach-v3")
    args = parser.parse_args(argv)

    task = cached_task()
    rng = np.random.default_rng(0)
    thetas = rng.normal(scale=0.5, size=(100, task.n_parameters))
    compiled = _use_compiled(None)
    if compiled:
        task.rollout_costs(thetas[:1])  # compile (or load numba's cache) outside the timings
    env = None
    if not args.no_panda:
        import gymnasium as gym
        import panda_gym  # noqa: F401  (bench-only dependency: registers PandaReach-v3)

        from spil.envs.core.sim import silenced_c_output

        with silenced_c_output():
            env = gym.make("PandaReach-v3")
        env.action_space.seed(0)
        env.reset(seed=0)

    def per_rollout(fn, n):
        t0 = time.perf_counter()
        fn()
        return (time.perf_counter() - t0) / n

    series: dict[str, list[float]] = {}
    for r in range(args.repeats):
        row = {
            "reference_rollout_s": per_rollout(lambda r=r: task.rollout_cost(thetas[r]), 1),
            "numpy_batch_5_per_rollout_s": per_rollout(
                lambda: task.rollout_costs(thetas[:5], compiled=False), 5
            ),
            "numpy_batch_100_per_rollout_s": per_rollout(
                lambda: task.rollout_costs(thetas, compiled=False), 100
            ),
        }
        if compiled:
            row["compiled_single_rollout_s"] = per_rollout(
                lambda r=r: task.rollout_costs(thetas[r : r + 1]), 1
            )
            row["compiled_batch_5_per_rollout_s"] = per_rollout(
                lambda: task.rollout_costs(thetas[:5]), 5
            )
            row["compiled_batch_100_per_rollout_s"] = per_rollout(
                lambda: task.rollout_costs(thetas), 100
            )
        if env is not None:
            row["panda_200_steps_s"] = _panda_steps(env, 200)
        for k, v in row.items():
            series.setdefault(k, []).append(v)
        print(f"round {r + 1}/{args.repeats}: " + ", ".join(f"{k} {v:.2e}" for k, v in row.items()))
    out: dict = {k: statistics.median(v) for k, v in series.items()}
    out["compiled"] = compiled
    ref = out["reference_rollout_s"]
    fastest = out.get("compiled_single_rollout_s", out["numpy_batch_5_per_rollout_s"])
    out["speedup_compiled_vs_reference"] = ref / fastest if compiled else None
    if compiled:
        big = rng.normal(scale=0.5, size=(10_000, task.n_parameters))
        t0 = time.perf_counter()
        for start in range(0, len(big), 5):
            task.rollout_costs(big[start : start + 5])
        out["compiled_10000_rollouts_s"] = time.perf_counter() - t0
        out["target_10000_rollouts_s"] = 60.0
    if env is not None:
        out["ratio_single_rollout_vs_panda_200_steps"] = out["panda_200_steps_s"] / fastest
        out["target_ratio_vs_panda_200_steps"] = 20.0
        env.close()
    out["machine"] = _bench.machine_notes()
    out["T"] = int(task.n_steps)
    for k, v in out.items():
        print(f"{k:45s} {v}")
    if args.json:
        save_json(args.json, out)  # makes the parent folders
    return out


if __name__ == "__main__":
    main()
