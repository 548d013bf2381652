"""PI^BB ask/tell, the runner, checkpoints and bit-identical resume (budget: a few seconds)."""

import json

import numpy as np
import pytest

from spil._util.linalg import is_spd
from spil.policy_search.pi2 import PI2, rng_from_json, rng_state_to_json
from spil.policy_search.runner import rollout_seed, run_policy_search
from spil.policy_search.toy import Quadratic, Rosenbrock, ToySequencingCost
from spil.policy_search.updates import BlockDiagonalAdaptation, joint_block_labels


def test_one_update_is_eq_10_16_with_the_thesis_settings():
    cost = Quadratic(np.ones(4))
    opt = PI2(np.zeros(4), covariance=1e-2, n_samples=5, seed=3)
    rng = np.random.default_rng(3)
    eps = rng.standard_normal((5, 4)) * 0.1  # chol(1e-2 I) = 0.1 I
    thetas = opt.ask()
    np.testing.assert_allclose(thetas, eps, rtol=1e-12)
    costs = np.array([cost(t) for t in thetas])
    opt.tell(thetas, costs)
    w = np.exp(-costs / 0.3) / np.exp(-costs / 0.3).sum()  # literal (no underflow here)
    np.testing.assert_allclose(opt.mean_, w @ eps, rtol=1e-10)
    np.testing.assert_array_equal(opt.covariance_, 1e-2 * np.eye(4))
    assert 1.0 <= opt.ess_ <= 5.0


def test_seeded_runs_are_reproducible_and_improve_the_toy_problem():
    cost = ToySequencingCost()
    runs = [
        run_policy_search(PI2(np.zeros(35), seed=7), cost, 20, progress=False) for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0].mean_cost, runs[1].mean_cost)
    np.testing.assert_array_equal(runs[0].mean, runs[1].mean)
    r = runs[0]
    assert r.rollouts[-1] == 100 and r.costs.shape == (20, 5)
    assert r.mean_cost[-1] < r.mean_cost[0]
    assert r.trace.shape == (21,) and r.ess.shape == (20,)
    np.testing.assert_allclose(r.trace, 35e-2)


@pytest.mark.parametrize(
    "exploration",
    ["diagonal", "decay", {"kind": "block", "labels": joint_block_labels(5, 7).tolist()}],
)
def test_adaptive_range_variants_get_close_to_the_known_optimum(exploration):
    cost = ToySequencingCost()
    _, best = cost.optimum()
    opt = PI2(np.zeros(35), 1e-2, weighting="range", exploration=exploration, seed=0)
    r = run_policy_search(opt, cost, 200, progress=False)
    assert r.mean_cost[-1] < best + 0.15 * (r.mean_cost[0] - best)
    assert is_spd(opt.covariance_)


def test_rosenbrock_progress_with_diagonal_adaptation():
    opt = PI2(np.zeros(4), 1e-2, weighting="range", exploration="diagonal", seed=1)
    r = run_policy_search(opt, Rosenbrock(), 300, progress=False)
    assert r.mean_cost[-1] < 0.2 * r.mean_cost[0]


def test_nan_rollouts_are_skipped_not_propagated():
    base = Quadratic(np.ones(3))

    def flaky(theta, seed):
        return float("nan") if seed % 4 == 1 else base(theta, seed)

    r = run_policy_search(PI2(np.zeros(3), seed=0, weighting="range"), flaky, 30, progress=False)
    assert np.all(np.isfinite(r.mean)) and np.isnan(r.costs).any()
    assert base(r.mean) < 0.5 * base(np.zeros(3))


class _Crash(RuntimeError):
    pass


class _CrashingCost:
    def __init__(self, inner, crash_at):
        self.inner, self.crash_at, self.calls = inner, crash_at, 0

    def __call__(self, theta, seed):
        self.calls += 1
        if self.calls == self.crash_at:
            raise _Crash
        return self.inner(theta, seed)


def _resumable_pi2() -> PI2:
    """The optimiser of the resume tests: block adaptation, so the checkpoint carries a
    covariance that changes every update."""
    return PI2(
        np.zeros(35),
        1e-2,
        weighting="range",
        exploration=BlockDiagonalAdaptation(joint_block_labels(5, 7), learning_rate=0.5),
        seed=11,
    )


@pytest.mark.parametrize("crash_at", [1, 8, 17, 40])
def test_killed_run_resumes_bit_identically(tmp_path, crash_at):
    cost = ToySequencingCost(T=50)
    make = _resumable_pi2

    reference = run_policy_search(make(), cost, 10, seed=5, progress=False)
    with pytest.raises(_Crash):
        run_policy_search(
            make(),
            _CrashingCost(cost, crash_at),
            10,
            seed=5,
            checkpoint_dir=tmp_path,
            checkpoint_every=2,
            progress=False,
        )
    resumed = run_policy_search(make(), cost, 10, seed=5, checkpoint_dir=tmp_path, progress=False)
    # 2 evaluations at the start, then 6 per update: the last save before the crash.
    assert resumed.resumed_from == 2 * (max(crash_at - 3, 0) // 12)
    np.testing.assert_array_equal(resumed.mean, reference.mean)
    np.testing.assert_array_equal(resumed.optimizer.covariance_, reference.optimizer.covariance_)
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)
    np.testing.assert_array_equal(resumed.costs, reference.costs)
    assert len(list(tmp_path.glob("state_*.npz"))) == 1  # old states are cleaned up
    # Extending a finished run continues exactly like a longer run.
    longer = run_policy_search(make(), cost, 12, seed=5, progress=False)
    extended = run_policy_search(make(), cost, 12, seed=5, checkpoint_dir=tmp_path, progress=False)
    np.testing.assert_array_equal(extended.mean, longer.mean)


def test_checkpoint_of_another_run_is_refused(tmp_path):
    cost = Quadratic(np.ones(3))
    run_policy_search(PI2(np.zeros(3), seed=0), cost, 2, checkpoint_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="different run"):
        run_policy_search(
            PI2(np.zeros(3), seed=1), cost, 2, checkpoint_dir=tmp_path, progress=False
        )
    with pytest.raises(ValueError, match="beyond"):
        run_policy_search(
            PI2(np.zeros(3), seed=0), cost, 1, checkpoint_dir=tmp_path, progress=False
        )


def test_resuming_with_a_changed_cost_is_refused(tmp_path):
    run_policy_search(
        PI2(np.zeros(3), seed=0), Quadratic(np.ones(3)), 2, checkpoint_dir=tmp_path, progress=False
    )
    with pytest.raises(ValueError, match="cost changed"):
        run_policy_search(
            PI2(np.zeros(3), seed=0),
            Quadratic(np.ones(3), offset=1.0),
            4,
            checkpoint_dir=tmp_path,
            progress=False,
        )
    # Same cost at Theta_0 = 0 but a different scale: the probe point catches it.
    other = tmp_path / "scaled"
    run_policy_search(
        PI2(np.zeros(3), seed=0),
        Quadratic(np.zeros(3), 1.0),
        2,
        checkpoint_dir=other,
        progress=False,
    )
    with pytest.raises(ValueError, match="cost changed"):
        run_policy_search(
            PI2(np.zeros(3), seed=0),
            Quadratic(np.zeros(3), 2.0),
            4,
            checkpoint_dir=other,
            progress=False,
        )


def test_rng_state_json_round_trip():
    rng = np.random.default_rng(123)
    rng.standard_normal(7)
    text = json.dumps(rng_state_to_json(rng))
    clone = rng_from_json(json.loads(text))
    np.testing.assert_array_equal(clone.standard_normal(5), rng.standard_normal(5))


def test_rollout_seeds_are_distinct_and_stable():
    seeds = {rollout_seed(0, u, j) for u in range(20) for j in range(5)}
    assert len(seeds) == 100
    assert rollout_seed(3, 2, 1) == rollout_seed(3, 2, 1) != rollout_seed(4, 2, 1)


def test_option_validation():
    with pytest.raises(TypeError):
        PI2(np.zeros(3), lambda_=0.3)  # unknown kwargs are errors
    with pytest.raises(ValueError, match="n_samples"):
        PI2(np.zeros(3), n_samples=0)
    with pytest.raises(ValueError, match="covariance"):
        PI2(np.zeros(3), covariance=-1.0)
    with pytest.raises(ValueError, match="symmetric positive definite"):
        PI2(np.zeros(2), covariance=np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="covariance must have shape"):
        PI2(np.zeros(3), covariance=np.ones(4))
    with pytest.raises(ValueError, match="theta0 contains NaN"):
        PI2(np.array([np.nan, 0.0]))
    with pytest.raises(TypeError, match="seed"):
        PI2(np.zeros(3), seed=1.5)
    opt = PI2(np.zeros(3), seed=0)
    with pytest.raises(ValueError, match="costs must have shape"):
        opt.tell(opt.ask(), [1.0, 2.0])
    with pytest.raises(ValueError, match="samples must have shape"):
        opt.tell(np.zeros((5, 4)), np.zeros(5))
    with pytest.raises(TypeError, match="n_updates"):
        run_policy_search(opt, Quadratic(np.ones(3)), 2.0, progress=False)
    assert PI2(np.zeros((5, 7))).mean_as_theta0_shape().shape == (5, 7)


def test_parallel_rollouts_give_the_same_run():
    from concurrent.futures import ThreadPoolExecutor

    cost = ToySequencingCost(T=50)
    serial = run_policy_search(PI2(np.zeros(35), seed=2), cost, 5, progress=False)
    with ThreadPoolExecutor(2) as pool:
        parallel = run_policy_search(
            PI2(np.zeros(35), seed=2), cost, 5, map_fn=pool.map, progress=False
        )
    np.testing.assert_array_equal(serial.costs, parallel.costs)
    np.testing.assert_array_equal(serial.mean, parallel.mean)


@pytest.mark.parametrize("kind", ["diagonal", "block"])
def test_covariance_adaptation_is_around_the_old_mean(kind):
    """At learning rate 1 one tell gives ``sum_l P_l (theta_l - Theta_i)(theta_l - Theta_i)^T``
    (diagonal, or restricted to the blocks) with ``Theta_i`` the mean the samples were drawn
    around, not the updated mean."""
    n_basis, n_joints = 3, 2
    labels = joint_block_labels(n_basis, n_joints)
    theta0 = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2])
    floor = 1e-12
    if kind == "diagonal":
        exploration = {"kind": "diagonal", "learning_rate": 1.0, "floor": floor}
    else:
        exploration = BlockDiagonalAdaptation(labels, learning_rate=1.0, floor=floor)
    opt = PI2(theta0, 1e-2, n_samples=5, weighting="range", exploration=exploration, seed=4)
    thetas = opt.ask()
    cost = Quadratic(np.ones(6))
    opt.tell(thetas, [cost(t) for t in thetas])
    weights = opt.weights_
    assert np.all(weights > 0) and not np.allclose(opt.mean_, theta0)  # the mean moved

    def literal(centre):
        out = np.zeros((6, 6))
        for l in range(len(thetas)):
            for i in range(6):
                for j in range(6):
                    same = i == j if kind == "diagonal" else labels[i] == labels[j]
                    if same:
                        out[i, j] += (
                            weights[l] * (thetas[l, i] - centre[i]) * (thetas[l, j] - centre[j])
                        )
        return out

    expected = literal(theta0)
    assert np.linalg.eigvalsh(expected).min() > 1e3 * floor  # the floor is not active
    np.testing.assert_allclose(opt.covariance_, expected, rtol=1e-10, atol=1e-16)
    # Centring on the updated mean gives a visibly different (smaller) covariance.
    assert not np.allclose(literal(opt.mean_), expected, rtol=1e-3, atol=0.0)


def _strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("optimizer", ["pi2", "cma"])
def test_checkpoint_json_is_strict_at_every_iteration_and_resumes(tmp_path, optimizer):
    from spil.policy_search.cma_es import CMAES

    cost = ToySequencingCost(T=50)

    def make():
        if optimizer == "pi2":
            return PI2(np.zeros(35), 1e-2, weighting="range", exploration="diagonal", seed=3)
        return CMAES(np.zeros(35), seed=3)

    reference = run_policy_search(make(), cost, 3, seed=1, progress=False)
    # Iteration 0: no update yet, so the ESS is undefined.
    run_policy_search(make(), cost, 0, seed=1, checkpoint_dir=tmp_path, progress=False)
    pointer = _strict_json((tmp_path / "checkpoint.json").read_text())
    assert pointer["iteration"] == 0
    if optimizer == "pi2":
        assert pointer["optimizer_meta"]["ess"] is None
        restored = make().set_state(*make().get_state())
        assert np.isnan(restored.ess_)
    for n_updates in (1, 3):
        resumed = run_policy_search(
            make(), cost, n_updates, seed=1, checkpoint_dir=tmp_path, progress=False
        )
        pointer = _strict_json((tmp_path / "checkpoint.json").read_text())
        assert pointer["iteration"] == n_updates
    np.testing.assert_array_equal(resumed.mean, reference.mean)
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)
    np.testing.assert_array_equal(resumed.ess, reference.ess)


@pytest.mark.parametrize("crash_at_write", [1, 2, 5])
def test_crash_between_the_npz_and_the_json_write_resumes_bit_identically(
    tmp_path, monkeypatch, crash_at_write, crash_on_call
):
    """A kill after an update's ``.npz`` is written but before ``checkpoint.json`` points to it
    leaves the previous pointer in place; resuming redoes that update exactly."""
    import spil.policy_search.runner as runner

    cost = ToySequencingCost(T=50)
    make = _resumable_pi2

    reference = run_policy_search(make(), cost, 6, seed=5, progress=False)
    real_save_json = runner.save_json
    crash_once = crash_on_call(real_save_json, crash_at_write, _Crash)
    monkeypatch.setattr(runner, "save_json", crash_once)
    with pytest.raises(_Crash):
        run_policy_search(
            make(), cost, 6, seed=5, checkpoint_dir=tmp_path, checkpoint_every=1, progress=False
        )
    monkeypatch.setattr(runner, "save_json", real_save_json)
    # The interrupted update's state file exists; the pointer still names the one before.
    crashed_iteration = crash_at_write  # checkpoint_every=1: write k follows update k
    assert (tmp_path / f"state_{crashed_iteration:06d}.npz").exists()
    if crashed_iteration == 1:
        assert not (tmp_path / "checkpoint.json").exists()
    else:
        assert json.loads((tmp_path / "checkpoint.json").read_text())["iteration"] == (
            crashed_iteration - 1
        )
    resumed = run_policy_search(make(), cost, 6, seed=5, checkpoint_dir=tmp_path, progress=False)
    assert resumed.resumed_from == crashed_iteration - 1
    np.testing.assert_array_equal(resumed.mean, reference.mean)
    np.testing.assert_array_equal(resumed.optimizer.covariance_, reference.optimizer.covariance_)
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)
    np.testing.assert_array_equal(resumed.costs, reference.costs)
    assert [p.name for p in tmp_path.glob("state_*.npz")] == ["state_000006.npz"]


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"covariance": "1e-2"}, TypeError, "covariance"),
        ({"covariance": b"1e-2"}, TypeError, "covariance"),
        ({"covariance": None}, TypeError, "covariance"),
        ({"covariance": ["1e-2"] * 3}, TypeError, "covariance"),
        ({"covariance": 0.0}, ValueError, "covariance"),
        ({"covariance": float("nan")}, ValueError, "covariance"),
        ({"n_samples": 5.0}, TypeError, "n_samples"),
        ({"n_samples": 0}, ValueError, "n_samples"),
    ],
)
def test_bad_constructor_arguments_name_the_argument(kwargs, error, match):
    with pytest.raises(error, match=match):
        PI2(np.zeros(3), **kwargs)


def test_an_update_too_large_for_memory_is_refused_with_the_estimate():
    # 3 float64 arrays of (1e9, 35): 3 * 8 * 35e9 bytes = 782 GiB.
    with pytest.raises(ValueError, match=r"n_samples = 1000000000 .* 782 GiB per update"):
        PI2(np.zeros(35), n_samples=10**9)
    PI2(np.zeros(35), n_samples=10**4)  # 8 MiB: fine


@pytest.mark.parametrize(
    ("entry", "value", "match"),
    [
        ("mean", np.full(35, np.nan), "state mean contains NaN"),
        ("mean", np.zeros(34), "state mean must have shape"),
        ("covariance", -np.eye(35), "symmetric positive definite"),
        ("covariance", np.full((35, 35), np.inf), "state covariance contains NaN"),
        ("weights", np.array([0.5, 0.5, 0.5, -0.5, 0.0]), "state weights"),
        ("weights", np.full(5, np.nan), "state weights must be finite"),  # after an update
        ("weights", np.array([np.nan, 0.25, 0.25, 0.25, 0.25]), "state weights"),
        ("iteration", 1.5, "state iteration"),
        ("iteration", -1, "state iteration"),
        ("ess", float("nan"), "state ess"),
        ("rng_state", {"bit_generator": "os.system"}, "rng_state"),
    ],
)
def test_set_state_refuses_what_no_run_can_reach(entry, value, match):
    opt = PI2(np.zeros(35), seed=0)
    opt.tell(opt.ask(), np.arange(5.0))
    arrays, meta = opt.get_state()
    if entry in arrays:
        arrays[entry] = value
    else:
        meta[entry] = value
    fresh = PI2(np.zeros(35), seed=0)
    before = fresh.get_state()
    with pytest.raises((ValueError, TypeError), match=match):
        fresh.set_state(arrays, meta)
    np.testing.assert_array_equal(fresh.get_state()[0]["mean"], before[0]["mean"])


@pytest.mark.parametrize("seed", [1.5, -1, "3", True, None])
def test_run_policy_search_refuses_a_seed_that_is_not_an_int(seed):
    from spil.policy_search.runner import run_policy_search

    with pytest.raises((TypeError, ValueError), match="seed"):
        run_policy_search(PI2(np.zeros(3), seed=0), lambda t, s: 0.0, 1, seed=seed, progress=False)


def test_set_state_weights_follow_the_iteration():
    """NaN weights are the state before the first update, and only that."""
    opt = PI2(np.zeros(4), n_samples=5, seed=0)
    arrays, meta = opt.get_state()
    assert np.isnan(arrays["weights"]).all() and meta["iteration"] == 0
    PI2(np.zeros(4), n_samples=5).set_state(arrays, meta)  # the fresh state round-trips
    arrays["weights"] = np.full(5, 0.2)
    with pytest.raises(ValueError, match="state weights must be all NaN at state iteration 0"):
        PI2(np.zeros(4), n_samples=5).set_state(arrays, meta)
