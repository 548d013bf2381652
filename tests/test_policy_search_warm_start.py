"""The warm start Theta_0 from the prior (SequencingTask.posture_parameters) and the
``theta0`` option of the black-box methods. Budget: ~3 s."""

import numpy as np
import pytest

from spil.envs.icub.task import cached_task
from spil.policy_search.problems import ICubTaskProblem, ToyProblem, initial_parameters
from spil.policy_search.sweep import (
    METHOD_STARTS,
    make_optimizer,
    method_options,
    method_problem,
    method_start,
)


@pytest.fixture(scope="module")
def task20():
    return cached_task(n_basis=20)


@pytest.mark.parametrize("gain, lookahead", [(16.0, 3), (0.5, 0), (1e3, 40)])
def test_feedback_actions_follow_the_feedback_law_on_their_own_rollout(task20, gain, lookahead):
    # Replaying the actions open loop must visit the states the feedback saw: each action is
    # then the clipped law evaluated on the replayed configuration (independent of the loop).
    task = task20
    actions = task.posture_feedback_actions(gain, lookahead)
    assert actions.shape == (task.n_steps, task.n_joints)
    assert np.all(np.abs(actions) <= 1.0)
    q = task.rollout(actions)["q"]
    steps = np.minimum(np.arange(1, task.n_steps + 1) + lookahead, task.n_steps)
    goal = task.ik.to_internal(task._mix_mean[steps])
    law = np.clip(gain * (goal - task.ik.to_internal(q[:-1])) / task.max_null_speed, -1, 1)
    np.testing.assert_allclose(actions, law, rtol=0, atol=1e-9)


def test_posture_parameters_are_the_least_squares_fit_and_near_the_closed_loop(task20):
    task = task20
    actions = task.posture_feedback_actions()
    theta = task.posture_parameters()
    assert theta.shape == (task.n_basis, task.n_joints)
    # normal equations of min ||Phi Theta - a||: the residual is orthogonal to every basis
    residual = task.basis @ theta - actions
    np.testing.assert_allclose(task.basis.T @ residual, 0.0, atol=1e-9)
    closed = task.rollout(actions)["J_KL"]
    fitted = task.rollout_cost(theta)
    plain = task.rollout_cost(np.zeros(task.n_parameters))
    assert abs(fitted - closed) <= 0.02 * closed  # the docstring's promise, at the defaults
    assert fitted < 0.67 * plain  # "a third below plain IK's"


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"gain": 0.0}, ValueError),
        ({"gain": -1.0}, ValueError),
        ({"gain": float("nan")}, ValueError),
        ({"gain": "16"}, TypeError),
        ({"lookahead": -1}, ValueError),
        ({"lookahead": 1.5}, TypeError),
        ({"lookahead": True}, TypeError),
    ],
)
def test_bad_feedback_options_name_the_argument(task20, kwargs, error):
    name = next(iter(kwargs))
    with pytest.raises(error, match=name):
        task20.posture_parameters(**kwargs)


def test_initial_parameters_kinds():
    icub = ICubTaskProblem((("n_basis", 20),))
    np.testing.assert_array_equal(initial_parameters(icub, None), np.zeros((20, 7)))
    np.testing.assert_array_equal(initial_parameters(icub, "zeros"), np.zeros((20, 7)))
    warm = initial_parameters(icub, {"kind": "posture", "gain": 4.0, "lookahead": 0})
    np.testing.assert_array_equal(warm, icub.task().posture_parameters(4.0, 0))
    with pytest.raises(ValueError, match="iCub task"):
        initial_parameters(ToyProblem(), {"kind": "posture"})
    with pytest.raises(ValueError, match="theta0 kind"):
        initial_parameters(icub, {"kind": "random"})
    with pytest.raises(TypeError, match="theta0"):
        initial_parameters(icub, 3.0)
    with pytest.raises(TypeError, match="theta0 'posture'"):
        initial_parameters(icub, {"kind": "posture", "gian": 4.0})


@pytest.mark.parametrize("method", ["pi2_best", "cma"])
def test_tuned_methods_start_from_the_prior_on_icub_and_from_zero_elsewhere(method):
    icub = method_problem(method, ICubTaskProblem())
    assert method_start(method, icub) == METHOD_STARTS[method]
    opt = make_optimizer(method, icub, seed=0)
    warm = initial_parameters(icub, METHOD_STARTS[method]).ravel()
    np.testing.assert_array_equal(opt.mean_, warm)
    assert icub.make_rollout()(opt.mean_, 0) < 0.67 * icub.make_rollout()(0 * warm, 0)
    toy = method_problem(method, ToyProblem())
    assert method_start(method, toy) is None
    np.testing.assert_array_equal(make_optimizer(method, toy, seed=0).mean_, 0.0)
    # an explicit start wins, and must suit the problem
    zero = {**method_options(method), "theta0": None}
    np.testing.assert_array_equal(make_optimizer(method, icub, 0, zero).mean_, 0.0)
    with pytest.raises(ValueError, match="iCub task"):
        make_optimizer(method, toy, 0, {**method_options(method), "theta0": METHOD_STARTS[method]})


def test_a_warm_started_job_is_extended_not_moved_aside(tmp_path):
    # run_job recognises a stored run by the cost at its own Theta_0 (here the posture
    # start), so extending the job continues it instead of starting afresh.
    from spil.policy_search.sweep import Job, run_job

    icub = method_problem("pi2_best", ICubTaskProblem())
    short = run_job(Job("pi2_best", 0, 20, icub, str(tmp_path)))
    warm = initial_parameters(icub, METHOD_STARTS["pi2_best"]).ravel()
    assert short["cost"][0] == icub.make_rollout()(warm, 0)
    longer = run_job(Job("pi2_best", 0, 40, icub, str(tmp_path)))
    assert "error" not in longer and longer["rollouts"] == [0, 10, 20, 30, 40]
    assert longer["cost"][:3] == short["cost"]
    assert not list((tmp_path / icub.name / "pi2_best").glob("seed_0.stale-*"))
