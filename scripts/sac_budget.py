"""What SAC at 1,000 episodes costs on the iCub task, per setting of its update schedule.

SAC's cost per episode is dominated by its gradient steps (a 400-300 MLP, batch 256, one
torch thread), not by the 200 env steps. For each ``(train_freq, gradient_steps)`` setting
this trains SAC (the project's :data:`~spil.policy_search.sb3_baselines.HYPERPARAMS`
otherwise) for ``--episodes`` episodes, i.e. the 10 warm-up episodes without updates plus
``--episodes - 10`` training episodes, and reports from the run's learning curve:

* ``s_per_training_episode``: wall seconds per episode after the warm-up
  (curve points 10 -> ``--episodes``);
* ``gradient_steps_per_episode``: ``T / train_freq * gradient_steps`` (steps) or
  ``gradient_steps`` (per episode);
* ``hours_1000_episodes_per_seed`` and ``hours_1000_episodes_5_seeds`` (one core each,
  serial): ``10 * warm-up + 990 * s_per_training_episode`` extrapolated;
* ``cost_at_end``: J_KL of the deterministic policy after ``--episodes`` (indicative only).

Usage::

    python scripts/sac_budget.py [--json PATH] [--episodes 20]

Each setting's line is printed; the JSON is written only to ``--json PATH`` (the committed
run: ``--json results/sac_budget.json``).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)

from spil.io import save_json

#: (label, train_freq, gradient_steps): the zoo schedule (8 steps, 8 updates: 200 per
#: episode) and per-episode schedules with fewer updates.
SETTINGS = (
    ("zoo_8_steps_8_updates", 8, 8),
    ("per_episode_50_updates", (1, "episode"), 50),
    ("per_episode_20_updates", (1, "episode"), 20),
)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--json", default=None, help="write the results JSON here (none if omitted)"
    )
    parser.add_argument("--episodes", type=int, default=20, help="10 warm-up + training")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.episodes <= 10 or args.episodes % 10:
        parser.error("--episodes must be a multiple of 10 above the 10 warm-up episodes")
    from spil.policy_search.sb3_baselines import train_sb3

    out: dict = {"episodes": args.episodes, "T": 200, "settings": {}}
    for label, freq, steps in SETTINGS:
        with tempfile.TemporaryDirectory() as tmp:
            res = train_sb3(
                "sac",
                "spil/ICubSequencing-v0",
                n_episodes=args.episodes,
                seed=args.seed,
                out_dir=Path(tmp),
                hyperparams={"train_freq": freq, "gradient_steps": steps},
                tensorboard=False,
                progress=False,
            )
        eps, wall = res["episodes"], res["wall_s"]
        warm = wall[eps.index(10)] / 10
        per = (wall[-1] - wall[eps.index(10)]) / (eps[-1] - 10)
        per_episode = steps if isinstance(freq, tuple) else 200 // freq * steps
        hours = (10 * warm + 990 * per) / 3600
        out["settings"][label] = {
            "train_freq": list(freq) if isinstance(freq, tuple) else freq,
            "gradient_steps": steps,
            "gradient_steps_per_episode": per_episode,
            "s_per_warmup_episode": warm,
            "s_per_training_episode": per,
            "s_per_gradient_step": per / per_episode,
            "hours_1000_episodes_per_seed": hours,
            "hours_1000_episodes_5_seeds": 5 * hours,
            "cost_at_end": res["cost"][-1],
        }
        print(label, out["settings"][label], flush=True)
    out["machine"] = _bench.machine_notes()
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        save_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
