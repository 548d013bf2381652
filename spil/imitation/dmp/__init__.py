"""Dynamic movement primitives and constrained (tanh-space) DMPs, thesis chapter 11.

>>> from spil.imitation.dmp import CDMP
>>> cdmp = CDMP(q_min, q_max, n_basis=20).fit(t, q_demo)      # q_demo (T, D)
>>> out = cdmp.rollout(goal=new_goal)                        # out.position strictly inside
"""

from spil.imitation.dmp.canonical import CanonicalSystem
from spil.imitation.dmp.cdmp import CDMP, LimitClippingWarning
from spil.imitation.dmp.coupling import GaussianObstacleCoupling
from spil.imitation.dmp.dmp import DMP, Rollout
from spil.imitation.dmp.forcing import NormalizedGaussianBasis, lwr_weights, ridge_weights
from spil.imitation.dmp.output_map import IdentityMap
from spil.imitation.dmp.tanh_space import TanhJointMap
from spil.imitation.dmp.transformation import SpringDamperSystem, goal_trajectory

__all__ = [
    "CDMP",
    "DMP",
    "CanonicalSystem",
    "GaussianObstacleCoupling",
    "IdentityMap",
    "LimitClippingWarning",
    "NormalizedGaussianBasis",
    "Rollout",
    "SpringDamperSystem",
    "TanhJointMap",
    "goal_trajectory",
    "lwr_weights",
    "ridge_weights",
]
