"""The table of spil environments registered with Gymnasium under the ``spil/`` namespace.

Add an environment by appending one row to ``_TABLE``; ``ENV_IDS`` (what the
tests iterate over) is derived from it.

``max_episode_steps`` is each env's own episode length at its registered defaults (the
env truncates there itself; the tests check the two agree): KUKA writing ``round(T f)``
with the LASA "N" reference's duration ``T = 4.99 s`` at ``f = 120 Hz``, polishing 6 s at
120 Hz, iCub 20 s at 10 Hz. An episode made longer through the constructor or
``reset(options=...)`` needs ``gym.make(env_id, max_episode_steps=n)`` with its own length
(or ``env.unwrapped``), since Gymnasium's ``TimeLimit`` truncates at the registered value.
"""

from __future__ import annotations

import gymnasium

# (id, entry point, default kwargs, max_episode_steps)
_TABLE: list[tuple[str, str, dict, int]] = [
    ("spil/ICubSequencing-v0", "spil.envs.icub.env:ICubSequencingEnv", {}, 200),
    ("spil/KukaWriting-v0", "spil.envs.kuka.envs:KukaWritingEnv", {}, 599),
    ("spil/KukaPolishing-v0", "spil.envs.kuka.envs:KukaPolishingEnv", {}, 720),
]

ENV_IDS: list[str] = [row[0] for row in _TABLE]


def register_envs() -> None:
    """Register every row of the table (idempotent)."""
    for env_id, entry_point, kwargs, max_steps in _TABLE:
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=entry_point,
                kwargs=dict(kwargs),
                max_episode_steps=max_steps,
            )
