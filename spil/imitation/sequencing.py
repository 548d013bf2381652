"""Multi-task sequencing of probabilistic trajectories (thesis chapter 10, eqs. 10.1-10.5).

Pieces, in the order Algorithm 4 uses them:

* :class:`ActivationSchedule` - activations ``pi_k(t)`` (non-negative, summing to one) and
  the clock of every task;
* :func:`blend_gaussians` - the Cartesian Gaussian product ``prod_k N(mu_k, Sigma_k)^pi_k``
  of eqs. (10.1)-(10.2), computed in precisions;
* :class:`TimeVaryingMixture` - the joint-space reference ``sum_k pi_k N(mu_k^J, Sigma_k^J)``
  of eq. (10.5);
* :func:`normalized_gaussian_basis` and :func:`null_space_velocities` - ``N(Theta) =
  Theta^T Phi(t)`` of eq. (10.3);
* :func:`sequence_references` - all of it evaluated on a time grid.

Task clocks (a decision the thesis leaves open). "Pick-and-place lasts 15 s and cleaning is
triggered during it for 5 s" in a 20 s sequence: each task's own time advances in
proportion to its activation, ``s_k(t) = D_k int_0^t pi_k / int_0^T pi_k``, so the
pick-and-place demonstration (``D_1 = 15 s``) pauses smoothly while cleaning (``D_2 = 5 s``)
runs, and both references are played exactly once from start to end.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int, check_positive
from spil._util.linalg import batched_cholesky, spd_inverse, symmetrize
from spil.imitation.gmm_kl import check_mixture
from spil.imitation.reference import set_read_only

__all__ = [
    "ActivationSchedule",
    "SequencedReference",
    "TimeVaryingMixture",
    "blend_gaussians",
    "normalized_gaussian_basis",
    "null_space_velocities",
    "sequence_references",
]


def _log_cosh(x: np.ndarray | float) -> np.ndarray:
    # log cosh x = |x| + log(1 + exp(-2|x|)) - log 2, without overflow for large |x|.
    a = np.abs(x)
    return a + np.log1p(np.exp(-2.0 * a)) - np.log(2.0)


@dataclass(frozen=True)
class ActivationSchedule:
    """Smooth activations ``pi_k(t)`` of a base task interrupted by other tasks.

    Every interrupting task ``j`` is active inside its window ``[on_j, off_j]`` with the smooth
    box ``pi_j(t) = (tanh((t - on_j)/w) - tanh((t - off_j)/w)) / 2``; the base task takes the
    rest, ``pi_base = 1 - sum_j pi_j``. With non-overlapping windows every ``pi_k`` lies in
    ``(0, 1)`` and they sum to one (Figure 10.4, bottom).

    Parameters
    ----------
    duration : float
        Length of the sequence ``T`` (s); default 20 s.
    n_tasks : int
        Number of tasks ``K``.
    base_task : int
        Index of the task active outside the windows.
    windows : sequence of (task, on, off)
        Interruptions; default: task 1 from 7.5 s to 12.5 s (5 s of cleaning in the middle of
        15 s of pick-and-place).
    transition : float
        Time scale ``w`` of the tanh edges (s); an edge rises from 12 % to 88 % in ``2 w``.
    """

    duration: float = 20.0
    n_tasks: int = 2
    base_task: int = 0
    windows: tuple[tuple[int, float, float], ...] = ((1, 7.5, 12.5),)
    transition: float = 0.5

    def __post_init__(self) -> None:
        check_positive(self.duration, "duration")
        check_positive(self.transition, "transition")
        if not isinstance(self.n_tasks, (int, np.integer)) or self.n_tasks < 1:
            raise ValueError(f"n_tasks must be a positive integer, got {self.n_tasks!r}")
        if not 0 <= self.base_task < self.n_tasks:
            raise ValueError(f"base_task must be in [0, {self.n_tasks}), got {self.base_task!r}")
        windows = tuple((int(k), float(on), float(off)) for k, on, off in self.windows)
        ends = sorted(windows, key=lambda w: w[1])
        for k, on, off in windows:
            if not 0 <= k < self.n_tasks or k == self.base_task:
                raise ValueError(f"window task {k} must be a non-base task index < {self.n_tasks}")
            if not on < off:
                raise ValueError(f"window ({k}, {on}, {off}) must have on < off")
        for (_, _, off_a), (_, on_b, _) in zip(ends, ends[1:]):
            if on_b < off_a:
                raise ValueError("windows must not overlap")
        object.__setattr__(self, "windows", windows)

    def _times(self, t) -> np.ndarray:
        return as_float_array(t, "t", ndim=(0, 1)).reshape(-1)

    def weights(self, t: ArrayLike) -> np.ndarray:
        """Activations ``pi_k(t)``, shape (T, K), rows summing to one."""
        t = self._times(t)
        w = self.transition
        pi = np.zeros((t.size, self.n_tasks))
        for k, on, off in self.windows:
            pi[:, k] += 0.5 * (np.tanh((t - on) / w) - np.tanh((t - off) / w))
        pi[:, self.base_task] = 1.0 - pi.sum(axis=1)
        return pi

    def _integrals(self, t: np.ndarray) -> np.ndarray:
        """``int_0^t pi_k``, shape (T, K), in closed form."""
        w = self.transition
        out = np.zeros((t.size, self.n_tasks))
        for k, on, off in self.windows:
            lc = _log_cosh
            out[:, k] += (
                0.5 * w * (lc((t - on) / w) - lc((t - off) / w) - lc(-on / w) + lc(-off / w))
            )
        out[:, self.base_task] = t - out.sum(axis=1)
        return out

    def task_times(self, t: ArrayLike, task_durations: Sequence[float]) -> np.ndarray:
        """Each task's own clock ``s_k(t) = D_k int_0^t pi_k / int_0^T pi_k``, shape (T, K).

        Monotone, from ``0`` at ``t = 0`` to ``D_k`` at ``t = T``.
        """
        t = self._times(t)
        d = as_float_array(task_durations, "task_durations", shape=(self.n_tasks,))
        if np.any(d <= 0):
            raise ValueError("task_durations must be positive")
        total = self._integrals(np.array([self.duration]))[0]
        return d * self._integrals(t) / total


def blend_gaussians(
    weights: ArrayLike, means: ArrayLike, covariances: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian product ``prod_k N(mu_k, Sigma_k)^{pi_k}`` per time step (eqs. 10.1-10.2).

    In precisions, ``Lambda = sum_k pi_k Sigma_k^{-1}``, ``mu = Lambda^{-1} sum_k pi_k
    Sigma_k^{-1} mu_k``: this is eq. (10.2) (``(Sigma_k / pi_k)^{-1} = pi_k Sigma_k^{-1}``)
    without the division, so a task whose activation is zero simply drops out.

    Parameters
    ----------
    weights : array_like, shape (T, K)
        Activations ``pi_k(t) >= 0``; every row needs one positive entry.
    means : array_like, shape (T, K, D)
    covariances : array_like, shape (T, K, D, D)
        SPD.

    Returns
    -------
    mean : ndarray, shape (T, D)
    covariance : ndarray, shape (T, D, D)
        SPD.
    """
    weights, means, covariances = check_mixture(weights, means, covariances, sum_tol=None)
    precisions = spd_inverse(covariances)
    weighted = weights[:, :, None, None] * precisions
    precision = symmetrize(weighted.sum(axis=1))
    info = np.einsum("tkij,tkj->ti", weighted, means)
    chol = batched_cholesky(precision)
    y = np.linalg.solve(chol, info[..., None])
    mean = np.linalg.solve(np.swapaxes(chol, -1, -2), y)[..., 0]
    return mean, spd_inverse(precision)


@dataclass(frozen=True)
class TimeVaryingMixture:
    """``p(q_t) = sum_k pi_k(t) N(mu_k(t), Sigma_k(t))`` on a time grid (eq. 10.5).

    Parameters
    ----------
    weights : array_like, shape (T, K)
        Mixing weights (non-negative, rows summing to one).
    means : array_like, shape (T, K, D)
    covariances : array_like, shape (T, K, D, D)
        SPD.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self) -> None:
        w, mu, cov = check_mixture(self.weights, self.means, self.covariances, sum_tol=1e-8)
        batched_cholesky(cov)
        set_read_only(self, weights=w, means=mu, covariances=symmetrize(cov))

    @property
    def n_steps(self) -> int:
        return self.means.shape[0]

    @property
    def dim(self) -> int:
        return self.means.shape[2]

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        """Mixture mean (T, D) and covariance (T, D, D) (law of total covariance)."""
        mean = np.einsum("tk,tkd->td", self.weights, self.means)
        diff = self.means - mean[:, None]
        cov = np.einsum("tk,tkij->tij", self.weights, self.covariances) + np.einsum(
            "tk,tki,tkj->tij", self.weights, diff, diff
        )
        return mean, symmetrize(cov)


def normalized_gaussian_basis(
    times: ArrayLike, n_basis: int, duration: float, h: float | None = None
) -> np.ndarray:
    """Normalised Gaussian bases ``Phi_i(t) = exp(-h_i (t - c_i)^2) / sum_j exp(-h_j (t - c_j)^2)``.

    The centres ``c_i`` are equally spaced on ``[0, duration]`` (eq. 10.3). The default width
    makes neighbouring kernels cross at half height, ``h = 4 ln 2 / dc^2``.

    Parameters
    ----------
    times : array_like, shape (T,)
    n_basis : int
        Number of bases ``O``.
    duration : float
    h : float, optional
        Width ``h_i > 0`` shared by all kernels.

    Returns
    -------
    ndarray, shape (T, O)
        Rows sum to one.
    """
    times = as_float_array(times, "times", ndim=1)
    n_basis = check_int(n_basis, "n_basis")
    duration = check_positive(duration, "duration")
    centres = np.linspace(0.0, duration, n_basis)
    if h is None:
        spacing = duration / max(n_basis - 1, 1)
        h = 4.0 * np.log(2.0) / spacing**2
    h = check_positive(h, "h")
    logits = -h * (times[:, None] - centres[None, :]) ** 2
    # Normalising in log space keeps far-from-every-centre times finite.
    logits -= logits.max(axis=1, keepdims=True)
    phi = np.exp(logits)
    return phi / phi.sum(axis=1, keepdims=True)


def null_space_velocities(theta: ArrayLike, basis: ArrayLike) -> np.ndarray:
    """``N(Theta)_t = Theta^T Phi(t)`` (eq. 10.3), shape (T, d).

    Parameters
    ----------
    theta : array_like, shape (O, d) or (O * d,)
        Parameters; a flat vector is read row-major (basis-major).
    basis : array_like, shape (T, O)
        :func:`normalized_gaussian_basis` values.
    """
    basis = as_float_array(basis, "basis", ndim=2)
    o = basis.shape[1]
    theta = as_float_array(theta, "theta", ndim=(1, 2))
    if theta.ndim == 1:
        if theta.size % o:
            raise ValueError(f"theta must have O * d entries with O = {o}, got {theta.size}")
        theta = theta.reshape(o, -1)
    if theta.shape[0] != o:
        raise ValueError(f"theta must have shape (O, d) with O = {o}, got {theta.shape}")
    return basis @ theta


@dataclass(frozen=True)
class SequencedReference:
    """Everything a sequencing rollout needs, on its time grid.

    Attributes
    ----------
    times : ndarray, shape (T,)
    weights : ndarray, shape (T, K)
        Activations ``pi_k(t)``.
    task_times : ndarray, shape (T, K)
        Each task's own clock.
    task_cartesian_means : ndarray, shape (T, K, D_x)
    task_cartesian_covariances : ndarray, shape (T, K, D_x, D_x)
    cartesian_mean : ndarray, shape (T, D_x)
        Blended path (10.2).
    cartesian_covariance : ndarray, shape (T, D_x, D_x)
    joint : TimeVaryingMixture
        Joint reference (10.5).
    """

    times: np.ndarray
    weights: np.ndarray
    task_times: np.ndarray
    task_cartesian_means: np.ndarray
    task_cartesian_covariances: np.ndarray
    cartesian_mean: np.ndarray
    cartesian_covariance: np.ndarray
    joint: TimeVaryingMixture


Predictor = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def sequence_references(
    schedule: ActivationSchedule,
    times: ArrayLike,
    task_durations: Sequence[float],
    cartesian: Sequence[Predictor],
    joint: Sequence[Predictor],
) -> SequencedReference:
    """Evaluate the per-task references on their clocks and combine them (Algorithm 4, l. 2-3).

    Parameters
    ----------
    schedule : ActivationSchedule
    times : array_like, shape (T,)
        Global time grid (s).
    task_durations : sequence of float, length K
        Duration of each task's own reference (s).
    cartesian, joint : sequences of callables, length K
        ``predict(local_times (T,)) -> (means (T, D), covariances (T, D, D))`` for each task,
        e.g. GMR on (t, x) and on (t, q).
    """
    times = as_float_array(times, "times", ndim=1)
    k = schedule.n_tasks
    if len(cartesian) != k or len(joint) != k:
        raise ValueError(f"cartesian and joint need one predictor per task ({k})")
    weights = schedule.weights(times)
    local = schedule.task_times(times, task_durations)
    cart = [cartesian[i](local[:, i]) for i in range(k)]
    jnt = [joint[i](local[:, i]) for i in range(k)]
    c_mu = np.stack([m for m, _ in cart], axis=1)
    c_cov = np.stack([c for _, c in cart], axis=1)
    j_mu = np.stack([m for m, _ in jnt], axis=1)
    j_cov = np.stack([c for _, c in jnt], axis=1)
    mean, cov = blend_gaussians(weights, c_mu, c_cov)
    return SequencedReference(
        times=times,
        weights=weights,
        task_times=local,
        task_cartesian_means=c_mu,
        task_cartesian_covariances=c_cov,
        cartesian_mean=mean,
        cartesian_covariance=cov,
        joint=TimeVaryingMixture(weights, j_mu, j_cov),
    )
