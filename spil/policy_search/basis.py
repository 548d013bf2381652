"""The open-loop basis policy of policy search: ``a(t) = Theta^T Phi(t)`` (Eq. 10.3).

``Phi(t)`` are the ``O`` normalised Gaussian bases of Eq. (10.3)
(:func:`spil.imitation.sequencing.normalized_gaussian_basis`, centres equally spaced over
``[0, duration]``) and ``Theta`` has shape ``(O, action_dim)``, basis-major (its C-order
flattening is the optimisers' parameter vector). Given a box ``[low, high]`` the raw
actions are squashed into it, ``a = c + r * tanh(Theta^T Phi)`` with ``c``, ``r`` the box's
centre and half-width, so ``Theta = 0`` is the centre; unbounded dimensions keep the raw
value (clipped to a finite bound if one side has one).

Without a box this is exactly the iCub sequencing policy
(``spil.envs.icub.task.SequencingTask.actions_from_parameters``, joint velocities over the
schedule's duration; ``tests/test_policy_search_problems.py`` checks it bit for bit); with
the env's action box over the phase ``t / (T - 1)`` it is
:class:`spil.policy_search.problems.GaussianBasisPolicy`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int, check_positive
from spil.imitation.sequencing import normalized_gaussian_basis

__all__ = ["BasisPolicy"]


class BasisPolicy:
    """``a(t) = Theta^T Phi(t)``, optionally squashed into a box.

    Parameters
    ----------
    n_basis : int
        ``O``, bases per action dimension.
    action_dim : int
    duration : float
        The bases' centres span ``[0, duration]`` (1 for a phase in ``[0, 1]``).
    low, high : array_like (action_dim,), optional
        The action box; without one the actions are the raw ``Theta^T Phi(t)``.
    """

    def __init__(
        self,
        n_basis: int,
        action_dim: int,
        *,
        duration: float = 1.0,
        low: ArrayLike | None = None,
        high: ArrayLike | None = None,
    ) -> None:
        self.n_basis = check_int(n_basis, "n_basis", 1)
        self.action_dim = check_int(action_dim, "action_dim", 1)
        self.duration = check_positive(duration, "duration")
        if (low is None) != (high is None):
            raise ValueError("give both low and high, or neither")
        self.low = self.high = None
        if low is not None:
            self.low = as_float_array(low, "low", shape=(self.action_dim,), finite=False)
            self.high = as_float_array(
                np.asarray(high), "high", shape=(self.action_dim,), finite=False
            )
            if np.any(self.low >= self.high) or np.isnan(self.low).any():
                raise ValueError("low must be below high in every dimension")
            self._bounded = np.isfinite(self.low) & np.isfinite(self.high)
            lo = np.where(self._bounded, self.low, -1.0)
            hi = np.where(self._bounded, self.high, 1.0)
            self._centre, self._half_width = 0.5 * (lo + hi), 0.5 * (hi - lo)

    @property
    def theta_shape(self) -> tuple[int, int]:
        """Shape ``(O, action_dim)`` of ``Theta``."""
        return (self.n_basis, self.action_dim)

    @property
    def n_params(self) -> int:
        return self.n_basis * self.action_dim

    def features(self, times: ArrayLike) -> np.ndarray:
        """``Phi(t)``, shape ``(T, O)``; rows sum to one."""
        return normalized_gaussian_basis(times, self.n_basis, self.duration)

    def as_theta(self, theta: ArrayLike) -> np.ndarray:
        """``theta`` as ``(O, action_dim)``; ValueError naming the expected size."""
        theta = as_float_array(theta, "theta")
        if theta.size != self.n_params:
            raise ValueError(
                f"theta must have O * action_dim = {self.n_basis} * {self.action_dim} entries, "
                f"got shape {theta.shape}"
            )
        return theta.reshape(self.theta_shape)

    def actions(self, theta: ArrayLike, times: ArrayLike) -> np.ndarray:
        """The actions at ``times``, shape ``(T, action_dim)``."""
        raw = self.features(times) @ self.as_theta(theta)
        if self.low is None:
            return raw
        squashed = self._centre + self._half_width * np.tanh(raw)
        return np.clip(np.where(self._bounded, squashed, raw), self.low, self.high)
