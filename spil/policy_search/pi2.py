"""PI^BB: black-box path-integral policy improvement (Stulp & Sigaud 2013), Eq. (10.16).

Ask/tell interface in the style of pycma: the optimiser proposes parameter vectors and is
told their costs; it never calls the cost itself, so rollouts can run in parallel, on
another machine or on a real robot::

    opt = PI2(np.zeros(35), covariance=1e-2, n_samples=5, seed=0)
    for _ in range(20):
        thetas = opt.ask()                          # (L, n)
        costs = [rollout(t, seed) for t in thetas]  # anything, anywhere
        opt.tell(thetas, costs)
    opt.mean_                                       # the noise-free policy

One update is three combinable pieces: a cost-to-weight map (:mod:`.weighting`), the
reward-weighted mean update (:func:`.updates.weighted_mean_update`) and an exploration
update (:mod:`.updates`). The thesis setting is ``Theta_0 = 0``, ``Sigma_eps = 1e-2 I``,
``lambda = 0.3``, ``L = 5`` with fixed exploration, which is this class's default.

Reuse of past rollouts (``reuse = K > 0``, as in PI^2-CMA's and PoWER's use of earlier
samples): an update weighs the ``L`` new samples together with the ``K L`` samples of the
previous ``K`` updates. Those were drawn from other search distributions ``q_k = N(Theta_k,
Sigma_k)``, so with ``importance=True`` each sample's cost weight is multiplied by the
self-normalised importance ratio ``N(theta; Theta_i, Sigma_i) / q_mix(theta)``, where
``q_mix = (1 / (K + 1)) sum_k q_k`` is the mixture of the proposals that drew the pool (the
balance heuristic: every proposal drew ``L`` of them). Only the current proposal's density
is in the numerator, so samples that the current search would no longer draw fade out.
The iCub cost is deterministic, so an old sample's cost is still exact (no re-evaluation;
a noisy cost would need it).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular
from scipy.special import logsumexp

from spil._util.checks import as_float_array, check_int
from spil._util.linalg import is_spd, symmetrize
from spil.policy_search.updates import ExplorationUpdate, make_exploration, weighted_mean_update
from spil.policy_search.weighting import (
    CostWeighting,
    ExponentialWeighting,
    effective_sample_size,
    make_weighting,
)

__all__ = ["PI2", "rng_state_to_json", "rng_from_json"]


def rng_state_to_json(rng: np.random.Generator) -> Any:
    """The bit generator state as a JSON-safe dict (PCG64's 128-bit ints become strings)."""
    state = rng.bit_generator.state

    def encode(obj):
        if isinstance(obj, dict):
            return {k: encode(v) for k, v in obj.items()}
        if isinstance(obj, (int, np.integer)) and not isinstance(obj, bool):
            return {"__int__": str(int(obj))}
        if isinstance(obj, np.ndarray):
            return {"__array__": obj.tolist(), "dtype": str(obj.dtype)}
        return obj

    return encode(state)


def rng_from_json(state: dict) -> np.random.Generator:
    """Inverse of :func:`rng_state_to_json`."""

    def decode(obj):
        if isinstance(obj, dict):
            if set(obj) == {"__int__"}:
                return int(obj["__int__"])
            if set(obj) == {"__array__", "dtype"}:
                return np.asarray(obj["__array__"], dtype=obj["dtype"])
            return {k: decode(v) for k, v in obj.items()}
        return obj

    decoded = decode(state)
    name = decoded.get("bit_generator")
    bit_generator_cls = getattr(np.random, str(name), None)
    if bit_generator_cls is None:
        raise ValueError(f"unknown bit generator {name!r} in RNG state")
    bit_generator = bit_generator_cls()
    bit_generator.state = decoded
    return np.random.Generator(bit_generator)


def _gaussian_logpdf(x: np.ndarray, mean: np.ndarray, chol: np.ndarray) -> np.ndarray:
    """``log N(x_m; mean, L L^T)`` of rows ``x (M, n)`` from the Cholesky factor ``L``."""
    z = solve_triangular(chol, (x - mean).T, lower=True, check_finite=False)
    half_logdet = np.sum(np.log(np.diag(chol)))
    return -0.5 * np.sum(z * z, axis=0) - half_logdet - 0.5 * mean.size * np.log(2 * np.pi)


def _as_covariance(covariance: ArrayLike, n: int) -> np.ndarray:
    # as_float_array refuses strings, None and ragged input with a TypeError naming the
    # argument (``covariance="1e-2"`` must not pass as the number it spells).
    cov = as_float_array(covariance, "covariance")
    if cov.ndim == 0:
        if cov <= 0:
            raise ValueError(f"covariance must be a positive scalar variance, got {covariance!r}")
        return float(cov) * np.eye(n)
    if cov.ndim == 1:
        cov = as_float_array(cov, "covariance", shape=(n,))
        if np.any(cov <= 0):
            raise ValueError("covariance given as a diagonal (n,) must be positive")
        return np.diag(cov)
    cov = as_float_array(cov, "covariance", shape=(n, n))
    if not is_spd(cov):
        raise ValueError("covariance must be symmetric positive definite")
    return symmetrize(cov)


#: Float64 arrays of shape ``(L, n)`` one update holds at once: the standard normal draws,
#: the samples, and the centred samples of the mean / covariance updates.
_ARRAYS_PER_UPDATE = 3


def _physical_memory_bytes() -> int | None:
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def _check_update_memory(n_samples: int, n_params: int) -> None:
    """Refuse an ``(L, n)`` update that cannot fit in memory, with the estimate."""
    need = _ARRAYS_PER_UPDATE * 8 * int(n_samples) * int(n_params)
    have = _physical_memory_bytes()
    limit = have // 2 if have else 2**40
    if need > limit:
        raise ValueError(
            f"n_samples = {n_samples} with n = {n_params} parameters needs about "
            f"{need / 2**30:.3g} GiB per update ({_ARRAYS_PER_UPDATE} float64 arrays of shape "
            f"(n_samples, n)); the limit is half of this machine's memory, "
            f"{limit / 2**30:.3g} GiB: lower n_samples"
        )


class PI2:
    """PI^BB with ask/tell.

    Parameters
    ----------
    theta0 : array_like, any shape with n entries
        Initial parameters ``Theta_0`` (thesis: zeros of shape ``(O, d)``). Work is done on
        the C-order flattening ``(n,)``; :meth:`mean_as_theta0_shape` reshapes back.
    covariance : float, (n,) or (n, n)
        Initial exploration covariance ``Sigma_eps``: a scalar variance (``1e-2`` in the
        thesis, i.e. a standard deviation of 0.1), a diagonal or a full SPD matrix.
    n_samples : int
        ``L``, rollouts per update (thesis: 5).
    weighting : CostWeighting, str or dict, optional
        Cost-to-weight map; default :class:`ExponentialWeighting` with ``lambda = 0.3``
        (Eq. 10.16). ``"range"`` gives the scale-invariant weighting with ``h = 10``.
    exploration : ExplorationUpdate, str or dict
        How ``Sigma_eps`` evolves: ``"fixed"`` (thesis, default), ``"decay"``,
        ``"diagonal"``, ``{"kind": "block", "labels": ...}``, ``"full"``.
    seed : int or None
        Seed of the ``numpy.random.Generator`` (PCG64) drawing the perturbations.
    reuse : int
        ``K``: the samples of the previous ``K`` updates join each update (module notes;
        default 0, the thesis).
    importance : bool
        With ``reuse``, weight old samples by their importance ratio (default); ``False``
        pools them with their cost weights only.

    Attributes
    ----------
    mean_ : ndarray (n,)
        Current parameters ``Theta_i`` (the noise-free policy).
    covariance_ : ndarray (n, n)
        Current ``Sigma_eps`` (SPD).
    iteration_ : int
        Number of completed :meth:`tell` calls.
    weights_, ess_ : ndarray (L,), float
        Weights of the last update and their effective sample size (NaN before the first).
        With ``reuse`` the weights are over the pool, ``(L (1 + K'),)`` with ``K' <= K``
        the updates remembered.

    Raises
    ------
    TypeError
        For a non-numeric ``covariance`` (e.g. the string ``"1e-2"``), a non-int
        ``n_samples`` or ``seed``, or an unknown keyword (the signature is closed on purpose).
    ValueError
        For a non-positive / non-SPD covariance, ``n_samples < 1``, or an ``n_samples`` whose
        update would need more than half of the machine's memory (the message gives the
        estimate, ``3 * 8 * n_samples * n`` bytes).
    """

    def __init__(
        self,
        theta0: ArrayLike,
        covariance: ArrayLike = 1e-2,
        *,
        n_samples: int = 5,
        weighting: CostWeighting | str | dict | None = None,
        exploration: ExplorationUpdate | str | dict = "fixed",
        seed: int | None = None,
        reuse: int = 0,
        importance: bool = True,
    ) -> None:
        theta0 = as_float_array(theta0, "theta0")
        if theta0.size == 0:
            raise ValueError("theta0 must have at least one entry")
        n_samples = check_int(n_samples, "n_samples", 1)
        _check_update_memory(n_samples, theta0.size)
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            raise TypeError(f"seed must be a non-negative int or None, got {seed!r}")
        self.theta0_shape = theta0.shape
        self.n_samples = int(n_samples)
        self.weighting = make_weighting(
            ExponentialWeighting(0.3) if weighting is None else weighting
        )
        self.exploration = make_exploration(exploration)
        self.seed = None if seed is None else int(seed)
        self.mean_ = theta0.ravel().copy()
        self.covariance_ = _as_covariance(covariance, self.mean_.size)
        self._initial_covariance = self.covariance_.copy()
        self.iteration_ = 0
        self.weights_ = np.full(self.n_samples, np.nan)
        self.ess_ = float("nan")
        self._rng = np.random.default_rng(self.seed)
        if isinstance(reuse, bool) or not isinstance(reuse, (int, np.integer)) or reuse < 0:
            raise ValueError(f"reuse must be an int >= 0 (past updates kept), got {reuse!r}")
        self.reuse = int(reuse)
        self.importance = bool(importance)
        # (samples (L, n), costs (L,), proposal mean (n,), proposal Cholesky factor (n, n))
        self._memory: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    @property
    def n_params(self) -> int:
        """Number of parameters ``n``."""
        return self.mean_.size

    def ask(self) -> np.ndarray:
        """Draw ``L`` perturbed parameter vectors ``Theta_i + eps_l``, ``eps_l ~ N(0, Sigma)``.

        Returns
        -------
        ndarray, shape (L, n)
        """
        chol = np.linalg.cholesky(self.covariance_)
        z = self._rng.standard_normal((self.n_samples, self.n_params))
        return self.mean_ + z @ chol.T

    def tell(self, samples: ArrayLike, costs: ArrayLike) -> PI2:
        """Update mean and exploration from the costs of ``samples``.

        Parameters
        ----------
        samples : array_like, shape (L, n)
            The parameters that were evaluated (normally the output of :meth:`ask`).
        costs : array_like, shape (L,)
            Their costs; NaN / +inf mark failed rollouts and get zero weight.

        Returns
        -------
        self
        """
        samples = as_float_array(samples, "samples", shape=(None, self.n_params))
        costs = np.asarray(costs, dtype=np.float64)
        if costs.shape != (samples.shape[0],):
            raise ValueError(
                f"costs must have shape (L,) = ({samples.shape[0]},), got {costs.shape}"
            )
        drawn = (samples, costs)
        if self.reuse:
            samples, costs, weights = self._pooled_weights(samples, costs)
        else:
            weights = self.weighting.weights(costs)
        new_mean = weighted_mean_update(self.mean_, samples, weights)
        new_cov = self.exploration.update(
            self.covariance_, self.mean_, samples, weights, self.iteration_
        )
        if not is_spd(new_cov):
            raise FloatingPointError("exploration update produced a non-SPD covariance")
        if self.reuse:
            chol = np.linalg.cholesky(self.covariance_)
            self._memory = [(*drawn, self.mean_.copy(), chol), *self._memory][: self.reuse]
        self.mean_, self.covariance_ = new_mean, symmetrize(new_cov)
        self.weights_ = weights
        self.ess_ = effective_sample_size(weights)
        self.iteration_ += 1
        return self

    def _pooled_weights(
        self, samples: np.ndarray, costs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pool (new and remembered samples, their costs) and its normalised weights."""
        pool = np.vstack([samples, *(m[0] for m in self._memory)])
        pool_costs = np.concatenate([costs, *(m[1] for m in self._memory)])
        weights = self.weighting.weights(pool_costs)
        if self.importance and self._memory:
            proposals = [(self.mean_, np.linalg.cholesky(self.covariance_))]
            proposals += [(m[2], m[3]) for m in self._memory]
            logq = np.stack([_gaussian_logpdf(pool, mu, chol) for mu, chol in proposals])
            log_ratio = logq[0] - (logsumexp(logq, axis=0) - np.log(len(proposals)))
            keep = weights > 0
            ratio = np.zeros_like(weights)
            ratio[keep] = np.exp(log_ratio[keep] - log_ratio[keep].max())
            weights = weights * ratio
            weights = weights / weights.sum()
        return pool, pool_costs, weights

    def mean_as_theta0_shape(self) -> np.ndarray:
        """The current mean reshaped like ``theta0`` (e.g. ``(O, d)``)."""
        return self.mean_.reshape(self.theta0_shape)

    @property
    def exploration_trace_(self) -> float:
        """``trace(Sigma_eps)``, logged per update."""
        return float(np.trace(self.covariance_))

    # --- checkpointing -------------------------------------------------------------------
    def config(self) -> dict:
        """JSON-safe hyperparameters; a checkpoint only resumes an optimiser with equal config."""
        return {
            "class": "PI2",
            "theta0_shape": list(self.theta0_shape),
            "n_samples": self.n_samples,
            "weighting": self.weighting.get_params(),
            "exploration": self.exploration.get_params(),
            "seed": self.seed,
            "initial_covariance_trace": float(np.trace(self._initial_covariance)),
            **({"reuse": self.reuse, "importance": self.importance} if self.reuse else {}),
        }

    def get_state(self) -> tuple[dict[str, np.ndarray], dict]:
        """``(arrays, meta)``: arrays for an ``.npz``, a JSON-safe dict (RNG state included).

        ``meta["ess"]`` is ``None`` before the first update (the ESS is NaN then, and NaN is
        not valid JSON).
        """
        arrays = {
            "mean": self.mean_.copy(),
            "covariance": self.covariance_.copy(),
            "weights": self.weights_.copy(),
        }
        for i, (smp, cst, mu, chol) in enumerate(self._memory):
            arrays.update(
                {f"memory{i}_samples": smp, f"memory{i}_costs": cst, f"memory{i}_mean": mu}
            )
            arrays[f"memory{i}_chol"] = chol
        meta = {
            **({"memory": len(self._memory)} if self.reuse else {}),
            "iteration": self.iteration_,
            "ess": self.ess_ if math.isfinite(self.ess_) else None,
            "rng_state": rng_state_to_json(self._rng),
        }
        return arrays, meta

    def set_state(self, arrays: dict[str, np.ndarray], meta: dict) -> PI2:
        """Restore what :meth:`get_state` returned (bit-exactly).

        Raises
        ------
        ValueError
            If an array has the wrong shape or holds a value no run can reach (a non-finite
            mean, a covariance that is not SPD, negative weights, an iteration that is not
            an int >= 0, ...): the message names the entry.
        """
        n = self.n_params
        mean = as_float_array(arrays["mean"], "state mean", shape=(n,))
        cov = as_float_array(arrays["covariance"], "state covariance", shape=(n, n))
        if not is_spd(cov):
            raise ValueError("state covariance must be symmetric positive definite")
        iteration = meta.get("iteration")
        iteration = check_int(iteration, "state iteration", 0)
        weights = _state_weights(arrays["weights"], iteration)
        ess = meta.get("ess")
        if ess is not None and not (_is_number(ess) and math.isfinite(ess) and ess > 0):
            raise ValueError(f"state ess must be null or a positive number, got {ess!r}")
        n_memory = check_int(meta.get("memory", 0), "state memory", 0)
        if n_memory > self.reuse:
            raise ValueError(f"checkpoint remembers {n_memory} updates, reuse is {self.reuse}")
        try:
            rng = rng_from_json(meta["rng_state"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"state rng_state is not a numpy bit generator state: {exc}") from None
        memory = [
            (
                as_float_array(
                    arrays[f"memory{i}_samples"], f"state memory{i}_samples", shape=(None, n)
                ),
                _state_costs(arrays[f"memory{i}_costs"], f"state memory{i}_costs"),
                as_float_array(arrays[f"memory{i}_mean"], f"state memory{i}_mean", shape=(n,)),
                as_float_array(arrays[f"memory{i}_chol"], f"state memory{i}_chol", shape=(n, n)),
            )
            for i in range(n_memory)
        ]
        self.mean_, self.covariance_, self.weights_ = mean.copy(), cov.copy(), weights.copy()
        self.iteration_ = iteration
        self.ess_ = float("nan") if ess is None else float(ess)
        self._rng = rng
        self._memory = [tuple(a.copy() for a in m) for m in memory]  # type: ignore[misc]
        return self


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _state_weights(weights: object, iteration: int) -> np.ndarray:
    """The stored weights: all NaN before the first update (``iteration`` 0, nothing else
    then), after it finite, non-negative and summing to 1."""
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"state weights must have shape (L,), got {w.shape}")
    if iteration == 0:
        if not np.all(np.isnan(w)):
            raise ValueError("state weights must be all NaN at state iteration 0 (no update yet)")
        return w
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not np.isclose(w.sum(), 1.0):
        raise ValueError("state weights must be finite, non-negative and sum to 1")
    return w


def _state_costs(costs: object, name: str) -> np.ndarray:
    """Stored rollout costs: finite, +inf or NaN (failed rollouts), never -inf."""
    c = np.asarray(costs, dtype=np.float64)
    if c.ndim != 1 or np.any(c == -np.inf):
        raise ValueError(f"{name} must have shape (L,) and no -inf, got shape {c.shape}")
    return c
