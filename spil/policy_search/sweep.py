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
tasks on a local runtime or a cluster, with resources per method, a ``runtime_env``,
retries of lost workers and failure isolation per job; the ``ray`` extra). On a cluster
the jobs' ``root`` is a folder every node mounts or an fsspec URL
(:mod:`spil.policy_search.storage`). :mod:`spil.policy_search.tune` runs variant studies
through Ray Tune (ASHA) with the same jobs.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from spil._util.checks import check_int
from spil.io import load_json, save_json
from spil.policy_search.configs import METHOD_CONFIGS, POSTURE_START, SAC_PER_EPISODE
from spil.policy_search.storage import is_url, join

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
    "METHOD_STARTS",
    "METHOD_CONFIGS",
    "POSTURE_START",
    "SAC_PER_EPISODE",
    "method_start",
    "make_optimizer",
    "run_job",
    "run_sweep",
    "DEFAULT_RESOURCES",
    "read_curve",
    "limit_blas_threads",
    "worker_pool",
]

METHODS = ("pi2_thesis", "pi2_best", "cma", "ppo", "sac")

# The configurations live in spil.policy_search.configs (one place, documented there); the
# names below are the views of them the sweep and older callers use.
PI2_THESIS = METHOD_CONFIGS["pi2_thesis"].optimizer.options()
PI2_BEST = METHOD_CONFIGS["pi2_best"].optimizer.options()
PI2_ZERO = METHOD_CONFIGS["pi2_zero"].optimizer.options()
CMA = METHOD_CONFIGS["cma"].optimizer.options()
CMA_ZERO = METHOD_CONFIGS["cma_zero"].optimizer.options()

#: The policy class of each method with one (``{"n_basis": O}``; :func:`method_problem`):
#: 40 bases per joint for pi2_best and cma, 20 for pi2_zero and cma_zero; the others run
#: on the problem they are given (pi2_thesis: the thesis's O = 5).
METHOD_TASKS = {m: c.task for m, c in METHOD_CONFIGS.items() if c.task is not None}

#: The Theta_0 each tuned method was chosen with on the iCub task (:func:`method_start`):
#: the prior's posture start. Other problems (toy, generic envs) have no prior to start
#: from, so these methods start there at Theta_0 = 0, as every method of the thesis.
METHOD_STARTS = {m: dict(c.start) for m, c in METHOD_CONFIGS.items() if c.start is not None}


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

    ``method_problem("pi2_best", icub)`` is the iCub task with 40 bases per joint; a method
    without task options (``pi2_thesis``, ``ppo``, ``sac``) gets ``problem`` itself.
    """
    return problem_with_task(problem, METHOD_TASKS.get(method))


def method_options(method: str) -> dict:
    """A copy of the settings a method runs with (:data:`METHOD_CONFIGS`)."""
    if method in METHOD_CONFIGS:
        return METHOD_CONFIGS[method].optimizer.options()
    raise ValueError(f"method must be one of {sorted(METHOD_CONFIGS)}, got {method!r}")


def method_start(method: str, problem: Problem, options: dict | None = None) -> dict | None:
    """The ``theta0`` spec a black-box run starts from
    (:func:`spil.policy_search.problems.initial_parameters`).

    An explicit ``options["theta0"]`` wins (and must suit the problem); otherwise
    :data:`METHOD_STARTS` on the iCub task, and ``None`` (``Theta_0 = 0``) elsewhere.
    """
    from spil.policy_search.problems import ICubTaskProblem

    if options is not None and "theta0" in options:
        return options["theta0"]
    if isinstance(problem, ICubTaskProblem):
        return METHOD_STARTS.get(method)
    return None


def make_optimizer(
    method: str, problem: Problem, seed: int, options: dict | None = None
) -> PI2 | CMAES:
    """The ask/tell optimiser of a black-box method, at the ``Theta_0`` of
    :func:`method_start` (``0`` unless the options or :data:`METHOD_STARTS` name another)."""
    from spil.policy_search.cma_es import CMAES
    from spil.policy_search.pi2 import PI2
    from spil.policy_search.problems import initial_parameters

    opts = method_options(method) if options is None else dict(options)
    theta0 = initial_parameters(problem, method_start(method, problem, opts))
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
    problem: Problem
    root: str
    options: tuple = ()  # optional overrides, as sorted (key, value) pairs
    label: str = ""  # directory name instead of the method's (for variants of a method)

    @property
    def parts(self) -> tuple[str, str, str]:
        """``(problem, method or label, seed_<s>)``: the job's place under ``root``."""
        return (self.problem.name, self.label or self.method, f"seed_{self.seed}")

    @property
    def location(self) -> str:
        """The job's directory: a path, or a URL if ``root`` is one (:mod:`.storage`)."""
        if is_url(self.root):
            return join(self.root, *self.parts)
        return str(Path(self.root).joinpath(*self.parts))

    @property
    def directory(self) -> Path:
        """The job's local directory (``root`` must be a path, not a URL)."""
        if is_url(self.root):
            raise ValueError(f"{self.location} is a URL; a job there runs in a scratch copy")
        return Path(self.root).joinpath(*self.parts)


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
    from spil.policy_search._files import CorruptStateError
    from spil.policy_search.runner import read_log

    try:
        logged = read_log(directory / "checkpoint")
    except (CorruptStateError, ValueError):  # e.g. a header torn by a kill: no progress yet
        logged = None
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


def _run_blackbox(job: Job, on_update=None, on_checkpoint=None) -> dict:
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
        on_update=on_update,
        on_checkpoint=on_checkpoint,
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
    close = getattr(rollout, "close", None)
    if close is not None:
        close()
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


def run_job(job: Job, *, on_update=None) -> dict:
    """Run (or resume, or skip if finished) one job; never raises — errors are returned.

    A black-box job whose stored run started from a different cost at ``Theta_0`` than
    the current rollout gives (the problem changed since) is moved aside to
    ``<dir>.stale-<time>`` and run afresh. If ``job.root`` is an fsspec URL the job runs
    in a node-local scratch copy of its directory, uploaded after every checkpoint and at
    the end (:mod:`spil.policy_search.storage`).

    Parameters
    ----------
    job : Job
    on_update : callable, optional
        ``on_update(iteration, rollouts, mean_cost)`` after every update of a black-box job
        (what the Ray Tune path reports); exceptions it raises propagate (a stopped trial).

    Returns
    -------
    dict
        The job's curve (``rollouts``, ``cost``, ``wall_s``, ...) or ``{"error": ...}``.
    """
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if not is_url(job.root):
        return _run_job_here(job, on_update, None)
    from dataclasses import replace

    from spil.policy_search.storage import scratch_dir, staged, upload

    scratch = scratch_dir()
    local = replace(job, root=str(scratch))
    try:
        with staged(job.location, local.directory):
            result = _run_job_here(
                local, on_update, lambda _: upload(local.directory, job.location)
            )
    except Exception as exc:  # the storage failed: an error of this job, not of the sweep
        return _error(job, exc, 0.0)
    finally:
        import shutil

        shutil.rmtree(scratch, ignore_errors=True)
    if "model_path" in result:
        result["model_path"] = join(job.location, "sb3", "model.zip")
    result["location"] = job.location
    return result


def _error(job: Job, exc: BaseException, elapsed: float) -> dict:
    return {
        "method": job.method,
        "seed": job.seed,
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_exception(exc)),
        "elapsed_s": elapsed,
    }


def _run_job_here(job: Job, on_update, on_checkpoint) -> dict:
    existing = read_curve(job.directory)
    if existing and job.method not in ("ppo", "sac"):
        from spil.policy_search.problems import initial_parameters
        from spil.policy_search.runner import probe_theta, rollout_seed

        options = {**method_options(job.method), **dict(job.options)}
        start = method_start(job.method, job.problem, options)
        theta0 = initial_parameters(job.problem, start).ravel()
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
            curve = _run_blackbox(job, on_update, on_checkpoint)
    except Exception as exc:  # a failing job must not take the sweep down
        if on_update is not None and type(exc).__module__.startswith("ray"):
            raise  # Ray Tune stopping a trial
        return _error(job, exc, time.perf_counter() - t0)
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


#: Ray resources of one job (``ray.remote`` options) unless ``run_sweep(resources=...)``
#: says otherwise for its method.
DEFAULT_RESOURCES = {"num_cpus": 1}
_RESOURCE_KEYS = ("num_cpus", "num_gpus", "memory", "resources", "accelerator_type")


def _resources(resources: dict | None, method: str) -> dict:
    if resources is None:
        return dict(DEFAULT_RESOURCES)
    if not isinstance(resources, dict):
        raise TypeError(f"resources must be a dict of method -> dict, got {resources!r}")
    out = dict(DEFAULT_RESOURCES)
    spec = resources.get(method, resources.get("*", {}))
    if not isinstance(spec, dict) or set(spec) - set(_RESOURCE_KEYS):
        raise ValueError(
            f"resources[{method!r}] must be a dict with keys among {_RESOURCE_KEYS}, got {spec!r}"
        )
    out.update(spec)
    return out


def run_sweep(
    jobs: list[Job],
    *,
    backend: str = "process",
    n_workers: int | None = None,
    progress: bool = True,
    deadline: float | None = None,
    ray_address: str | None = None,
    runtime_env: dict | None = None,
    resources: dict | None = None,
    max_retries: int = 3,
) -> list[dict]:
    """Run ``jobs`` (in the given priority order) and return their results in that order.

    Jobs must have distinct directories (each ``(method, seed)`` at most once per call).
    A job that fails — an exception in the job, a worker that dies on every retry, a node
    lost — gives ``{"method", "seed", "error", "traceback"}`` in its slot; the other jobs
    run on and ``run_sweep`` returns all results.

    Parameters
    ----------
    backend : {"serial", "process", "ray"}
        ``"ray"`` needs ``ray`` installed (the ``ray`` extra). It uses an already
        initialised Ray runtime if there is one, else connects to ``ray_address`` (e.g.
        ``"auto"`` or ``"10.0.0.1:6379"``), else starts a local one with ``n_workers`` CPUs.
    n_workers : int, optional
        Jobs in flight at once: worker processes for ``"process"`` (default 2, one per
        core), Ray tasks submitted at a time for ``"ray"`` (default: the cluster's CPUs).
        Jobs are submitted lazily in priority order, so ``deadline`` holds on every backend.
    deadline : float, optional
        ``time.time()`` after which no further job is started (running ones finish; jobs
        not started are returned as ``{"skipped": True}``).
    ray_address : str, optional
        Ray cluster to connect to when Ray is not initialised yet.
    runtime_env : dict, optional
        Ray ``runtime_env`` of every job (e.g. ``{"env_vars": {...}, "pip": [...],
        "working_dir": ...}``) so that workers on other nodes get the same code and settings.
    resources : dict, optional
        Ray resources per method, ``{"ppo": {"num_cpus": 2, "num_gpus": 0.5}, "*": {...}}``
        (keys among ``num_cpus``, ``num_gpus``, ``memory``, ``resources``,
        ``accelerator_type``); default :data:`DEFAULT_RESOURCES` (one CPU).
    max_retries : int
        Ray retries of a job whose worker process or node died (its rerun resumes from the
        job's last checkpoint). Exceptions raised by a job are not retried: they are
        returned as that job's error.

    Notes
    -----
    For a cluster, give the jobs a ``root`` every node reaches: a shared folder, or an
    fsspec URL (:mod:`spil.policy_search.storage`). On a node-local path, a job retried on
    another node starts over.
    """
    from tqdm.auto import tqdm

    jobs = list(jobs)
    n_workers, max_retries = _check_sweep(
        jobs, backend, n_workers, runtime_env, resources, max_retries
    )

    def too_late() -> bool:
        return deadline is not None and time.time() > deadline

    bar = tqdm(total=len(jobs), disable=not progress, desc="sweep", unit="job")
    results: list[dict | None] = [None] * len(jobs)
    try:
        if backend == "serial":
            for i, job in enumerate(jobs):
                results[i] = _skipped(job) if too_late() else run_job(job)
                bar.update(1)
        elif backend == "process":
            _run_process(Dispatch(jobs, too_late, bar, results), n_workers or 2)
        else:
            ray = RayOptions(ray_address, runtime_env, resources, max_retries)
            _run_ray(Dispatch(jobs, too_late, bar, results), n_workers, ray)
    finally:
        bar.close()
    return [r if r is not None else _skipped(job) for r, job in zip(results, jobs)]


def _check_sweep(
    jobs: list[Job],
    backend: str,
    n_workers: int | None,
    runtime_env: dict | None,
    resources: dict | None,
    max_retries: int,
) -> tuple[int | None, int]:
    """Validate :func:`run_sweep`'s arguments before anything runs; ``(n_workers, retries)``."""
    if backend not in ("serial", "process", "ray"):
        raise ValueError(f"backend must be 'serial', 'process' or 'ray', got {backend!r}")
    if n_workers is not None:
        n_workers = check_int(n_workers, "n_workers", 1)
    max_retries = check_int(max_retries, "max_retries", 0)
    if runtime_env is not None and not isinstance(runtime_env, dict):
        raise TypeError(f"runtime_env must be a dict, got {type(runtime_env).__name__}")
    for job in jobs:
        _resources(resources, job.method)
    dirs = [job.location for job in jobs]
    if len(set(dirs)) != len(dirs):
        raise ValueError("two jobs share a directory; give each (method, seed) once per sweep")
    return n_workers, max_retries


def _skipped(job: Job) -> dict:
    return {"skipped": True, "method": job.method, "seed": job.seed}


@dataclass
class Dispatch:
    """What a backend's loop over jobs works with (one object, not a dozen arguments).

    ``jobs`` in priority order; ``too_late()`` says the deadline passed; ``bar`` the
    progress bar; ``results`` the list (one slot per job) the loop fills; ``fn(job)`` runs
    one job (default: the backend's own, :func:`run_job`); ``on_error(job, exc, seconds)``
    turns a lost worker into the job's result (default :func:`_error`); ``on_done(i,
    result)`` is called as each job finishes.
    """

    jobs: list
    too_late: Callable[[], bool]
    bar: Any
    results: list
    fn: Callable[[Any], dict] | None = None
    on_error: Callable[[Any, BaseException, float], dict] = _error
    on_done: Callable[[int, dict], None] | None = None


@dataclass(frozen=True)
class RayOptions:
    """The Ray backend's settings (:func:`run_sweep` documents them); ``resources_of(job)``
    overrides the per-method ``resources`` lookup."""

    address: str | None = None
    runtime_env: dict | None = None
    resources: dict | None = None
    max_retries: int = 3
    resources_of: Callable[[Any], dict] | None = None


def _lazy(d: Dispatch, n_workers: int, submit: Callable, wait_one: Callable) -> None:
    """Keep ``n_workers`` jobs in flight, in priority order, none started after the deadline;
    ``d.on_done(i, result)`` as each finishes."""
    queue = list(enumerate(d.jobs))
    running: dict = {}
    while queue or running:
        while queue and len(running) < n_workers and not d.too_late():
            i, job = queue.pop(0)
            running[submit(job)] = i
        if not running:
            for i, job in queue:
                d.results[i] = _skipped(job)
                d.bar.update(1)
            return
        for handle, result in wait_one(list(running)):
            i = running.pop(handle)
            d.results[i] = result
            if d.on_done is not None:
                d.on_done(i, result)
            d.bar.update(1)


def _run_process(d: Dispatch, n_workers: int) -> None:
    from concurrent.futures import FIRST_COMPLETED, wait

    fn = run_job if d.fn is None else d.fn
    by_future: dict = {}
    with worker_pool(n_workers) as pool:

        def submit(job):
            fut = pool.submit(fn, job)
            by_future[fut] = job
            return fut

        def wait_one(pending):
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            out = []
            for fut in done:
                try:
                    out.append((fut, fut.result()))
                except Exception as exc:  # a worker process died (BrokenProcessPool, ...)
                    out.append((fut, d.on_error(by_future[fut], exc, 0.0)))
            return out

        _lazy(d, n_workers, submit, wait_one)


def _run_ray(d: Dispatch, n_workers: int | None, options: RayOptions) -> None:
    import ray

    fn = _run_job_one_blas_thread if d.fn is None else d.fn
    resources_of = options.resources_of
    if resources_of is None:

        def _by_method(job):
            return _resources(options.resources, job.method)

        resources_of = _by_method

    started = False
    if not ray.is_initialized():
        if options.address is not None:
            ray.init(address=options.address, log_to_driver=False)
        else:
            ray.init(num_cpus=n_workers or 2, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        if n_workers is None:
            n_workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        remote = ray.remote(fn)
        by_ref: dict = {}

        def submit(job):
            task = {**resources_of(job), "max_retries": options.max_retries}
            if options.runtime_env is not None:
                task["runtime_env"] = options.runtime_env
            ref = remote.options(**task).remote(job)
            by_ref[ref] = job
            return ref

        def wait_one(pending):
            done, _ = ray.wait(pending, num_returns=1)
            out = []
            for ref in done:
                try:
                    out.append((ref, ray.get(ref)))
                except Exception as exc:  # worker or node died on every retry, ...
                    out.append((ref, d.on_error(by_ref[ref], exc, 0.0)))
            return out

        _lazy(d, n_workers, submit, wait_one)
    finally:
        if started:
            ray.shutdown()
