"""spil.envs: pybullet-backed Gymnasium environments wrapping spil trajectory priors.

Importing this package registers every id of :data:`ENV_IDS` (the thesis settings) and
:data:`RL_ENV_IDS` (the varied RL benchmark) under ``spil/``.
"""

from spil.envs.registration import ENV_IDS, RL_ENV_IDS, register_envs

register_envs()

__all__ = ["ENV_IDS", "RL_ENV_IDS"]
