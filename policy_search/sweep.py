"""Seeds x methods sweeps: one resumable job per (method, seed), run on local cores or Ray.

Each job writes into its own directory ``<root>/<problem>/<method>/seed_<s>/``:
the optimiser checkpoint (PI^BB / CMA-ES, see :mod:`spil.policy_search.runner`) or the SB3
checkpoint, and ``curve.json`` — the learning curve of the deterministic policy, updated
as the job runs. An interrupted sweep therefore loses at most one update per job, and a
re-run skips finished jobs and resumes the others.

A job's curve is read at every budget it reaches: the methods' hyperparameters do not
depend on the budget, so the first ``B`` rollouts of a longer run are the run of length
``B`` (bit-identically for PI^BB and CMA-ES; for SB3 too unless the job was resumed).

Backends: ``"serial"``, ``"process"`` (``concurrent.futures.ProcessPoolExecutor`` with
the ``spawn`` start method, one job per worker; call it under ``if __name__ ==
"__main__":``) and ``"ray"`` (``ray.remote`` tasks with ``num_cpus=1``; optional extra).
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from spil.imitation.io import load_json, save_json

if TYPE_CHECKING:
    from spil.policy_search.cma_es import CMAES
    from spil.policy_search.pi2 import PI2
    from spil.policy_search.problems import Problem

__all__ = [
    "METHODS",
    "Job",
    "method_options",
    "make_optimizer",
    "run_job",
    "run_sweep",
    "read_curve",
]

METHODS = ("pi2_thesis", "pi2_best", "cma", "ppo", "sac")

#: The thesis setting (Sec. 10.3): Theta_0 = 0, Sigma_eps = 1e-2 I, lambda = 0.3, L = 5.
PI2_THESIS = {
    "covariance": 1e-2,
    "n_samples": 5,
    "weighting": {"kind": "exponential", "temperature": 0.3},
    "exploration": {"kind": "fixed"},
}

#: Range-normalised weights (h = 10) and per-joint block covariance adaptation (learning
#: rate 0.5, variance floor 1e-4), from the thesis's Sigma_0 = 1e-2 I and L = 5. Chosen from
#: the variant study in scripts/compare_policy_search.py (VARIANTS; the JSON's
#: "pi2_variant_study" entry) as the lowest median J_KL at 100 rollouts over seeds 0-4 among
#: the variants that keep Sigma_0 = 1e-2 I and L = 5: 2432, against 2557 with learning rate 1
#: and 3022 without adaptation. It is not the study's lowest median overall: the same scheme
#: with L = 10 reached 2343. Seeds 0-4 are also evaluation seeds of the comparison, so
#: pi2_best's results on them are not held out.
PI2_BEST = {
    "covariance": 1e-2,
    "n_samples": 5,
    "weighting": {"kind": "range", "eliteness": 10.0},
    "exploration": {"kind": "block", "learning_rate": 0.5, "floor": 1e-4},
}

#: pycma's CMA-ES with its default strategy parameters (termination off, see CMAES),
#: sigma0 = 0.1 (the standard deviation of the thesis's Sigma_eps = 1e-2 I) and
#: popsize = L = 5; not tuned (no variant study).
CMA = {"sigma0": 0.1, "popsize": 5, "diagonal": False}


def method_options(method: str) -> dict:
    """A copy of the settings a method runs with."""
    table = {
        "pi2_thesis": PI2_THESIS,
        "pi2_best": PI2_BEST,
        "cma": CMA,
        "cma_diag": {**CMA, "diagonal": True},
    }
    if method in table:
        return {k: (dict(v) if isinstance(v, dict) else v) for k, v in table[method].items()}
    if method in ("ppo", "sac"):
        from spil.policy_search.sb3_baselines import HYPERPARAMS

        return dict(HYPERPARAMS[method])
    raise ValueError(f"method must be one of {sorted(set(METHODS) | {'cma_diag'})}, got {method!r}")


def make_optimizer(
    method: str, problem: Problem, seed: int, options: dict | None = None
) -> PI2 | CMAES:
    """The ask/tell optimiser of a black-box method, at ``Theta_0 = 0``."""
    from spil.policy_search.cma_es import CMAES
    from spil.policy_search.pi2 import PI2

    opts = method_options(method) if options is None else dict(options)
    theta0 = np.zeros(problem.theta_shape)
    if method.startswith("pi2"):
        expl = dict(opts.get("exploration", {"kind": "fixed"}))
        if expl.get("kind") == "block" and "labels" not in expl:
            expl["labels"] = problem.block_labels()
        return PI2(
            theta0,
            opts["covariance"],
            n_samples=opts["n_samples"],
            weighting=opts["weighting"],
            exploration=expl,
            seed=seed,
        )
    if method.startswith("cma"):
        return CMAES(
            theta0, opts["sigma0"], popsize=opts["popsize"], diagonal=opts["diagonal"], seed=seed
        )
    raise ValueError(f"{method!r} is not a black-box method")


@dataclass(frozen=True)
class Job:
    """One (method, seed) run of ``n_rollouts`` episodes on ``problem``, stored under ``root``."""

    method: str
    seed: int
    n_rollouts: int
    problem: object
    root: str
    options: tuple = ()  # optional overrides, as sorted (key, value) pairs
    label: str = ""  # directory name instead of the method's (for variants of a method)

    @property
    def directory(self) -> Path:
        return (
            Path(self.root) / self.problem.name / (self.label or self.method) / f"seed_{self.seed}"
        )


def read_curve(directory: str | Path) -> dict | None:
    """The learning curve of a job directory, finished or not, or ``None``.

    A finished job has ``curve.json``; for a running or interrupted one the curve is read
    from its last checkpoint (PI^BB / CMA-ES ``.npz`` log, or the SB3 run's curve), with
    ``"complete": False``.
    """
    directory = Path(directory)
    path = directory / "curve.json"
    if path.exists():
        curve = load_json(path)
        if curve.get("complete"):
            return curve
    from spil.policy_search.runner import read_log

    logged = read_log(directory / "checkpoint")
    if logged is not None and len(logged["rollouts"]):
        return {
            "rollouts": logged["rollouts"].tolist(),
            "cost": logged["mean_cost"].tolist(),
            "wall_s": logged["wall"].tolist(),
            "final_theta": logged["means"][-1].tolist(),
            "probe_cost": logged["probe_cost"],
            "complete": False,
        }
    sb3 = directory / "sb3" / "curve.json"
    if sb3.exists():
        c = load_json(sb3)
        return {
            "rollouts": c["episodes"],
            "cost": c["cost"],
            "wall_s": c["wall_s"],
            "complete": False,
        }
    return None


def _run_blackbox(job: Job) -> dict:
    from spil.policy_search.runner import run_policy_search

    options = method_options(job.method)
    options.update(dict(job.options))
    opt = make_optimizer(job.method, job.problem, job.seed, options)
    n_samples = opt.n_samples
    if job.n_rollouts % n_samples:
        raise ValueError(f"n_rollouts = {job.n_rollouts} is not a multiple of L = {n_samples}")
    rollout = job.problem.make_rollout()
    result = run_policy_search(
        opt,
        rollout,
        job.n_rollouts // n_samples,
        seed=job.seed,
        checkpoint_dir=job.directory / "checkpoint",
        progress=False,
    )
    curve = {
        "method": job.method,
        "seed": job.seed,
        "problem": job.problem.name,
        "rollouts": result.rollouts.tolist(),
        "cost": result.mean_cost.tolist(),
        "wall_s": result.wall_s.tolist(),
        "ess": result.ess.tolist(),
        "trace": result.trace.tolist(),
        "final_theta": result.mean.tolist(),
        "probe_cost": result.probe_cost,
        "options": repr(options),
        "complete": True,
    }
    save_json(job.directory / "curve.json", curve)
    if hasattr(rollout, "close"):
        rollout.close()
    return curve


def _run_sb3(job: Job) -> dict:
    from spil.policy_search.sb3_baselines import train_sb3

    if job.problem.env_id is None:
        raise ValueError(f"{job.method} needs an env; {job.problem.name} has none")
    res = train_sb3(
        job.method,
        job.problem.env_id,
        n_episodes=job.n_rollouts,
        seed=job.seed,
        out_dir=job.directory / "sb3",
        env_kwargs=job.problem.kwargs,
        hyperparams=dict(job.options) or None,
        tensorboard=True,
        progress=False,
        existing="resume",  # the sweep's own directory; hashes are verified before loading
    )
    curve = {
        "method": job.method,
        "seed": job.seed,
        "problem": job.problem.name,
        "rollouts": res["episodes"],
        "cost": res["cost"],
        "wall_s": res["wall_s"],
        "model_path": res["model_path"],
        "final_cost": res["final_cost"],
        "trained_episodes": res["trained_episodes"],
        "complete": True,
    }
    save_json(job.directory / "curve.json", curve)
    return curve


def run_job(job: Job) -> dict:
    """Run (or resume, or skip if finished) one job; never raises — errors are returned.

    A black-box job whose stored run started from a different cost at ``Theta_0`` than
    the current rollout gives (the problem changed since) is moved aside to
    ``<dir>.stale-<time>`` and run afresh.

    Returns
    -------
    dict
        The job's curve (``rollouts``, ``cost``, ``wall_s``, ...) or ``{"error": ...}``.
    """
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    existing = read_curve(job.directory)
    if existing and job.method not in ("ppo", "sac"):
        from spil.policy_search.runner import probe_theta, rollout_seed

        theta0 = np.zeros(int(np.prod(job.problem.theta_shape)))
        rollout = job.problem.make_rollout()
        eval_seed = rollout_seed(job.seed, 0, -1)
        checks = [(theta0, existing["cost"][0])]
        if existing.get("probe_cost") is not None:
            checks.append((probe_theta(theta0), existing["probe_cost"]))
        changed = any(
            not np.isclose(float(rollout(t, eval_seed)), c, rtol=1e-9, atol=0.0) for t, c in checks
        )
        if changed:
            job.directory.rename(
                job.directory.with_name(
                    f"{job.directory.name}.stale-{time.strftime('%Y%m%dT%H%M%S')}"
                )
            )
            existing = None
    if existing and existing.get("complete") and existing["rollouts"][-1] >= job.n_rollouts:
        return existing
    t0 = time.perf_counter()
    try:
        if job.method in ("ppo", "sac"):
            curve = _run_sb3(job)
        else:
            curve = _run_blackbox(job)
    except Exception as exc:  # a failing job must not take the sweep down
        return {
            "method": job.method,
            "seed": job.seed,
            "error": repr(exc),
            "traceback": traceback.format_exc(),
            "elapsed_s": time.perf_counter() - t0,
        }
    return curve


def run_sweep(
    jobs: list[Job],
    *,
    backend: str = "process",
    n_workers: int = 2,
    progress: bool = True,
    deadline: float | None = None,
) -> list[dict]:
    """Run ``jobs`` (in the given priority order) and return their results in that order.

    Jobs must have distinct directories (each ``(method, seed)`` at most once per call).

    Parameters
    ----------
    backend : {"serial", "process", "ray"}
        ``"ray"`` needs ``ray`` installed and uses an already initialised Ray runtime if
        there is one (``ray.init(num_cpus=2)`` otherwise).
    n_workers : int
        Worker processes for ``"process"`` (one job per core).
    deadline : float, optional
        ``time.time()`` after which no further job is started (running ones finish; jobs
        not started are returned as ``{"skipped": True}``). Only for "serial"/"process".
    """
    from tqdm.auto import tqdm

    if backend not in ("serial", "process", "ray"):
        raise ValueError(f"backend must be 'serial', 'process' or 'ray', got {backend!r}")
    if n_workers < 1:
        raise ValueError(f"n_workers must be >= 1, got {n_workers}")
    jobs = list(jobs)
    dirs = [job.directory for job in jobs]
    if len(set(dirs)) != len(dirs):
        raise ValueError("two jobs share a directory; give each (method, seed) once per sweep")

    def too_late() -> bool:
        return deadline is not None and time.time() > deadline

    skipped = {"skipped": True}
    bar = tqdm(total=len(jobs), disable=not progress, desc="sweep", unit="job")
    results: list[dict | None] = [None] * len(jobs)
    try:
        if backend == "serial":
            for i, job in enumerate(jobs):
                results[i] = {**skipped, "method": job.method} if too_late() else run_job(job)
                bar.update(1)
        elif backend == "process":
            import multiprocessing as mp
            from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

            with ProcessPoolExecutor(
                max_workers=n_workers, mp_context=mp.get_context("spawn")
            ) as pool:
                # Submit lazily, n_workers in flight, so the priority order and the
                # deadline are honoured.
                queue = list(enumerate(jobs))
                running: dict = {}
                while queue or running:
                    while queue and len(running) < n_workers and not too_late():
                        i, job = queue.pop(0)
                        running[pool.submit(run_job, job)] = i
                    if not running:
                        for i, job in queue:
                            results[i] = {**skipped, "method": job.method}
                            bar.update(1)
                        break
                    done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                    for fut in done:
                        results[running.pop(fut)] = fut.result()
                        bar.update(1)
        else:
            import ray

            if not ray.is_initialized():
                ray.init(num_cpus=max(n_workers, 1), include_dashboard=False, log_to_driver=False)
            remote = ray.remote(num_cpus=1)(run_job)
            refs = [remote.remote(job) for job in jobs]
            index = {ref: i for i, ref in enumerate(refs)}
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                results[index[done[0]]] = ray.get(done[0])
                bar.update(1)
    finally:
        bar.close()
    return results
