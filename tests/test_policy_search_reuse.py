"""The study's levers: adaptive temperature (target ESS), rank weights, and PI^BB's reuse of
past rollouts by importance weighting (against scipy's densities), resumable bit-exactly.
Budget: ~3 s."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

from spil.policy_search.pi2 import PI2
from spil.policy_search.runner import run_policy_search
from spil.policy_search.toy import Quadratic, ToySequencingCost
from spil.policy_search.updates import BlockDiagonalAdaptation, joint_block_labels
from spil.policy_search.weighting import (
    RangeNormalizedWeighting,
    RankWeighting,
    TargetESSWeighting,
    effective_sample_size,
    make_weighting,
)

costs_st = st.lists(
    st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False), min_size=2, max_size=40
)


@settings(max_examples=60, deadline=None)
@given(costs=costs_st, target=st.floats(0.05, 1.0), scale=st.sampled_from([1e-6, 1.0, 1e5]))
@example(costs=[0.0, 1.4234477389703713e-302], target=0.5, scale=1e-6)  # subnormal spread
def test_target_ess_weights_reach_their_ess_and_are_affine_invariant(costs, target, scale):
    costs = np.asarray(costs) * scale
    weighting = TargetESSWeighting(target)
    w = weighting.weights(costs)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
    ess = effective_sample_size(w)
    n_min = int(np.sum(costs == costs.min()))
    if np.ptp(costs) == 0 or target == 1:
        np.testing.assert_allclose(w, 1.0 / costs.size)
    elif weighting.eliteness(costs) < weighting.max_eliteness:
        assert ess == pytest.approx(target * costs.size, rel=1e-6)
    else:  # ties at the minimum: the ESS cannot go below their count
        assert ess >= target * costs.size or ess == pytest.approx(n_min, rel=1e-3)
    # The same as the range weighting at the solved eliteness, and invariant to J -> a J + b.
    h = weighting.eliteness(costs)
    if 0 < h:
        np.testing.assert_allclose(w, RangeNormalizedWeighting(h).weights(costs), rtol=1e-9)
    if np.ptp(costs) > 1e-9 * np.abs(costs).max():  # the map keeps the costs apart
        moved = weighting.weights(3.0 * costs + 7.0 * np.ptp(costs))
        np.testing.assert_allclose(moved, w, rtol=1e-6, atol=1e-12)


def test_target_ess_handles_failures_and_options():
    w = TargetESSWeighting(0.5).weights([np.nan, 1.0, 2.0, np.inf, 3.0, 4.0])
    assert w[0] == w[3] == 0 and effective_sample_size(w) == pytest.approx(2.0, rel=1e-6)
    for bad in (0.0, 1.5, -1.0):
        with pytest.raises(ValueError, match="target"):
            TargetESSWeighting(bad)
    assert make_weighting({"kind": "ess", "target": 0.3}).get_params()["target"] == 0.3


@pytest.mark.parametrize("n", [4, 10, 20])
def test_rank_weights_are_cma_es_default_recombination_weights(n):
    from cma.recombination_weights import RecombinationWeights

    reference = np.array([w for w in RecombinationWeights(n) if w > 0])
    costs = np.random.default_rng(n).normal(size=n)
    w = RankWeighting().weights(costs)
    np.testing.assert_allclose(w[np.argsort(costs)][: n // 2], reference, rtol=1e-12)
    assert np.all(w[np.argsort(costs)][n // 2 :] == 0)
    # invariant to any increasing map of the costs; failed rollouts get nothing
    np.testing.assert_array_equal(RankWeighting().weights(np.exp(costs) ** 3), w)
    with_nan = np.append(costs, np.nan)
    assert RankWeighting().weights(with_nan)[-1] == 0
    with pytest.raises(ValueError, match="fraction"):
        RankWeighting(0.0)


def _pi2(reuse, importance=True, n=4, seed=3):
    return PI2(
        np.zeros(n),
        0.05,
        n_samples=6,
        weighting="range",
        exploration={"kind": "diagonal", "learning_rate": 0.5},
        seed=seed,
        reuse=reuse,
        importance=importance,
    )


def test_reuse_weights_are_cost_weights_times_importance_ratios():
    cost = Quadratic(np.array([1.0, -0.5, 0.3, 2.0]))
    opt = _pi2(reuse=2)
    plain = _pi2(reuse=0)
    proposals, pool, pool_costs = [], [], []
    for it in range(4):
        samples = opt.ask()
        costs = np.array([cost(s, 0) for s in samples])
        proposals.insert(0, (opt.mean_.copy(), opt.covariance_.copy()))
        pool.insert(0, samples)
        pool_costs.insert(0, costs)
        if it == 0:  # nothing remembered yet: the plain update
            plain.tell(samples, costs)
        opt.tell(samples, costs)
        if it == 0:
            np.testing.assert_array_equal(opt.mean_, plain.mean_)
        proposals, pool, pool_costs = proposals[:3], pool[:3], pool_costs[:3]
    # Independent reference for the last update: scipy's Gaussian densities.
    theta = np.vstack(pool)
    c = np.concatenate(pool_costs)
    dens = np.array([multivariate_normal(m, s).pdf(theta) for m, s in proposals])
    ratio = dens[0] / dens.mean(axis=0)
    expected = RangeNormalizedWeighting(10.0).weights(c) * ratio
    np.testing.assert_allclose(opt.weights_, expected / expected.sum(), rtol=1e-9)
    assert opt.weights_.shape == (18,)
    # without importance weighting the pool gets its cost weights only
    noimp = _pi2(reuse=2, importance=False)
    for samples, costs in zip(pool[::-1], pool_costs[::-1]):
        noimp.tell(samples, costs)
    np.testing.assert_allclose(noimp.weights_, RangeNormalizedWeighting(10.0).weights(c))


def test_reuse_remembers_at_most_k_updates_and_validates():
    opt = _pi2(reuse=3)
    for _ in range(5):
        s = opt.ask()
        opt.tell(s, np.sum(s**2, axis=1))
    assert len(opt._memory) == 3 and opt.config()["reuse"] == 3
    assert "reuse" not in _pi2(reuse=0).config()  # configs of thesis runs are unchanged
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="reuse"):
            _pi2(reuse=bad)


@pytest.mark.parametrize("crash_at", [3, 20])
def test_reuse_run_resumes_bit_identically(tmp_path, crash_at, crash_on_call):
    cost = ToySequencingCost(T=50)

    def make():
        return PI2(
            np.zeros(35),
            1e-2,
            weighting={"kind": "ess", "target": 0.5},
            exploration=BlockDiagonalAdaptation(joint_block_labels(5, 7), learning_rate=0.5),
            seed=11,
            reuse=2,
        )

    class Crash(RuntimeError):
        pass

    crashing = crash_on_call(cost, crash_at, Crash)
    reference = run_policy_search(make(), cost, 8, seed=5, progress=False)
    with pytest.raises(Crash):
        run_policy_search(make(), crashing, 8, seed=5, checkpoint_dir=tmp_path, progress=False)
    resumed = run_policy_search(make(), cost, 8, seed=5, checkpoint_dir=tmp_path, progress=False)
    np.testing.assert_array_equal(resumed.mean, reference.mean)
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)
    assert resumed.mean_cost[-1] < resumed.mean_cost[0]


def test_methods_with_task_options_get_their_own_problem():
    from spil.policy_search import sweep
    from spil.policy_search.problems import ICubTaskProblem, ToyProblem, make_problem

    icub = make_problem("icub")
    assert sweep.METHOD_TASKS["pi2_best"] == sweep.METHOD_TASKS["cma"] == {"n_basis": 40}
    assert sweep.METHOD_TASKS["pi2_zero"] == sweep.METHOD_TASKS["cma_zero"] == {"n_basis": 20}
    rich = sweep.method_problem("pi2_zero", icub)
    assert isinstance(rich, ICubTaskProblem) and rich.theta_shape == (20, 7)
    assert rich.name == "icub_sequencing_n_basis20"
    assert sweep.method_problem("cma", icub).theta_shape == (40, 7)
    assert sweep.method_problem("pi2_thesis", icub) is icub
    assert sweep.method_problem("ppo", icub) is icub
    toy = sweep.method_problem("pi2_zero", ToyProblem())
    assert toy.theta_shape == (20, 7) and toy.name == "toy_sequencing_basis20"
    assert sweep.make_optimizer("pi2_zero", rich, 0).mean_.shape == (140,)
    assert sweep.make_optimizer("pi2_zero", icub, 0).mean_.shape == (35,)  # as given
    options = {**sweep.method_options("pi2_zero"), "task": {"n_basis": 20}}
    assert sweep.make_optimizer("pi2_zero", rich, 0, options).mean_.shape == (140,)
    with pytest.raises(ValueError, match="n_basis = 20"):
        sweep.make_optimizer("pi2_zero", icub, 0, options)
    with pytest.raises(ValueError, match="iCub task only"):
        sweep.problem_with_task(ToyProblem(), {"joint_space": "plain"})


def test_policy_class_floor_batched_gradient_is_the_forward_difference():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "policy_class_floor.py"
    spec = importlib.util.spec_from_file_location("policy_class_floor", path)
    floor = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(floor)
    a = np.array([[3.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 1.0]])
    calls = []

    def batch(thetas):
        calls.append(len(thetas))
        return 0.5 * np.einsum("bi,ij,bj->b", thetas, a, thetas)

    fun = floor.batched_value_and_gradient(batch, 3, 1e-6)
    x = np.array([0.3, -1.0, 2.0])
    value, grad = fun(x)
    assert value == pytest.approx(0.5 * x @ a @ x) and calls == [4]
    np.testing.assert_allclose(grad, a @ x + 0.5e-6 * np.diag(a), rtol=1e-6)


@pytest.mark.parametrize("n", [2, 35, 140])
def test_diagonal_floor_shortcut_is_the_eigenvalue_projection(n):
    from spil._util.linalg import floor_eigenvalues
    from spil.policy_search.updates import DiagonalAdaptation

    rng = np.random.default_rng(n)
    diag = np.diag(rng.uniform(0.0, 3e-4, n))
    adapt = DiagonalAdaptation(0.5, floor=1e-4)
    np.testing.assert_array_equal(adapt._floor(diag), floor_eigenvalues(diag, 1e-4))
    full = diag + 1e-5 * np.ones((n, n))  # not diagonal: the general projection
    np.testing.assert_allclose(adapt._floor(full), floor_eigenvalues(full, 1e-4), atol=1e-18)
    assert np.linalg.eigvalsh(adapt._floor(full)).min() >= 1e-4 * (1 - 1e-9)
