"""One-call construction of a manifold trajectory prior from demonstrations.

Demonstrations ``->`` Riemannian GMM/GMR reference (thesis 2.3, Zeestraten et al. 2017b)
``->`` :class:`~spil.imitation.manifolds.estimator.ManifoldStructuredPredictionEstimator`
(Algorithm 3). The returned estimator gives means on the manifold, tangent covariances and
velocities at any phase (:meth:`~ManifoldStructuredPredictionEstimator.trajectory`) and
adapts to via-points (:meth:`~ManifoldStructuredPredictionEstimator.with_via_points`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int
from spil.imitation.manifolds.base import Manifold
from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
from spil.imitation.manifolds.gmr import fit_manifold_reference


def learn_manifold_prior(
    manifold: Manifold,
    phases: ArrayLike,
    points: ArrayLike,
    n_components: int = 8,
    n_reference: int = 200,
    kappa: float = 200.0,
    reg: float = 1e-10,
    solver: str = "auto",
    duration: float | None = None,
) -> ManifoldStructuredPredictionEstimator:
    """Fit a manifold trajectory prior.

    Parameters
    ----------
    manifold : Manifold
        E.g. ``Sphere(2, radius=0.3, center=ball_centre)`` for tool positions on a ball.
    phases : array_like, shape (M, T) or (M * T,)
        Phase (or time) of every demonstration sample.
    points : array_like, shape (M, T, A) or (M * T, A)
        Samples on ``manifold`` (off by more than ``1e-8 L`` raises; project them first).
    n_components : int
        Components of the Riemannian GMM.
    n_reference : int
        Reference points, evenly spaced over the phase range.
    kappa, reg, solver
        Estimator hyperparameters (``kappa = 200`` suits a phase in ``[0, 1]``).
    duration : float, optional
        Stored on the reference (seconds per unit phase).

    Returns
    -------
    ManifoldStructuredPredictionEstimator
        Fitted; ``.trajectory(phase)`` -> means ``(T, A)``, covariances ``(T, A, A)``,
        velocities ``(T, A)`` (per unit phase).
    """
    x = as_float_array(phases, "phases").reshape(-1)
    y = as_float_array(points, "points")
    y = y.reshape(-1, y.shape[-1])
    if y.shape[0] != x.shape[0]:
        raise ValueError(f"points must hold one sample per phase ({x.shape[0]}), got {y.shape[0]}")
    queries = np.linspace(x.min(), x.max(), check_int(n_reference, "n_reference", minimum=2))
    reference, _ = fit_manifold_reference(
        manifold, x, y, queries, n_components=n_components, duration=duration
    )
    est = ManifoldStructuredPredictionEstimator(manifold, kappa=kappa, reg=reg, solver=solver)
    return est.fit(reference)
