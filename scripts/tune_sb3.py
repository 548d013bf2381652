"""Equal tuning of the benchmark's learners with Optuna, and the rl-zoo3 YAML files it ships.

Every learner gets the same number of trials (``--trials``) of the same budget
(``--steps`` env steps per trial and id) on the same tuning ids (``--envs``: one per task
at its medium level), sampled by Optuna's TPE sampler (seeded) from the search space of
:data:`SPACES` around rl-baselines3-zoo's values. A trial trains with a tuning seed
(``spil.policy_search.rl_seeds.TUNING_TRAIN_SEEDS``) and is scored on 20 episodes reset
with the tuning evaluation seeds (``TUNING_EVAL_SEEDS``), both disjoint from the benchmark's
training and evaluation seeds, so no benchmark cell is tuned on what it reports. Score:
the final success rate, plus ``0.01 * return / T`` to break ties (a dense spil return per
step lies in ``[-1, 0]``, so the tie-break is smaller than one episode of success), averaged
over the tuning ids.

``--write-yaml`` writes the best trial's hyperparameters (over the defaults) as
``spil/envs/hyperparams/<algo>.yml``, one rl-zoo3 entry per id of ``--yaml-ids`` (default
``spil.envs.RL_ENV_IDS``), the same values for every id. ``--write-defaults`` writes the
files from ``spil.policy_search.sb3_algos.HYPERPARAMS`` without tuning (the zoo's pybullet
values; how the files shipped before the task families were tuned on).

rl-zoo3 (``pip install rl_zoo3``; its ``pytablewriter`` dependency conflicts with spil's
pinned ``python-dateutil``, so it is not a dependency) trains from the same files::

    python -m rl_zoo3.train --algo tqc --env spil/KukaWritingVariedDense-v0 \\
        --gym-packages spil.envs --conf-file spil/envs/hyperparams/tqc.yml

Examples::

    python scripts/tune_sb3.py --algo sac --trials 20 --json tune_sac.json --write-yaml
    python scripts/tune_sb3.py --write-defaults --steps 10000
"""

from __future__ import annotations

import argparse
import datetime
from pathlib import Path

import _bench  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np  # noqa: E402
from _runs import int_at_least  # noqa: E402
from experiments.rl_grid import STEPS  # noqa: E402

ALGOS = ("sac", "tqc", "td3", "ppo", "ars")
_NETS = {"small": [64, 64], "medium": [256, 256], "large": [400, 300]}


def _sac_like(trial) -> dict:
    freq = trial.suggest_categorical("train_freq", [1, 4, 8, 16, 64])
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256]),
        "gamma": trial.suggest_categorical("gamma", [0.95, 0.98, 0.99]),
        "tau": trial.suggest_categorical("tau", [0.005, 0.01, 0.02]),
        "train_freq": freq,
        "gradient_steps": freq,
        "learning_starts_episodes": trial.suggest_categorical(
            "learning_starts_episodes", [2, 5, 10]
        ),
        "use_sde": trial.suggest_categorical("use_sde", [True, False]),
        "policy_kwargs": {
            "log_std_init": trial.suggest_float("log_std_init", -4.0, -1.0),
            "net_arch": _NETS[trial.suggest_categorical("net", list(_NETS))],
        },
    }


def _td3(trial) -> dict:
    freq = trial.suggest_categorical("train_freq", [1, 8, 100, 1000])
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "batch_size": trial.suggest_categorical("batch_size", [64, 100, 256]),
        "gamma": trial.suggest_categorical("gamma", [0.95, 0.98, 0.99]),
        "train_freq": freq,
        "gradient_steps": freq,
        "action_noise_std": trial.suggest_float("action_noise_std", 0.05, 0.3),
        "learning_starts_episodes": trial.suggest_categorical(
            "learning_starts_episodes", [2, 5, 10]
        ),
        "policy_kwargs": {"net_arch": _NETS[trial.suggest_categorical("net", list(_NETS))]},
    }


def _ppo(trial) -> dict:
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "n_steps": trial.suggest_categorical("n_steps", [128, 256, 512]),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128]),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95]),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.4]),
        "policy_kwargs": {
            "log_std_init": trial.suggest_float("log_std_init", -3.0, 0.0),
            "ortho_init": False,
            "activation_fn": "relu",
            "net_arch": {"pi": _NETS["medium"], "vf": _NETS["medium"]},
        },
    }


def _ars(trial) -> dict:
    n_delta = trial.suggest_categorical("n_delta", [8, 16, 32])
    return {
        "learning_rate": trial.suggest_float("learning_rate", 0.005, 0.05, log=True),
        "delta_std": trial.suggest_float("delta_std", 0.01, 0.1, log=True),
        "n_delta": n_delta,
        "n_top": max(
            1, int(n_delta * trial.suggest_categorical("top_fraction", [0.125, 0.25, 0.5]))
        ),
    }


#: The search space of each learner (overrides of HYPERPARAMS).
SPACES = {"sac": _sac_like, "tqc": _sac_like, "td3": _td3, "ppo": _ppo, "ars": _ars}


def score_trial(
    algo: str, hp: dict, envs: list[str], steps: int, episodes: int, seed: int, work: Path
) -> dict:
    """Train ``algo`` with ``hp`` on each tuning id; the tuning score (module notes)."""
    from spil.policy_search.rl_seeds import TUNING_EVAL_SEEDS
    from spil.policy_search.sb3_baselines import episode_length, train_sb3

    per_env = {}
    for env_id in envs:
        T = episode_length(env_id)
        n = max(1, -(-steps // T))
        res = train_sb3(
            algo,
            env_id,
            n_episodes=n,
            seed=seed,
            out_dir=work / f"{env_id.replace('/', '.')}_{algo}_{seed}",
            eval_every_episodes=n,
            eval_seeds=list(TUNING_EVAL_SEEDS[:episodes]),
            hyperparams=hp,
            tensorboard=False,
            progress=False,
            existing="restart",
        )
        success, ret = res["success_rate"][-1], res["return"][-1]
        per_env[env_id] = {
            "success_rate": success,
            "return": ret,
            "score": success + 0.01 * ret / T,
        }
    return {"score": float(np.mean([v["score"] for v in per_env.values()])), "envs": per_env}


def tune(algo: str, envs: list[str], trials: int, steps: int, episodes: int, work: Path) -> dict:
    import optuna

    from spil.policy_search.rl_seeds import TUNING_TRAIN_SEEDS

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=0))
    records = []

    def objective(trial) -> float:
        hp = SPACES[algo](trial)
        seed = TUNING_TRAIN_SEEDS[trial.number % len(TUNING_TRAIN_SEEDS)]
        result = score_trial(algo, hp, envs, steps, episodes, seed, work)
        records.append({"number": trial.number, "seed": seed, "hyperparams": hp, **result})
        print(f"{algo} trial {trial.number}: score {result['score']:.3f}", flush=True)
        return result["score"]

    study.optimize(objective, n_trials=trials)
    best = records[study.best_trial.number]
    return {
        "algo": algo,
        "envs": envs,
        "trials": trials,
        "steps": steps,
        "eval_episodes": episodes,
        "best": best,
        "records": records,
    }


def write_yaml(
    algo: str, hp: dict | None, ids: list[str], n_timesteps: int, origin: str, folder: Path | None
) -> Path:
    from spil.policy_search.zoo_hyperparams import write_hyperparams

    header = [
        f"{algo.upper()} hyperparameters of spil's RL benchmark, rl-baselines3-zoo format.",
        "The same values serve every id and both modes (residual, scratch): only",
        "learning_starts (in steps: episodes x T), policy and HER follow from the id.",
        origin,
        f"python -m rl_zoo3.train --algo {algo} --env <id> --gym-packages spil.envs",
        "    --conf-file <this file>",
    ]
    path = None if folder is None else folder / f"{algo}.yml"
    return write_hyperparams(algo, hp, ids, n_timesteps=n_timesteps, header=header, path=path)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(
        description=(__doc__ or "\n\n").split("\n\n")[0],
        epilog=(__doc__ or "\n\n").split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--algo", choices=ALGOS, default="sac")
    p.add_argument(
        "--envs", default="spil/KukaWritingVariedDense-v0", help="comma-separated tuning ids"
    )
    p.add_argument("--trials", type=int_at_least(1), default=20, help="Optuna trials")
    p.add_argument(
        "--steps",
        type=int_at_least(1),
        default=STEPS,
        help="env steps per trial and id (and the YAML's n_timesteps)",
    )
    p.add_argument("--eval-episodes", type=int_at_least(1), default=20, help="scoring episodes")
    p.add_argument("--work-dir", type=Path, default=Path("runs") / "tune_sb3", help="trial runs")
    p.add_argument("--json", type=Path, default=None, help="write the study here")
    p.add_argument("--write-yaml", action="store_true", help="ship the best trial's YAML")
    p.add_argument(
        "--write-defaults", action="store_true", help="write every YAML from HYPERPARAMS"
    )
    p.add_argument(
        "--yaml-dir", type=Path, default=None, help="write the YAML here (default: the package's)"
    )
    p.add_argument("--yaml-ids", default="", help="ids of the YAML entries (default RL_ENV_IDS)")
    args = p.parse_args(argv)
    import spil.envs

    ids = [s for s in args.yaml_ids.split(",") if s] or list(spil.envs.RL_ENV_IDS)
    if args.write_defaults:
        written = [
            str(
                write_yaml(
                    a,
                    None,
                    ids,
                    args.steps,
                    "Not tuned yet: rl-baselines3-zoo's pybullet values "
                    "(spil.policy_search.sb3_algos.HYPERPARAMS).",
                    args.yaml_dir,
                )
            )
            for a in ALGOS
        ]
        print("\n".join(written))
        return {"written": written}
    from spil.policy_search.rl_seeds import TUNING_EVAL_SEEDS

    if args.eval_episodes > len(TUNING_EVAL_SEEDS):
        p.error(f"--eval-episodes must be <= {len(TUNING_EVAL_SEEDS)}")
    envs = [s for s in args.envs.split(",") if s]
    unknown = [e for e in envs if e not in spil.envs.RL_ENV_IDS and not e.startswith("spil/")]
    if unknown:
        p.error(f"--envs: {unknown} are not spil ids")
    study = tune(args.algo, envs, args.trials, args.steps, args.eval_episodes, args.work_dir)
    if args.json is not None:
        from spil.io import save_json

        save_json(args.json, study)
    if args.write_yaml:
        origin = (
            f"Tuned {datetime.date.today()}: {args.trials} Optuna TPE trials of {args.steps} "
            f"steps on {', '.join(envs)}; best score {study['best']['score']:.3f} "
            f"(trial {study['best']['number']})."
        )
        best = study["best"]["hyperparams"]
        print(write_yaml(args.algo, best, ids, args.steps, origin, args.yaml_dir))
    return study


if __name__ == "__main__":
    main()
