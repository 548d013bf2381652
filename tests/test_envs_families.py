"""The family table and the one entry of the no-learning references."""

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401
from spil.envs.families import FamilyEntry, reference_action


def test_an_unknown_level_is_refused():
    with pytest.raises(ValueError, match="level must be one of"):
        FamilyEntry("spil/KukaWritingVariedDense-v0", "pose/writing", "extreme")


def test_prior_is_zero_and_random_stays_in_the_box():
    env = gym.make("spil/KukaWritingVariedDense-v0")
    try:
        obs, _ = env.reset(seed=0)
        rng = np.random.default_rng(0)
        assert not np.any(reference_action(env, "prior", obs, rng))
        draws = np.array([reference_action(env, "random", obs, rng) for _ in range(200)])
        space = env.action_space
        assert np.all(draws >= space.low) and np.all(draws <= space.high)
        assert draws.std(axis=0).min() > 0.4  # uniform on [-1, 1]: std 0.577
        with pytest.raises(ValueError, match="name must be one of"):
            reference_action(env, "best", obs, rng)
    finally:
        env.close()
