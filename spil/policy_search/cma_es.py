"""pycma's CMA-ES behind the ask/tell + checkpoint interface of
:class:`~spil.policy_search.pi2.PI2`.

This is what a user would reach for instead of PI^BB, so the comparison runs it through
exactly the same rollout function and budget accounting.

Reproducibility and checkpoints
-------------------------------
pycma's internal state is a large Python object whose only serialisation is pickle, which
spil's formats refuse. CMA-ES is, however, a deterministic function of its seed and the
sequence of costs it was told, and our sampling goes through a seeded
``numpy.random.Generator`` handed to pycma as its ``randn``. A checkpoint therefore stores
the told samples and costs (plain arrays), and :meth:`CMAES.set_state` *replays* them
into a fresh strategy — no rollout is re-run — checking that every replayed ``ask``
reproduces the stored samples bit for bit.

Dependency
----------
pycma is a comparison peer, not a runtime dependency of spil: it comes with the ``bench``
and ``test`` extras (``pip install -e ".[bench]"``). It is imported when a :class:`CMAES` is
built, so the rest of :mod:`policy_search` works without it.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int, check_positive
from spil.policy_search.weighting import validated_costs

__all__ = ["CMAES"]


def _import_cma() -> ModuleType:
    """pycma, or an ImportError that names the extras providing it."""
    try:
        import cma
    except ImportError as exc:
        raise ImportError(
            "CMAES needs pycma (the 'cma' package), which spil installs only with its "
            "'bench' or 'test' extra: pip install -e \".[bench]\" (or pip install 'cma>=3.3')"
        ) from exc
    return cma


class CMAES:
    """CMA-ES (pycma) with ask/tell.

    Parameters
    ----------
    theta0 : array_like, n entries
        Initial mean.
    sigma0 : float
        Initial step size; ``0.1`` matches the thesis's ``Sigma_eps = 1e-2 I`` for PI^BB.
    popsize : int
        Samples per generation (``L``; default 5 as for PI^BB).
    diagonal : bool
        Separable CMA-ES (``CMA_diagonal=True``): learns only variances, O(n) per sample.
    seed : int
        Seed of the Generator that draws the samples.
    options : dict, optional
        Further pycma options (validated by pycma; unknown names raise ``ValueError``).
        Termination criteria are switched off by default: the budget decides when to stop.

    Attributes
    ----------
    mean_ : ndarray (n,)
        Distribution mean (the noise-free policy).
    iteration_ : int
    ess_ : float
        pycma's variance-effective selection mass ``mu_eff`` (the analogue of the weights' ESS).
    """

    def __init__(
        self,
        theta0: ArrayLike,
        sigma0: float = 0.1,
        *,
        popsize: int = 5,
        diagonal: bool = False,
        seed: int = 0,
        options: dict | None = None,
    ) -> None:
        theta0 = as_float_array(theta0, "theta0")
        if theta0.size < 2:
            raise ValueError("CMA-ES needs at least 2 parameters")
        self.theta0 = theta0.ravel().copy()
        self.theta0_shape = theta0.shape
        self.sigma0 = check_positive(sigma0, "sigma0")
        if isinstance(popsize, bool) or not isinstance(popsize, (int, np.integer)) or popsize < 2:
            raise ValueError(f"popsize must be an int >= 2, got {popsize!r}")
        self.popsize = int(popsize)
        if not isinstance(diagonal, bool):
            raise TypeError(f"diagonal must be a bool, got {type(diagonal).__name__}")
        self.diagonal = diagonal
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise TypeError(f"seed must be a non-negative int, got {seed!r}")
        self.seed = int(seed)
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {type(options).__name__}")
        self.options = dict(options or {})
        for reserved in ("popsize", "seed", "randn", "CMA_diagonal"):
            if reserved in self.options:
                raise ValueError(f"option {reserved!r} is set through the constructor")
        self._build()

    def _build(self) -> None:
        cma = _import_cma()
        self._rng = np.random.default_rng(self.seed)
        rng = self._rng
        opts = {
            "tolfun": 0.0,
            "tolfunhist": 0.0,
            "tolflatfitness": np.inf,
            "tolx": 0.0,
            "tolstagnation": np.inf,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
        }
        opts.update(self.options)
        # pycma also seeds the global numpy state from "seed"; our samples come from rng.
        opts.update(
            popsize=self.popsize,
            seed=self.seed + 1,
            CMA_diagonal=self.diagonal,
            randn=lambda lam, n: rng.standard_normal((lam, n)),
        )
        self._es = cma.CMAEvolutionStrategy(self.theta0, self.sigma0, opts)
        self.iteration_ = 0
        self._history_samples: list[np.ndarray] = []
        self._history_costs: list[np.ndarray] = []

    @property
    def n_params(self) -> int:
        """Number of parameters ``n``."""
        return self.theta0.size

    @property
    def n_samples(self) -> int:
        """Samples per :meth:`ask` (``popsize``), the ask/tell protocol's name for it."""
        return self.popsize

    @property
    def mean_(self) -> np.ndarray:
        return np.asarray(self._es.mean, dtype=np.float64).copy()

    @property
    def ess_(self) -> float:
        return float(self._es.sp.weights.mueff)

    @property
    def exploration_trace_(self) -> float:
        """``trace(sigma^2 C)``, the analogue of ``trace(Sigma_eps)``."""
        return float(self._es.sigma**2 * np.sum(self._es.sm.variances))

    def ask(self) -> np.ndarray:
        """``popsize`` samples, shape ``(popsize, n)``."""
        return np.asarray(self._es.ask(), dtype=np.float64)

    def tell(self, samples: ArrayLike, costs: ArrayLike) -> CMAES:
        """Tell pycma the costs of ``samples``.

        NaN / +inf (failed rollouts) are ranked worst: they are replaced by
        ``max(finite) + 1`` (CMA-ES only uses ranks, so the value is immaterial).

        Parameters
        ----------
        samples : array_like, shape (popsize, n)
            The parameters that were evaluated (the output of :meth:`ask`).
        costs : array_like, shape (popsize,)

        Returns
        -------
        self
        """
        samples = as_float_array(samples, "samples", shape=(self.popsize, self.n_params))
        costs, finite = validated_costs(costs, self.popsize)
        told = np.where(finite, costs, costs[finite].max() + 1.0)
        self._es.tell(list(samples), told.tolist())
        self._history_samples.append(samples.copy())
        self._history_costs.append(costs.copy())
        self.iteration_ += 1
        return self

    def mean_as_theta0_shape(self) -> np.ndarray:
        """The current mean reshaped like ``theta0``."""
        return self.mean_.reshape(self.theta0_shape)

    # --- checkpointing -------------------------------------------------------------------
    def config(self) -> dict:
        """JSON-safe hyperparameters; a checkpoint only resumes an optimiser with equal config."""
        return {
            "class": "CMAES",
            "theta0_shape": list(self.theta0_shape),
            "sigma0": self.sigma0,
            "popsize": self.popsize,
            "diagonal": self.diagonal,
            "seed": self.seed,
            "options": {k: repr(v) for k, v in sorted(self.options.items())},
        }

    def get_state(self) -> tuple[dict[str, np.ndarray], dict]:
        """``(arrays, meta)``: the told samples and costs, and the iteration count."""
        n = self.n_params
        samples = (
            np.stack(self._history_samples)
            if self._history_samples
            else np.zeros((0, self.popsize, n))
        )
        costs = (
            np.stack(self._history_costs) if self._history_costs else np.zeros((0, self.popsize))
        )
        return {"told_samples": samples, "told_costs": costs}, {"iteration": self.iteration_}

    def set_state(self, arrays: dict[str, np.ndarray], meta: dict) -> CMAES:
        """Rebuild the strategy by replaying the told history of :meth:`get_state`."""
        samples = as_float_array(
            arrays["told_samples"], "state told_samples", shape=(None, self.popsize, self.n_params)
        )
        costs = as_float_array(arrays["told_costs"], "state told_costs", finite=False)
        if costs.shape != samples.shape[:2] or np.any(costs == -np.inf):
            raise ValueError("state told_costs must match told_samples and hold no -inf")
        if check_int(meta.get("iteration"), "state iteration", 0) != len(samples):
            raise ValueError("checkpoint iteration does not match the stored history")
        self._build()
        for i, (x, c) in enumerate(zip(samples, costs)):
            asked = self.ask()
            if not np.array_equal(asked, x):
                raise RuntimeError(f"CMA-ES replay diverged at generation {i}")
            self.tell(x, c)
        return self
