"""The table of spil environments registered with Gymnasium under the ``spil/`` namespace.

Add an environment by appending one row to ``_TABLE``; ``ENV_IDS`` (what the
tests iterate over) is derived from it.
"""

from __future__ import annotations

import gymnasium

# (id, entry point, default kwargs)
_TABLE: list[tuple[str, str, dict]] = [
    ("spil/ICubSequencing-v0", "spil.envs.icub.env:ICubSequencingEnv", {}),
    ("spil/KukaWriting-v0", "spil.envs.kuka.envs:KukaWritingEnv", {}),
    ("spil/KukaPolishing-v0", "spil.envs.kuka.envs:KukaPolishingEnv", {}),
]

ENV_IDS: list[str] = [row[0] for row in _TABLE]


def register_envs() -> None:
    """Register every row of the table (idempotent)."""
    for env_id, entry_point, kwargs in _TABLE:
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, kwargs=dict(kwargs))
