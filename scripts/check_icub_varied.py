"""The iCub sequencing family (``spil/ICubSequencingVariedDense-v0``): joint limits under
held box-edge actions, and the four no-learning references per level.

* ``limits``: on the hard level, ``--limits-steps`` steps (default 10^5, 500 episodes) of
  box-edge actions: each episode holds one sign vector of ``{-1, 1}^(3 + d)`` drawn from
  ``--seed`` for its 200 steps. Recorded: the smallest joint-limit margin (rad, > 0 means
  every joint stayed strictly inside its URDF limits), the largest hand error to its
  target (m) and the episodes whose hand left its target by more than 1 cm (the IK lost
  the path: the target near the edge of the workspace), the largest target offset as a
  fraction of the level's half width, and the episodes that raised.
* ``references``: ``--episodes`` episodes per level and reference (``prior``, ``random``,
  ``constant``, ``oracle``, :func:`spil.envs.families.reference_action`), reset seeds
  ``3_000_000 + k`` (disjoint from every training, tuning and evaluation seed of
  :mod:`spil.policy_search.rl_seeds`); success rate, mean return, median and largest
  ``J_KL``.

Example: ``python scripts/check_icub_varied.py --json results/icub_varied.json --out
results/icub`` (``--out``: two frames of the oracle on the hard level).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _bench  # noqa: F401  (BLAS pins, import path)
import gymnasium as gym
import numpy as np

import spil.envs  # noqa: F401
from spil.envs.families import REFERENCES, family_entries, reference_action
from spil.envs.icub.family import DENSE_ID, FAMILY

SEED_BASE = 3_000_000


def held_edges(steps: int, seed: int) -> dict:
    """``steps`` held box-edge steps on the hard level (whole episodes)."""
    env = gym.make(DENSE_ID, difficulty="hard")
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    episodes = max(1, steps // u.n_steps)
    margin, hand, offset, raised, lost = np.inf, 0.0, 0.0, 0, 0
    start = time.perf_counter()
    try:
        for k in range(episodes):
            action = rng.choice([-1.0, 1.0], size=shape).astype(np.float32)
            env.reset(seed=seed + k)
            worst = 0.0
            try:
                for _ in range(u.n_steps):
                    _, _, _, _, info = env.step(action)
                    margin = min(margin, info["joint_limit_margin"])
                    worst = max(worst, info["cartesian_error"])
                    offset = max(offset, float(np.abs(info["target_offset"]).max()))
            except FloatingPointError:
                raised += 1
            hand = max(hand, worst)
            lost += worst > 0.01
    finally:
        env.close()
    return {
        "level": "hard",
        "steps": episodes * u.n_steps,
        "episodes": episodes,
        "min_joint_limit_margin": margin,
        "max_cartesian_error": hand,
        "max_offset_fraction": offset / u.half_width,
        "episodes_raised": raised,
        "episodes_lost_tracking": lost,
        "seconds": time.perf_counter() - start,
    }


def references(episodes: int) -> dict:
    """The four references on every level of the family."""
    out = {}
    for entry in family_entries(FAMILY):
        env = entry.make()
        rates = {}
        try:
            for name in REFERENCES:
                success, returns, costs = [], [], []
                for k in range(episodes):
                    rng = np.random.default_rng([SEED_BASE, k])
                    obs, info = env.reset(seed=SEED_BASE + k)
                    ret, done = 0.0, False
                    while not done:
                        action = reference_action(env, name, obs, rng)
                        obs, r, terminated, truncated, info = env.step(action)
                        ret += float(r)
                        done = terminated or truncated
                    success.append(bool(info["is_success"]))
                    returns.append(ret)
                    costs.append(info["j_kl"])
                rates[name] = {
                    "success_rate": float(np.mean(success)),
                    "return": float(np.mean(returns)),
                    "median_j_kl": float(np.median(costs)),
                    "max_j_kl": float(np.max(costs)),
                }
                print(f"{entry.level} {name}: {rates[name]}", flush=True)
        finally:
            env.close()
        out[entry.level] = {"env_id": entry.env_id, "episodes": episodes, **rates}
    return out


def frames(out: Path, seed: int = 3) -> Path:
    """Two frames of the oracle on the hard level, at the grasp and at the release."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = gym.make(DENSE_ID, difficulty="hard", render_mode="rgb_array")
    u = env.unwrapped
    shots = {}
    try:
        obs, _ = env.reset(seed=SEED_BASE + seed)
        for i in range(1, u.n_steps + 1):
            obs, *_ = env.step(reference_action(env, "oracle", obs, np.random.default_rng(0)))
            if i in (u.grasp_step, u.release_step):
                shots[i] = env.render()
    finally:
        env.close()
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
    for ax, (i, image), what in zip(axes, shots.items(), ("grasp at the handover", "release")):
        ax.imshow(image)
        ax.set_title(f"t = {i / 10:.1f} s: {what}", fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    path = out / "icub_varied_frames.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--json", default=None, help="write the results here (else print only)")
    parser.add_argument("--limits-steps", type=int, default=100_000, help="held steps (hard)")
    parser.add_argument("--episodes", type=int, default=50, help="episodes per reference")
    parser.add_argument("--seed", type=int, default=0, help="seed of the held sign vectors")
    parser.add_argument("--out", type=Path, default=None, help="figure directory (none if omitted)")
    args = parser.parse_args(argv)
    if args.limits_steps < 0 or args.episodes < 0:
        parser.error("--limits-steps and --episodes must be >= 0")
    result: dict = {"seed_base": SEED_BASE}
    if args.limits_steps:
        result["limits"] = held_edges(args.limits_steps, args.seed)
        print(f"limits: {result['limits']}", flush=True)
    if args.episodes:
        result["references"] = references(args.episodes)
    if args.out is not None:
        print(f"wrote {frames(args.out)}")
    _bench.write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
