"""Train a stable-baselines3 learner (SAC, TQC, TD3, PPO or ARS) on any registered env.

Examples::

    python scripts/train_sb3.py --env spil/ICubSequencing-v0 --algo ppo --episodes 1000
    python scripts/train_sb3.py --env spil/KukaWriting-v0 --algo sac --episodes 200 --seed 1
    python scripts/train_sb3.py --env spil/KukaWritingVariedGoalSparse-v0 --algo tqc --episodes 200
    python scripts/train_sb3.py --env CartPole-v1 --algo ars --episodes 300
    python scripts/train_sb3.py --algo ppo --hp learning_rate=1e-4,n_epochs=10
    tensorboard --logdir results/train_sb3        # needs the 'bench' extra (tensorboard)

Hyperparameters are rl-baselines3-zoo's tuned pybullet settings (see
``spil.policy_search.sb3_algos.HYPERPARAMS`` for the values and the documented changes); TQC
and ARS come from sb3-contrib. On a goal-conditioned id (a Dict observation with goals,
e.g. ``spil/KukaWritingVariedGoalSparse-v0``) SAC, TQC and TD3 run ``MultiInputPolicy`` with a
``HerReplayBuffer``, PPO ``MultiInputPolicy``. The env, its ``--env-kwargs`` and every
value are checked against the env's own constraints before anything trains. Training runs
on the CPU with one torch thread. The deterministic policy is evaluated in a separate env
every ``--eval-every`` episodes; each evaluation also checkpoints. Re-running the command
on the same ``--out`` needs ``--resume`` (continue from the checkpoint; statistically, not
bit-identically: torch's RNG state is not in a checkpoint) or ``--fresh`` (delete the run
and start over); without either it refuses.

The reported ``final_cost`` is that of the saved ``model.zip``, re-loaded and evaluated
with its own ``vecnormalize.npz`` in a fresh env. PPO and ARS train in whole updates and
may train past ``--episodes``; the off-policy learners do not train before
``learning_starts``; both are stated in the printed notes and in ``result.json``.

Output directory (nothing is written elsewhere, SB3's logger included): ``model.zip`` +
``vecnormalize.npz`` (the final model and its normalisation statistics, when it has them),
``checkpoint.zip`` + ``checkpoint_vecnormalize.npz`` / ``checkpoint_replay_buffer.npz``,
``curve.json`` (with the checkpoint files' sha256), ``learning_curve.png``,
``result.json``, ``tb/`` (TensorBoard). The default ``results/train_sb3/`` is ignored by
git.

SECURITY: nothing is unpickled. A model zip carries the run's JSON spec, from which the
model is rebuilt before only its tensors are loaded (``torch.load(weights_only=True)``);
statistics and replay buffers are ``.npz`` files read with ``allow_pickle=False``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _bench  # (the scripts' bootstrap: BLAS threads, sys.path)
from _runs import add_counts, existing_mode, parse_kwargs_flag, run_in, run_parser

from spil.io import save_json

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ("ppo", "sac", "tqc", "td3", "ars")


def build_parser() -> argparse.ArgumentParser:
    p = run_parser(
        __doc__,
        "spil/ICubSequencing-v0",
        "any registered Gymnasium id; 'import spil.envs' registers the spil/ ones "
        "(spil.envs.ENV_IDS, spil.envs.RL_ENV_IDS)",
    )
    p.add_argument(
        "--algo", choices=ALGOS, default="ppo", help="the learner (default: %(default)s)"
    )
    counts = (
        ("--episodes", 100, "training budget in episodes (x T env steps)"),
        ("--eval-every", 10, "episodes between deterministic evaluations / checkpoints"),
        ("--eval-episodes", 1, "episodes per evaluation"),
    )
    add_counts(p, counts, show_default=True)
    p.add_argument(
        "--gsde",
        choices=("auto", "on", "off"),
        default="auto",
        help="gSDE exploration (use_sde): auto keeps the zoo's setting where the action "
        "space is a Box and drops it elsewhere (e.g. CartPole-v1); on needs a Box and "
        "PPO, SAC or TQC (default: %(default)s)",
    )
    p.add_argument(
        "--hp",
        default="",
        help="hyperparameter overrides key=value,... (any SB3 constructor argument, or spil's "
        "n_envs / normalize / learning_starts_episodes / action_noise_std)",
    )
    p.add_argument("--no-tensorboard", action="store_true", help="skip TensorBoard logs")
    return p


def validated(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[dict, dict]:
    """``(env_kwargs, hyperparams)`` once the env and the learner accept them: the env is
    built with its kwargs (its own validation) and the run's spec made, before anything
    trains; every refusal is an argparse error naming its flag."""
    from spil.policy_search.sb3_algos import EnvIdError, model_spec, probe_env

    env_kwargs = parse_kwargs_flag(parser, "--env-kwargs", args.env_kwargs)
    hp = parse_kwargs_flag(parser, "--hp", args.hp)
    if args.gsde != "auto":
        hp["use_sde"] = args.gsde == "on"
    try:
        env = probe_env(args.env, env_kwargs)
    except EnvIdError as exc:
        parser.error(f"--env: {exc}")
    except (TypeError, ValueError) as exc:
        parser.error(f"--env-kwargs {args.env_kwargs!r}: {exc}")
    try:
        model_spec(args.algo, env, env_kwargs, hp or None, seed=args.seed)
    except (TypeError, ValueError) as exc:
        text = str(exc)
        flag = "--hp" if args.hp and "hyperparams" in text or "policy_kwargs" in text else "--algo"
        if "use_sde" in text:
            flag = "--gsde" if args.gsde == "on" else "--hp"
        parser.error(f"{flag}: {exc}")
    return env_kwargs, hp


def plot_curve(result: dict, path: Path) -> None:
    plt = _bench.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.plot(result["episodes"], result["cost"], "-o", ms=2)
    ax.set_xlabel("training episodes")
    ax.set_ylabel("cost = -return of the deterministic policy")
    if min(result["cost"]) > 0:
        ax.set_yscale("log")
    ax.set_title(f"{result['algo']} on {result['env_id']}, seed {result['seed']}", fontsize=9)
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    env_kwargs, hp = validated(parser, args)
    from spil.policy_search.sb3_baselines import train_sb3

    name = f"{args.env.replace('/', '_')}_{args.algo}_seed{args.seed}"
    out = Path(args.out or ROOT / "results" / "train_sb3" / name)

    def body() -> dict:  # with --out locked until result.json and the figure are written
        try:
            result = train_sb3(
                args.algo,
                args.env,
                n_episodes=args.episodes,
                seed=args.seed,
                out_dir=out,
                env_kwargs=env_kwargs,
                eval_every_episodes=args.eval_every,
                n_eval_episodes=args.eval_episodes,
                hyperparams=hp or None,
                tensorboard=not args.no_tensorboard,
                progress=not args.no_progress,
                existing=existing_mode(args),
            )
        except ValueError as exc:  # e.g. --out holds a run of another algo/seed/env
            raise SystemExit(f"error: {exc}") from None
        plot_curve(result, out / "learning_curve.png")
        result["out_dir"] = str(out)
        save_json(out / "result.json", result)
        return result

    result = run_in(out, body)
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
