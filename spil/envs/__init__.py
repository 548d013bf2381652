"""spil.envs: pybullet-backed Gymnasium environments wrapping spil trajectory priors.

Importing this package registers every id of :data:`ENV_IDS` (the thesis settings) and
:data:`RL_ENV_IDS` (the varied RL benchmark) under ``spil/``. :func:`make_vec`
(:mod:`spil.envs.vec`, loaded at its first use: it needs stable-baselines3) builds a
vector of envs stepped in batches by worker processes.
"""

from typing import TYPE_CHECKING, Any

from spil.envs.registration import ENV_IDS, RL_ENV_IDS, register_envs

if TYPE_CHECKING:
    from spil.envs.vec import make_vec

register_envs()

__all__ = ["ENV_IDS", "RL_ENV_IDS", "make_vec"]


def __getattr__(name: str) -> Any:
    """``make_vec`` from :mod:`spil.envs.vec`, imported on first access."""
    if name == "make_vec":
        from spil.envs.vec import make_vec

        return make_vec
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
