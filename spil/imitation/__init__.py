"""spil.imitation: demonstrations -> GMM/GMR reference -> structured-prediction estimators.

The most used names are re-exported here; subpackages hold the rest:
:mod:`spil.imitation.adaptation` (via-points, phase, derivatives, transfer),
:mod:`spil.imitation.manifolds` (Riemannian outputs), :mod:`spil.imitation.dmp` (DMP / CDMP),
:mod:`spil.imitation.baselines` (ProMP, KMP).
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

# Re-exports are resolved on first access (PEP 562): importing a submodule such as
# ``spil._util.checks`` must not load scipy.interpolate, GMMs and estimators.
_EXPORTS = {
    "Demonstrations": "spil.imitation.data",
    "GaussianKernel": "spil.imitation.kernels",
    "NotFittedError": "spil.imitation.base",
    "ViaPoint": "spil.imitation.via_points",
    "GaussianMixture": "spil.imitation.gmm",
    "GaussianMixtureRegression": "spil.imitation.gmr",
    "ReferenceTrajectory": "spil.imitation.reference",
    "StructuredPredictionEstimator": "spil.imitation.estimator",
    "fit_reference": "spil.imitation.gmr",
    "load_lasa": "spil.imitation.data",
}

__all__ = [
    "Demonstrations",
    "GaussianKernel",
    "GaussianMixture",
    "NotFittedError",
    "GaussianMixtureRegression",
    "ReferenceTrajectory",
    "StructuredPredictionEstimator",
    "ViaPoint",
    "fit_reference",
    "load_lasa",
]

if TYPE_CHECKING:
    from spil.imitation.base import NotFittedError
    from spil.imitation.data import Demonstrations, load_lasa
    from spil.imitation.estimator import StructuredPredictionEstimator
    from spil.imitation.gmm import GaussianMixture
    from spil.imitation.gmr import GaussianMixtureRegression, fit_reference
    from spil.imitation.kernels import GaussianKernel
    from spil.imitation.reference import ReferenceTrajectory
    from spil.imitation.via_points import ViaPoint


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value  # later lookups skip this hook
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
