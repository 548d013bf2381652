"""Frames of the surface pose family on its hard level: the tilted, yawed board and the
moved ball of another radius, the privileged oracle writing (polishing) the moved path.

The dark line is the ink the tool laid within 2 mm of the surface along the moved and
rotated prior path ``T(mu_k)``, at the episode's end.

Example::

    python scripts/figure_surface_families.py --out results/kuka_surface_families.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _bench  # noqa: F401  (one BLAS thread, before numpy)
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

IDS = ("spil/KukaWritingPoseDense-v0", "spil/KukaPolishingPoseDense-v0")


def frame(env_id: str, seed: int) -> np.ndarray:
    """The last frame of an oracle episode on the hard level of ``env_id``."""
    from spil.envs.families import reference_action

    env = gym.make(env_id, difficulty="hard", render_mode="rgb_array")
    try:
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        done = False
        while not done:
            obs, _, _, truncated, info = env.step(reference_action(env, "oracle", obs, rng))
            done = truncated
        image = env.render()
        assert isinstance(image, np.ndarray)
        return image
    finally:
        env.close()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("results/kuka_surface_families.png"))
    p.add_argument("--seed", type=int, default=3)
    args = p.parse_args(argv)
    import spil.envs  # noqa: F401  (registers the ids)
    from spil.io import save_figure

    plt = _bench.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 3.8))
    for ax, env_id in zip(axes, IDS):
        ax.imshow(frame(env_id, args.seed))
        ax.set_title(f"{env_id} (hard), oracle", fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    save_figure(fig, args.out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
