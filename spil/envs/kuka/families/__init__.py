"""The KUKA task families of the RL benchmark registered here: via-point goals
(:mod:`~spil.envs.kuka.families.via`) and disturbances
(:mod:`~spil.envs.kuka.families.disturbed`). Importing the package registers their ids and
their :class:`~spil.envs.families.FamilyEntry` rows."""

from spil.envs.kuka.families import disturbed, via

__all__ = ["disturbed", "via"]
