"""stable-baselines3 PPO and SAC baselines on any spil env, budgeted in episodes.

The hyperparameters are rl-baselines3-zoo's tuned values for the pybullet locomotion tasks
(``HalfCheetahBulletEnv-v0`` defaults in ``hyperparams/ppo.yml`` and ``sac.yml``), with
the changes this problem forces, each stated in :data:`HYPERPARAMS`:

* PPO runs 4 environments instead of 16 (a 2-core machine; it also keeps 10 episodes per
  update, so the 100-episode budget gets 10 policy updates instead of 2).
* SAC warms up for 10 episodes (the zoo's ``learning_starts = 10000`` steps would be half
  of the 100-episode budget at T = 200; the zoo's own real-robot entry also uses
  "10 episodes of warm-up").

Everything runs on ``device="cpu"`` with one torch thread. Evaluation uses SB3's
``EvalCallback`` with ``deterministic=True`` in a separate environment; its episode
return is ``-J`` (spil envs reward ``-KL_t`` per step), so the learning curve is the cost
of the deterministic policy, comparable to the PI^BB / CMA-ES mean. The point at ``B``
episodes evaluates the policy SB3 holds after ``B`` episodes of interaction (for PPO: the
last *completed* update; data of a partially collected rollout buffer is not used yet).

Security note
-------------
Models are saved as SB3 ``.zip`` files (plus ``vecnormalize.pkl`` and, for SAC, the replay
buffer). SB3 stores parts of them with (cloud)pickle, so **loading an untrusted SB3 zip runs
arbitrary code**: only load files you produced yourself.

Reproducibility
---------------
A run is seeded (``seed`` for the model and the training envs, ``seed + 10_000`` for the
evaluation env) and repeatable on the same machine and library versions. Resuming from a
checkpoint continues the run statistically, not bit-identically: the torch RNG and the
PPO rollout buffer are not part of an SB3 zip.
"""

from __future__ import annotations

import importlib.util
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from spil.imitation.io import load_json, save_json

__all__ = ["HYPERPARAMS", "episode_length", "train_sb3"]

HYPERPARAMS: dict[str, dict] = {
    "ppo": {
        # rl-zoo3 ppo.yml, HalfCheetahBulletEnv-v0 (&pybullet-defaults)
        "normalize": True,
        "n_envs": 4,  # zoo: 16
        "n_steps": 512,
        "batch_size": 128,
        "gamma": 0.99,
        "gae_lambda": 0.9,
        "n_epochs": 20,
        "ent_coef": 0.0,
        "sde_sample_freq": 4,
        "max_grad_norm": 0.5,
        "vf_coef": 0.5,
        "learning_rate": 3e-5,
        "use_sde": True,
        "clip_range": 0.4,
        "policy_kwargs": {
            "log_std_init": -2.0,
            "ortho_init": False,
            "activation_fn": "relu",
            "net_arch": {"pi": [256, 256], "vf": [256, 256]},
        },
    },
    "sac": {
        # rl-zoo3 sac.yml, HalfCheetahBulletEnv-v0 (&pybullet-defaults)
        "normalize": False,
        "n_envs": 1,
        "learning_rate": 7.3e-4,
        "buffer_size": 300_000,
        "batch_size": 256,
        "ent_coef": "auto",
        "gamma": 0.98,
        "tau": 0.02,
        "train_freq": 8,
        "gradient_steps": 8,
        "learning_starts_episodes": 10,  # zoo: learning_starts = 10000 steps
        "use_sde": True,
        "policy_kwargs": {"log_std_init": -3.0, "net_arch": [400, 300]},
    },
}


def _register(env_id: str) -> None:
    if env_id.startswith("spil/"):
        import spil.envs  # noqa: F401  (registers the spil/ ids in this process)


def episode_length(env_id: str, env_kwargs: dict | None = None) -> int:
    """Steps per episode ``T``: the first of the env's ``max_episode_steps`` (the registered
    ``TimeLimit``) and its own ``T``/``n_steps`` (an env made shorter truncates itself)."""
    import gymnasium

    _register(env_id)

    env = gymnasium.make(env_id, **(env_kwargs or {}))
    try:
        limit = None
        if env.spec is not None and env.spec.max_episode_steps:
            limit = int(env.spec.max_episode_steps)
        for owner in (env.unwrapped, getattr(env.unwrapped, "task", None)):
            for name in ("T", "n_steps", "episode_steps"):
                value = getattr(owner, name, None)
                if isinstance(value, (int, np.integer)) and value > 0:
                    return int(value) if limit is None else min(int(value), limit)
        if limit is not None:
            return limit
        # Fall back to counting the steps of one episode with zero actions.
        env.reset(seed=0)
        zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
        for steps in range(1, 1_000_001):
            _, _, terminated, truncated, _ = env.step(zero)
            if terminated or truncated:
                return steps
    finally:
        env.close()
    raise ValueError(f"cannot tell the episode length of {env_id}; give max_episode_steps")


def _merged(algo: str, overrides: dict | None) -> dict:
    if algo not in HYPERPARAMS:
        raise ValueError(f"algo must be one of {sorted(HYPERPARAMS)}, got {algo!r}")
    if overrides is not None and not isinstance(overrides, dict):
        raise TypeError(f"hyperparams must be a dict, got {type(overrides).__name__}")
    # Any SB3 constructor argument may be overridden; a misspelt one is a TypeError from SB3.
    return {**HYPERPARAMS[algo], **(overrides or {})}


def _policy_kwargs(raw: dict) -> dict:
    import torch

    out = dict(raw)
    act = out.get("activation_fn")
    if isinstance(act, str):
        table = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh, "gelu": torch.nn.GELU}
        if act not in table:
            raise ValueError(f"activation_fn must be one of {sorted(table)}, got {act!r}")
        out["activation_fn"] = table[act]
    return out


def _make_envs(
    env_id: str,
    env_kwargs: dict | None,
    n_envs: int,
    seed: int,
    normalize: bool,
    gamma: float,
    training: bool,
) -> Any:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=dict(env_kwargs or {}))
    if normalize:
        venv = VecNormalize(
            venv, norm_obs=True, norm_reward=training, gamma=gamma, training=training
        )
    return venv


def _fsync(path: Path) -> None:
    """Flush ``path``'s data to disk (SB3 writes and closes the file itself)."""
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def _atomic_model_save(model: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    model.save(tmp)
    _fsync(tmp)
    os.replace(tmp, path)


def _atomic_pickle_save(save_fn: Callable[[Path], object], path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    save_fn(tmp)
    _fsync(tmp)
    os.replace(tmp, path)


def train_sb3(
    algo: str,
    env_id: str,
    *,
    n_episodes: int,
    seed: int = 0,
    out_dir: str | Path,
    env_kwargs: dict | None = None,
    eval_every_episodes: int = 10,
    n_eval_episodes: int = 1,
    hyperparams: dict | None = None,
    tensorboard: bool = True,
    progress: bool = True,
    resume: bool = True,
) -> dict:
    """Train PPO or SAC for ``n_episodes`` episodes; evaluate the deterministic policy.

    Parameters
    ----------
    algo : {"ppo", "sac"}
    env_id : str
        Any registered Gymnasium id (``import envs`` registers the ``spil/`` ones).
    n_episodes : int
        Budget in episodes of ``T`` steps (``n_episodes * T`` environment steps).
    seed : int
    out_dir : path
        Receives ``model.zip`` (final), ``checkpoint.zip`` (+ normalisation / replay buffer),
        ``curve.json`` (the learning curve, written at every evaluation) and ``tb/``
        (TensorBoard logs).
    eval_every_episodes : int
        Evaluation (and checkpoint) period. Raised (with a warning) to the next value for
        which ``eval_every_episodes * T`` is divisible by ``n_envs``, so that evaluations fall
        on episode boundaries (e.g. T = 599 on the KUKA writing env with 4 PPO envs).
    n_eval_episodes : int
        Deterministic evaluation episodes per point (1 suffices for a deterministic env).
    hyperparams : dict, optional
        Overrides of :data:`HYPERPARAMS` (any SB3 constructor argument).
    resume : bool
        Continue from ``checkpoint.zip`` / ``curve.json`` in ``out_dir`` if present.

    Returns
    -------
    dict
        ``{"episodes": [...], "cost": [...], "wall_s": [...], "final_cost", "T", "algo",
        "seed", "model_path"}``; ``cost`` is ``-return`` of the deterministic policy.
    """
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    torch.set_num_threads(1)
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)):
        raise TypeError(f"n_episodes must be an int, got {type(n_episodes).__name__}")
    if n_episodes < 1 or eval_every_episodes < 1 or n_eval_episodes < 1:
        raise ValueError("n_episodes, eval_every_episodes and n_eval_episodes must be >= 1")
    params = _merged(algo, hyperparams)
    n_envs = int(params.pop("n_envs"))
    normalize = bool(params.pop("normalize"))
    T = episode_length(env_id, env_kwargs)
    if "learning_starts_episodes" in params:
        params["learning_starts"] = int(params.pop("learning_starts_episodes")) * T
    params["policy_kwargs"] = _policy_kwargs(params.get("policy_kwargs", {}))
    requested = int(eval_every_episodes)
    while (eval_every_episodes * T) % n_envs:
        eval_every_episodes += 1
    if eval_every_episodes != requested:
        warnings.warn(
            f"eval_every_episodes raised from {requested} to {eval_every_episodes} so that "
            f"evaluations fall on episode boundaries (T = {T}, n_envs = {n_envs})",
            stacklevel=2,
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    curve_path, ckpt_path = out / "curve.json", out / "checkpoint.zip"
    vecnorm_path, buffer_path = out / "vecnormalize.pkl", out / "replay_buffer.pkl"
    total_steps = int(n_episodes) * T
    gamma = float(params.get("gamma", 0.99))

    venv = _make_envs(env_id, env_kwargs, n_envs, seed, normalize, gamma, training=True)
    eval_env = _make_envs(env_id, env_kwargs, 1, seed + 10_000, normalize, gamma, training=False)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    curve = None
    if resume and curve_path.exists() and ckpt_path.exists():
        curve = load_json(curve_path)
        if curve.get("algo") != algo or curve.get("seed") != seed or curve.get("T") != T:
            raise ValueError(f"{out} holds a run of another algo/seed/env; use another out_dir")
        if normalize and vecnorm_path.exists():
            from stable_baselines3.common.vec_env import VecNormalize

            venv = VecNormalize.load(str(vecnorm_path), venv.venv)
            venv.training = True
        model = cls.load(ckpt_path, env=venv, device="cpu")
        if algo == "sac" and buffer_path.exists():
            model.load_replay_buffer(buffer_path)
    else:
        if tensorboard and importlib.util.find_spec("tensorboard") is None:
            warnings.warn(
                "tensorboard is not installed (pip install 'spil[bench]'); no TensorBoard logs",
                stacklevel=2,
            )
            tensorboard = False
        tb = str(out / "tb") if tensorboard else None
        model = cls(
            "MlpPolicy", venv, seed=seed, device="cpu", verbose=0, tensorboard_log=tb, **params
        )
        # Point 0 of the curve: the untrained deterministic policy.
        if normalize:
            from stable_baselines3.common.vec_env import sync_envs_normalization

            sync_envs_normalization(venv, eval_env)
        ret, _ = evaluate_policy(
            model, eval_env, n_eval_episodes=n_eval_episodes, deterministic=True
        )
        curve = {
            "algo": algo,
            "seed": seed,
            "T": T,
            "env_id": env_id,
            "episodes": [0],
            "cost": [-float(ret)],
            "wall_s": [0.0],
            "hyperparams": repr(params),
        }
        save_json(curve_path, curve)

    done_steps = int(curve["episodes"][-1]) * T
    wall_offset = float(curve["wall_s"][-1])
    t0 = time.perf_counter()

    class _RecordAndCheckpoint(BaseCallback):
        """Called by EvalCallback after each evaluation: log the point, then checkpoint."""

        def _on_step(self) -> bool:
            episodes = int(round(self.num_timesteps / T))
            curve["episodes"].append(episodes)
            curve["cost"].append(-float(self.parent.last_mean_reward))
            curve["wall_s"].append(wall_offset + time.perf_counter() - t0)
            _atomic_model_save(self.model, ckpt_path)
            if normalize:
                _atomic_pickle_save(
                    lambda p: self.model.get_vec_normalize_env().save(str(p)), vecnorm_path
                )
            if algo == "sac":
                _atomic_pickle_save(self.model.save_replay_buffer, buffer_path)
            save_json(curve_path, curve)  # written last: the commit marker
            return True

    remaining = total_steps - done_steps
    if remaining > 0:
        eval_cb = EvalCallback(
            eval_env,
            callback_after_eval=_RecordAndCheckpoint(),
            n_eval_episodes=n_eval_episodes,
            eval_freq=eval_every_episodes * T // n_envs,
            deterministic=True,
            verbose=0,
            warn=False,
        )
        callbacks = [eval_cb]
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(
                total=n_episodes,
                initial=done_steps // T,
                unit="episode",
                desc=f"{algo} {env_id}",
                leave=False,
            )

            class _Progress(BaseCallback):
                def _on_step(self) -> bool:
                    bar.n = min(self.num_timesteps // T, n_episodes)
                    if self.n_calls % 50 == 0:
                        bar.refresh()
                    return True

            callbacks.append(_Progress())
        try:
            model.learn(
                total_timesteps=remaining,
                callback=CallbackList(callbacks),
                reset_num_timesteps=False,
                tb_log_name=algo,
            )
        finally:
            if bar is not None:
                bar.close()
    final_path = out / "model.zip"
    _atomic_model_save(model, final_path)
    if normalize:
        _atomic_pickle_save(lambda p: model.get_vec_normalize_env().save(str(p)), vecnorm_path)
    venv.close()
    eval_env.close()
    # Only evaluation points within the budget count (PPO may overshoot to a full update).
    keep = [i for i, e in enumerate(curve["episodes"]) if e <= n_episodes]
    result = {
        "algo": algo,
        "seed": seed,
        "T": T,
        "env_id": env_id,
        "episodes": [curve["episodes"][i] for i in keep],
        "cost": [curve["cost"][i] for i in keep],
        "wall_s": [curve["wall_s"][i] for i in keep],
        "model_path": str(final_path),
    }
    result["final_cost"] = result["cost"][-1]
    return result
