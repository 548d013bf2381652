"""Training speed of sbx (SB3 in JAX) against stable-baselines3 on one benchmark cell.

SAC and TQC, each trained by stable-baselines3 (torch) and by sbx-rl (JAX) with the same
hyperparameters (``spil.policy_search.sb3_algos.HYPERPARAMS``: the same network, batch,
learning rate, update ratio and gSDE setting; sbx's gSDE holds one noise sample per
rollout as SB3's does with ``sde_sample_freq = -1``, without SB3's state-dependent
features), on one id, for ``--steps`` env steps and ``--seeds`` seeds, interleaved (seed
by seed, library by library) so that the load of the shared machine falls on both alike.
One torch thread and one XLA thread (``--xla_cpu_multi_thread_eigen=false``).

Measured per run: env steps per second of training over the whole run (JAX compilation
included) and over the update phase (from ``learning_starts + --warmup`` steps to the end,
timed by a callback), CPU seconds, and the final deterministic policy's success rate and
return on the benchmark's 20 held-out evaluation tasks (``spil.policy_search.rl_seeds``).
The summary gives, per algorithm, the median ratio sbx / SB3 of the update-phase rate over
paired seeds, the median ratio SB3 / sbx of the CPU seconds per run (steadier under load
than wall time; JAX compilation included), and the difference of mean final success
(sbx - SB3) with a 95% bootstrap CI and a two-sided Mann-Whitney p-value.

Usage::

    pip install sbx-rl jax     # not a dependency of spil
    python scripts/benchmark_sbx.py --json results/benchmark_sbx.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _bench  # noqa: F401  (one BLAS thread and one XLA thread, before numpy and jax)
import numpy as np

from spil.io import load_json, save_json

LIBS = ("sb3", "sbx")


def make_model(lib: str, algo: str, env_id: str, seed: int):
    """``(model, spec)``: the SB3 model train_sb3 would build, or sbx's with its kwargs."""
    from stable_baselines3.common.env_util import make_vec_env

    from spil.policy_search.sb3_algos import build_model
    from spil.policy_search.sb3_baselines import sb3_run_spec

    spec = sb3_run_spec(algo, env_id, seed=seed)
    venv = make_vec_env(env_id, n_envs=1, seed=seed)
    if lib == "sb3":
        return build_model(spec, venv), spec
    import sbx

    cls = getattr(sbx, algo.upper())
    kwargs = dict(spec["kwargs"])
    return cls("MlpPolicy", venv, seed=seed, verbose=0, **kwargs), spec


def run(lib: str, algo: str, env_id: str, seed: int, steps: int, warmup: int) -> dict:
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    from spil.policy_search.rl_seeds import EVAL_SEEDS
    from spil.policy_search.sb3_baselines import evaluate_on_seeds

    model, spec = make_model(lib, algo, env_id, seed)
    start_updates = int(spec["kwargs"].get("learning_starts", 0)) + warmup
    marks: dict[str, float] = {}

    class Mark(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == start_updates:
                marks["t"], marks["cpu"] = time.perf_counter(), time.process_time()
            return True

    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps, callback=Mark())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    update_wall = t0 + wall - marks["t"]
    eval_env = make_vec_env(env_id, n_envs=1, seed=0)
    try:
        scores = evaluate_on_seeds(model, eval_env, EVAL_SEEDS)
    finally:
        eval_env.close()
        model.get_env().close()
    return {
        "lib": lib,
        "algo": algo,
        "seed": seed,
        "steps": steps,
        "wall_s": wall,
        "cpu_s": cpu,
        "steps_per_s": steps / wall,
        "update_steps_per_s": (steps - start_updates) / update_wall,
        "success_rate": scores["success_rate"],
        "return": scores["return"],
    }


def summarise(runs: list[dict], n_boot: int = 10_000) -> dict:
    """Per algorithm: rates, paired speed ratios and the success difference (see module)."""
    from scipy.stats import mannwhitneyu

    out = {}
    rng = np.random.default_rng(0)
    for algo in sorted({r["algo"] for r in runs}):
        by = {
            lib: {r["seed"]: r for r in runs if r["algo"] == algo and r["lib"] == lib}
            for lib in LIBS
        }
        seeds = sorted(set(by["sb3"]) & set(by["sbx"]))
        if not seeds:
            continue
        entry: dict = {"seeds": seeds}
        for lib in LIBS:
            rows = [by[lib][s] for s in seeds]
            entry[lib] = {
                key: float(np.median([r[key] for r in rows]))
                for key in ("steps_per_s", "update_steps_per_s", "cpu_s")
            }
            entry[lib]["success_rate"] = [r["success_rate"] for r in rows]
            entry[lib]["mean_success"] = float(np.mean(entry[lib]["success_rate"]))
        ratios = [
            by["sbx"][s]["update_steps_per_s"] / by["sb3"][s]["update_steps_per_s"] for s in seeds
        ]
        entry["speedup"] = float(np.median(ratios))
        entry["speedup_per_seed"] = ratios
        entry["cpu_speedup"] = float(
            np.median([by["sb3"][s]["cpu_s"] / by["sbx"][s]["cpu_s"] for s in seeds])
        )
        entry["speedup_whole_run"] = float(
            np.median([by["sbx"][s]["steps_per_s"] / by["sb3"][s]["steps_per_s"] for s in seeds])
        )
        a = np.array(entry["sbx"]["success_rate"])
        b = np.array(entry["sb3"]["success_rate"])
        boot = [rng.choice(a, a.size).mean() - rng.choice(b, b.size).mean() for _ in range(n_boot)]
        entry["success_difference"] = float(a.mean() - b.mean())
        entry["success_difference_ci95"] = [float(q) for q in np.quantile(boot, [0.025, 0.975])]
        same = bool(np.all(a == a[0]) and np.all(b == a[0]))
        entry["mannwhitney_p"] = 1.0 if same else float(mannwhitneyu(a, b).pvalue)
        out[algo] = entry
    return out


def conclusion(summary: dict) -> str:
    """The decision the measurement supports, in words (from the numbers, never typed)."""
    parts, adopt = [], bool(summary)
    for algo, e in summary.items():
        lo, hi = e["success_difference_ci95"]
        equal = lo <= 0.0 <= hi
        fast = e["speedup"] >= 2.0
        adopt = adopt and fast and equal
        parts.append(
            f"{algo.upper()}: sbx's update rate {e['speedup']:.2f}x SB3's, SB3's CPU time per "
            f"run {e['cpu_speedup']:.2f}x sbx's (medians of "
            f"{len(e['seeds'])} paired seeds), final success difference "
            f"{e['success_difference']:+.0%} ({'CI includes 0' if equal else 'CI excludes 0'})"
        )
    verdict = (
        "sbx is at least 2x faster with statistically equal results: the grid may run it."
        if adopt
        else "sbx is not at least 2x faster with statistically equal results on this machine: "
        "SB3 stays the grid's learner and sbx is not adopted (no dependency, no extra)."
    )
    return "; ".join(parts) + ". " + verdict


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(
        description=(__doc__ or "\n\n").split("\n\n")[0],
        epilog=(__doc__ or "\n\n").split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--env", default="spil/KukaWritingVaried-v0", help="the cell's id")
    p.add_argument("--algos", default="sac,tqc", help="comma-separated: sac, tqc")
    p.add_argument("--steps", type=int, default=5_000, help="env steps per run")
    p.add_argument("--warmup", type=int, default=500, help="update steps before timing")
    p.add_argument("--seeds", type=int, default=5, help="seeds per algorithm and library")
    p.add_argument("--json", type=Path, default=None, help="results JSON (kept after each run)")
    args = p.parse_args(argv)
    algos = [a for a in args.algos.split(",") if a]
    if set(algos) - {"sac", "tqc"}:
        p.error(f"--algos: choose among sac, tqc; got {args.algos!r}")
    if args.steps < 1 or args.seeds < 1 or args.warmup < 0:
        p.error("--steps and --seeds must be >= 1, --warmup >= 0")
    import importlib.util

    if importlib.util.find_spec("sbx") is None:
        p.error("sbx is not installed: pip install sbx-rl jax")
    import jax
    import sbx
    import stable_baselines3
    import torch

    import spil.envs  # noqa: F401  (registers the ids)

    torch.set_num_threads(1)
    out: dict = {
        "env_id": args.env,
        "steps": args.steps,
        "warmup": args.warmup,
        "seeds": args.seeds,
        "versions": {
            "stable_baselines3": stable_baselines3.__version__,
            "sbx": sbx.__version__,
            "jax": jax.__version__,
            "torch": torch.__version__,
        },
        "note": "shared 2-core machine under load from other jobs; ratios are per paired seed",
        "runs": [],
    }
    if args.json is not None and args.json.exists():  # a rerun keeps the runs it has
        old = load_json(args.json)
        if all(old.get(k) == out[k] for k in ("env_id", "steps", "warmup")):
            out["runs"] = old.get("runs", [])
    done = {(r["lib"], r["algo"], r["seed"]) for r in out["runs"]}
    for seed in range(args.seeds):
        for algo in algos:
            for lib in LIBS:
                if (lib, algo, seed) in done:
                    continue
                r = run(lib, algo, args.env, seed, args.steps, args.warmup)
                print(
                    f"{lib} {algo} seed {seed}: {r['update_steps_per_s']:.1f} steps/s "
                    f"(whole run {r['steps_per_s']:.1f}), success {r['success_rate']:.2f}",
                    flush=True,
                )
                out["runs"].append(r)
                out["summary"] = summarise(out["runs"])
                if args.json is not None:
                    save_json(args.json, out)
    out["summary"] = summarise(out["runs"])
    out["conclusion"] = conclusion(out["summary"])
    if args.json is not None:
        save_json(args.json, out)
    print(out["conclusion"])
    return out


if __name__ == "__main__":
    main()
