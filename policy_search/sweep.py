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
the ``spawn`` start method, one job per worker and one BLAS thread per worker through
threadpoolctl; call it under ``if __name__ == "__main__":``) and ``"ray"`` (``ray.remote``
tasks with ``num_cpus=1``; optional extra).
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
    "method_problem",
    "problem_with_task",
    "METHOD_TASKS",
    "make_optimizer",
    "run_job",
    "run_sweep",
    "read_curve",
    "limit_blas_threads",
    "worker_pool",
]

METHODS = ("pi2_thesis", "pi2_best", "cma", "ppo", "sac")

#: The thesis setting (Sec. 10.3): Theta_0 = 0, Sigma_eps = 1e-2 I, lambda = 0.3, L = 5.
PI2_THESIS = {
    "covariance": 1e-2,
    "n_samples": 5,
    "weighting": {"kind": "exponential", "temperature": 0.3},
    "exploration": {"kind": "fixed"},
}

#: Chosen by the tuning study of scripts/compare_policy_search.py (PI2_GRID: 20 settings x
#: seeds 100-109 x 1,000 rollouts; results/compare_policy_search_tuning.json) as the lowest
#: median J_KL at 1,000 rollouts over the tuning seeds, 1610: O = 20 bases per joint (140
#: parameters), range-normalised weights (h = 10), per-joint block covariance adaptation
#: (learning rate 0.5, variance floor 1e-4), Sigma_0 = 1e-2 I and L = 5. The runner-up levers
#: (diagonal adaptation, adaptive temperature, rank weights, reuse of past rollouts with
#: importance weights, L = 10, smaller Sigma_0) all land between 1634 and 1700; 5 bases give
#: 1942 and 10 bases 1638. The evaluation seeds 0-9 were never used for the choice.
PI2_BEST = {
    "covariance": 1e-2,
    "n_samples": 5,
    "weighting": {"kind": "range", "eliteness": 10.0},
    "exploration": {"kind": "block", "learning_rate": 0.5, "floor": 1e-4},
    "reuse": 0,
    "importance": True,
}

#: pycma's CMA-ES with its default strategy parameters (termination off, see CMAES), tuned
#: with the same budget as PI2_BEST (CMA_GRID: 20 settings of bases per joint, sigma0 and
#: popsize, seeds 100-109, 1,000 rollouts): O = 20 bases per joint, sigma0 = 0.05, popsize 5
#: (median 1599 on the tuning seeds, against 1718 with sigma0 = 0.1 and 1917 with 5 bases).
CMA = {"sigma0": 0.05, "popsize": 5, "diagonal": False}

#: The policy class each tuned method was chosen with: task options merged into the
#: comparison's problem by :func:`method_problem` (20 bases per joint for pi2_best and cma;
#: pi2_thesis keeps the thesis's O = 5). A job given a problem directly runs on that problem.
METHOD_TASKS = {"pi2_best": {"n_basis": 20}, "cma": {"n_basis": 20}}


_BLACK_BOX_TABLE = {
    "pi2_thesis": PI2_THESIS,
    "pi2_best": PI2_BEST,
    "cma": CMA,
    "cma_diag": {**CMA, "diagonal": True},
}


def problem_with_task(problem: Problem, task: dict | None) -> Problem:
    """``problem`` with task options merged in (``{"n_basis": 20}``, ...).

    The iCub task takes any of its options; the toy and generic-env problems only
    ``n_basis`` (bases per action dimension of their open-loop policy).
    """
    from dataclasses import replace

    from spil.policy_search.problems import ICubTaskProblem, ToyProblem

    if not task:
        return problem
    if isinstance(problem, ICubTaskProblem):
        merged = {**problem.kwargs, **task}
        return ICubTaskProblem(tuple(sorted(merged.items())), env_id=problem.env_id)
    unknown = set(task) - {"n_basis"}
    if unknown:
        raise ValueError(f"task options {sorted(unknown)} apply to the iCub task only")
    n_basis = int(task["n_basis"])
    if n_basis == problem.n_basis:
        return problem
    name = f"{problem.name}_basis{n_basis}" if isinstance(problem, ToyProblem) else ""
    return replace(problem, n_basis=n_basis, name=name)


def method_problem(method: str, problem: Problem) -> Problem:
    """The problem ``method`` is compared on: ``problem`` with :data:`METHOD_TASKS` options.

    ``method_problem("pi2_best", icub)`` is the iCub task with 20 bases per joint; a method
    without task options (``pi2_thesis``, ``ppo``, ``sac``) gets ``problem`` itself.
    """
    return problem_with_task(problem, METHOD_TASKS.get(method))


def method_options(method: str) -> dict:
    """A copy of the settings a method runs with."""
    table = _BLACK_BOX_TABLE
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
    n_basis = opts.get("task", {}).get("n_basis")
    if n_basis is not None and problem.theta_shape[0] != n_basis:
        raise ValueError(
            f"{method} runs with n_basis = {n_basis} bases per joint, but the problem's Theta "
            f"has shape {problem.theta_shape}; use problem_with_task(problem, options['task'])"
        )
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
            reuse=opts.get("reuse", 0),
            importance=opts.get("importance", True),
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
    pointer = directory / "checkpoint" / "checkpoint.json"
    if pointer.exists():
        from spil.imitation.io import load_npz

        meta = load_json(pointer)
        arrays = load_npz(directory / "checkpoint" / meta["arrays_file"])
        return {
            "rollouts": arrays["log__rollouts"].tolist(),
            "cost": arrays["log__mean_cost"].tolist(),
            "wall_s": arrays["log__wall"].tolist(),
            "final_theta": arrays["log__means"][-1].tolist(),
            "probe_cost": meta.get("probe_cost"),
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
    n_samples = opt.n_samples if hasattr(opt, "n_samples") else opt.popsize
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
    )
    curve = {
        "method": job.method,
        "seed": job.seed,
        "problem": job.problem.name,
        "rollouts": res["episodes"],
        "cost": res["cost"],
        "wall_s": res["wall_s"],
        "model_path": res["model_path"],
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


_BLAS_LIMIT = None


def limit_blas_threads(n_threads: int = 1) -> None:
    """Cap this process's BLAS / OpenMP thread pools at ``n_threads`` (threadpoolctl).

    Environment variables such as ``OPENBLAS_NUM_THREADS`` are read when the BLAS library
    loads, so setting them in a process that has imported numpy has no effect; the
    libraries' own APIs, which threadpoolctl calls, do. Sweep workers run one job a core
    and call this first, so that jobs do not oversubscribe the cores.
    """
    global _BLAS_LIMIT
    from threadpoolctl import threadpool_limits

    _BLAS_LIMIT = threadpool_limits(limits=int(n_threads))


def worker_pool(n_workers: int):
    """The ``"process"`` backend's pool: ``spawn`` workers with one BLAS thread each."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(
        max_workers=n_workers,
        mp_context=mp.get_context("spawn"),
        initializer=limit_blas_threads,
    )


def _run_job_one_blas_thread(job: Job) -> dict:
    limit_blas_threads()
    return run_job(job)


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
            from concurrent.futures import FIRST_COMPLETED, wait

            with worker_pool(n_workers) as pool:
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
            remote = ray.remote(num_cpus=1)(_run_job_one_blas_thread)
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
