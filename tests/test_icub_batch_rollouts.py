"""Batched iCub rollouts (``rollout_costs``): numpy and compiled paths against the per-step
reference loop of ``SequencingTask.rollout``, and the problem's rollout that uses them.
Budget: ~15 s (plus numba's first compile, cached afterwards)."""

import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spil.envs.icub import task as task_module
from spil.envs.icub.robot import DEFAULT_ACTIVE_JOINTS, hand_kinematics
from spil.envs.icub.task import SequencingTask, cached_task, rollout_cost, rollout_costs
from spil.policy_search.problems import make_problem

needs_numba = pytest.mark.skipif(
    not task_module._use_compiled(None),
    reason="compiled rollouts off (numba missing or SPIL_DISABLE_NUMBA)",
)
PATHS = [False, pytest.param(True, marks=needs_numba)]


def _reference(task, thetas):
    return np.array([task.rollout_cost(t) for t in thetas])


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-3, 0.3, 3.0]),
    batch=st.integers(1, 9),
)
def test_forward_batch_is_forward_row_by_row(seed, scale, batch):
    kin = hand_kinematics(DEFAULT_ACTIVE_JOINTS)
    q = np.random.default_rng(seed).normal(scale=scale, size=(batch, kin.n_joints))
    x, jac = kin.forward_batch(q)
    for i, qi in enumerate(q):
        xi, ji = kin.forward(qi)
        np.testing.assert_allclose(x[i], xi, rtol=0, atol=1e-14)
        np.testing.assert_allclose(jac[i], ji, rtol=0, atol=1e-14)


@pytest.mark.parametrize("compiled", PATHS)
@settings(
    max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-2, 0.5, 3.0, 30.0]))
def test_rollout_costs_equal_rollout_cost_default_task(compiled, seed, scale):
    # Scales from a nudge of Theta = 0 to actions saturated at +-1 almost everywhere.
    task = cached_task()
    thetas = np.random.default_rng(seed).normal(scale=scale, size=(3, task.n_parameters))
    thetas[0] = 0.0  # plain IK in every batch
    got = task.rollout_costs(thetas, compiled=compiled)
    np.testing.assert_allclose(got, _reference(task, thetas), rtol=1e-12, atol=0)


@pytest.mark.parametrize("compiled", PATHS)
@pytest.mark.parametrize("options", [{"joint_space": "plain"}, {"n_basis": 20}])
def test_rollout_costs_equal_rollout_cost_other_tasks(compiled, options):
    task = cached_task(**options)
    thetas = np.random.default_rng(7).normal(scale=0.8, size=(3, task.n_parameters))
    got = task.rollout_costs(thetas.reshape(3, task.n_basis, task.n_joints), compiled=compiled)
    np.testing.assert_allclose(got, _reference(task, thetas), rtol=1e-12, atol=0)
    assert np.all(got > 0) and len(set(got.tolist())) == 3


@pytest.mark.parametrize("compiled", PATHS)
def test_rollouts_q_jac_follow_the_reference_loop(compiled):
    task = cached_task()
    thetas = np.random.default_rng(3).normal(scale=1.0, size=(2, task.n_parameters))
    qs, jacs = task.rollouts_q_jac(thetas, compiled=compiled)
    assert qs.shape == (2, task.n_steps, task.n_joints)
    assert jacs.shape == (2, task.n_steps, 3, task.n_joints)
    for b, theta in enumerate(thetas):
        ref = task.rollout(task.actions_from_parameters(theta))
        np.testing.assert_allclose(qs[b], ref["q"][1:], rtol=0, atol=1e-12)
        x = task.kinematics.forward_batch(qs[b])[0]
        np.testing.assert_allclose(x, ref["x"][1:], rtol=0, atol=1e-12)
        # the IK tracks the blended path (the corrections stop within ik_tol when they can)
        err = np.linalg.norm(x - task.reference.cartesian_mean[1:], axis=1)
        assert np.median(err) <= task.ik.tol


def test_module_function_and_empty_batch():
    thetas = np.random.default_rng(0).normal(scale=0.2, size=(2, 35))
    np.testing.assert_allclose(
        rollout_costs(thetas), [rollout_cost(t) for t in thetas], rtol=1e-12, atol=0
    )
    assert rollout_costs(np.zeros((0, 35))).shape == (0,)


@pytest.mark.parametrize(
    ("thetas", "seeds", "match"),
    [
        (np.zeros(35), None, "thetas must have shape"),
        (np.zeros((2, 34)), None, "thetas must have shape"),
        (np.zeros((2, 7, 5)), None, "thetas must have shape"),
        (np.full((1, 35), np.nan), None, "thetas contains NaN"),
        (np.zeros((2, 35)), [0], "seeds must have shape"),
    ],
)
def test_bad_input_names_the_argument(thetas, seeds, match):
    with pytest.raises(ValueError, match=match):
        cached_task().rollout_costs(thetas, seeds)


def test_compiled_without_numba_is_a_clear_import_error(monkeypatch):
    monkeypatch.setattr(task_module, "_kernels", lambda: None)
    task = cached_task()
    assert not task_module._use_compiled(None)  # the default falls back to numpy
    np.testing.assert_allclose(
        task.rollout_costs(np.zeros((1, 35))), [task.rollout_cost(np.zeros(35))], rtol=1e-12
    )
    with pytest.raises(ImportError, match="numba"):
        task.rollout_costs(np.zeros((1, 35)), compiled=True)


@pytest.mark.parametrize(("status", "match"), [(2, "rank deficient at step 17"), (1, "damped")])
def test_compiled_failures_raise_floating_point_error(monkeypatch, status, match):
    # The kernel flags a rollout it cannot finish; the wrapper must raise, not return NaN.
    def fake(vel, *args):
        n = len(vel)
        return np.zeros(n), np.array([0] + [status] * (n - 1)), np.array([0] + [17] * (n - 1))

    monkeypatch.setattr(task_module, "_kernels", lambda: types.SimpleNamespace(ik_rollouts=fake))
    with pytest.raises(FloatingPointError, match=match):
        cached_task().rollout_costs(np.zeros((2, 35)), compiled=True)


def test_numpy_path_raises_at_a_singular_jacobian(monkeypatch):
    task = SequencingTask()
    monkeypatch.setattr(task.kinematics, "forward_batch", _rank_deficient(task))
    with pytest.raises(FloatingPointError, match="rank deficient"):
        task.rollout_costs(np.zeros((2, task.n_parameters)), compiled=False)


def _rank_deficient(task):
    real = task.kinematics.forward_batch

    def forward_batch(q):
        x, jac = real(q)
        jac = jac.copy()
        jac[:, 2] = jac[:, 1]  # two equal rows: J J^T singular, x unchanged
        return x, jac

    return forward_batch


def test_problem_rollout_is_batched_and_equal_to_rollout_cost():
    problem = make_problem("icub")
    roll = problem.make_rollout()
    thetas = np.random.default_rng(5).normal(scale=0.5, size=(4, 35))
    ref = [rollout_cost(t) for t in thetas]
    np.testing.assert_allclose(roll.batch(thetas, [0, 1, 2, 3]), ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose([roll(t, 9) for t in thetas], ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(roll.map(roll, list(thetas), range(4)), ref, rtol=1e-12, atol=0)
    other = make_problem("icub").make_rollout()  # not the same object: plain map
    np.testing.assert_allclose(roll.map(other, list(thetas), range(4)), ref, rtol=1e-12, atol=0)
    # and the runner drives it through map_fn with the same result as the plain loop
    from spil.policy_search.pi2 import PI2
    from spil.policy_search.runner import run_policy_search

    runs = [
        run_policy_search(PI2(np.zeros(35), seed=1), roll, 2, seed=1, map_fn=fn, progress=False)
        for fn in (None, roll.map)
    ]
    np.testing.assert_allclose(runs[0].mean_cost, runs[1].mean_cost, rtol=1e-12, atol=0)
