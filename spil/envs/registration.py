"""The table of spil environments registered with Gymnasium under the ``spil/`` namespace.

Add an environment by appending one row to ``_TABLE`` (the thesis settings, ``ENV_IDS``)
or ``_RL_TABLE`` (the varied RL benchmark, ``RL_ENV_IDS``); the tests iterate over both.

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

# The RL benchmark (README "RL benchmark", :mod:`spil.envs.core.goal`): the surface moves at
# every reset, by an offset drawn from ``np_random`` that the prior does not know; dense or
# sparse rewards, Box or goal-conditioned Dict observations; 20 Hz, the thesis durations.
_W, _P = "spil.envs.kuka.envs:KukaWritingVariedEnv", "spil.envs.kuka.envs:KukaPolishingVariedEnv"
_RL_TABLE: list[tuple[str, str, dict, int]] = [
    (f"spil/Kuka{name}Varied{variant}-v0", entry, kwargs, steps)
    for name, entry, steps in (("Writing", _W, 100), ("Polishing", _P, 120))
    for variant, kwargs in (
        ("", {"reward_type": "dense"}),
        ("Sparse", {"reward_type": "sparse"}),
        ("Goal", {"reward_type": "sparse", "goal_conditioned": True}),
        ("GoalDense", {"reward_type": "dense", "goal_conditioned": True}),
    )
]

ENV_IDS: list[str] = [row[0] for row in _TABLE]
RL_ENV_IDS: list[str] = [row[0] for row in _RL_TABLE]


def register_envs() -> None:
    """Register every row of the tables (idempotent)."""
    for env_id, entry_point, kwargs, max_steps in _TABLE + _RL_TABLE:
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=entry_point,
                kwargs=dict(kwargs),
                max_episode_steps=max_steps,
            )
