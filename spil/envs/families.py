"""The RL task families: which registered ids stand for which family and level, and the
no-learning references each family provides.

A task family (surface pose, hidden surface, via-point goals, disturbances, iCub variation)
is registered as ids whose ``difficulty`` keyword (``"easy"``, ``"medium"``, ``"hard"``)
widens its distribution. Each (id, level) an RL benchmark should run is a
:class:`FamilyEntry` here, added by the module that registers the id
(:func:`register_family`); :func:`family_entries` lists them all.

References (no learning, computed by ``scripts/benchmark_rl.py --references-only``)
    ``prior``: the zero residual; ``random``: a residual drawn uniformly from the action
    box; ``constant``: the strongest residual that depends only on the episode's observed
    task parameters and not on time; ``oracle``: privileged, it reads the true scene
    through the unwrapped env, never through the observation. The env itself computes the
    last two: its unwrapped env (or its task) implements
    :meth:`ReferencePolicies.reference_action`; :func:`reference_action` is the one entry
    for all four.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import gymnasium
import numpy as np

LEVELS = ("easy", "medium", "hard")
REFERENCES = ("prior", "random", "constant", "oracle")
#: the references the env computes itself (privileged or task-aware)
ENV_REFERENCES = ("constant", "oracle")


@dataclass(frozen=True)
class FamilyEntry:
    """One (id, level) of a task family.

    Attributes
    ----------
    env_id : str
        A registered id.
    family : str
        The family and task, e.g. ``"pose/writing"``, ``"icub/sequencing"``.
    level : {"easy", "medium", "hard"}
    kwargs : mapping
        What ``gym.make(env_id, **kwargs)`` needs for this level (``difficulty`` at least,
        unless the level is the id's default).
    """

    env_id: str
    family: str
    level: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"level must be one of {LEVELS}, got {self.level!r}")

    def make(self, **extra: Any) -> gymnasium.Env:
        """``gym.make`` of this entry (``extra`` kwargs override the entry's)."""
        return gymnasium.make(self.env_id, **{**self.kwargs, **extra})


_ENTRIES: dict[tuple[str, str], FamilyEntry] = {}


def register_family(entry: FamilyEntry) -> None:
    """Add ``entry`` to the table (idempotent by ``(env_id, level)``)."""
    _ENTRIES.setdefault((entry.env_id, entry.level), entry)


def family_entries(family: str | None = None) -> list[FamilyEntry]:
    """Every registered entry (of ``family`` if given), in registration order."""
    import spil.envs  # noqa: F401  (registers the ids and their entries)

    return [e for e in _ENTRIES.values() if family is None or e.family == family]


@runtime_checkable
class ReferencePolicies(Protocol):
    """What an env of a family provides for the task-aware references."""

    def reference_action(self, name: str, observation: Any) -> np.ndarray:
        """The action of reference ``name`` (``"constant"`` or ``"oracle"``) at this step.

        ``"constant"`` may read only the episode's observed task parameters (in
        ``observation``) and must not depend on the time step; ``"oracle"`` may read the
        true scene of the current episode.
        """
        ...


def reference_action(
    env: gymnasium.Env, name: str, observation: Any, rng: np.random.Generator
) -> np.ndarray:
    """The action of reference ``name`` (one of :data:`REFERENCES`) in ``env`` at this step.

    Raises
    ------
    ValueError
        For an unknown ``name``.
    TypeError
        For ``"constant"`` / ``"oracle"`` on an env whose unwrapped env implements no
        :class:`ReferencePolicies`.
    """
    if name not in REFERENCES:
        raise ValueError(f"name must be one of {REFERENCES}, got {name!r}")
    space = env.action_space
    assert isinstance(space, gymnasium.spaces.Box)
    if name == "prior":
        return np.zeros(space.shape, dtype=space.dtype)
    if name == "random":
        return rng.uniform(space.low, space.high).astype(space.dtype)
    unwrapped = env.unwrapped
    if not isinstance(unwrapped, ReferencePolicies):
        raise TypeError(f"{env.spec.id if env.spec else env!r} computes no {name!r} reference")
    return np.asarray(unwrapped.reference_action(name, observation), dtype=space.dtype)
