"""Train a stable-baselines3 PPO or SAC agent on any registered spil env.

Examples::

    python scripts/train_sb3.py --env spil/ICubSequencing-v0 --algo ppo --episodes 1000
    python scripts/train_sb3.py --env spil/KukaWriting-v0 --algo sac --episodes 200 --seed 1
    python scripts/train_sb3.py --algo ppo --hp learning_rate=1e-4,n_epochs=10
    tensorboard --logdir results/train_sb3        # needs the 'bench' extra (tensorboard)

Hyperparameters are rl-baselines3-zoo's tuned pybullet settings (see
``spil.policy_search.sb3_baselines.HYPERPARAMS`` for the values and the two documented changes).
Training runs on the CPU with one torch thread. The deterministic policy is evaluated in a
separate env every ``--eval-every`` episodes (SB3 ``EvalCallback``); each evaluation also
checkpoints, and re-running the same command resumes from the checkpoint (statistically,
not bit-identically: torch's RNG state is not in an SB3 zip).

Output directory: ``model.zip`` (final), ``checkpoint.zip``, ``vecnormalize.pkl`` (PPO),
``replay_buffer.pkl`` (SAC), ``curve.json``, ``learning_curve.png``, ``result.json``,
``tb/`` (TensorBoard).

SECURITY: SB3 zips and the .pkl files are loaded with pickle; loading an untrusted one runs
arbitrary code. Only load files you produced.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from spil.imitation.io import save_figure, save_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--env",
        default="spil/ICubSequencing-v0",
        help="any registered Gymnasium id; 'import envs' registers the spil/ ones "
        "(spil.envs.ENV_IDS) (default: %(default)s)",
    )
    p.add_argument("--env-kwargs", default="", help="env options as key=value,key=value")
    p.add_argument(
        "--algo",
        choices=("ppo", "sac"),
        default="ppo",
        help="the SB3 algorithm (default: %(default)s)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=100,
        help="training budget in episodes (x T env steps) (default: %(default)s)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the model and the envs")
    p.add_argument(
        "--eval-every",
        type=int,
        default=10,
        help="episodes between deterministic evaluations / checkpoints (default: %(default)s)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=1,
        help="episodes per evaluation (default: %(default)s)",
    )
    p.add_argument(
        "--hp",
        default="",
        help="hyperparameter overrides key=value,... (any SB3 constructor argument, "
        "or n_envs / normalize / learning_starts_episodes)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default: results/train_sb3/<env>_<algo>_seed<seed>)",
    )
    p.add_argument(
        "--fresh",
        action="store_true",
        help="do not resume: start over even if --out holds a checkpoint",
    )
    p.add_argument("--no-tensorboard", action="store_true", help="skip TensorBoard logs")
    p.add_argument("--json", type=Path, default=None, help="also write the result JSON here")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def _parse_kwargs(text: str) -> dict:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, _, value = item.partition("=")
        if value in ("True", "False"):
            out[key] = value == "True"
            continue
        try:
            out[key] = float(value) if any(c in value for c in ".e") else int(value)
        except ValueError:
            out[key] = value
    return out


def plot_curve(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.plot(result["episodes"], result["cost"], "-o", ms=2)
    ax.set_xlabel("training episodes")
    ax.set_ylabel("cost = -return of the deterministic policy")
    if min(result["cost"]) > 0:
        ax.set_yscale("log")
    ax.set_title(f"{result['algo']} on {result['env_id']}, seed {result['seed']}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    import spil.envs  # noqa: F401  (registers the spil/ ids)
    from spil.policy_search.sb3_baselines import train_sb3

    out = args.out or (
        ROOT / "results" / "train_sb3" / f"{args.env.replace('/', '_')}_{args.algo}_seed{args.seed}"
    )
    result = train_sb3(
        args.algo,
        args.env,
        n_episodes=args.episodes,
        seed=args.seed,
        out_dir=out,
        env_kwargs=_parse_kwargs(args.env_kwargs),
        eval_every_episodes=args.eval_every,
        n_eval_episodes=args.eval_episodes,
        hyperparams=_parse_kwargs(args.hp) or None,
        tensorboard=not args.no_tensorboard,
        progress=not args.no_progress,
        resume=not args.fresh,
    )
    plot_curve(result, Path(out) / "learning_curve.png")
    result["out_dir"] = str(out)
    save_json(Path(out) / "result.json", result)
    if args.json is not None:
        save_json(args.json, result)
    return result


if __name__ == "__main__":
    res = main()
    print(
        f"{res['algo']} on {res['env_id']}: final deterministic cost {res['final_cost']:.4g} "
        f"after {res['episodes'][-1]} episodes; output in {res['out_dir']}"
    )
