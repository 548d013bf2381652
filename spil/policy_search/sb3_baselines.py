"""stable-baselines3 PPO and SAC baselines on any spil env, budgeted in episodes.

The hyperparameters are rl-baselines3-zoo's tuned values for the pybullet locomotion tasks
(``HalfCheetahBulletEnv-v0`` defaults in ``hyperparams/ppo.yml`` and ``sac.yml``), with
the changes this problem forces, each stated in :data:`HYPERPARAMS`:

* PPO runs 4 environments instead of 16 (a 2-core machine; it also keeps 10 episodes per
  update, so the 100-episode budget gets 10 policy updates instead of 2).
* SAC warms up for 10 episodes (the zoo's ``learning_starts = 10000`` steps would be half
  of the 100-episode budget at T = 200; the zoo's own real-robot entry also uses
  "10 episodes of warm-up").

Everything runs on ``device="cpu"`` with one torch thread unless the hyperparameters say
``device="cuda"`` (e.g. for a sweep job given a GPU through Ray resources). Evaluation uses SB3's
``EvalCallback`` with ``deterministic=True`` in a separate environment; its episode
return is ``-J`` (spil envs reward ``-KL_t`` per step), so the learning curve is the cost
of the deterministic policy, comparable to the PI^BB / CMA-ES mean. The point at ``B``
episodes evaluates the policy SB3 holds after ``B`` episodes of interaction (for PPO: the
last *completed* update; data of a partially collected rollout buffer is not used yet).

Security note
-------------
Models are saved as SB3 ``.zip`` files (plus ``vecnormalize.pkl`` and, for SAC, the replay
buffer). SB3 stores parts of them with (cloud)pickle, so **loading an untrusted SB3 zip runs
arbitrary code**: only load files you produced yourself. :func:`train_sb3` therefore resumes
only when asked (``existing="resume"``), and only from checkpoint files whose sha256 the
run recorded in its ``curve.json`` when it wrote them; a planted or altered file is refused
before it is opened.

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

from spil._util.checks import check_choice
from spil.io import load_json, save_json
from spil.policy_search._files import (
    CorruptStateError,
    DirectoryLock,
    confined_file,
    remove_orphans,
    sha256_file,
)

__all__ = ["HYPERPARAMS", "EXISTING", "RUN_FILES", "delete_run", "episode_length", "train_sb3"]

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


#: What ``train_sb3`` does when ``out_dir`` already holds a run.
EXISTING = ("error", "resume", "restart")

#: The files of a run in ``out_dir`` (``tb/`` too); ``existing="restart"`` deletes them.
RUN_FILES = (
    "model.zip",
    "vecnormalize.pkl",
    "checkpoint.zip",
    "checkpoint_vecnormalize.pkl",
    "checkpoint_replay_buffer.pkl",
    "curve.json",
    "result.json",
    "learning_curve.png",
)
_CKPT_FILES = ("checkpoint.zip", "checkpoint_vecnormalize.pkl", "checkpoint_replay_buffer.pkl")


def delete_run(out_dir: str | Path) -> list[str]:
    """Delete the files of a :func:`train_sb3` run in ``out_dir`` (nothing else); their names."""
    import shutil

    out = Path(out_dir)
    removed = []
    for name in RUN_FILES:
        if (out / name).is_file():
            (out / name).unlink()
            removed.append(name)
    if (out / "tb").is_dir():
        shutil.rmtree(out / "tb")
        removed.append("tb/")
    return removed


def _verified_checkpoint(out: Path, curve: dict) -> dict[str, Path]:
    """The checkpoint files this run wrote, after checking their sha256 against ``curve``.

    SB3 zips and ``.pkl`` files unpickle, so only files whose hash this run recorded in its
    ``curve.json`` are loaded; anything else is refused before it is opened.
    """
    recorded = curve.get("checkpoint_sha256")
    if not isinstance(recorded, dict) or "checkpoint.zip" not in recorded:
        raise CorruptStateError(
            f"{out / 'curve.json'} records no checkpoint hash (written by an older spil, or "
            "not by train_sb3): refusing to unpickle its checkpoint; restart the run"
        )
    files = {}
    for name, digest in recorded.items():
        if name not in _CKPT_FILES:
            raise CorruptStateError(f"{out / 'curve.json'} names an unexpected file {name!r}")
        path = confined_file(out, name, "checkpoint file")
        if not path.is_file() or sha256_file(path) != digest:
            raise CorruptStateError(
                f"{path} is not the file this run wrote (its sha256 differs from the one in "
                "curve.json): refusing to unpickle it"
            )
        files[name] = path
    return files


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
    existing: str = "error",
) -> dict:
    """Train PPO or SAC for ``n_episodes`` episodes; evaluate the deterministic policy.

    Parameters
    ----------
    algo : {"ppo", "sac"}
    env_id : str
        Any registered Gymnasium id (``import spil.envs`` registers the ``spil/`` ones).
    n_episodes : int
        Budget in episodes of ``T`` steps (``n_episodes * T`` environment steps). PPO trains
        in whole updates of ``n_steps * n_envs`` steps, so it may train past the budget
        (``trained_episodes`` in the result says how far; ``notes`` says why).
    seed : int
    out_dir : path
        Receives ``model.zip`` and ``vecnormalize.pkl`` (the final model and, for PPO, its
        normalisation statistics), ``checkpoint.zip`` (+ ``checkpoint_vecnormalize.pkl`` /
        ``checkpoint_replay_buffer.pkl``), ``curve.json`` (the learning curve and the
        sha256 of the checkpoint files, written at every evaluation) and ``tb/``
        (TensorBoard logs). Locked for the run (a second run in it fails with
        :class:`~spil.policy_search._files.RunDirectoryBusy`); temporary files of a killed
        run are removed.
    eval_every_episodes : int
        Evaluation (and checkpoint) period. Raised (with a warning) to the next value for
        which ``eval_every_episodes * T`` is divisible by ``n_envs``, so that evaluations fall
        on episode boundaries (e.g. T = 599 on the KUKA writing env with 4 PPO envs).
    n_eval_episodes : int
        Deterministic evaluation episodes per point (1 suffices for a deterministic env).
    hyperparams : dict, optional
        Overrides of :data:`HYPERPARAMS` (any SB3 constructor argument).
    existing : {"error", "resume", "restart"}
        If ``out_dir`` holds a run (``curve.json``): refuse (``FileExistsError``, default),
        continue it from its checkpoint — only if every checkpoint file still has the
        sha256 this run recorded (:class:`~spil.policy_search._files.CorruptStateError`
        otherwise, before anything is unpickled) — or delete its files and start over.

    Returns
    -------
    dict
        ``{"episodes": [...], "cost": [...], "wall_s": [...], "final_cost",
        "trained_episodes", "gradient_updates", "notes", "T", "algo", "seed",
        "model_path"}``; ``cost`` is ``-return`` of the deterministic policy at each
        evaluation within the budget, and ``final_cost`` that of ``model.zip`` as saved,
        re-loaded and evaluated with its own ``vecnormalize.pkl`` in a fresh env.
    """
    check_choice(existing, "existing", EXISTING)
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)):
        raise TypeError(f"n_episodes must be an int, got {type(n_episodes).__name__}")
    if n_episodes < 1 or eval_every_episodes < 1 or n_eval_episodes < 1:
        raise ValueError("n_episodes, eval_every_episodes and n_eval_episodes must be >= 1")
    params = _merged(algo, hyperparams)
    out = Path(out_dir)
    with DirectoryLock(out):
        remove_orphans(out)
        if existing == "restart":
            delete_run(out)
        return _train(
            algo,
            env_id,
            int(n_episodes),
            seed,
            out,
            env_kwargs,
            int(eval_every_episodes),
            int(n_eval_episodes),
            params,
            tensorboard,
            progress,
            resume=existing == "resume",
        )


def _evaluate_saved(
    cls: Any,
    model_path: Path,
    vecnorm_path: Path | None,
    env_id: str,
    env_kwargs: dict | None,
    seed: int,
    n_eval_episodes: int,
) -> float:
    """``-return`` of the deterministic policy of a saved model, in a fresh env."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecNormalize

    venv = _make_envs(env_id, env_kwargs, 1, seed, False, 0.99, training=False)
    if vecnorm_path is not None:
        venv = VecNormalize.load(str(vecnorm_path), venv)
        venv.training, venv.norm_reward = False, False
    try:
        model = cls.load(model_path, device="cpu")
        ret, _ = evaluate_policy(model, venv, n_eval_episodes=n_eval_episodes, deterministic=True)
    finally:
        venv.close()
    return -float(ret)


def _train(
    algo: str,
    env_id: str,
    n_episodes: int,
    seed: int,
    out: Path,
    env_kwargs: dict | None,
    eval_every_episodes: int,
    n_eval_episodes: int,
    params: dict,
    tensorboard: bool,
    progress: bool,
    resume: bool,
) -> dict:
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    torch.set_num_threads(1)
    n_envs = int(params.pop("n_envs"))
    normalize = bool(params.pop("normalize"))
    device = params.pop("device", "cpu")  # e.g. "cuda" for a job given a GPU by Ray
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
            stacklevel=3,
        )
    curve_path = out / "curve.json"
    ckpt_path = out / "checkpoint.zip"
    ckpt_vecnorm, ckpt_buffer = (
        out / "checkpoint_vecnormalize.pkl",
        out / ("checkpoint_replay_buffer.pkl"),
    )
    final_path, final_vecnorm = out / "model.zip", out / "vecnormalize.pkl"
    total_steps = n_episodes * T
    gamma = float(params.get("gamma", 0.99))

    curve = None
    if curve_path.exists():
        if not resume:
            raise FileExistsError(
                f"{out} holds a run already ({curve_path.name}): resume it (--resume, "
                "existing='resume'), start over (--fresh, existing='restart') or choose "
                "another output directory"
            )
        curve = load_json(curve_path)
        if curve.get("algo") != algo or curve.get("seed") != seed or curve.get("T") != T:
            raise ValueError(f"{out} holds a run of another algo/seed/env; use another out_dir")
        if curve.get("checkpoint_sha256") is None and len(curve.get("episodes", [])) == 1:
            curve = None  # killed before its first checkpoint: nothing to resume
    venv = _make_envs(env_id, env_kwargs, n_envs, seed, normalize, gamma, training=True)
    eval_env = _make_envs(env_id, env_kwargs, 1, seed + 10_000, normalize, gamma, training=False)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    if curve is not None:
        files = _verified_checkpoint(out, curve)
        if normalize:
            from stable_baselines3.common.vec_env import VecNormalize

            venv = VecNormalize.load(str(files["checkpoint_vecnormalize.pkl"]), venv.venv)
            venv.training = True
        model = cls.load(files["checkpoint.zip"], env=venv, device=device)
        if "checkpoint_replay_buffer.pkl" in files:
            model.load_replay_buffer(files["checkpoint_replay_buffer.pkl"])
    else:
        if tensorboard and importlib.util.find_spec("tensorboard") is None:
            warnings.warn(
                "tensorboard is not installed (pip install 'spil[bench]'); no TensorBoard logs",
                stacklevel=3,
            )
            tensorboard = False
        tb = str(out / "tb") if tensorboard else None
        model = cls(
            "MlpPolicy", venv, seed=seed, device=device, verbose=0, tensorboard_log=tb, **params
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
            "checkpoint_sha256": None,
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
            written = [ckpt_path]
            _atomic_model_save(self.model, ckpt_path)
            if normalize:
                _atomic_pickle_save(
                    lambda p: self.model.get_vec_normalize_env().save(str(p)), ckpt_vecnorm
                )
                written.append(ckpt_vecnorm)
            if algo == "sac":
                _atomic_pickle_save(self.model.save_replay_buffer, ckpt_buffer)
                written.append(ckpt_buffer)
            curve["checkpoint_sha256"] = {p.name: sha256_file(p) for p in written}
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
    _atomic_model_save(model, final_path)
    if normalize:
        _atomic_pickle_save(lambda p: model.get_vec_normalize_env().save(str(p)), final_vecnorm)
    elif final_vecnorm.exists():
        final_vecnorm.unlink()
    venv.close()
    eval_env.close()
    final_cost = _evaluate_saved(
        cls,
        final_path,
        final_vecnorm if normalize else None,
        env_id,
        env_kwargs,
        seed + 10_000,
        n_eval_episodes,
    )
    trained_steps = int(model.num_timesteps)
    trained_episodes = trained_steps / T
    if trained_episodes == int(trained_episodes):
        trained_episodes = int(trained_episodes)
    gradient_updates = int(getattr(model, "_n_updates", 0))
    notes = _notes(algo, params, n_envs, T, n_episodes, trained_steps, gradient_updates)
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
        "final_cost": final_cost,
        "final_cost_of": "model.zip" + (" with vecnormalize.pkl" if normalize else ""),
        # what scripts/enjoy.py checks before it unpickles the saved files
        "model_sha256": {
            p.name: sha256_file(p) for p in (final_path, final_vecnorm) if p.is_file()
        },
        "requested_episodes": n_episodes,
        "trained_episodes": trained_episodes,
        "gradient_updates": gradient_updates,
        "notes": notes,
    }
    return result


def _notes(
    algo: str,
    params: dict,
    n_envs: int,
    T: int,
    n_episodes: int,
    trained_steps: int,
    gradient_updates: int,
) -> list[str]:
    """Plain statements of what the budget bought, for the CLI to print."""
    notes = []
    if algo == "ppo":
        per_update = int(params.get("n_steps", 2048)) * n_envs
        if trained_steps > n_episodes * T:
            notes.append(
                f"PPO trains in whole updates of n_steps x n_envs = {per_update} steps "
                f"({per_update / T:g} episodes): {n_episodes} episode(s) requested, "
                f"{trained_steps / T:g} trained ({gradient_updates} gradient steps)"
            )
    if algo == "sac" and gradient_updates == 0:
        starts = int(params.get("learning_starts", 100))
        notes.append(
            f"SAC did not train: learning_starts = {starts} steps ({starts / T:g} episodes) "
            f"is not below the {n_episodes}-episode budget; model.zip is the untrained policy"
        )
    return notes
