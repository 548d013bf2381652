"""Joint limits on the hard levels of the surface families: 10^5 held box-edge steps each.

For every hard level of the surface pose and hidden surface families (their ``...Dense-v0``
ids with ``difficulty="hard"``, the registered defaults otherwise: 20 Hz, 1 m/s of residual
per unit action, 12 physics ticks a step), episodes cycle through held box-edge actions
(one of the 8 sign patterns of ``a in {-1, 1}^3`` per episode, held for the whole
episode, the patterns drawn from a seeded generator) for ``--steps`` steps; at every
step the joint positions are read straight from pybullet and the smallest distance to a
URDF limit is kept. ``info["joint_limit_guard_saturated"]`` (the guard needed more than
the effort limits) is counted, not asserted away. ``tests/test_envs_families_surface.py``
reads the committed JSON (``worst_margin >= 0`` over ``>= 10^5`` steps per level).

Example::

    python scripts/family_joint_limits.py --json results/family_joint_limits.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import _bench  # noqa: F401  (one BLAS thread, before numpy)
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from _runs import int_at_least  # noqa: E402

IDS = (
    "spil/KukaWritingPoseDense-v0",
    "spil/KukaPolishingPoseDense-v0",
    "spil/KukaWritingHiddenDense-v0",
    "spil/KukaPolishingHiddenDense-v0",
)


def held_rollout(env_id: str, n_steps: int, seed: int) -> dict:
    """``n_steps`` held box-edge steps on the hard level of ``env_id``: the worst margin."""
    env: Any = gym.make(env_id, difficulty="hard").unwrapped
    rng = np.random.default_rng(seed)
    worst, steps, episodes, saturated = np.inf, 0, 0, 0
    c, robot = env.sim.client, env.robot
    lower, upper = robot.limits.lower, robot.limits.upper
    start = time.perf_counter()
    try:
        while steps < n_steps:
            env.reset(seed=seed + episodes)
            held = rng.choice([-1.0, 1.0], size=env.action_space.shape)
            done = False
            while not done and steps < n_steps:
                *_, truncated, info = env.step(held)
                done = truncated
                q = np.array([s[0] for s in c.getJointStates(robot.body, robot.joint_indices)])
                worst = min(worst, float(np.min(np.minimum(q - lower, upper - q))))
                saturated += bool(info["joint_limit_guard_saturated"])
                steps += 1
            episodes += 1
    finally:
        env.close()
    return {
        "env_id": env_id,
        "level": "hard",
        "steps": steps,
        "episodes": episodes,
        "worst_margin": worst,
        "saturated_steps": saturated,
        "wall_s": time.perf_counter() - start,
    }


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--steps", type=int_at_least(1), default=100_000, help="steps per level")
    p.add_argument("--ids", default=",".join(IDS), help="comma-separated family ids")
    p.add_argument("--seed", type=int, default=40_000)
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    args = p.parse_args(argv)
    import spil.envs  # noqa: F401  (registers the ids)

    ids = [i for i in args.ids.split(",") if i]
    unknown = sorted(set(ids) - set(IDS))
    if unknown:
        p.error(f"--ids: {unknown} are not among {list(IDS)}")
    out: dict = {"seed": args.seed, "levels": {}}
    if args.json is not None and args.json.is_file():  # the other levels' records are kept
        from spil.io import load_json

        out["levels"] = load_json(args.json).get("levels", {})
    for env_id in ids:
        record = held_rollout(env_id, args.steps, args.seed)
        out["levels"][f"{env_id}:hard"] = record
        print(
            f"{env_id} hard: {record['steps']} steps, worst margin {record['worst_margin']:.4f} "
            f"rad, {record['saturated_steps']} saturated steps ({record['wall_s']:.0f} s)",
            flush=True,
        )
        if args.json is not None:  # after every level: a long run keeps what it measured
            from spil.io import save_json

            save_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
