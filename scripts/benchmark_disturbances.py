"""Joint limits under disturbances at the entry's maximum (default 10^5 steps per KUKA id).

Each id is driven through :meth:`RobotTaskEnv.apply_disturbance
<spil.envs.core.env.RobotTaskEnv.apply_disturbance>` with disturbances at exactly its maxima
(:mod:`spil.envs.core.disturbances`): at every step, with probability ``--rate``, either a
push (a tool velocity change of norm ``MAX_VELOCITY_CHANGE`` in a uniformly random
direction) or a force of norm ``MAX_FORCE`` in a random direction on a random link (the
elbow to the tool; half of them on the tool at the tool point, scaled down to the moment
``MAX_MOMENT`` about the tool's centre of mass), for a random duration of 0.05-0.5 s, unless one of
that kind is still pending (the maxima bound the sum of what acts at once, so the entry
would refuse it). The actions cycle by episode through a held box-edge sign pattern,
uniform random actions, and huge (+-1e6, clipped) ones, as the joint-limit tests do. After
every step the joint positions are read straight from pybullet and the smallest distance to
a URDF limit is kept; a step with a joint past a limit is a violation.

The cases: the thesis ids with ``joint_tanh`` actions (held box-edge actions park joints on
the guard's edge), and the disturbance family's hard levels with their residual actions
(their own pushes of 0.2 m/s come on top of the script's).

Output (``--json``): per id the steps, episodes, pushes and forces applied, violations,
the worst URDF margin (rad) and the steps the guard reported saturated.

Usage::

    python scripts/benchmark_disturbances.py [--steps 100000] [--cases ID:ACTION[:LEVEL],...]
        [--kinds push,force] [--json PATH]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import gymnasium as gym
import numpy as np

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.disturbances import MAX_FORCE, MAX_MOMENT, MAX_VELOCITY_CHANGE
from spil.envs.families import LEVELS

# (id, action type, level): the thesis ids with joint actions (box-edge actions park joints on
# the guard's edge), the disturbance family's hard levels (their own pushes of 0.2 m/s on top)
CASES = (
    ("spil/KukaWriting-v0", "joint_tanh", ""),
    ("spil/KukaPolishing-v0", "joint_tanh", ""),
    ("spil/KukaWritingDisturbedDense-v0", "cartesian_residual", "hard"),
    ("spil/KukaPolishingDisturbedDense-v0", "cartesian_residual", "hard"),
)


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


KINDS = ("push", "force")


def disturb_at_maximum(env, rng: np.random.Generator, kinds: tuple[str, ...] = KINDS) -> str:
    """One disturbance at the entry's maximum on the unwrapped ``env``: ``"push"`` or
    ``"force"`` (half and half if both are in ``kinds``), or ``"none"`` when the one of
    that kind the entry allows at a time is still pending."""
    push = rng.random() < 0.5 if len(kinds) == 2 else kinds[0] == "push"
    pending = env.pending_disturbances
    if any((d.velocity_change is not None) == push for d in pending):
        return "none"
    if push:
        env.apply_disturbance(velocity_change=MAX_VELOCITY_CHANGE * _unit(rng))
        return "push"
    link = int(rng.integers(env.robot.joint_indices[3], env.robot.link_indices[-1] + 1))
    position, force = None, MAX_FORCE * _unit(rng)
    if rng.random() < 0.5:  # on the tool at the tool point, at the largest moment allowed
        link = env.robot.tool_link
        position = env.robot.tool_position()
        com = np.array(env.sim.client.getLinkState(env.robot.body, link)[0])
        lever = float(np.linalg.norm(np.cross(position - com, force / MAX_FORCE)))
        force = force * min(1.0, MAX_MOMENT / (MAX_FORCE * lever))
    env.apply_disturbance(
        force=force,
        duration=float(rng.uniform(0.05, 0.5)),
        link=link,
        position=position,
    )
    return "force"


def rollout(
    env_id: str,
    n_steps: int,
    rate: float,
    seed: int,
    kinds: tuple[str, ...] = KINDS,
    **make_kwargs,
) -> dict:
    """``n_steps`` steps of ``env_id`` under disturbances at the maximum (module docstring);
    ``violations_at`` lists ``(step, margin, last disturbance, steps since it)`` for the
    first violations."""
    env: Any = gym.make(env_id, **make_kwargs).unwrapped
    rng = np.random.default_rng(seed)
    c, robot = env.sim.client, env.robot
    lower, upper = robot.limits.lower, robot.limits.upper
    shape = env.action_space.shape
    counts = {"push": 0, "force": 0, "none": 0}
    worst, steps, episode, saturated, violations = np.inf, 0, 0, 0, 0
    last, since, where = "none", 0, []
    try:
        while steps < n_steps:
            env.reset(seed=int(rng.integers(2**31)))
            kind, held = episode % 3, rng.choice([-1.0, 1.0], size=shape)
            done = False
            while not done and steps < n_steps:
                since += 1
                if rng.random() < rate:
                    last, since = disturb_at_maximum(env, rng, kinds), 0
                    counts[last] += 1
                if kind == 0:
                    a = held
                elif kind == 1:
                    a = rng.uniform(-1.0, 1.0, shape)
                else:
                    a = rng.choice([-1e6, 1e6], size=shape)
                *_, done, info = env.step(a)
                q = np.array([s[0] for s in c.getJointStates(robot.body, robot.joint_indices)])
                margin = float(np.min(np.minimum(q - lower, upper - q)))
                worst = min(worst, margin)
                if margin < 0.0:
                    violations += 1
                    if len(where) < 20:
                        where.append((steps, margin, last, since))
                saturated += bool(info["joint_limit_guard_saturated"])
                steps += 1
            episode += 1
    finally:
        env.close()
    return {
        "steps": steps,
        "episodes": episode,
        "pushes": counts["push"],
        "forces": counts["force"],
        "skipped_while_pending": counts["none"],
        "violations": int(violations),
        "worst_margin_rad": worst,
        "saturated_steps": saturated,
        "violations_at": where,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100_000, help="steps per id")
    parser.add_argument("--rate", type=float, default=0.1, help="disturbances per step")
    parser.add_argument(
        "--cases",
        default=",".join(":".join(c).rstrip(":") for c in CASES),
        help="comma-separated ID:ACTION_TYPE[:LEVEL] (a family id's difficulty)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kinds", default="push,force", help="push, force or both")
    parser.add_argument("--json", default=None, help="write the results here")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    if not 0.0 <= args.rate <= 1.0:
        parser.error(f"--rate must lie in [0, 1], got {args.rate}")
    kinds = tuple(k for k in args.kinds.split(",") if k)
    if not kinds or any(k not in KINDS for k in kinds) or len(set(kinds)) != len(kinds):
        parser.error(f"--kinds must be push, force or push,force, got {args.kinds!r}")
    cases = [(*c.split(":"), "")[:3] for c in args.cases.split(",") if c]
    bad = [c for c in cases if c[0] not in gym.registry or c[2] not in ("", *LEVELS)]
    if bad:
        parser.error(f"--cases must be registered ID:ACTION_TYPE[:LEVEL], got {bad}")
    result: dict = {
        "max_force_n": MAX_FORCE,
        "max_velocity_change_m_s": MAX_VELOCITY_CHANGE,
        "rate": args.rate,
        "kinds": list(kinds),
        "seed": args.seed,
        "envs": {},
        "machine": _bench.machine_notes(),
    }
    for i, (env_id, action_type, level) in enumerate(cases):
        start = time.perf_counter()
        kwargs = {"action_type": action_type, **({"difficulty": level} if level else {})}
        out = rollout(env_id, args.steps, args.rate, args.seed + i, kinds, **kwargs)
        out["wall_s"] = time.perf_counter() - start
        name = ":".join((env_id, action_type, level)).rstrip(":")
        result["envs"][name] = out
        print(name, out, flush=True)
    result["violations"] = sum(e["violations"] for e in result["envs"].values())
    _bench.write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
