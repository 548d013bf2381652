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
checkpoints. Re-running the command on the same ``--out`` needs ``--resume`` (continue
from the checkpoint; statistically, not bit-identically: torch's RNG state is not in an
SB3 zip) or ``--fresh`` (delete the run and start over); without either it refuses.

The reported ``final_cost`` is that of the saved ``model.zip``, re-loaded and evaluated
with its own ``vecnormalize.pkl`` in a fresh env. PPO trains in whole updates of
``n_steps x n_envs`` steps and may train past ``--episodes``; SAC does not train before
``learning_starts``; both are stated in the printed notes and in ``result.json``.

Output directory: ``model.zip`` + ``vecnormalize.pkl`` (PPO) (the final model),
``checkpoint.zip`` + ``checkpoint_vecnormalize.pkl`` (PPO) / ``checkpoint_replay_buffer.pkl``
(SAC), ``curve.json`` (with the checkpoint files' sha256), ``learning_curve.png``,
``result.json``, ``tb/`` (TensorBoard). The default ``results/train_sb3/`` is ignored by
git.

SECURITY: SB3 zips and the .pkl files are loaded with pickle; loading an untrusted one runs
arbitrary code. ``--resume`` loads only checkpoint files whose sha256 this run recorded;
load other files only if you produced them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _bench  # noqa: E402, F401  (the scripts' bootstrap: BLAS threads, sys.path)
from _runs import add_existing_flags, existing_mode  # noqa: E402

from spil.io import save_figure, save_json  # noqa: E402
from spil.policy_search._files import (  # noqa: E402
    CorruptStateError,
    DirectoryLock,
    RunDirectoryBusy,
)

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
    add_existing_flags(p)
    p.add_argument("--no-tensorboard", action="store_true", help="skip TensorBoard logs")
    p.add_argument("--json", type=Path, default=None, help="also write the result JSON here")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


_parse_kwargs = _bench.parse_kwargs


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

    name = f"{args.env.replace('/', '_')}_{args.algo}_seed{args.seed}"
    out = Path(args.out or ROOT / "results" / "train_sb3" / name)
    try:
        with DirectoryLock(out):  # held until result.json and the figure are written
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
                existing=existing_mode(args),
            )
            plot_curve(result, out / "learning_curve.png")
            result["out_dir"] = str(out)
            save_json(out / "result.json", result)
    except FileExistsError:
        from _runs import refusal

        raise SystemExit(refusal(out)) from None
    except (RunDirectoryBusy, CorruptStateError) as exc:
        raise SystemExit(str(exc)) from None
    if args.json is not None:
        save_json(args.json, result)
    return result


def report(res: dict) -> str:
    """What the run saved, in words: the cost of model.zip and how much it trained."""
    lines = [
        f"{res['algo']} on {res['env_id']}: deterministic cost {res['final_cost']:.6g} of "
        f"{res['final_cost_of']} after {res['trained_episodes']:g} training episodes "
        f"({res['requested_episodes']} requested, {res['gradient_updates']} gradient steps); "
        f"output in {res['out_dir']}"
    ]
    lines += [f"note: {note}" for note in res["notes"]]
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(main()))
