"""spil.envs: pybullet-backed Gymnasium environments wrapping spil trajectory priors.

Importing this package registers every id of :data:`ENV_IDS` under ``spil/``.
"""

from spil.envs.registration import ENV_IDS, register_envs

register_envs()

__all__ = ["ENV_IDS"]
