"""The loop that drives an ask/tell optimiser with a pure rollout function, resumably.

The rollout protocol is ``rollout(theta (n,), seed: int) -> float`` (a cost, lower is
better; NaN for a failed rollout). It must be pure — the same ``(theta, seed)`` always gives
the same cost and nothing is shared between calls — which is what lets rollouts run in
parallel (``map_fn=executor.map``) and makes resumed runs bit-identical.

Per update the loop

1. asks the optimiser for ``L`` samples and evaluates them (the rollout budget),
2. tells it the costs,
3. evaluates the noise-free mean once more (logged apart: it does **not** count towards
   the budget),
4. logs costs, mean cost, ESS of the weights and ``trace(Sigma)``, and
5. checkpoints atomically (``.npz`` + JSON through :mod:`spil.imitation.io`).

Checkpoint layout in ``checkpoint_dir``: ``state_<iteration>.npz`` holds every array, and
``checkpoint.json`` (written *after* it, atomically) names the ``.npz`` of the last complete
update and holds the JSON part (RNG state, config). A run killed at any instant therefore
finds a consistent pair and resumes to exactly the result of an uninterrupted run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from spil.imitation.io import load_json, load_npz, save_json, save_npz

if TYPE_CHECKING:
    from spil.policy_search.cma_es import CMAES
    from spil.policy_search.pi2 import PI2

__all__ = ["SearchResult", "run_policy_search", "rollout_seed", "probe_theta", "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "spil.policy_search/1"
_JSON_NAME = "checkpoint.json"


def probe_theta(theta0: ArrayLike) -> np.ndarray:
    """A fixed perturbation of ``theta0`` whose cost fingerprints the problem.

    The cost at ``theta0`` alone cannot tell e.g. a changed action scale (``Theta = 0``
    gives zero actions at any scale); the cost at this probe can.
    """
    theta0 = np.asarray(theta0, dtype=np.float64)
    return theta0 + 0.05 * np.random.default_rng(20_26).standard_normal(theta0.shape)


def rollout_seed(run_seed: int, update: int, index: int) -> int:
    """Seed of rollout ``index`` of update ``update`` (``index = -1``: the noise-free mean).

    Derived with ``numpy.random.SeedSequence`` so seeds of different runs and rollouts are
    independent streams. The mean is always evaluated with the same seed (common random
    numbers), so its learning curve is not blurred by environment noise.
    """
    if index < 0:
        key = (2**31 - 1,)
    else:
        key = (int(update), int(index))
    seq = np.random.SeedSequence(entropy=int(run_seed), spawn_key=key)
    return int(seq.generate_state(1, dtype=np.uint32)[0])


@dataclass
class SearchResult:
    """Outcome of :func:`run_policy_search`.

    Attributes
    ----------
    mean : ndarray (n,)
        Final noise-free parameters.
    rollouts : ndarray (K+1,)
        Rollouts used before each logged point (0, L, 2L, ...).
    mean_cost : ndarray (K+1,)
        Cost of the noise-free mean at each point (the learning curve).
    costs : ndarray (K, L)
        Rollout costs of each update.
    sample_mean_cost : ndarray (K,)
        Mean of the finite rollout costs of each update.
    ess : ndarray (K,)
        Effective sample size of each update's weights.
    trace : ndarray (K+1,)
        ``trace(Sigma)`` at each point.
    wall_s : ndarray (K+1,)
        Cumulative wall-clock seconds at each point (summed over resumed sessions).
    means : ndarray (K+1, n)
        The noise-free parameters at each point.
    optimizer : object
        The optimiser in its final state.
    """

    mean: np.ndarray
    rollouts: np.ndarray
    mean_cost: np.ndarray
    costs: np.ndarray
    sample_mean_cost: np.ndarray
    ess: np.ndarray
    trace: np.ndarray
    wall_s: np.ndarray
    means: np.ndarray
    optimizer: object = field(repr=False, default=None)
    resumed_from: int = 0
    probe_cost: float | None = None

    def as_dict(self) -> dict:
        """JSON-safe summary (lists), e.g. for a result file."""
        return {
            "rollouts": self.rollouts.tolist(),
            "mean_cost": self.mean_cost.tolist(),
            "sample_mean_cost": self.sample_mean_cost.tolist(),
            "ess": self.ess.tolist(),
            "trace": self.trace.tolist(),
            "wall_s": self.wall_s.tolist(),
            "final_cost": float(self.mean_cost[-1]),
            "resumed_from": self.resumed_from,
            "probe_cost": self.probe_cost,
        }


class _Log:
    def __init__(self, n_samples: int) -> None:
        self.rollouts: list[int] = []
        self.mean_cost: list[float] = []
        self.costs: list[np.ndarray] = []
        self.ess: list[float] = []
        self.trace: list[float] = []
        self.wall: list[float] = []
        self.means: list[np.ndarray] = []
        self.probe_cost: float | None = None
        self.n_samples = n_samples

    def arrays(self) -> dict[str, np.ndarray]:
        costs = np.stack(self.costs) if self.costs else np.zeros((0, self.n_samples))
        return {
            "log__rollouts": np.asarray(self.rollouts, dtype=np.int64),
            "log__mean_cost": np.asarray(self.mean_cost, dtype=np.float64),
            "log__costs": costs,
            "log__ess": np.asarray(self.ess, dtype=np.float64),
            "log__trace": np.asarray(self.trace, dtype=np.float64),
            "log__wall": np.asarray(self.wall, dtype=np.float64),
            "log__means": np.asarray(self.means, dtype=np.float64),
        }

    @classmethod
    def from_arrays(cls, arrays: dict, n_samples: int) -> _Log:
        log = cls(n_samples)
        log.rollouts = [int(v) for v in arrays["log__rollouts"]]
        log.mean_cost = [float(v) for v in arrays["log__mean_cost"]]
        log.costs = [np.asarray(row) for row in arrays["log__costs"]]
        log.ess = [float(v) for v in arrays["log__ess"]]
        log.trace = [float(v) for v in arrays["log__trace"]]
        log.wall = [float(v) for v in arrays["log__wall"]]
        log.means = [np.asarray(row) for row in arrays["log__means"]]
        return log


def _sample_mean(costs: np.ndarray) -> float:
    finite = costs[np.isfinite(costs)]
    return float(finite.mean()) if finite.size else float("nan")


def _save_checkpoint(directory: Path, optimizer: PI2 | CMAES, seed: int, log: _Log) -> None:
    opt_arrays, opt_meta = optimizer.get_state()
    iteration = int(opt_meta["iteration"])
    arrays = {f"opt__{k}": v for k, v in opt_arrays.items()}
    arrays.update(log.arrays())
    npz_name = f"state_{iteration:06d}.npz"
    save_npz(directory / npz_name, **arrays)
    previous = _read_pointer(directory)
    save_json(
        directory / _JSON_NAME,
        {
            "format": CHECKPOINT_FORMAT,
            "config": optimizer.config(),
            "seed": int(seed),
            "iteration": iteration,
            "arrays_file": npz_name,
            "optimizer_meta": opt_meta,
            "probe_cost": log.probe_cost,
        },
    )
    # Only once the new pointer is in place is the old state file garbage.
    if previous is not None and previous.get("arrays_file") != npz_name:
        old = directory / previous["arrays_file"]
        if old.exists():
            old.unlink()


def _read_pointer(directory: Path) -> dict | None:
    path = directory / _JSON_NAME
    return load_json(path) if path.exists() else None


def _restore(directory: Path, optimizer: PI2 | CMAES, seed: int) -> _Log | None:
    pointer = _read_pointer(directory)
    if pointer is None:
        return None
    if pointer.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{directory}: not a {CHECKPOINT_FORMAT} checkpoint")
    # JSON turns tuples into lists etc.; compare through a JSON round trip.
    import json

    expected = json.loads(json.dumps(optimizer.config()))
    if pointer["config"] != expected or int(pointer["seed"]) != int(seed):
        raise ValueError(
            f"{directory} holds a checkpoint of a different run "
            f"(config/seed {pointer['config']}, {pointer['seed']} vs {expected}, {seed}); "
            "use another checkpoint_dir"
        )
    arrays = load_npz(directory / pointer["arrays_file"])
    opt_arrays = {k[5:]: v for k, v in arrays.items() if k.startswith("opt__")}
    optimizer.set_state(opt_arrays, pointer["optimizer_meta"])
    log = _Log.from_arrays(
        arrays, optimizer.n_samples if hasattr(optimizer, "n_samples") else optimizer.popsize
    )
    log.probe_cost = pointer.get("probe_cost")
    return log


def _evaluate(rollout, thetas: np.ndarray, seeds: list[int], map_fn) -> np.ndarray:
    out = list(map_fn(rollout, list(thetas), seeds))
    costs = np.asarray(out, dtype=np.float64)
    if costs.shape != (len(seeds),):
        raise ValueError(f"rollout must return one scalar cost per call, got shape {costs.shape}")
    return costs


def run_policy_search(
    optimizer: PI2 | CMAES,
    rollout: Callable[[np.ndarray, int], float],
    n_updates: int,
    *,
    seed: int = 0,
    checkpoint_dir: str | Path | None = None,
    map_fn: Callable[..., Iterable] | None = None,
    progress: bool = True,
    desc: str | None = None,
) -> SearchResult:
    """Run ``n_updates`` ask/tell updates of ``optimizer`` on ``rollout``; resume if possible.

    Parameters
    ----------
    optimizer : PI2 or CMAES (anything with ask/tell/mean_/get_state/set_state/config)
    rollout : callable ``(theta (n,), seed) -> cost``
        Pure cost of one episode.
    n_updates : int
        Total number of updates of the run (a resumed run continues up to it). The rollout
        budget is ``n_updates * L``.
    seed : int
        Seeds the rollouts (:func:`rollout_seed`); the optimiser has its own seed.
    checkpoint_dir : path, optional
        Where to checkpoint after every update. If it holds a checkpoint of the same run
        (same optimiser config and seed) the run resumes from it, after checking
        that the rollout still gives the logged cost at the initial parameters (ValueError
        otherwise: the cost function changed and resuming would mix two problems).
    map_fn : callable, optional
        ``map``-like ``map_fn(rollout, thetas, seeds)``; e.g. ``executor.map`` to run the
        ``L`` rollouts of an update in parallel. Default: built-in ``map``.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    SearchResult
    """
    if isinstance(n_updates, bool) or not isinstance(n_updates, (int, np.integer)):
        raise TypeError(f"n_updates must be an int, got {type(n_updates).__name__}")
    if n_updates < 0:
        raise ValueError(f"n_updates must be >= 0, got {n_updates}")
    if not callable(rollout):
        raise TypeError("rollout must be callable as rollout(theta, seed) -> cost")
    map_fn = map if map_fn is None else map_fn
    n_samples = optimizer.n_samples if hasattr(optimizer, "n_samples") else optimizer.popsize
    directory = None if checkpoint_dir is None else Path(checkpoint_dir)
    if directory is not None:
        directory.mkdir(parents=True, exist_ok=True)

    log = _restore(directory, optimizer, seed) if directory is not None else None
    resumed_from = 0
    eval_seed = rollout_seed(seed, 0, -1)
    t0 = time.perf_counter()
    wall_offset = 0.0
    if log is None:
        log = _Log(n_samples)
        log.rollouts.append(0)
        log.mean_cost.append(
            float(_evaluate(rollout, optimizer.mean_[None], [eval_seed], map_fn)[0])
        )
        log.trace.append(optimizer.exploration_trace_)
        log.wall.append(time.perf_counter() - t0)
        log.means.append(optimizer.mean_.copy())
        log.probe_cost = float(
            _evaluate(rollout, probe_theta(optimizer.mean_)[None], [eval_seed], map_fn)[0]
        )
        if directory is not None:
            _save_checkpoint(directory, optimizer, seed, log)
    else:
        resumed_from = optimizer.iteration_
        # A resumed run must optimise the same cost: re-evaluate the logged initial point.
        # (Relative 1e-9, not bit equality: a refactoring of the cost that changes it in the
        # last digits must not block a resume; a changed problem changes it far more.)
        points = [(log.means[0], log.mean_cost[0])]
        if log.probe_cost is not None:
            points.append((probe_theta(log.means[0]), log.probe_cost))
        for theta, logged in points:
            again = float(_evaluate(rollout, theta[None], [eval_seed], map_fn)[0])
            same = np.isclose(again, logged, rtol=1e-9, atol=0.0) or (
                np.isnan(again) & np.isnan(logged)
            )
            if not same:
                raise ValueError(
                    f"{directory}: the rollout cost changed since the checkpoint was written "
                    f"(cost {again!r} != logged {logged!r}); resuming would mix two problems"
                )
        if resumed_from > n_updates:
            raise ValueError(
                f"checkpoint is at update {resumed_from}, beyond the requested {n_updates}"
            )
        wall_offset = log.wall[-1]

    from tqdm.auto import tqdm

    bar = tqdm(
        total=n_updates,
        initial=optimizer.iteration_,
        disable=not progress,
        desc=desc,
        unit="update",
        leave=False,
    )
    try:
        while optimizer.iteration_ < n_updates:
            it = optimizer.iteration_
            samples = optimizer.ask()
            seeds = [rollout_seed(seed, it, j) for j in range(samples.shape[0])]
            costs = _evaluate(rollout, samples, seeds, map_fn)
            optimizer.tell(samples, costs)
            mean_cost = float(_evaluate(rollout, optimizer.mean_[None], [eval_seed], map_fn)[0])
            log.rollouts.append(log.rollouts[-1] + samples.shape[0])
            log.mean_cost.append(mean_cost)
            log.costs.append(costs)
            log.ess.append(float(optimizer.ess_))
            log.trace.append(optimizer.exploration_trace_)
            log.wall.append(wall_offset + time.perf_counter() - t0)
            log.means.append(optimizer.mean_.copy())
            if directory is not None:
                _save_checkpoint(directory, optimizer, seed, log)
            bar.update(1)
            bar.set_postfix(cost=f"{mean_cost:.4g}")
    finally:
        bar.close()

    arrays = log.arrays()
    costs = arrays["log__costs"]
    return SearchResult(
        mean=optimizer.mean_.copy(),
        rollouts=arrays["log__rollouts"],
        mean_cost=arrays["log__mean_cost"],
        costs=costs,
        sample_mean_cost=np.array([_sample_mean(c) for c in costs]),
        ess=arrays["log__ess"],
        trace=arrays["log__trace"],
        wall_s=arrays["log__wall"],
        means=arrays["log__means"],
        optimizer=optimizer,
        resumed_from=resumed_from,
        probe_cost=log.probe_cost,
    )
