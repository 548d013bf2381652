"""Timing of ``spil/ICubSequencing-v0`` for ``scripts/benchmark_envs.py`` (a benchmark, so it
lives in ``scripts/``, not in the library).

Measures (median of repeats, ``time.perf_counter``, one BLAS thread by ``_bench``):

* ``icub_episode_s`` (and ``icub_episode_min_s``, the fastest repeat, a guide to the
  figure on an idle machine): one full episode (reset + T steps) through the Gymnasium API with the
  open-loop basis policy at a random ``Theta`` (target <= 0.050 s at 10 Hz, T = 200);
* ``icub_rollout_cost_s``: ``J_KL(Theta)`` by the numpy-only rollout (what policy search calls);
* ``icub_reset_s``, ``icub_steps_per_s``, ``icub_make_s`` (construction incl. the iCub load);
* the peer: the same rollout with pybullet's own kinematics (``getLinkState`` +
  ``calculateJacobian`` per evaluation) in place of the numpy chain,
  ``icub_pybullet_kinematics_rollout_s`` and the ratio ``icub_speedup_vs_pybullet_kinematics``;
* ``icub_max_cartesian_error_m`` over the timed episodes (target < 1e-3 m).
"""

from __future__ import annotations

import statistics
import time

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from spil.io import save_json

_median_time = _bench.median_time


def benchmark_icub(repeats: int = 7, seed: int = 0) -> dict:
    """Run the measurements listed in the module docstring and return them as a dict."""
    import gymnasium

    import spil.envs  # noqa: F401  (registers the ids)
    from spil.envs.icub.robot import PybulletHandKinematics
    from spil.envs.icub.task import SequencingTask

    start = time.perf_counter()
    env = gymnasium.make("spil/ICubSequencing-v0")
    make_s = time.perf_counter() - start
    unwrapped = env.unwrapped
    rng = np.random.default_rng(seed)
    theta = rng.normal(scale=0.1, size=unwrapped.n_parameters)
    actions = unwrapped.parameter_actions(theta)
    errors = []

    def episode():
        env.reset(seed=seed)
        worst = 0.0
        for a in actions:
            _, _, _, _, info = env.step(a)
            worst = max(worst, info["cartesian_error"])
        errors.append(worst)

    episode_times = _bench.repeat_times(episode, repeats)
    episode_s = statistics.median(episode_times)
    reset_s = _median_time(lambda: env.reset(seed=seed), repeats)
    task = unwrapped.task
    rollout_s = _median_time(lambda: task.rollout_cost(theta), repeats)

    peer_task = SequencingTask()
    peer_task.kinematics = PybulletHandKinematics(unwrapped.robot)
    peer_task.ik.kinematics = peer_task.kinematics
    peer_s = _median_time(lambda: peer_task.rollout_cost(theta), max(3, repeats // 2))
    peer_cost = peer_task.rollout_cost(theta)
    ours_cost = task.rollout_cost(theta)
    env.close()
    return {
        "icub_T": int(unwrapped.n_steps),
        "icub_make_s": make_s,
        "icub_episode_s": episode_s,
        "icub_episode_min_s": min(episode_times),
        "icub_reset_s": reset_s,
        "icub_steps_per_s": unwrapped.n_steps / episode_s,
        "icub_rollout_cost_s": rollout_s,
        "icub_pybullet_kinematics_rollout_s": peer_s,
        "icub_speedup_vs_pybullet_kinematics": peer_s / rollout_s,
        "icub_pybullet_kinematics_cost_abs_diff": abs(peer_cost - ours_cost),
        "icub_max_cartesian_error_m": max(errors),
        "icub_episode_target_s": 0.050,
    }


def main(argv: list[str] | None = None) -> dict:
    """``python scripts/benchmark_icub_episode.py [--json PATH] [--repeats N]``."""
    import argparse
    import json

    parser = argparse.ArgumentParser(description="Time spil/ICubSequencing-v0.")
    parser.add_argument("--json", default=None, help="write the results here")
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats (median)")
    args = parser.parse_args(argv)
    result = benchmark_icub(repeats=args.repeats)
    print(json.dumps(result, indent=2))
    if args.json:
        save_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
