"""The goal envs' contract and the ids' names: every goal-conditioned id has Gymnasium-
Robotics' compute_reward / compute_terminated / compute_truncated, vectorised and agreeing
with step; non-finite goals are refused (naming the argument) and never count as success;
every id states its reward type, and the ids of the previous release are deprecated aliases
that build the same env.

Budget: a few seconds (one env per goal id, a few steps each).
"""

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.registration import RENAMED_IDS, RL_ENV_IDS, canonical_id

GOAL_IDS = [i for i in RL_ENV_IDS if gym.spec(i).kwargs.get("goal_conditioned", False)]
CONTRACT = ("compute_reward", "compute_terminated", "compute_truncated")


@pytest.fixture(scope="module")
def goal_envs():
    made = {i: gym.make(i).unwrapped for i in GOAL_IDS}
    yield made
    for env in made.values():
        env.close()


def test_the_goal_ids_have_the_contract_and_box_ids_do_not(goal_envs):
    assert len(GOAL_IDS) == 4
    for env in goal_envs.values():
        assert isinstance(env.observation_space, gym.spaces.Dict)
        assert all(callable(getattr(env, name)) for name in CONTRACT)
    box = gym.make("spil/KukaPolishingVariedDense-v0")
    try:  # the checkers take an env with compute_reward for a goal env
        assert isinstance(box.observation_space, gym.spaces.Box)
        assert not any(hasattr(box.unwrapped, name) for name in CONTRACT)
    finally:
        box.close()


@pytest.mark.parametrize("env_id", GOAL_IDS)
def test_terminated_and_truncated_agree_with_step_and_are_vectorised(env_id, goal_envs):
    env = goal_envs[env_id]
    obs, info = env.reset(seed=3)
    ags, dgs, infos = [], [], []
    for _ in range(4):
        a = env.action_space.sample() * 0.5
        obs, reward, terminated, truncated, info = env.step(a)
        ag, dg = obs["achieved_goal"], obs["desired_goal"]
        assert env.compute_terminated(ag, dg, info) is terminated is False
        assert env.compute_truncated(ag, dg, info) is truncated is False  # not the last step
        assert env.compute_reward(ag, dg, info) == reward
        ags.append(ag)
        dgs.append(dg)
        infos.append(info)
    ag, dg = np.array(ags), np.array(dgs)
    for name in ("compute_terminated", "compute_truncated"):
        out = getattr(env, name)(ag, dg, np.array(infos, dtype=object))
        assert out.shape == (4,) and out.dtype == bool and not out.any()
        batch = getattr(env, name)(ag.reshape(2, 2, 3), dg.reshape(2, 2, 3), None)
        assert batch.shape == (2, 2) and not batch.any()
    with pytest.raises(ValueError, match="one shape"):
        env.compute_terminated(ag, dg[:3], None)


@pytest.mark.parametrize("env_id", GOAL_IDS)
def test_success_test_agrees_with_the_episode(env_id, goal_envs):
    env = goal_envs[env_id]
    obs, info = env.reset(seed=5)
    held = bool(env.task.is_success(obs["achieved_goal"], obs["desired_goal"]))
    assert held == info["is_success"]
    for _ in range(5):
        obs, _, _, _, info = env.step(env.action_space.sample())
        held &= bool(env.task.is_success(obs["achieved_goal"], obs["desired_goal"]))
        assert held == info["is_success"]


@settings(max_examples=40, deadline=None)
@given(
    bad=st.sampled_from([np.nan, np.inf, -np.inf]),
    which=st.sampled_from(["achieved_goal", "desired_goal"]),
    shape=st.sampled_from([(3,), (5, 3), (2, 4, 3)]),
    data=st.data(),
)
def test_non_finite_goals_are_refused_never_a_success(goal_envs, bad, which, shape, data):
    """A NaN goal used to score as the sparse reward's success (-0.0)."""
    env_id = data.draw(st.sampled_from(GOAL_IDS))
    env = goal_envs[env_id]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**16)))
    goals = {"achieved_goal": rng.normal(size=shape), "desired_goal": rng.normal(size=shape)}
    flat = goals[which].reshape(-1)
    flat[data.draw(st.integers(0, flat.size - 1))] = bad
    for fn in (*(getattr(env, n) for n in CONTRACT), env.task.is_success):
        with pytest.raises(ValueError, match=f"{which} must be finite"):
            fn(
                goals["achieved_goal"],
                goals["desired_goal"],
                *([None] if fn != env.task.is_success else []),
            )


@pytest.mark.parametrize("bad", ["abc", [1, "x", 2], None])
def test_goals_that_are_not_numbers_are_refused_naming_the_argument(goal_envs, bad):
    env = goal_envs[GOAL_IDS[0]]
    with pytest.raises(ValueError, match="desired_goal"):
        env.compute_reward(np.zeros(3), bad, None)


def test_every_id_states_its_reward_type():
    scheme = re.compile(r"^spil/Kuka(Writing|Polishing)\w*(Dense|Sparse)-v0$")
    for env_id in RL_ENV_IDS:
        assert scheme.match(env_id), env_id
        kwargs = gym.spec(env_id).kwargs
        assert env_id.endswith(f"{kwargs['reward_type'].capitalize()}-v0")
        assert ("Goal" in env_id) == kwargs.get("goal_conditioned", False)
    assert not set(RENAMED_IDS) & set(RL_ENV_IDS)
    assert set(RENAMED_IDS.values()) <= set(RL_ENV_IDS)


@pytest.mark.parametrize("old_id", sorted(RENAMED_IDS))
def test_old_ids_are_deprecated_aliases_of_the_same_env(old_id):
    new_id = canonical_id(old_id)
    assert new_id != old_id and canonical_id(new_id) == new_id
    with pytest.warns(DeprecationWarning, match=re.escape(new_id)):
        old = gym.make(old_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        new = gym.make(new_id)  # the new id warns about nothing
    try:
        assert old.spec.max_episode_steps == new.spec.max_episode_steps
        assert old.observation_space == new.observation_space
        a, b = old.reset(seed=11), new.reset(seed=11)
        for _ in range(3):
            action = new.action_space.sample()
            a, b = old.step(action), new.step(action)
            assert a[1] == b[1]
        first, second = a[0], b[0]
        if isinstance(first, dict):
            for key in first:
                np.testing.assert_array_equal(first[key], second[key])
        else:
            np.testing.assert_array_equal(first, second)
    finally:
        old.close()
        new.close()


def test_an_alias_takes_the_same_arguments_and_reads_the_new_ids_hyperparameters():
    from spil.policy_search.zoo_hyperparams import load_hyperparams

    old_id = "spil/KukaWritingVaried-v0"
    with pytest.warns(DeprecationWarning):
        env = gym.make(old_id, reward_type="sparse")
    try:
        assert env.unwrapped.task.reward_type == "sparse"
    finally:
        env.close()
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="unexpected"):
        gym.make(old_id, no_such_argument=1)
    assert load_hyperparams("sac", old_id) == load_hyperparams("sac", canonical_id(old_id))
