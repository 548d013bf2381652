"""Baselines of thesis chapter 9: ProMP (Paraschos et al., 2013) and KMP (Huang et al., 2019)."""

from spil.imitation.baselines.kmp import KMP
from spil.imitation.baselines.promp import ProMP

__all__ = ["KMP", "ProMP"]
