"""Frames of the via-point and disturbance families under their oracle (docs images).

``results/kuka_via_point_frames.png``: ``spil/KukaWritingViaPointDense-v0`` at the hard
level, seed 0: the target path (the prior adapted to the episode's via-point, green dots),
the via-point (a large red dot) and the ink the tool leaves on the surface (the env's own
markers, dark dots) at four phases.
``results/kuka_disturbed_frames.png``: ``spil/KukaPolishingDisturbedDense-v0`` at the hard
level, seed 0, the same with the surface moving (the target dots stay where the target is
at its own time). The markers are visual-only bodies (they do not collide).

Usage::

    python scripts/figure_families.py [--out results]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import gymnasium as gym
import numpy as np
from experiments.kuka import plot_frames

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.sim import Camera
from spil.envs.families import reference_action

FIGURES = (
    (
        "spil/KukaWritingViaPointDense-v0",
        "kuka_via_point_frames.png",
        Camera(
            target=(0.55, 0.0, 0.2), distance=0.7, yaw=120.0, pitch=-60.0, width=400, height=300
        ),
    ),
    (
        "spil/KukaPolishingDisturbedDense-v0",
        "kuka_disturbed_frames.png",
        Camera(target=(0.55, 0.0, 0.3), distance=0.9, yaw=40.0, pitch=-35.0, width=400, height=300),
    ),
)


def render_oracle(env_id: str, camera: Camera, path: Path, phases=(0.0, 0.33, 0.66, 1.0)):
    """Frames of the oracle's episode at ``phases`` with the markers of the module docstring."""
    env = gym.make(env_id, difficulty="hard", render_mode="rgb_array")
    try:
        u: Any = env.unwrapped
        obs, _ = env.reset(seed=0)
        task, sim = u.task, u.sim
        for i, p in enumerate(task.target[::3]):
            sim.create_sphere(
                f"target_{i}", 0.003, position=p, rgba=(0.1, 0.7, 0.2, 1), collision=False
            )
        if hasattr(task, "via_point"):
            sim.create_sphere(
                "via", 0.008, position=task.via_point, rgba=(0.9, 0.1, 0.1, 1), collision=False
            )
        want = {int(round(s * u.n_steps)) for s in phases}
        frames = [sim.render(camera)] if 0 in want else []
        for k in range(1, u.n_steps + 1):
            obs, _, _, _, info = env.step(
                reference_action(env, "oracle", obs, np.random.default_rng(0))
            )
            if k in want:
                frames.append(sim.render(camera))
    finally:
        env.close()
    plot_frames(frames, phases, path)


def main(argv: list[str] | None = None) -> list[Path]:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--out", default="results", help="folder of the PNGs")
    args = parser.parse_args(argv)
    paths = []
    for env_id, name, camera in FIGURES:
        path = Path(args.out) / name
        render_oracle(env_id, camera, path)
        paths.append(path)
        print(path)
    return paths


if __name__ == "__main__":
    main()
