"""One ``rgb_array`` frame per environment family, as the env renders it, for the env pages.

Each frame is the env's own ``render()`` at its default camera (the task's) part-way
through a seeded episode of zero actions: the trace so far (dark blue), the target path
(green) and, on the KUKA tasks, one via-point 2 cm off the path at mid-episode (red)::

    python scripts/render_env_frames.py [--out results/frames] [--phase 0.6]

writes ``frame_<id>.png`` per env (``spil/KukaWriting-v0``, ``spil/KukaPolishing-v0``,
``spil/ICubSequencing-v0``; 640 x 480).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import gymnasium as gym
import numpy as np

import spil.envs  # noqa: F401  (registers the ids)

ENV_IDS = ("spil/KukaWriting-v0", "spil/KukaPolishing-v0", "spil/ICubSequencing-v0")
VIA_OFFSET = 0.02  # m, along the surface, across the path


def _via_point(env) -> tuple[float, np.ndarray]:
    """(time, position): 2 cm off the path's mid point, across the path along the surface."""
    track, k = env.track, env.n_steps // 2
    mean, tangent = track.means[k], track.means[k + 1] - track.means[k - 1]
    across = np.cross(env.task.normal(mean), tangent)
    return k / env.control_hz, mean + VIA_OFFSET * across / np.linalg.norm(across)


def frame(env_id: str, phase: float = 0.6, *, width: int = 640, height: int = 480) -> np.ndarray:
    """The env's frame at ``phase`` of a seeded episode of zero actions (module docstring)."""
    env = gym.make(env_id, render_mode="rgb_array", render_width=width, render_height=height)
    try:
        u: Any = env.unwrapped
        options = None
        if env_id.startswith("spil/Kuka"):
            env.reset(seed=0)
            options = {"via_points": [_via_point(u)]}
        env.reset(seed=0, options=options)
        shape = env.action_space.shape
        assert shape is not None
        zero = np.zeros(shape, dtype=env.action_space.dtype)
        for _ in range(int(round(phase * u.n_steps))):
            env.step(zero)
        image = env.render()
        assert image is not None
        return np.asarray(image)
    finally:
        env.close()


def main(argv: list[str] | None = None) -> list[Path]:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--out", default="results/frames", help="folder of the PNGs")
    p.add_argument("--phase", type=float, default=0.6, help="episode phase of the frame")
    args = p.parse_args(argv)
    if not 0.0 <= args.phase <= 1.0:
        p.error(f"--phase must lie in [0, 1], got {args.phase}")
    plt = _bench.pyplot()
    paths = []
    for env_id in ENV_IDS:
        image = frame(env_id, args.phase)
        fig = plt.figure(figsize=(image.shape[1] / 100, image.shape[0] / 100))
        fig.figimage(image)
        path = Path(args.out) / f"frame_{env_id.split('/')[1]}.png"
        paths.append(_bench.save_plot(fig, path, dpi=100))
        print(path)
    return paths


if __name__ == "__main__":
    main()
