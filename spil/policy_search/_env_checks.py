"""What the policy-search code asks of an env before it runs on it, asked of the env itself.

:func:`probe_env` builds the env once with the given kwargs, so a value the env refuses is
refused here with the env's own message (its constructor is the only validation: nothing is
duplicated), and describes it: spaces, episode length, goal-conditioned or not.
:func:`episode_length` is the one reading of an env's episode length.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["EnvIdError", "EnvInfo", "probe_env", "episode_length"]

_GOAL_KEYS = {"observation", "achieved_goal", "desired_goal"}


class EnvIdError(ValueError):
    """An env id Gymnasium does not know (no registered env of that name)."""


@dataclass(frozen=True)
class EnvInfo:
    """What :func:`probe_env` found out about an env (built once with its kwargs)."""

    env_id: str
    observation_space: Any
    action_space: Any
    T: int
    goal_conditioned: bool


def _register(env_id: str) -> None:
    if env_id.startswith("spil/"):
        import spil.envs  # noqa: F401  (registers the spil/ ids in this process)


def probe_env(env_id: str, env_kwargs: Mapping | None = None) -> EnvInfo:
    """Build ``env_id`` once with ``env_kwargs`` (the env's own validation) and describe it.

    Raises
    ------
    EnvIdError
        If no env of that id is registered.
    TypeError, ValueError
        What the env's constructor raises for a bad kwarg (it names the kwarg).
    """
    import gymnasium

    if not isinstance(env_id, str) or not env_id:
        raise EnvIdError(f"env_id must be a registered Gymnasium id, got {env_id!r}")
    if env_kwargs is not None and not isinstance(env_kwargs, Mapping):
        raise TypeError(f"env_kwargs must be a dict, got {type(env_kwargs).__name__}")
    _register(env_id)
    try:
        gymnasium.spec(env_id)
    except gymnasium.error.Error as exc:
        raise EnvIdError(f"env_id {env_id!r} is not a registered Gymnasium id ({exc})") from None
    env = gymnasium.make(env_id, **dict(env_kwargs or {}))
    try:
        T = episode_length(env)
        obs = env.observation_space
        goal = (
            type(obs).__name__ == "Dict"
            and _GOAL_KEYS <= set(getattr(obs, "spaces", {}))
            and callable(getattr(env.unwrapped, "compute_reward", None))
        )
        return EnvInfo(env_id, obs, env.action_space, T, bool(goal))
    finally:
        env.close()


def episode_length(env: Any) -> int:
    """Steps per episode ``T``: the first of the registered ``max_episode_steps`` and the
    env's own ``T`` / ``n_steps`` (an env made shorter truncates itself)."""
    limit = None
    if env.spec is not None and env.spec.max_episode_steps:
        limit = int(env.spec.max_episode_steps)
    for owner in (env.unwrapped, getattr(env.unwrapped, "task", None)):
        for name in ("T", "n_steps", "episode_steps"):
            value = getattr(owner, name, None)
            if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value > 0:
                return int(value) if limit is None else min(int(value), limit)
    if limit is not None:
        return limit
    raise ValueError(
        f"cannot tell the episode length of {env.spec.id if env.spec else env}; register it "
        "with max_episode_steps"
    )
