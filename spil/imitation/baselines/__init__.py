"""Baselines of thesis chapter 9: ProMP (Paraschos et al., 2013), KMP (Huang et al., 2019)
and LPV-DS (Figueroa and Billard, 2018)."""

from spil.imitation.baselines.kmp import KMP
from spil.imitation.baselines.lpvds import LPVDS
from spil.imitation.baselines.promp import ProMP

__all__ = ["KMP", "LPVDS", "ProMP"]
