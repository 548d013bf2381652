"""Registration rows of the iCub sequencing family (``"icub/sequencing"``).

Kept free of heavy imports: :func:`spil.envs.registration.register_envs` reads these rows
at ``import spil.envs``; the env class (:mod:`spil.envs.icub.varied`) loads on ``gym.make``.
"""

from __future__ import annotations

from spil.envs.families import LEVELS, FamilyEntry, register_family

ENTRY_POINT = "spil.envs.icub.varied:ICubSequencingVariedEnv"
DENSE_ID = "spil/ICubSequencingVariedDense-v0"
SPARSE_ID = "spil/ICubSequencingVariedSparse-v0"
#: (id, entry point, default kwargs, max_episode_steps), as in the registration table
ENV_ROWS: list[tuple[str, str, dict, int]] = [
    (DENSE_ID, ENTRY_POINT, {"reward_type": "dense"}, 200),
    (SPARSE_ID, ENTRY_POINT, {"reward_type": "sparse"}, 200),
]
FAMILY = "icub/sequencing"


def register_family_entries() -> None:
    """One :class:`~spil.envs.families.FamilyEntry` per level of the dense id."""
    for level in LEVELS:
        register_family(FamilyEntry(DENSE_ID, FAMILY, level, {"difficulty": level}))
