"""The ask/tell optimiser protocol the runner drives (:class:`PI2`, :class:`CMAES`).

An optimiser proposes ``n_samples`` parameter vectors (:meth:`AskTellOptimizer.ask`), is
told their costs (:meth:`AskTellOptimizer.tell`) and never calls the cost itself; its state
round-trips through plain arrays and a JSON-safe dict (:meth:`get_state` /
:meth:`set_state`), and :meth:`config` names the hyperparameters a checkpoint must match.
:func:`spil.policy_search.runner.run_policy_search` relies on exactly these members and on
nothing else.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["AskTellOptimizer", "check_optimizer"]


@runtime_checkable
class AskTellOptimizer(Protocol):
    """What :func:`~spil.policy_search.runner.run_policy_search` needs of an optimiser."""

    @property
    def n_samples(self) -> int:
        """Samples per :meth:`ask` (``L`` of PI^BB, ``popsize`` of CMA-ES)."""
        ...

    @property
    def n_params(self) -> int:
        """Number of parameters ``n``."""
        ...

    @property
    def mean_(self) -> np.ndarray:
        """The noise-free parameters ``(n,)``."""
        ...

    @property
    def iteration_(self) -> int:
        """Completed :meth:`tell` calls."""
        ...

    @property
    def ess_(self) -> float:
        """Effective sample size of the last update (NaN before the first)."""
        ...

    @property
    def exploration_trace_(self) -> float:
        """Trace of the current exploration covariance."""
        ...

    def ask(self) -> np.ndarray:
        """``(n_samples, n)`` parameter vectors to evaluate."""
        ...

    def tell(self, samples: ArrayLike, costs: ArrayLike) -> AskTellOptimizer:
        """Update from the costs ``(n_samples,)`` of ``samples``."""
        ...

    def config(self) -> dict:
        """JSON-safe hyperparameters."""
        ...

    def get_state(self) -> tuple[dict[str, np.ndarray], dict]:
        """``(arrays, meta)`` of the full state."""
        ...

    def set_state(self, arrays: dict[str, np.ndarray], meta: dict) -> AskTellOptimizer:
        """Restore :meth:`get_state` bit-exactly."""
        ...


def check_optimizer(optimizer: object, name: str = "optimizer") -> AskTellOptimizer:
    """``optimizer`` if it implements :class:`AskTellOptimizer`, else a ``TypeError``."""
    missing = [
        member
        for member in (
            "n_samples",
            "n_params",
            "mean_",
            "iteration_",
            "ess_",
            "exploration_trace_",
            "ask",
            "tell",
            "config",
            "get_state",
            "set_state",
        )
        if not hasattr(optimizer, member)
    ]
    if missing:
        raise TypeError(
            f"{name} must implement the ask/tell protocol (spil.policy_search.protocol."
            f"AskTellOptimizer); {type(optimizer).__name__} lacks {', '.join(missing)}"
        )
    return optimizer  # type: ignore[return-value]
