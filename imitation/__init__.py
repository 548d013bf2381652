"""spil.imitation: demonstrations -> GMM/GMR reference -> structured-prediction estimators.

The most used names are re-exported here; subpackages hold the rest:
:mod:`spil.imitation.adaptation` (via-points, phase, derivatives, transfer),
:mod:`spil.imitation.manifolds` (Riemannian outputs), :mod:`spil.imitation.dmp` (DMP / CDMP),
:mod:`spil.imitation.baselines` (ProMP, KMP).
"""

from spil.imitation.data import Demonstrations, load_lasa
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.gmm import GaussianMixture
from spil.imitation.gmr import GaussianMixtureRegression, fit_reference
from spil.imitation.reference import ReferenceTrajectory

__all__ = [
    "Demonstrations",
    "GaussianMixture",
    "GaussianMixtureRegression",
    "ReferenceTrajectory",
    "StructuredPredictionEstimator",
    "fit_reference",
    "load_lasa",
]
