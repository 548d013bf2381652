"""Riemannian manifolds and imitation with manifold-valued outputs (chapter 8)."""

from spil.imitation.manifolds.base import Manifold
from spil.imitation.manifolds.cylinder import GeneralizedCylinder
from spil.imitation.manifolds.estimator import (
    ManifoldStructuredPredictionEstimator,
    ManifoldTrajectory,
)
from spil.imitation.manifolds.euclidean import Euclidean
from spil.imitation.manifolds.frechet import weighted_frechet_mean
from spil.imitation.manifolds.gmm import RiemannianGaussianMixture
from spil.imitation.manifolds.gmr import RiemannianGMR, fit_manifold_reference
from spil.imitation.manifolds.prior import learn_manifold_prior
from spil.imitation.manifolds.product import ProductManifold
from spil.imitation.manifolds.quaternion import (
    UnitQuaternions,
    align_signs,
    quaternion_from_rotvec,
    quaternion_multiply,
    quaternion_to_matrix,
)
from spil.imitation.manifolds.reference import ManifoldReference
from spil.imitation.manifolds.sphere import Sphere

__all__ = [
    "Euclidean",
    "ManifoldReference",
    "ManifoldStructuredPredictionEstimator",
    "ManifoldTrajectory",
    "RiemannianGMR",
    "RiemannianGaussianMixture",
    "fit_manifold_reference",
    "learn_manifold_prior",
    "weighted_frechet_mean",
    "GeneralizedCylinder",
    "Manifold",
    "ProductManifold",
    "Sphere",
    "UnitQuaternions",
    "align_signs",
    "quaternion_from_rotvec",
    "quaternion_multiply",
    "quaternion_to_matrix",
]
