"""stable-baselines3 baselines (SAC, TQC, TD3, PPO, ARS) on any Gymnasium id, budgeted in
episodes.

The learners, their rl-baselines3-zoo hyperparameters and the HER / gSDE choices on goal
and discrete ids are :mod:`spil.policy_search.sb3_algos`. Everything runs on
``device="cpu"`` with one torch thread unless the hyperparameters say ``device="cuda"``
(e.g. for a sweep job given a GPU through Ray resources). The deterministic policy is
evaluated in a separate environment every ``eval_every_episodes`` episodes of training;
its episode return is ``-J`` (spil envs reward ``-KL_t`` per step), so the learning curve
is the cost of the deterministic policy, comparable to the PI^BB / CMA-ES mean. The point
at ``B`` episodes evaluates the policy SB3 holds after ``B`` episodes of interaction (for
PPO and ARS: the last *completed* update).

Files and trust
---------------
A run writes, into its ``out_dir`` only: ``model.zip`` and ``checkpoint.zip`` (SB3 zips
with the run's spec inside, :mod:`spil.policy_search.sb3_files`), the VecNormalize
statistics and the replay buffer as spil ``.npz`` files, ``curve.json`` and, with
TensorBoard, ``tb/`` — SB3's logger is pointed there (never at the system temp dir).
Nothing is ever unpickled: a resume rebuilds the model from the checkpoint's spec and loads
only its tensors, so a planted checkpoint cannot run code whatever JSON is planted beside
it. The sha256 recorded in ``curve.json`` guards against a modified or corrupted checkpoint
(integrity), not against an author.

Reproducibility
---------------
A run is seeded (``seed`` for the model and the training envs, ``seed + 10_000`` for the
evaluation env) and repeatable on the same machine and library versions. Resuming from a
checkpoint continues the run statistically, not bit-identically: the torch RNG and the
PPO rollout buffer are not part of a checkpoint.
"""

from __future__ import annotations

import importlib.util
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from spil._util.checks import check_choice, check_int
from spil.io import load_json, save_json
from spil.policy_search._env_checks import EnvIdError, _register, probe_env
from spil.policy_search._files import (
    CorruptStateError,
    DirectoryLock,
    confined_file,
    remove_orphans,
    sha256_file,
)
from spil.policy_search.sb3_algos import ALGORITHMS, HYPERPARAMS, model_spec
from spil.policy_search.sb3_files import (
    load_model,
    load_replay_buffer,
    load_vecnormalize,
    save_model,
    save_replay_buffer,
    save_vecnormalize,
)

__all__ = [
    "ALGORITHMS",
    "HYPERPARAMS",
    "EXISTING",
    "RUN_FILES",
    "EnvIdError",
    "delete_run",
    "episode_length",
    "sb3_run_spec",
    "train_sb3",
]

_ = _register  # re-exported: pool workers register the spil ids through it

#: What ``train_sb3`` does when ``out_dir`` already holds a run.
EXISTING = ("error", "resume", "restart")

_CKPT = {
    "model": "checkpoint.zip",
    "vecnormalize": "checkpoint_vecnormalize.npz",
    "replay_buffer": "checkpoint_replay_buffer.npz",
}
_FINAL = {"model": "model.zip", "vecnormalize": "vecnormalize.npz"}
#: The pickle files of runs written by older spil versions (deleted by a restart).
_LEGACY = ("vecnormalize.pkl", "checkpoint_vecnormalize.pkl", "checkpoint_replay_buffer.pkl")
#: The files of a run in ``out_dir`` (``tb/`` too); ``existing="restart"`` deletes them.
RUN_FILES = (
    *_FINAL.values(),
    *_CKPT.values(),
    *_LEGACY,
    "curve.json",
    "result.json",
    "learning_curve.png",
)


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


def episode_length(env_id: str, env_kwargs: dict | None = None) -> int:
    """Steps per episode ``T``: the first of the env's ``max_episode_steps`` (the registered
    ``TimeLimit``) and its own ``T``/``n_steps`` (an env made shorter truncates itself)."""
    return probe_env(env_id, env_kwargs).T


def sb3_run_spec(
    algo: str,
    env_id: str,
    env_kwargs: Mapping | None = None,
    hyperparams: Mapping | None = None,
    seed: int = 0,
) -> dict:
    """The spec of a :func:`train_sb3` run, validated against the env's own constraints
    before anything trains (the env is built once with ``env_kwargs``).

    Raises
    ------
    EnvIdError
        For an id Gymnasium does not know.
    ValueError, TypeError
        For env kwargs the env refuses, an algorithm that cannot act in its spaces, or a
        hyperparameter that is not the algorithm's; the message names it.
    """
    seed = check_int(seed, "seed", 0)
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")
    env = probe_env(env_id, env_kwargs)
    return model_spec(algo, env, env_kwargs, hyperparams, seed=seed)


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
    eval_seeds: Sequence[int] | None = None,
    hyperparams: dict | None = None,
    tensorboard: bool = True,
    progress: bool = True,
    existing: str = "error",
) -> dict:
    """Train an SB3 learner for ``n_episodes`` episodes; evaluate the deterministic policy.

    Parameters
    ----------
    algo : {"sac", "tqc", "td3", "ppo", "ars"}
    env_id : str
        Any registered Gymnasium id (``import spil.envs`` registers the ``spil/`` ones).
    n_episodes : int
        Budget in episodes of ``T`` steps (``n_episodes * T`` environment steps). PPO and
        ARS train in whole updates, so they may train past the budget
        (``trained_episodes`` in the result says how far; ``notes`` says why).
    seed : int
    out_dir : path
        Receives the files listed in the module notes. Locked for the run (a second run in
        it fails with :class:`~spil.policy_search._files.RunDirectoryBusy`); temporary files
        of a killed run are removed.
    eval_every_episodes : int
        Evaluation (and checkpoint) period. Raised (with a warning) to the next value for
        which ``eval_every_episodes * T`` is divisible by ``n_envs``, so that evaluations fall
        on episode boundaries (e.g. T = 599 on the KUKA writing env with 4 PPO envs).
    n_eval_episodes : int
        Deterministic evaluation episodes per point (1 suffices for a deterministic env).
    eval_seeds : sequence of int, optional
        Evaluate instead on one episode per reset seed of this list, the same episodes at
        every point (held-out tasks, common to every run given them); the curve then also
        holds ``success_rate`` (the fraction of episodes with ``info["is_success"]``) and
        ``return`` (the mean return). Replaces ``n_eval_episodes``.
    hyperparams : dict, optional
        Overrides of :data:`HYPERPARAMS` (SB3 constructor arguments or spil's own keys), as
        JSON values.
    existing : {"error", "resume", "restart"}
        If ``out_dir`` holds a run (``curve.json``): refuse (``FileExistsError``, default),
        continue it from its checkpoint (only if every checkpoint file still has the sha256
        the run recorded: :class:`~spil.policy_search._files.CorruptStateError` otherwise),
        or delete its files and start over.

    Returns
    -------
    dict
        ``{"episodes": [...], "cost": [...], "wall_s": [...], "final_cost",
        ("success_rate": [...], "return": [...], "final_success_rate" with ``eval_seeds``)
        "trained_episodes", "gradient_updates", "notes", "T", "algo", "seed",
        "model_path", ...}``; ``cost`` is ``-return`` of the deterministic policy at each
        evaluation within the budget, and ``final_cost`` that of ``model.zip`` as saved,
        re-loaded (tensors only) and evaluated with its own statistics in a fresh env.
    """
    check_choice(existing, "existing", EXISTING)
    n_episodes = check_int(n_episodes, "n_episodes", 1)
    eval_every_episodes = check_int(eval_every_episodes, "eval_every_episodes", 1)
    n_eval_episodes = check_int(n_eval_episodes, "n_eval_episodes", 1)
    seeds = _check_seeds(eval_seeds)
    spec = sb3_run_spec(algo, env_id, env_kwargs, hyperparams, seed)
    device = str((hyperparams or {}).get("device", "cpu"))
    out = Path(out_dir)
    with DirectoryLock(out):
        remove_orphans(out)
        if existing == "restart":
            delete_run(out)
        run = _Run(spec, out, n_episodes, eval_every_episodes, n_eval_episodes, device)
        run.eval_seeds = seeds
        return run.train(resume=existing == "resume", tensorboard=tensorboard, progress=progress)


class _Run:
    """One :func:`train_sb3` call, in named steps: prepare the envs, restore or start the
    model, learn with evaluations and checkpoints, save and re-evaluate the final model."""

    def __init__(
        self, spec: dict, out: Path, n_episodes: int, eval_every: int, n_eval: int, device: str
    ) -> None:
        self.spec, self.out, self.device = spec, out, device
        self.algo, self.T, self.n_envs = spec["algo"], int(spec["T"]), int(spec["n_envs"])
        self.n_episodes, self.n_eval = n_episodes, n_eval
        self.normalize = spec["normalize"]
        self.gamma = float(spec["kwargs"].get("gamma", 0.99))
        self.eval_every = _episode_aligned(eval_every, self.T, self.n_envs)
        self.curve_path = out / "curve.json"
        self.curve: dict = {}
        self.model: Any = None
        self.eval_seeds: list[int] | None = None
        self.t0 = time.perf_counter()
        self.wall_offset = 0.0

    # --- envs ----------------------------------------------------------------------------
    def make_envs(self, n_envs: int, seed: int, training: bool) -> Any:
        """``n_envs`` envs of the spec, normalised as it says (frozen for evaluation)."""
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize

        spec = self.spec
        venv = make_vec_env(spec["env_id"], n_envs=n_envs, seed=seed, env_kwargs=spec["env_kwargs"])
        if self.normalize:
            venv = VecNormalize(
                venv,
                norm_obs=True,
                norm_reward=training and self.normalize is True,
                gamma=self.gamma,
                training=training,
            )
        return venv

    # --- the steps -----------------------------------------------------------------------
    def train(self, resume: bool, tensorboard: bool, progress: bool) -> dict:
        import torch

        torch.set_num_threads(1)
        curve = self.existing_curve(resume)
        seed = int(self.spec["seed"])
        self.venv = self.make_envs(self.n_envs, seed, training=True)
        self.eval_env = self.make_envs(1, seed + 10_000, training=False)
        try:
            if curve is not None:
                self.restore(curve)
            else:
                self.start()
            _attach_logger(self.model, self.out, tensorboard, self.algo)
            self.learn(progress)
            self.save_final()
        finally:
            self.venv.close()
            self.eval_env.close()
        return self.result()

    def existing_curve(self, resume: bool) -> dict | None:
        """The curve of the run ``out`` holds, if it is to be resumed (checked to be this run)."""
        if not self.curve_path.exists():
            return None
        if not resume:
            raise FileExistsError(
                f"{self.out} holds a run already ({self.curve_path.name}): resume it (--resume, "
                "existing='resume'), start over (--fresh, existing='restart') or choose "
                "another output directory"
            )
        curve = load_json(self.curve_path)
        spec = self.spec
        same = (
            curve.get("algo"),
            curve.get("seed"),
            curve.get("T"),
            curve.get("env_id"),
            curve.get("eval_seeds"),
        ) == (self.algo, spec["seed"], self.T, spec["env_id"], self.eval_seeds)
        if not same:
            raise ValueError(
                f"{self.out} holds a run of another algo/seed/env/evaluation; use another out_dir"
            )
        if curve.get("checkpoint_sha256") is None and len(curve.get("episodes", [])) == 1:
            return None  # killed before its first checkpoint: nothing to resume
        return curve

    def restore(self, curve: dict) -> None:
        """The model, statistics and replay buffer of the checkpoint the curve records."""
        files = _verified_checkpoint(self.out, curve)
        if self.normalize:
            stats = files[_CKPT["vecnormalize"]]
            self.venv = load_vecnormalize(stats, self.venv.venv, training=True)
            self.venv.norm_reward = self.normalize is True
        self.model, _ = load_model(
            files[_CKPT["model"]], self.venv, device=self.device, for_training=True
        )
        if _CKPT["replay_buffer"] in files:
            load_replay_buffer(self.model, files[_CKPT["replay_buffer"]])
        self.curve = curve
        self.wall_offset = float(curve["wall_s"][-1])

    def start(self) -> None:
        """A new model, and point 0 of the curve: the untrained deterministic policy."""
        from spil.policy_search.sb3_algos import build_model

        self.model = build_model(self.spec, self.venv, device=self.device)
        spec = self.spec
        self.curve = {
            "algo": self.algo,
            "seed": spec["seed"],
            "T": self.T,
            "env_id": spec["env_id"],
            "episodes": [],
            "cost": [],
            "wall_s": [],
            "hyperparams": spec["kwargs"],
            "eval_seeds": self.eval_seeds,
            "checkpoint_sha256": None,
        }
        if self.eval_seeds is not None:
            self.curve.update({"success_rate": [], "return": []})
        self.record(0, 0.0)
        save_json(self.curve_path, self.curve)

    def evaluate(self) -> dict:
        """``{"cost": -return}`` of the deterministic policy in the evaluation env (statistics
        synced), with ``success_rate`` and ``return`` on the ``eval_seeds`` if given."""
        from stable_baselines3.common.vec_env import sync_envs_normalization

        if self.normalize:
            sync_envs_normalization(self.venv, self.eval_env)
        return self.evaluate_model(self.model, self.eval_env)

    def evaluate_model(self, model: Any, venv: Any) -> dict:
        if self.eval_seeds is None:
            return {"cost": _cost_of(model, venv, self.n_eval)}
        scores = evaluate_on_seeds(model, venv, self.eval_seeds)
        return {"cost": -scores["return"], **scores}

    def record(self, episodes: int, wall_s: float) -> None:
        """Evaluate and append the point to the curve (every list the curve keeps)."""
        scores = self.evaluate()
        self.curve["episodes"].append(episodes)
        self.curve["wall_s"].append(wall_s)
        for key in ("cost", "success_rate", "return"):
            if key in self.curve:
                self.curve[key].append(scores[key])

    def checkpoint(self) -> None:
        """Log the point just evaluated, then write the checkpoint; ``curve.json`` last."""
        written = [save_model(self.model, self.out / _CKPT["model"], self.spec)]
        if self.normalize:
            written.append(save_vecnormalize(self.venv, self.out / _CKPT["vecnormalize"]))
        if ALGORITHMS[self.algo].off_policy:
            written.append(save_replay_buffer(self.model, self.out / _CKPT["replay_buffer"]))
        self.curve["checkpoint_sha256"] = {p.name: sha256_file(p) for p in written}
        save_json(self.curve_path, self.curve)  # written last: the commit marker

    def learn(self, progress: bool) -> None:
        """Train up to the budget, evaluating and checkpointing every ``eval_every`` episodes."""
        done = int(self.curve["episodes"][-1]) * self.T
        remaining = self.n_episodes * self.T - done
        if remaining <= 0:
            return
        callbacks, bar = _callbacks(self, done, progress)
        try:
            self.model.learn(
                total_timesteps=remaining,
                callback=callbacks,
                reset_num_timesteps=False,
                tb_log_name=self.algo,
            )
        finally:
            if bar is not None:
                bar.close()

    def save_final(self) -> None:
        """``model.zip`` (and its statistics), written atomically."""
        save_model(self.model, self.out / _FINAL["model"], self.spec)
        final_norm = self.out / _FINAL["vecnormalize"]
        if self.normalize:
            save_vecnormalize(self.venv, final_norm)
        elif final_norm.exists():
            final_norm.unlink()

    def evaluate_saved(self) -> dict:
        """The scores of ``model.zip`` as saved, loaded (tensors only) in a fresh env."""
        venv = self.make_envs(1, int(self.spec["seed"]) + 10_000, training=False)
        try:
            if self.normalize:
                venv = load_vecnormalize(self.out / _FINAL["vecnormalize"], venv.venv)
            model, _ = load_model(self.out / _FINAL["model"], venv, device="cpu")
            return self.evaluate_model(model, venv)
        finally:
            venv.close()

    def result(self) -> dict:
        """The result dict of :func:`train_sb3` (only points within the budget)."""
        trained_steps = int(self.model.num_timesteps)
        trained: float | int = trained_steps / self.T
        if trained == int(trained):
            trained = int(trained)
        updates = int(getattr(self.model, "_n_updates", 0))
        keep = [i for i, e in enumerate(self.curve["episodes"]) if e <= self.n_episodes]
        final_path = self.out / _FINAL["model"]
        files = [final_path, self.out / _FINAL["vecnormalize"]]
        lists = [
            k for k in ("episodes", "cost", "wall_s", "success_rate", "return") if k in self.curve
        ]
        final = self.evaluate_saved()
        extra = (
            {}
            if self.eval_seeds is None
            else {
                "eval_seeds": self.eval_seeds,
                "final_success_rate": final["success_rate"],
                "final_return": final["return"],
            }
        )
        return {
            "algo": self.algo,
            "seed": self.spec["seed"],
            "T": self.T,
            "env_id": self.spec["env_id"],
            "policy": self.spec["policy"],
            "her": self.spec["her"] is not None,
            **{k: [self.curve[k][i] for i in keep] for k in lists},
            "model_path": str(final_path),
            "final_cost": final["cost"],
            **extra,
            "final_cost_of": "model.zip" + (" with vecnormalize.npz" if self.normalize else ""),
            "model_sha256": {p.name: sha256_file(p) for p in files if p.is_file()},
            "requested_episodes": self.n_episodes,
            "trained_episodes": trained,
            "gradient_updates": updates,
            "notes": _notes(self, trained_steps, updates),
        }


def _check_seeds(seeds: Sequence[int] | None) -> list[int] | None:
    if seeds is None:
        return None
    if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Sequence) or not len(seeds):
        raise TypeError(f"eval_seeds must be a non-empty sequence of ints, got {seeds!r}")
    out = [check_int(s, f"eval_seeds[{i}]", 0) for i, s in enumerate(seeds)]
    if len(set(out)) != len(out):
        raise ValueError("eval_seeds must be distinct (one episode per seed)")
    return out


def evaluate_on_seeds(model: Any, venv: Any, seeds: Sequence[int]) -> dict:
    """Success rate and mean return of ``model``'s deterministic policy, one episode per
    reset seed of ``seeds`` in the one-env VecEnv ``venv``.

    The episode's task is the one ``reset(seed=s)`` draws, so every model evaluated on the
    same seeds meets the same tasks (paired comparisons). Success is ``info["is_success"]``
    at the episode's last step (``False`` where the env does not report it); returns are
    the env's own rewards (a ``VecNormalize`` evaluation env does not normalise them).

    Returns
    -------
    dict
        ``{"success_rate", "return", "successes": [bool], "returns": [float]}``.
    """
    if getattr(venv, "num_envs", 1) != 1:
        raise ValueError(f"evaluate_on_seeds needs a VecEnv of one env, got {venv.num_envs}")
    successes, returns = [], []
    for seed in seeds:
        venv.seed(int(seed))
        obs = venv.reset()
        total, done, infos = 0.0, False, [{}]
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, dones, infos = venv.step(action)
            total += float(reward[0])
            done = bool(dones[0])
        successes.append(bool(infos[0].get("is_success", False)))
        returns.append(total)
    return {
        "success_rate": float(np.mean(successes)),
        "return": float(np.mean(returns)),
        "successes": successes,
        "returns": returns,
    }


def _cost_of(model: Any, venv: Any, n_episodes: int) -> float:
    """``-`` the mean return of ``model``'s deterministic policy over ``n_episodes``."""
    from stable_baselines3.common.evaluation import evaluate_policy

    mean, _ = evaluate_policy(
        model, venv, n_eval_episodes=n_episodes, deterministic=True, warn=False
    )
    return -float(cast(float, mean))


def _episode_aligned(eval_every: int, T: int, n_envs: int) -> int:
    """The first period from ``eval_every`` whose steps ``n_envs`` divides (warns if raised)."""
    requested = eval_every
    while (eval_every * T) % n_envs:
        eval_every += 1
    if eval_every != requested:
        warnings.warn(
            f"eval_every_episodes raised from {requested} to {eval_every} so that "
            f"evaluations fall on episode boundaries (T = {T}, n_envs = {n_envs})",
            stacklevel=4,
        )
    return eval_every


def _attach_logger(model: Any, out: Path, tensorboard: bool, algo: str) -> None:
    """SB3's logger into ``out`` (``tb/<algo>_<n>`` with TensorBoard, else no output), so
    that nothing lands in the system temp dir."""
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import get_latest_run_id

    if tensorboard and importlib.util.find_spec("tensorboard") is None:
        warnings.warn(
            "tensorboard is not installed (pip install 'spil[bench]'); no TensorBoard logs",
            stacklevel=4,
        )
        tensorboard = False
    if tensorboard:
        run_id = get_latest_run_id(str(out / "tb"), algo) + 1
        model.set_logger(configure(str(out / "tb" / f"{algo}_{run_id}"), ["tensorboard"]))
    else:
        model.set_logger(configure(str(out), []))


def _callbacks(run: _Run, done_steps: int, progress: bool) -> tuple[Any, Any]:
    """``(callback, progress bar or None)`` for ``model.learn``: evaluate and checkpoint each
    time the trained steps pass a multiple of the period, and move the bar."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    period = run.eval_every * run.T

    class EvalAndCheckpoint(BaseCallback):
        next_eval = done_steps + period

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                wall = run.wall_offset + time.perf_counter() - run.t0
                run.record(int(round(self.num_timesteps / run.T)), wall)
                run.checkpoint()
                while self.next_eval <= self.num_timesteps:
                    self.next_eval += period
            return True

    callbacks: list[BaseCallback] = [EvalAndCheckpoint()]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=run.n_episodes,
            initial=done_steps // run.T,
            unit="episode",
            desc=f"{run.algo} {run.spec['env_id']}",
            leave=False,
        )
        shown = bar

        class Progress(BaseCallback):
            def _on_step(self) -> bool:
                shown.n = min(self.num_timesteps // run.T, run.n_episodes)
                if self.n_calls % 50 == 0:
                    shown.refresh()
                return True

        callbacks.append(Progress())
    return CallbackList(callbacks), bar


def _verified_checkpoint(out: Path, curve: dict) -> dict[str, Path]:
    """The checkpoint files the run recorded, after checking their sha256 (integrity: a
    modified or corrupted checkpoint is refused; nothing in them is ever unpickled)."""
    recorded = curve.get("checkpoint_sha256")
    if not isinstance(recorded, dict) or _CKPT["model"] not in recorded:
        raise CorruptStateError(
            f"{out / 'curve.json'} records no checkpoint hash (written by an older spil, or "
            "not by train_sb3); restart the run"
        )
    files = {}
    for name, digest in recorded.items():
        if name in _LEGACY:
            raise CorruptStateError(
                f"{out / 'curve.json'} names {name}, a pickle file of an older spil (never "
                "loaded); restart the run (--fresh)"
            )
        if name not in _CKPT.values():
            raise CorruptStateError(f"{out / 'curve.json'} names an unexpected file {name!r}")
        path = confined_file(out, name, "checkpoint file")
        if not path.is_file() or sha256_file(path) != digest:
            raise CorruptStateError(
                f"{path} is not the file this run wrote (its sha256 differs from the one in "
                "curve.json): refusing to resume from it"
            )
        files[name] = path
    return files


def _notes(run: _Run, trained_steps: int, gradient_updates: int) -> list[str]:
    """Plain statements of what the budget bought, for the CLI to print."""
    notes = []
    algo, T, n_episodes = run.algo, run.T, run.n_episodes
    kwargs = run.spec["kwargs"]
    if algo in ("ppo", "ars") and trained_steps > n_episodes * T:
        if algo == "ppo":
            per_update = int(kwargs.get("n_steps", 2048)) * run.n_envs
            unit = (
                f"whole updates of n_steps x n_envs = {per_update} steps "
                f"({per_update / T:g} episodes)"
            )
        else:
            unit = f"whole updates of 2 x n_delta = {2 * int(kwargs.get('n_delta', 8))} episodes"
        notes.append(
            f"{algo.upper()} trains in {unit}: {n_episodes} episode(s) requested, "
            f"{trained_steps / T:g} trained ({gradient_updates} gradient steps)"
        )
    if ALGORITHMS[algo].off_policy and gradient_updates == 0:
        starts = int(kwargs.get("learning_starts", 100))
        notes.append(
            f"{algo.upper()} did not train: learning_starts = {starts} steps ({starts / T:g} "
            f"episodes) is not below the {n_episodes}-episode budget; model.zip is the "
            "untrained policy"
        )
    return notes
