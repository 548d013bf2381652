"""Problems: the generic open-loop basis policy for envs without one, on the KUKA writing env."""

import numpy as np
import pytest
from gymnasium import spaces

from spil.imitation.sequencing import normalized_gaussian_basis
from spil.policy_search.problems import EnvProblem, GaussianBasisPolicy, make_problem


def test_gaussian_basis_policy_is_squashed_into_the_box():
    box = spaces.Box(np.array([0.0, -2.0, -np.inf]), np.array([1.0, 2.0, np.inf]), dtype=np.float64)
    policy = GaussianBasisPolicy(box, n_basis=4)
    assert policy.theta_shape == (4, 3)
    theta = np.random.default_rng(0).normal(scale=3.0, size=(4, 3))
    actions = policy.actions(theta, 50)
    raw = normalized_gaussian_basis(np.linspace(0.0, 1.0, 50), 4, 1.0) @ theta
    centre, half = np.array([0.5, 0.0]), np.array([0.5, 2.0])
    np.testing.assert_allclose(actions[:, :2], centre + half * np.tanh(raw[:, :2]), rtol=1e-12)
    np.testing.assert_allclose(actions[:, 2], raw[:, 2], rtol=1e-12)  # unbounded: unsquashed
    assert np.all(actions[:, :2] >= box.low[:2]) and np.all(actions[:, :2] <= box.high[:2])
    # Theta = 0 is the centre of the box; a flat theta is accepted too.
    np.testing.assert_array_equal(policy.actions(np.zeros(12), 7), np.tile([0.5, 0.0, 0.0], (7, 1)))


def test_gaussian_basis_policy_rejects_bad_input():
    box = spaces.Box(-1.0, 1.0, shape=(2,))
    with pytest.raises(TypeError, match="1-D Box"):
        GaussianBasisPolicy(spaces.Discrete(3))
    with pytest.raises(ValueError, match="n_basis"):
        GaussianBasisPolicy(box, n_basis=0)
    policy = GaussianBasisPolicy(box, n_basis=3)
    with pytest.raises(ValueError, match="theta must have"):
        policy.actions(np.zeros(5), 10)
    with pytest.raises(ValueError, match="n_steps"):
        policy.actions(np.zeros(6), 0)


def test_kuka_writing_is_a_problem_with_the_generic_policy():
    import gymnasium

    import spil.envs  # noqa: F401

    problem = make_problem("spil/KukaWriting-v0", {"duration": 1.0})
    assert isinstance(problem, EnvProblem)
    assert problem.theta_shape == (5, 3) and problem.T == 120
    np.testing.assert_array_equal(problem.block_labels(), np.tile([0, 1, 2], 5))
    rollout = problem.make_rollout()
    theta = 0.3 * np.random.default_rng(1).standard_normal(15)
    cost = rollout(theta, 4)
    assert np.isfinite(cost) and rollout(theta, 4) == cost  # pure: same (theta, seed), same cost
    # Theta = 0 is the zero action (the prior alone): stepping the env by hand agrees.
    env = gymnasium.make("spil/KukaWriting-v0", duration=1.0)
    env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        _, reward, terminated, truncated, _ = env.step(np.zeros(3))
        total += reward
        done = terminated or truncated
    env.close()
    assert rollout(np.zeros(15), 0) == pytest.approx(-total, rel=1e-12)
    rollout.close()
    assert make_problem("spil/KukaWriting-v0", n_basis=2).theta_shape == (2, 3)


def test_env_without_a_box_action_space_is_refused_clearly():
    problem = make_problem("CartPole-v1")
    with pytest.raises(TypeError, match="exposes no open-loop basis policy.*1-D Box"):
        problem.make_rollout()(np.zeros(4), 0)


def test_default_exploration_is_the_thesis_value_on_the_thesis_problems():
    from spil.policy_search.problems import (
        THESIS_COVARIANCE,
        ICubTaskProblem,
        ToyProblem,
        default_exploration,
    )

    for problem in (ToyProblem(), ICubTaskProblem()):
        assert default_exploration(problem) == {
            "covariance": THESIS_COVARIANCE,
            "source": "thesis",
        }
    assert THESIS_COVARIANCE == 1e-2


def test_the_basis_policy_is_the_icub_task_policy_bit_for_bit():
    """One basis policy: without a box it gives the iCub sequencing task's actions exactly."""
    from spil.envs.icub.task import SequencingTask
    from spil.policy_search.basis import BasisPolicy

    task = SequencingTask()
    policy = BasisPolicy(task.n_basis, task.n_joints, duration=task.schedule.duration)
    theta = np.random.default_rng(3).normal(size=policy.theta_shape)
    np.testing.assert_array_equal(
        policy.actions(theta, task.times[:-1]), task.actions_from_parameters(theta)
    )
    np.testing.assert_array_equal(
        policy.actions(theta.ravel(), task.times[:-1]), task.actions_from_parameters(theta)
    )
    with pytest.raises(ValueError, match="low and high"):
        BasisPolicy(2, 2, low=[0.0, 0.0])
    with pytest.raises(ValueError, match="below high"):
        BasisPolicy(2, 2, low=[0.0, 1.0], high=[1.0, 1.0])
    with pytest.raises(TypeError, match="n_basis"):
        BasisPolicy(2.0, 2)
