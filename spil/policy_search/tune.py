"""Variant studies through Ray Tune with ASHA early stopping, on the sweep's own jobs.

Each trial is one ``(variant, seed)`` :class:`~spil.policy_search.sweep.Job` run by
:func:`~spil.policy_search.sweep.run_job` itself, in the same directory a sweep would use,
reporting the cost of the noise-free mean after every update (``training_iteration`` =
updates). ASHA (:class:`ray.tune.schedulers.ASHAScheduler`) stops the trials whose cost is
in the worst ``1 - 1/reduction_factor`` at each rung; a stopped trial leaves its resumable
checkpoint behind (re-running it, in Tune or in a sweep, continues from there), and a trial
that runs to its full length writes exactly the ``curve.json`` that ``run_sweep`` writes for
that job — the same code path, so the same numbers, bit for bit.

Dependency: ``ray[tune]`` (``pip install -e ".[tune]"``); imported when called.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from spil._util.checks import check_int, check_positive
from spil.policy_search.sweep import Job, read_curve, run_job

if TYPE_CHECKING:
    from spil.policy_search.problems import Problem

__all__ = ["variant_jobs", "tune_variants"]


def variant_jobs(
    variants: dict[str, dict],
    problem: Problem,
    seeds: list[int],
    n_rollouts: int,
    root: str,
    method: str = "pi2_best",
) -> list[Job]:
    """The sweep jobs of a variant study: one per ``(variant, seed)``, labelled by variant."""
    if not isinstance(variants, dict) or not variants:
        raise ValueError("variants must be a non-empty dict of label -> options")
    return [
        Job(method, int(s), int(n_rollouts), problem, root, options=tuple(v.items()), label=name)
        for name, v in variants.items()
        for s in seeds
    ]


def _import_tune():
    try:
        from ray import tune
        from ray.tune.schedulers import ASHAScheduler
    except ImportError as exc:
        raise ImportError(
            'the Ray Tune path needs ray[tune]: pip install -e ".[tune]" '
            "(or pip install 'ray[tune]')"
        ) from exc
    return tune, ASHAScheduler


def _samples_per_variant(method: str, problem: Problem, jobs: list[Job]) -> dict[str, int]:
    """Rollouts per update of each variant's optimiser (label -> ``L``)."""
    from spil.policy_search.sweep import make_optimizer, method_options

    samples = {}
    for job in jobs:
        opts = {**method_options(method), **dict(job.options)}
        samples[job.label] = make_optimizer(method, problem, 0, opts).n_samples
    return samples


def _trainable(tune, jobs: list[Job], samples: dict[str, int]):
    """The Tune function of one trial: run its sweep job, reporting after every update."""
    by_key = {(job.label, job.seed): job for job in jobs}

    def trainable(config: dict) -> None:
        job = by_key[(config["label"], config["seed"])]
        last = job.n_rollouts // samples[job.label]

        def early(iteration: int, rollouts: int, cost: float) -> None:
            # The last update is reported only once its curve.json is written: Tune stops
            # a trial when it reports max_t, which must not cut the job short of its file.
            if iteration < last:
                tune.report({"cost": cost, "rollouts": rollouts})

        curve = run_job(job, on_update=early)
        if "error" in curve:
            raise RuntimeError(f"{job.label} seed {job.seed}: {curve['error']}")
        tune.report({"cost": curve["cost"][-1], "rollouts": curve["rollouts"][-1]})

    return trainable


def tune_variants(
    variants: dict[str, dict],
    problem: Problem,
    seeds: list[int],
    n_rollouts: int,
    root: str,
    *,
    method: str = "pi2_best",
    grace_updates: int = 4,
    reduction_factor: float = 3.0,
    max_concurrent_trials: int | None = None,
    resources: dict | None = None,
    storage_path: str | None = None,
    name: str = "variant_study",
) -> dict[str, dict[int, dict]]:
    """Run a variant study under ASHA; the curve of every trial, finished or stopped.

    Parameters
    ----------
    variants : dict
        ``label -> options`` of ``method`` (as in ``scripts/compare_policy_search.py``'s
        ``PI2_GRID``).
    problem, seeds, n_rollouts, root
        As for :func:`variant_jobs` (``root``: a path or fsspec URL every node reaches).
    grace_updates : int
        Updates every trial runs before ASHA may stop it.
    reduction_factor : float
        ASHA's ``eta``: a trial continues past a rung if it is in the best ``1/eta``.
    max_concurrent_trials : int, optional
    resources : dict, optional
        Ray resources of one trial, e.g. ``{"cpu": 1}`` (Tune's spelling); default one CPU.
    storage_path : str, optional
        Where Tune keeps its own experiment state (default ``<root>/tune`` for a path root).

    Returns
    -------
    dict
        ``{label: {seed: curve}}``; a curve has ``"complete": False`` (and fewer rollouts
        than ``n_rollouts``) when ASHA stopped the trial. For a URL ``root`` the curves stay
        in the storage (the dict is empty): read them there.
    """
    tune, ASHAScheduler = _import_tune()
    jobs = variant_jobs(variants, problem, seeds, n_rollouts, root, method)
    grace_updates = check_int(grace_updates, "grace_updates", 1)
    reduction_factor = check_positive(reduction_factor, "reduction_factor")
    if reduction_factor <= 1:
        raise ValueError(f"reduction_factor must be > 1, got {reduction_factor!r}")
    samples = _samples_per_variant(method, problem, jobs)
    max_updates = max(n_rollouts // L for L in samples.values())
    trainable = _trainable(tune, jobs, samples)

    scheduler = ASHAScheduler(
        time_attr="training_iteration",
        metric="cost",
        mode="min",
        max_t=max_updates,
        grace_period=min(grace_updates, max_updates),
        reduction_factor=reduction_factor,
    )
    if storage_path is None and "://" not in root:
        storage_path = str(Path(root).resolve() / "tune")
    tuner = tune.Tuner(
        tune.with_resources(trainable, resources or {"cpu": 1}),
        param_space={
            "label": tune.grid_search(list(variants)),
            "seed": tune.grid_search([int(s) for s in seeds]),
        },
        tune_config=tune.TuneConfig(
            scheduler=scheduler, max_concurrent_trials=max_concurrent_trials
        ),
        run_config=tune.RunConfig(name=name, storage_path=storage_path, verbose=0),
    )
    tuner.fit()
    out: dict[str, dict[int, dict]] = {}
    for job in jobs:
        curve = read_curve(job.location) if "://" not in root else None
        if curve is not None:
            out.setdefault(job.label, {})[job.seed] = curve
    return out
