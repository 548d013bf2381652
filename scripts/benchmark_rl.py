"""RL benchmark on the varied KUKA ids: PPO, SAC and SAC + HER against the prior and random.

For every varied id (``spil.envs.RL_ENV_IDS``: the surface moves at every reset by an offset
the prior does not know), each learner trains a residual policy on top of the prior for a
fixed budget of env steps, with several seeds; its deterministic policy is evaluated every
``--eval-every`` steps on the same evaluation tasks (reset seeds ``10_000 + i``) as the two
references measured in the same run: the prior alone (zero residual) and a uniformly random
residual. Box ids get PPO and SAC, goal-conditioned ids SAC with SB3's ``HerReplayBuffer``
("future" relabelling, 4 goals per transition).

Budget (the full run, sized for this 2-core machine shared with other jobs, one torch and
BLAS thread): 3,000 env steps per learner and seed (30 writing / 25 polishing episodes), 3
seeds; evaluations on 5 tasks every 1,000 steps and on 10 at the end (30 per learner over
its seeds), the references on 20. PPO runs on both Box ids;
``spil/KukaPolishingVariedGoal-v0`` gets 6,000 steps (evaluated every 1,500), where
SAC + HER had reached 70% at 3,000. ``--steps`` and ``--eval-every`` set every id's. The
committed run took about 45 minutes of wall time as concurrent processes, one per id group
(``--ids``), at nice 19 on the loaded machine.
``--quick`` (the main job, a smoke run of a few CPU minutes that learns little): the two
writing ids, 1,000 steps, 2 seeds, 5 tasks.

Learners (SB3 defaults except): MLP 64x64; SAC learning rate 1e-3, ``learning_starts``
500, batch 128; PPO ``n_steps`` 500, batch 100, 10 epochs.

Output: ``--json PATH`` (schema: ``{"envs": {id: {"prior": {"success_rate", "return"},
"random": {...}, "ppo" | "sac" | "sac_her": {"success_rate", "return", "steps", "wall_s",
"per_seed": [...]}}}}``; a learner's ``success_rate`` and ``return`` are the means over its
seeds of the final evaluation) and, with ``--out DIR``, one learning-curve PNG per id
(``benchmark_rl_<id>.png``: success rate against env steps, median over seeds with the
interquartile band).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _bench  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np  # noqa: E402

FULL = {
    "ids": [
        "spil/KukaWritingVaried-v0",
        "spil/KukaWritingVariedGoal-v0",
        "spil/KukaPolishingVaried-v0",
        "spil/KukaPolishingVariedGoal-v0",
    ],
    "steps": 3_000,
    "seeds": 3,
    "eval_every": 1_000,
    "eval_episodes": 5,
    "final_episodes": 10,
    "reference_episodes": 20,
    "ppo_ids": ["spil/KukaWritingVaried-v0", "spil/KukaPolishingVaried-v0"],
    # SAC + HER had reached 70% on every seed at 3,000 steps here: twice the budget
    "steps_by_id": {"spil/KukaPolishingVariedGoal-v0": 6_000},
    "eval_every_by_id": {"spil/KukaPolishingVariedGoal-v0": 1_500},
}
QUICK = {
    "ids": ["spil/KukaWritingVaried-v0", "spil/KukaWritingVariedGoal-v0"],
    "steps": 1_000,
    "seeds": 2,
    "eval_every": 1_000,
    "eval_episodes": 3,
    "final_episodes": 5,
    "reference_episodes": 5,
    "ppo_ids": ["spil/KukaWritingVaried-v0"],
}
EVAL_SEED = 10_000


def learners_for(env, ppo: bool = True) -> list[str]:
    """``["sac_her"]`` for goal-conditioned envs, ``["ppo", "sac"]`` (``["sac"]`` without
    ``ppo``) otherwise."""
    if getattr(env.unwrapped, "goal_conditioned", False):
        return ["sac_her"]
    return ["ppo", "sac"] if ppo else ["sac"]


def evaluate(env, policy, episodes: int) -> dict:
    """Success rate and mean return of ``policy(obs) -> action`` on the evaluation tasks."""
    successes, returns = [], []
    for i in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total += reward
            done = terminated or truncated
        successes.append(bool(info["is_success"]))
        returns.append(total)
    return {"success_rate": float(np.mean(successes)), "return": float(np.mean(returns))}


def make_model(name: str, env, seed: int):
    """An SB3 learner for ``env`` (see the module docstring for the settings)."""
    from stable_baselines3 import PPO, SAC, HerReplayBuffer

    net = {"net_arch": [64, 64]}
    if name == "ppo":
        policy = "MultiInputPolicy" if env.unwrapped.goal_conditioned else "MlpPolicy"
        return PPO(
            policy, env, n_steps=500, batch_size=100, n_epochs=10, policy_kwargs=net, seed=seed
        )
    kwargs = {
        "learning_rate": 1e-3,
        "learning_starts": 500,
        "batch_size": 128,
        "policy_kwargs": net,
        "seed": seed,
    }
    if name == "sac_her":
        kwargs["replay_buffer_class"] = HerReplayBuffer
        kwargs["replay_buffer_kwargs"] = {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
        return SAC("MultiInputPolicy", env, **kwargs)
    return SAC("MlpPolicy", env, **kwargs)


def id_budget(cfg: dict, env_id: str) -> tuple[int, int]:
    """(env steps, steps between evaluations) of ``env_id`` (its own, else the default)."""
    steps = cfg.get("steps_by_id", {}).get(env_id, cfg["steps"])
    return steps, cfg.get("eval_every_by_id", {}).get(env_id, cfg["eval_every"])


def train(env_id: str, name: str, seed: int, cfg: dict) -> dict:
    """Train one learner with one seed; its curve and final evaluation."""
    import gymnasium as gym

    budget, eval_every = id_budget(cfg, env_id)

    env = gym.make(env_id)
    eval_env = gym.make(env_id)
    try:
        model = make_model(name, env, seed)

        def policy(obs):
            return model.predict(obs, deterministic=True)[0]

        steps, curve = [0], [evaluate(eval_env, policy, cfg["eval_episodes"])["success_rate"]]
        start, done = time.perf_counter(), 0
        train_s = 0.0
        while done < budget:
            chunk = min(eval_every, budget - done)
            t0 = time.perf_counter()
            model.learn(chunk, reset_num_timesteps=False)
            train_s += time.perf_counter() - t0
            done = int(model.num_timesteps)
            last = done >= budget
            n = cfg["final_episodes"] if last else cfg["eval_episodes"]
            result = evaluate(eval_env, policy, n)
            steps.append(done)
            curve.append(result["success_rate"])
        return {
            "seed": seed,
            "success_rate": result["success_rate"],
            "return": result["return"],
            "steps": done,
            "train_wall_s": train_s,
            "wall_s": time.perf_counter() - start,
            "curve": {"steps": steps, "success_rate": curve},
        }
    finally:
        env.close()
        eval_env.close()


def references(env_id: str, episodes: int) -> dict:
    """The prior alone (zero residual) and a uniformly random residual (seeded)."""
    import gymnasium as gym

    env = gym.make(env_id)
    try:
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        prior = evaluate(env, lambda obs: zero, episodes)
        env.action_space.seed(0)
        rand = evaluate(env, lambda obs: env.action_space.sample(), episodes)
    finally:
        env.close()
    return {"prior": prior, "random": rand}


def plot(env_id: str, entry: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from spil.io import save_figure

    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    colours = {"ppo": "tab:blue", "sac": "tab:orange", "sac_her": "tab:green"}
    labels = {"ppo": "PPO", "sac": "SAC", "sac_her": "SAC + HER"}
    top = 0
    for name in ("ppo", "sac", "sac_her"):
        if name not in entry:
            continue
        runs = entry[name]["per_seed"]
        steps = np.array(runs[0]["curve"]["steps"])
        rates = np.array([r["curve"]["success_rate"] for r in runs])
        q25, q50, q75 = np.percentile(rates, [25, 50, 75], axis=0)
        n = len(runs)
        ax.plot(
            steps, q50, color=colours[name], marker="o", label=f"{labels[name]} (median, {n} seeds)"
        )
        ax.fill_between(steps, q25, q75, color=colours[name], alpha=0.25)
        top = max(top, steps[-1])
    for key, style, colour in (("prior", "--", "black"), ("random", ":", "tab:red")):
        rate = entry[key]["success_rate"]
        ax.axhline(
            rate,
            ls=style,
            color=colour,
            label=f"{key} alone ({rate:.0%})"
            if key == "prior"
            else f"random residual ({rate:.0%})",
        )
    ax.axhline(0.9, color="grey", lw=0.8, alpha=0.6, label="target (90%)")
    ax.set_xlim(0, top)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("env steps")
    ax.set_ylabel("success rate (deterministic policy)")
    ax.set_title(f"{env_id}\nshaded: interquartile range over seeds")
    ax.legend(loc="center right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--quick", action="store_true", help="the reduced budget of the main job")
    p.add_argument("--json", type=Path, default=None, help="write the results JSON here")
    p.add_argument("--out", type=Path, default=None, help="write the learning-curve PNGs here")
    p.add_argument("--ids", default="", help="comma-separated ids (default: the budget's)")
    p.add_argument("--steps", type=int, default=None, help="env steps per learner and seed")
    p.add_argument("--seeds", type=int, default=None, help="seeds per learner")
    p.add_argument("--eval-every", type=int, default=None, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=None, help="tasks per evaluation")
    p.add_argument("--final-episodes", type=int, default=None, help="tasks of the last one")
    p.add_argument("--reference-episodes", type=int, default=None, help="tasks of the references")
    args = p.parse_args(argv)

    import torch

    import spil.envs  # noqa: F401  (registers the ids)

    torch.set_num_threads(1)
    cfg = dict(QUICK if args.quick else FULL)
    if args.ids:
        cfg["ids"] = [s for s in args.ids.split(",") if s]
    unknown = [i for i in cfg["ids"] if i not in spil.envs.RL_ENV_IDS]
    if unknown:
        p.error(f"--ids: {unknown} are not varied ids; choose from {spil.envs.RL_ENV_IDS}")
    for key in (
        "steps",
        "seeds",
        "eval_every",
        "eval_episodes",
        "final_episodes",
        "reference_episodes",
    ):
        value = getattr(args, key)
        if value is not None:
            if value < 1:
                p.error(f"--{key.replace('_', '-')} must be >= 1, got {value}")
            cfg[key] = value
            if key in ("steps", "eval_every"):
                cfg.pop(f"{key}_by_id", None)

    import gymnasium as gym

    out: dict = {"budget": {**cfg, "quick": bool(args.quick)}, "envs": {}}
    for env_id in cfg["ids"]:
        probe = gym.make(env_id)
        names = learners_for(probe, ppo=env_id in cfg["ppo_ids"])
        probe.close()
        entry = references(env_id, cfg["reference_episodes"])
        print(f"{env_id}: prior {entry['prior']}, random {entry['random']}", flush=True)
        for name in names:
            runs = []
            for seed in range(cfg["seeds"]):
                run = train(env_id, name, seed, cfg)
                print(
                    f"  {name} seed {seed}: success {run['success_rate']:.2f}, "
                    f"return {run['return']:.1f}, {run['wall_s']:.0f} s, "
                    f"curve {run['curve']['success_rate']}",
                    flush=True,
                )
                runs.append(run)
            entry[name] = {
                "success_rate": float(np.mean([r["success_rate"] for r in runs])),
                "return": float(np.mean([r["return"] for r in runs])),
                "steps": id_budget(cfg, env_id)[0],
                "wall_s": float(np.mean([r["wall_s"] for r in runs])),
                "per_seed": runs,
            }
        out["envs"][env_id] = entry
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            stem = env_id.split("/")[-1]
            plot(env_id, entry, args.out / f"benchmark_rl_{stem}.png")
        if args.json is not None:  # after every id: a long run keeps what it has
            from spil.io import save_json

            save_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
