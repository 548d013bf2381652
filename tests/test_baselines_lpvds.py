"""LPV-DS baseline: stability by construction, constraint satisfaction, linear recovery."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_continuous_lyapunov

from spil.imitation.baselines import LPVDS
from spil.imitation.data import load_lasa

pytest.importorskip("cvxpy")


@pytest.fixture(scope="module")
def lasa_fit():
    demos = load_lasa("Sshape", n_points=100)
    # a coarser RK4 step than the default keeps the rollout tests lean; the decay bound is a
    # property of f, which the step does not change
    return demos, LPVDS(n_components=6, max_step=0.05).fit(demos)


def _decay_eigs(ds):
    """Largest eigenvalue of P^{-1/2} (A_k^T P + P A_k + 2 margin P) P^{-1/2} per k."""
    chol = np.linalg.cholesky(ds.P_)
    lyap = np.swapaxes(ds.A_, 1, 2) @ ds.P_ + ds.P_ @ ds.A_ + 2 * ds.margin * ds.P_
    m = np.linalg.solve(chol, np.swapaxes(np.linalg.solve(chol, lyap), 1, 2))
    return np.linalg.eigvalsh(0.5 * (m + np.swapaxes(m, 1, 2)))[:, -1]


def _linear_data(a, starts, attractor, t_end=4.0, n=80):
    from scipy.linalg import expm

    t = np.linspace(0.0, t_end, n)
    props = np.array([expm(a * s) for s in t])  # (n, D, D)
    x, xdot = [], []
    for x0 in starts:
        e = np.einsum("nij,j->ni", props, x0 - attractor)
        x.append(e + attractor)
        xdot.append(e @ a.T)
    return np.concatenate(x), np.concatenate(xdot)


def test_constraints_hold_on_lasa(lasa_fit):
    demos, ds = lasa_fit
    assert np.all(_decay_eigs(ds) <= 1e-10)
    assert np.all(np.linalg.eigvalsh(ds.P_) > 0)
    assert np.isclose(np.trace(ds.P_), 2.0)
    # b_k = -A_k x*: the attractor is an equilibrium
    np.testing.assert_allclose(ds.velocity(ds.attractor_), 0.0, atol=1e-9)
    # the fit actually tracks the demonstrations (relative velocity error well below 1)
    speed = np.sqrt(np.mean(np.sum(np.concatenate(demos.velocities) ** 2, axis=1)))
    assert ds.train_rmse_ < 0.6 * speed


@settings(max_examples=8, deadline=None)
@given(
    log_scale=st.floats(-2.0, 3.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_rollouts_from_random_starts_converge(lasa_fit, log_scale, seed):
    """V decays at least like exp(-2 margin t) along rollouts from starts at any scale."""
    _, ds = lasa_fit
    rng = np.random.default_rng(seed)
    starts = ds.attractor_ + 10.0**log_scale * ds.scale_ * rng.standard_normal((8, 2))
    times = np.linspace(0.0, 25.0, 6)
    paths = ds.rollout(starts, times)
    v = np.array([ds.lyapunov_value(p) for p in paths])  # (8, T)
    bound = v[:, :1] * np.exp(-2 * ds.margin * times)[None]
    assert np.all(v <= bound * (1 + 1e-6) + 1e-12 * v[:, :1])
    assert np.all(v[:, 1:] < v[:, :-1])  # strictly decreasing


def test_rollouts_from_the_data_region_reach_the_attractor(lasa_fit):
    """Random starts in the demonstrations' bounding box end within 1 % of the data scale."""
    demos, ds = lasa_fit
    pts = np.concatenate(demos.positions)
    rng = np.random.default_rng(1)
    starts = rng.uniform(pts.min(axis=0), pts.max(axis=0), size=(20, 2))
    end = ds.rollout(starts, [30.0])[:, -1]
    assert np.all(np.linalg.norm(end - ds.attractor_, axis=1) < 1e-2 * ds.scale_)


def test_known_linear_system_is_recovered():
    """One component on data from xdot = A (x - x*), A + A^T < 0: A is recovered."""
    a = np.array([[-1.0, 2.0], [-2.0, -1.5]])
    attractor = np.array([3.0, -2.0])
    starts = attractor + np.array([[10.0, 0.0], [0.0, 10.0], [-7.0, 7.0]])
    x, xdot = _linear_data(a, starts, attractor)
    for lyapunov in ("identity", "learned"):
        ds = LPVDS(n_components=1, lyapunov=lyapunov, ridge=0.0).fit_samples(
            x, xdot, attractor=attractor
        )
        np.testing.assert_allclose(ds.A_[0], a, atol=1e-4)
        np.testing.assert_allclose(ds.b_[0], -a @ attractor, atol=1e-3)


def test_non_normal_system_needs_its_lyapunov_matrix():
    """A stable non-normal A violates A^T + A < 0: P = I cannot represent it, the
    Lyapunov-equation P can (and then A is recovered)."""
    a = np.array([[-1.0, 6.0], [0.0, -2.0]])
    assert np.linalg.eigvalsh(a + a.T)[-1] > 0
    p = solve_continuous_lyapunov(a.T, -np.eye(2))
    p *= 2.0 / np.trace(p)
    attractor = np.zeros(2)
    starts = np.array([[5.0, 5.0], [-5.0, 5.0], [5.0, -1.0], [0.0, -5.0]])
    x, xdot = _linear_data(a, starts, attractor)
    given_p = LPVDS(1, lyapunov=p, ridge=0.0).fit_samples(x, xdot, attractor=attractor)
    np.testing.assert_allclose(given_p.A_[0], a, atol=1e-4)
    identity = LPVDS(1, lyapunov="identity", ridge=0.0).fit_samples(x, xdot, attractor=attractor)
    assert np.abs(identity.A_[0] - a).max() > 0.5
    assert np.all(_decay_eigs(identity) <= 1e-10)


def test_scale_invariance_of_the_matrices():
    """Positions in mm or m give the same A_k (the system is linear in x)."""
    demos = load_lasa("CShape", n_points=60)
    from spil.imitation.data import Demonstrations

    metres = Demonstrations([p / 1000 for p in demos.positions], list(demos.times))
    a_mm = LPVDS(3).fit(demos).A_
    a_m = LPVDS(3).fit(metres).A_
    np.testing.assert_allclose(a_m, a_mm, rtol=1e-3, atol=1e-4 * np.abs(a_mm).max())


def test_predict_starts_at_the_mean_start_and_is_seeded():
    demos = load_lasa("CShape", n_points=60)
    ds1 = LPVDS(3, random_state=4).fit(demos)
    ds2 = LPVDS(3, random_state=4).fit(demos)
    t = np.linspace(0.0, demos.duration, 30)
    path = ds1.predict(t)
    np.testing.assert_allclose(path[0], np.mean([p[0] for p in demos.positions], axis=0))
    np.testing.assert_array_equal(path, ds2.predict(t))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_components": 0}, "n_components"),
        ({"margin": -1.0}, "margin"),
        ({"cos_margin": 1.0}, "cos_margin"),
        ({"lyapunov": "nope"}, "lyapunov"),
        ({"lyapunov": np.array([[1.0, 2.0], [2.0, 1.0]])}, "lyapunov"),
    ],
)
def test_bad_hyperparameters_name_the_argument(kwargs, match):
    demos = load_lasa("CShape", n_points=30)
    with pytest.raises(ValueError, match=match):
        LPVDS(**kwargs).fit(demos)


def test_bad_inputs_name_the_argument(lasa_fit):
    _, ds = lasa_fit
    with pytest.raises(ValueError, match="times"):
        ds.rollout(np.zeros((1, 2)), [1.0, 0.5])
    with pytest.raises(ValueError, match="starts"):
        ds.rollout(np.zeros((1, 3)), [1.0])
    with pytest.raises(ValueError, match="x"):
        ds.velocity(np.full((2, 2), np.nan))
    with pytest.raises(TypeError, match="demos"):
        LPVDS().fit(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="not fitted"):
        LPVDS().predict([0.0])
    with pytest.raises(ValueError, match="attractor"):
        LPVDS().fit_samples(np.ones((10, 2)), np.ones((10, 2)))


def test_missing_cvxpy_is_explained(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_cvxpy(name, *args, **kwargs):
        if name == "cvxpy":
            raise ImportError("no cvxpy")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_cvxpy)
    with pytest.raises(ImportError, match=r"spil-robotics\[lpvds\]"):
        LPVDS(2).fit(load_lasa("CShape", n_points=30))


@settings(max_examples=10, deadline=None)
@given(
    log_scale=st.floats(-3.0, 3.0),
    n_components=st.integers(1, 4),
    seed=st.integers(0, 2**31 - 1),
)
def test_constraints_hold_even_on_unstable_data(log_scale, n_components, seed):
    """Velocities drawn from an unstable system (and noise), at any scale: the returned
    matrices still satisfy the Lyapunov constraint, so every rollout still converges."""
    rng = np.random.default_rng(seed)
    scale = 10.0**log_scale
    x = scale * rng.standard_normal((120, 2))
    xdot = 0.7 * x + scale * rng.standard_normal((120, 2))  # xdot = +0.7 x: diverging
    ds = LPVDS(n_components).fit_samples(x, xdot, attractor=np.zeros(2))
    assert np.all(_decay_eigs(ds) <= 1e-10)
    v = ds.lyapunov_value(ds.rollout(x[:4], [0.0, 1.0, 2.0]).reshape(-1, 2)).reshape(4, 3)
    assert np.all(v[:, 1:] < v[:, :-1])


def test_lyapunov_decreases_on_a_grid_around_the_data(lasa_fit):
    """Global asymptotic stability, checked pointwise: on a grid spanning four times the
    data's box, dV/dt = 2 e^T P f(x) <= -2 margin V(x) < 0 at every point but x*, and
    lyapunov_derivative agrees with a finite difference of V along the flow."""
    demos, ds = lasa_fit
    pts = np.concatenate(demos.positions)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = hi - lo
    axes = [np.linspace(a - 1.5 * s, b + 1.5 * s, 61) for a, b, s in zip(lo, hi, span)]
    grid = np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)
    v, dv = ds.lyapunov_value(grid), ds.lyapunov_derivative(grid)
    assert np.all(dv <= -2 * ds.margin * v * (1 - 1e-9) + 1e-12 * v.max())
    assert np.all(dv[v > 1e-9 * v.max()] < 0)
    x, h = grid[::97], 1e-6
    fd = (ds.lyapunov_value(x + h * ds.velocity(x)) - ds.lyapunov_value(x)) / h
    np.testing.assert_allclose(ds.lyapunov_derivative(x), fd, rtol=1e-4, atol=1e-6 * v.max())


def test_mixture_nll_is_the_held_out_score_of_the_fitted_mixture():
    """mixture_nll scores held-out positions under the mixture LPVDS.fit builds (same
    normalisation, same EM): equal to its activations' mixture scored by hand."""
    from spil.imitation.baselines.lpvds import mixture_nll
    from spil.imitation.gmm import GaussianMixture

    demos = load_lasa("CShape", n_points=60)
    train, held = demos.select(range(1, 7)), demos[0].positions
    ds = LPVDS(n_components=3).fit(train)
    target = ds.attractor_
    gmm = GaussianMixture.from_parameters(ds.weights_, ds._means_z, ds._covs_z)
    expected = -gmm.score((held - target) / ds.scale_)
    assert mixture_nll(train, held, 3) == pytest.approx(expected, rel=1e-10)
    # more components always fit the training positions better, the held-out ones not:
    # the overfitting BIC cannot see on densely sampled curves
    seen = np.concatenate(train.positions)
    in_sample = [mixture_nll(train, seen, k) for k in (1, 4, 30)]
    held_out = [mixture_nll(train, held, k) for k in (1, 4, 30)]
    assert in_sample[0] > in_sample[1] > in_sample[2]
    assert held_out[2] > held_out[1] + 5.0
    with pytest.raises(ValueError, match="n_components"):
        mixture_nll(train, held, 0)
