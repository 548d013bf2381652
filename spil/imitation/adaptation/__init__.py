"""Trajectory adaptation (thesis 6.2, 7.3-7.4, ch. 12).

- via-points on a fitted estimator, online (bordered Cholesky / Nystrom feature update):
  :func:`with_via_points`, :class:`ViaPoint` (both from :mod:`spil.imitation.via_points`,
  re-exported here; the method is ``StructuredPredictionEstimator.with_via_points``);
- superposition of prioritised references: :func:`superpose`, :func:`blend_references`;
- temporal modulation by a phase ``z(t)``: :class:`PhaseModulated`, :class:`LinearPhase`,
  :class:`RatePhase`, :class:`FunctionPhase`;
- position + velocity outputs with derivative kernels, via-velocities and jerk
  minimisation: :class:`KinematicEstimator`;
- probabilistic trajectory transfer by thin-plate-spline registration:
  :class:`ProbabilisticThinPlateSpline`, :func:`transfer_reference`.
"""

from spil.imitation.adaptation.kinematic import KinematicEstimator, integrated_squared_jerk
from spil.imitation.adaptation.phase import FunctionPhase, LinearPhase, PhaseModulated, RatePhase
from spil.imitation.adaptation.superposition import blend_references, superpose
from spil.imitation.adaptation.tps_transfer import ProbabilisticThinPlateSpline, transfer_reference
from spil.imitation.via_points import ViaPoint, with_via_points

__all__ = [
    "FunctionPhase",
    "KinematicEstimator",
    "LinearPhase",
    "PhaseModulated",
    "ProbabilisticThinPlateSpline",
    "RatePhase",
    "ViaPoint",
    "blend_references",
    "integrated_squared_jerk",
    "superpose",
    "transfer_reference",
    "with_via_points",
]
