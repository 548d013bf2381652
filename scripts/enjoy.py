"""Run a trained policy on a spil env, render it, and optionally write a video.

Examples::

    python scripts/enjoy.py --env spil/KukaWritingVaried-v0 --model run/model.zip
    python scripts/enjoy.py --env spil/KukaWritingVaried-v0 --model run/model.zip \\
        --episodes 3 --video writing.mp4
    python scripts/enjoy.py --env spil/ICubSequencing-v0 --model results/train_pi2/x/theta.npz

``--model`` is either a stable-baselines3 zip (PPO or SAC, read from the zip's own metadata
unless ``--algo`` says; the deterministic policy is run) or a PI^BB / CMA-ES ``theta.npz``
of ``scripts/train_pi2.py`` (the open-loop basis policy it optimised: the env's own, or the
generic Gaussian-basis one with ``--n-basis`` bases). A PPO model trained with
``VecNormalize`` needs its statistics: ``--vecnormalize PATH``.

SECURITY: an SB3 zip (and a VecNormalize .pkl) is loaded with pickle, and loading an
untrusted one runs arbitrary code. So an SB3 file is loaded only when the ``result.json``
that ``scripts/train_sb3.py`` wrote beside it records its sha256 (``model_sha256``); the
run's ``vecnormalize.pkl`` is then found and checked the same way. ``--trust-pickle``
loads a file without that record: give it only for files you produced. ``theta.npz``
files are read with ``allow_pickle=False``.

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
import numpy as np  # noqa: E402

ALGOS = ("auto", "ppo", "sac")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--env", required=True, help="a registered id (spil.envs.RL_ENV_IDS, ...)")
    p.add_argument(
        "--model",
        required=True,
        type=Path,
        help="SB3 .zip (unpickled: only a file you trust) or PI^BB theta.npz",
    )
    p.add_argument("--algo", choices=ALGOS, default="auto", help="SB3 class (default: %(default)s)")
    p.add_argument(
        "--vecnormalize",
        type=Path,
        default=None,
        help="VecNormalize .pkl (PPO; default: the one the run's result.json records)",
    )
    p.add_argument(
        "--trust-pickle",
        action="store_true",
        help="load SB3 files that no result.json records (they unpickle: yours only)",
    )
    p.add_argument("--n-basis", type=int, default=5, help="generic basis policy's bases")
    p.add_argument("--episodes", type=int, default=1, help="episodes (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="reset seed of the first episode")
    p.add_argument("--video", type=Path, default=None, help="write an .mp4 here")
    p.add_argument("--frame-skip", type=int, default=1, help="keep every n-th frame")
    p.add_argument("--no-render", action="store_true", help="run without rendering frames")
    p.add_argument("--json", type=Path, default=None, help="write per-episode results here")
    return p


def sb3_algo(path: Path, algo: str) -> str:
    """``"ppo"`` or ``"sac"``: ``algo`` or, for ``"auto"``, the policy class module written
    in the zip's JSON ``data`` (read without unpickling anything)."""
    if algo != "auto":
        return algo
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"--model {path} is not a stable-baselines3 zip ({exc})") from None
    module = str(data.get("policy_class", {}).get("__module__", ""))
    if "sac" in module:
        return "sac"
    if "common.policies" in module or "ppo" in module:
        return "ppo"
    raise ValueError(f"--model {path}: cannot tell its algorithm from {module!r}; pass --algo")


def verified_sb3_files(model: Path, vecnormalize: Path | None, trust: bool):
    """``(model, vecnormalize)`` once their sha256 match the run's ``result.json``.

    SB3 zips and VecNormalize pickles run code when loaded, so only files that a
    ``train_sb3`` run recorded beside them are accepted (``trust`` skips the check for a
    file the user vouches for). The run's own ``vecnormalize.pkl`` is used when
    ``vecnormalize`` is ``None`` and the run recorded one.
    """
    if trust:
        return model, vecnormalize
    from spil.io import load_json
    from spil.policy_search._files import sha256_file

    record_path = model.parent / "result.json"
    recorded = load_json(record_path).get("model_sha256") if record_path.is_file() else None
    if not isinstance(recorded, dict):
        raise ValueError(
            f"--model {model}: no result.json of train_sb3 beside it records its sha256; SB3 "
            "files unpickle, so only recorded ones are loaded (--trust-pickle for a file "
            "you produced)"
        )
    if vecnormalize is None and "vecnormalize.pkl" in recorded:
        vecnormalize = model.parent / "vecnormalize.pkl"
    for flag, path in (("--model", model), ("--vecnormalize", vecnormalize)):
        if path is None:
            continue
        digest = recorded.get(path.name) if path.parent == model.parent else None
        if digest is None or not path.is_file() or sha256_file(path) != digest:
            raise ValueError(
                f"{flag} {path} is not a file {record_path} records (or its sha256 differs): "
                "refusing to unpickle it (--trust-pickle for a file you produced)"
            )
    return model, vecnormalize


def load_policy(args, env):
    """``policy(obs, t) -> action`` and a description."""
    path = args.model
    if not path.is_file():
        raise FileNotFoundError(f"--model {path} does not exist")
    if path.suffix == ".npz":
        from spil.io import load_npz
        from spil.policy_search._env_checks import episode_length
        from spil.policy_search.problems import _env_policy_api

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
                plan = generic.actions(theta, episode_length(env)) if generic else basis(theta)
                cache["actions"] = plan
            plan = cache["actions"]
            return plan(t) if callable(plan) else np.asarray(plan)[t]

        return open_loop, f"open-loop basis policy {shape} from {path.name}"
    algo = sb3_algo(path, args.algo)
    path, vecnormalize = verified_sb3_files(path, args.vecnormalize, args.trust_pickle)
    from stable_baselines3 import PPO, SAC

    model = (SAC if algo == "sac" else PPO).load(path, device="cpu")
    norm = None
    if vecnormalize is not None:
        import pickle

        with open(vecnormalize, "rb") as f:  # checked above (or vouched for)
            norm = pickle.load(f)

    def closed_loop(obs, t):
        if norm is not None:
            obs = norm.normalize_obs(obs)
        return model.predict(obs, deterministic=True)[0]

    return closed_loop, f"{algo.upper()} {path.name}"


def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("episodes", "frame_skip", "n_basis"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    writer = None
    if args.video is not None:
        try:
            import imageio.v2 as imageio
        except ImportError:
            parser.error(
                "--video needs imageio and imageio-ffmpeg: pip install 'spil-robotics[video]'"
            )

    import gymnasium as gym

    import spil.envs  # noqa: F401  (registers the ids)

    render = args.video is not None or not args.no_render
    env = gym.make(args.env, render_mode="rgb_array" if render else None)
    episodes = []
    try:
        try:
            policy, described = load_policy(args, env)
        except (ValueError, FileNotFoundError, TypeError) as exc:
            parser.error(str(exc))
        fps = float(env.metadata.get("render_fps", 30)) / args.frame_skip
        if args.video is not None:
            args.video.parent.mkdir(parents=True, exist_ok=True)
            writer = imageio.get_writer(args.video, fps=fps, macro_block_size=1)
        frames = 0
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
