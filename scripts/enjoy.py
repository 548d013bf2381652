"""Run a trained policy on a spil env, render it, and optionally write a video.

Examples::

    python scripts/enjoy.py --env spil/KukaWritingVariedDense-v0 --model run/model.zip
    python scripts/enjoy.py --env spil/KukaWritingVariedGoalSparse-v0 --model her_run/model.zip \\
        --episodes 3 --video writing.mp4
    python scripts/enjoy.py --env spil/ICubSequencing-v0 --model results/train_pi2/x/theta.npz

``--model`` is either a model zip of ``scripts/train_sb3.py`` (SAC, TQC, TD3, PPO or ARS,
HER models included; the deterministic policy is run) or a PI^BB / CMA-ES ``theta.npz`` of
``scripts/train_pi2.py`` (the open-loop basis policy it optimised: the env's own, or the
generic Gaussian-basis one with ``--n-basis`` bases). A model trained with normalised
observations uses the statistics its run saved beside it (``vecnormalize.npz``, or
``--vecnormalize PATH``).

SECURITY: nothing is unpickled. A zip of ``train_sb3.py`` carries its run's JSON spec; the
model is rebuilt from it on ``--env`` (whose spaces must be the model's) and only its tensors
are loaded (``torch.load(weights_only=True)``); statistics are ``.npz`` files read with
``allow_pickle=False``, and so is ``theta.npz``. A zip saved by SB3 elsewhere has no spec
and can only be loaded by unpickling it, which runs any code it holds: ``--trust-pickle``
does that (with a warning) for a file you produced yourself, and only then is a
VecNormalize ``.pkl`` accepted.

Frames are rendered in ``rgb_array`` mode (headless); ``--video OUT.mp4`` writes them with
imageio and imageio-ffmpeg (the ``video`` extra: ``pip install 'spil-robotics[video]'``) at
the env's ``render_fps`` divided by ``--frame-skip``. Per episode the return, the success
flag and the task (``info["scene_offset"]`` on the varied ids) are printed; ``--json PATH``
writes them.
"""

from __future__ import annotations

import argparse
import json
import zipfile
from pathlib import Path

import _bench  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np
from _runs import int_at_least

ALGOS = ("auto", "ppo", "sac", "tqc", "td3", "ars")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=(__doc__ or "").split("\n\n")[0],
        epilog=(__doc__ or "").split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--env", required=True, help="a registered id (spil.envs.RL_ENV_IDS, ...)")
    p.add_argument(
        "--model", required=True, type=Path, help="model zip of train_sb3.py or theta.npz"
    )
    p.add_argument(
        "--algo",
        choices=ALGOS,
        default="auto",
        help="SB3 class of a --trust-pickle zip (default: %(default)s, read from the zip)",
    )
    p.add_argument(
        "--vecnormalize",
        type=Path,
        default=None,
        help="VecNormalize statistics (.npz; default: the ones saved beside the model)",
    )
    p.add_argument(
        "--trust-pickle",
        action="store_true",
        help="load a zip SB3 saved elsewhere by unpickling it (runs its code: yours only)",
    )
    p.add_argument("--n-basis", type=int_at_least(1), default=5, help="generic policy's bases")
    p.add_argument("--episodes", type=int_at_least(1), default=1, help="episodes to run")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="reset seed of episode 0")
    p.add_argument("--video", type=Path, default=None, help="write an .mp4 here")
    p.add_argument("--frame-skip", type=int_at_least(1), default=1, help="keep every n-th frame")
    p.add_argument("--no-render", action="store_true", help="run without rendering frames")
    p.add_argument("--json", type=Path, default=None, help="write per-episode results here")
    return p


def sb3_algo(path: Path, algo: str) -> str:
    """The algorithm of an SB3 zip: ``algo`` or, for ``"auto"``, the policy class module
    written as text in the zip's JSON ``data`` (read without unpickling anything)."""
    if algo != "auto":
        return algo
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"--model {path} is not a stable-baselines3 zip ({exc})") from None
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for name in ("tqc", "td3", "ars", "sac", "ppo"):
        if f".{name}." in module or module.endswith(f".{name}"):
            return name
    if "common.policies" in module:
        return "ppo"
    raise ValueError(f"--model {path}: cannot tell its algorithm from {module!r}; pass --algo")


def _recorded_intact(model: Path) -> None:
    """If the run's ``result.json`` beside ``model`` records its sha256, it must match
    (integrity: a modified file is refused; the loading itself never runs code)."""
    from spil.io import load_json
    from spil.policy_search._files import sha256_file

    record = model.parent / "result.json"
    if not record.is_file():
        return
    recorded = load_json(record)
    digest = recorded.get("model_sha256", {}) if isinstance(recorded, dict) else {}
    want = digest.get(model.name) if isinstance(digest, dict) else None
    if want is not None and sha256_file(model) != want:
        raise ValueError(f"--model {model} is not the file {record} records (its sha256 differs)")


def _statistics(args, spec: dict | None, venv):
    """The VecNormalize of the model (``None`` if it has none), from ``.npz`` only unless
    ``--trust-pickle`` vouches for a ``.pkl``."""
    path = args.vecnormalize
    if path is None and spec is not None and spec.get("normalize"):
        stem = args.model.stem
        name = "vecnormalize.npz" if stem == "model" else f"{stem}_vecnormalize.npz"
        path = args.model.parent / name
        if not path.is_file():
            raise ValueError(
                f"--model {args.model} was trained with normalised observations; "
                f"its statistics {path} are missing (give --vecnormalize)"
            )
    if path is None:
        return None
    if not path.is_file():
        raise FileNotFoundError(f"--vecnormalize {path} does not exist")
    if path.suffix == ".pkl":
        if not args.trust_pickle:
            raise ValueError(f"--vecnormalize {path} is a pickle: only with --trust-pickle")
        from stable_baselines3.common.vec_env import VecNormalize

        norm = VecNormalize.load(str(path), venv)
        norm.training, norm.norm_reward = False, False
        return norm
    from spil.policy_search.sb3_files import load_vecnormalize

    return load_vecnormalize(path, venv)


def _sb3_policy(args, env):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from spil.policy_search._files import CorruptStateError
    from spil.policy_search.sb3_files import load_model, load_model_trusting_pickle, read_spec

    path = args.model
    _recorded_intact(path)
    try:
        spec = read_spec(path)
    except CorruptStateError as exc:
        raise ValueError(f"--model {exc}") from None
    venv = DummyVecEnv([lambda: env])
    if spec is None:
        if not args.trust_pickle:
            raise ValueError(
                f"--model {path} was not saved by spil's train_sb3 (no run spec inside), so "
                "it can only be loaded by unpickling it, which runs any code it holds: pass "
                "--trust-pickle only for a file you produced"
            )
        algo = sb3_algo(path, args.algo)
        model = load_model_trusting_pickle(path, venv, algo)
    else:
        try:
            model, _ = load_model(path, venv)
        except CorruptStateError as exc:
            raise ValueError(f"--model {exc}") from None
        algo = spec["algo"]
    norm = _statistics(args, spec, venv)

    def closed_loop(obs, t):
        if norm is not None:
            obs = norm.normalize_obs(obs)
        return model.predict(obs, deterministic=True)[0]

    return closed_loop, f"{algo.upper()} {path.name}"


def _open_loop_policy(args, env):
    from spil.io import load_npz
    from spil.policy_search._env_checks import episode_length
    from spil.policy_search.problems import _env_policy_api

    path = args.model
    theta = load_npz(path, required=("theta",))["theta"]
    shape, _, basis, generic = _env_policy_api(env.unwrapped, args.n_basis)
    if int(np.prod(shape)) != theta.size:
        raise ValueError(
            f"--model {path}: theta has {theta.size} entries, the env's policy needs {shape}"
        )
    theta = theta.reshape(shape)
    cache: dict = {}

    def open_loop(obs, t):
        if t == 0 or "actions" not in cache:
            if generic is not None:
                plan = generic.actions(theta, episode_length(env))
            else:
                assert basis is not None  # _env_policy_api gives one or the other
                plan = basis(theta)
            cache["actions"] = plan
        plan = cache["actions"]
        return plan(t) if callable(plan) else np.asarray(plan)[t]

    return open_loop, f"open-loop basis policy {shape} from {path.name}"


def load_policy(args, env):
    """``policy(obs, t) -> action`` and a description."""
    if not args.model.is_file():
        raise FileNotFoundError(f"--model {args.model} does not exist")
    if args.model.suffix == ".npz":
        return _open_loop_policy(args, env)
    return _sb3_policy(args, env)


def _make_env(parser: argparse.ArgumentParser, args: argparse.Namespace, render: bool):
    """``--env`` built (its own validation), or an argparse error naming the flag."""
    import gymnasium as gym

    from spil.policy_search._env_checks import EnvIdError, probe_env

    try:
        probe_env(args.env)
    except EnvIdError as exc:
        parser.error(f"--env: {exc}")
    except (TypeError, ValueError) as exc:
        parser.error(f"--env {args.env}: {exc}")
    return gym.make(args.env, render_mode="rgb_array" if render else None)


def _run_episodes(args, env, policy, described, render, writer) -> tuple[list, int]:
    episodes, frames = [], 0
    for i in range(args.episodes):
        obs, info = env.reset(seed=args.seed + i)
        total, t, done = 0.0, 0, False
        while not done:
            if render and t % args.frame_skip == 0:
                frame = env.render()
                frames += 1
                if writer is not None:
                    writer.append_data(frame)
            obs, reward, terminated, truncated, info = env.step(policy(obs, t))
            total += float(reward)
            t += 1
            done = terminated or truncated
        episode = {
            "seed": args.seed + i,
            "return": total,
            "steps": t,
            "is_success": bool(info.get("is_success", False)),
        }
        if "scene_offset" in info:
            episode["scene_offset"] = [float(v) for v in info["scene_offset"]]
        episodes.append(episode)
        print(f"{described}, episode {i} (seed {args.seed + i}): {episode}", flush=True)
    return episodes, frames


def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    imageio = None
    if args.video is not None:
        try:
            import imageio.v2 as imageio
        except ImportError:
            parser.error(
                "--video needs imageio and imageio-ffmpeg: pip install 'spil-robotics[video]'"
            )
    render = args.video is not None or not args.no_render
    env = _make_env(parser, args, render)
    writer = None
    try:
        try:
            policy, described = load_policy(args, env)
        except (ValueError, FileNotFoundError, TypeError) as exc:
            parser.error(str(exc))
        fps = float(env.metadata.get("render_fps", 30)) / args.frame_skip
        if imageio is not None and args.video is not None:
            args.video.parent.mkdir(parents=True, exist_ok=True)
            writer = imageio.get_writer(args.video, fps=fps, macro_block_size=1)
        episodes, frames = _run_episodes(args, env, policy, described, render, writer)
    finally:
        if writer is not None:
            writer.close()
        env.close()
    out = {"env": args.env, "model": str(args.model), "episodes": episodes, "frames": frames}
    if args.video is not None:
        out["video"] = str(args.video)
        print(f"wrote {args.video} ({frames} frames at {fps:g} fps)")
    if args.json is not None:
        from spil.io import save_json

        save_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
