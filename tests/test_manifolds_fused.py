"""The sphere's compiled loops (numba) against the numpy path and independent references:
the polynomial for theta / sin(theta) and theta^2, the batched sums on spheres of several
dimensions, radii and centres (quaternions included), rows near the cut locus, the row
sums, and the fallback when numba is off or broken. Budget: ~5 s (plus numba's compile on
a cold cache)."""

import os
import subprocess
import sys

import numpy as np
import pytest

from spil._util.compiled import numba_installed
from spil.imitation.manifolds import (
    ManifoldStructuredPredictionEstimator,
    Sphere,
    UnitQuaternions,
    _fused,
    fit_manifold_reference,
)
from spil.imitation.manifolds.base import Manifold
from spil.imitation.manifolds.demos import sphere_u_demos
from spil.imitation.manifolds.frechet import weighted_frechet_mean

needs_numba = pytest.mark.skipif(
    not _fused.enabled(), reason="compiled loops off (numba missing or SPIL_DISABLE_NUMBA)"
)

SPHERES = [
    Sphere(1, radius=2.0, center=[1.0, -1.0]),
    Sphere(2),
    Sphere(2, radius=0.01, center=[0.3, 0.0, -0.2]),
    UnitQuaternions(),
    Sphere(4, radius=3.0),
]


@pytest.fixture(autouse=True)
def compiled_at_every_size(monkeypatch):
    """The small problems here take the compiled loops too (not only batches of at least
    ``MIN_COMPILED_PAIRS`` pairs, as outside these tests)."""
    monkeypatch.setattr(_fused, "MIN_COMPILED_PAIRS", 0)


@pytest.fixture
def numpy_path(monkeypatch):
    """Run the block under the numpy path."""
    monkeypatch.setattr(_fused, "USE_NUMBA", False)


def _polynomial_terms(c):
    """f and theta^2 by the documented formula, evaluated in numpy from ``_fused._A``."""
    h = np.sqrt(0.5 + 0.5 * c)
    inv = 1.0 / ((1.0 + h) * h)
    z = 0.5 * (1.0 - c) * (h * inv) ** 2
    a = np.polynomial.polynomial.polyval(z, np.array(_fused._A))
    return 2.0 * a * inv, 16.0 * z * a * a


def test_coefficients_are_the_documented_interpolant_and_accurate():
    np.testing.assert_allclose(_fused.atan_ratio_coefficients(), _fused._A, rtol=0, atol=1e-14)
    assert _fused._A[0] == 1.0
    # Reference from the same (rounded) cosines: theta = arccos(c) and
    # sin(theta) = sqrt((1 - c)(1 + c)), both accurate to a few ulp for every c here.
    c = np.concatenate([np.linspace(-1.0 + 1e-4, 1.0, 20001), 1.0 - np.logspace(-16, -1, 200)])
    theta = np.arccos(c)
    s = np.sqrt((1.0 - c) * (1.0 + c))
    f_ref = np.where(s > 0, theta / np.where(s > 0, s, 1.0), 1.0)
    f, theta2 = _polynomial_terms(c)
    np.testing.assert_allclose(f, f_ref, rtol=5e-15)
    np.testing.assert_allclose(theta2, theta**2, rtol=1e-14, atol=1e-300)
    assert _polynomial_terms(np.array([1.0]))[0][0] == 1.0
    assert _polynomial_terms(np.array([1.0]))[1][0] == 0.0


def _problem(m, rng, n_query=9, n_ref=40, antipodal_row=True):
    mu = m.random_points(rng, n_query)
    pts = m.random_points(rng, n_ref)
    if antipodal_row:
        pts[0] = 2 * m.center - mu[0]  # row 0 has an exactly antipodal pair
    w = rng.random((n_query, n_ref)) - 0.2  # some negative weights
    w[:, 1] += 5.0
    d = m.dim
    a = rng.standard_normal((n_ref, d, d))
    covs = m.covariance_from_intrinsic(pts, a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(d))
    return mu, pts, w, covs


@needs_numba
@pytest.mark.parametrize("manifold", SPHERES, ids=repr)
def test_compiled_sums_match_numpy_path_and_per_pair_maps(manifold, monkeypatch):
    m = manifold
    mu, pts, w, covs = _problem(m, np.random.default_rng(3))
    step, obj = m.weighted_log_sum(mu, pts, w)
    cov = m.weighted_transported_covariance(mu, pts, covs, w)
    monkeypatch.setattr(_fused, "USE_NUMBA", False)
    step_np, obj_np = m.weighted_log_sum(mu, pts, w)
    cov_np = m.weighted_transported_covariance(mu, pts, covs, w)
    step_ref, obj_ref = Manifold.weighted_log_sum(m, mu, pts, w)
    cov_ref = Manifold.weighted_transported_covariance(m, mu, pts, covs, w)
    L = m.length_scale
    for fast in (step, step_np):
        np.testing.assert_allclose(fast, step_ref, rtol=0, atol=1e-12 * L * np.abs(w).sum())
    for fast in (obj, obj_np):
        np.testing.assert_allclose(fast, obj_ref, rtol=1e-12, atol=1e-13 * L**2)
    np.testing.assert_allclose(step, step_np, rtol=0, atol=1e-13 * L * np.abs(w).sum())
    scale = np.abs(cov_ref).max()
    for fast in (cov, cov_np):
        np.testing.assert_allclose(fast, cov_ref, rtol=0, atol=1e-12 * scale)
    # tangent at the queries
    u = (mu - m.center) / m.radius
    assert np.abs(np.einsum("qab,qb->qa", cov, u)).max() < 1e-13 * scale


@needs_numba
def test_flagged_rows_near_the_cut_locus_use_the_exact_path(monkeypatch):
    m = Sphere(2)
    rng = np.random.default_rng(5)
    mu, pts, w, _ = _problem(m, rng, antipodal_row=True)
    k = m._unit(mu)
    flagged = _fused.sphere_log_sum(k, np.ascontiguousarray(m._unit(pts).T), w, False, -1 + 1e-4)[2]
    assert flagged[0] and not flagged[1:].any()
    step, obj = m.weighted_log_sum(mu, pts, w)
    assert np.all(np.isfinite(step)) and np.all(np.isfinite(obj))
    step_ref, obj_ref = Manifold.weighted_log_sum(m, mu, pts, w)
    np.testing.assert_allclose(step, step_ref, atol=1e-12 * np.abs(w).sum())
    np.testing.assert_allclose(obj, obj_ref, rtol=1e-12)


@needs_numba
def test_compiled_sums_accept_any_memory_layout():
    m = UnitQuaternions()
    mu, pts, w, _ = _problem(m, np.random.default_rng(1), antipodal_row=False)
    step, obj = m.weighted_log_sum(mu, pts, w)
    step_f, obj_f = m.weighted_log_sum(mu, pts, np.asfortranarray(w))
    step_v, obj_v = m.weighted_log_sum(mu[::2], pts, w[::2])
    np.testing.assert_allclose(step_f, step, rtol=0, atol=1e-15)
    np.testing.assert_allclose(obj_f, obj, rtol=1e-15)
    np.testing.assert_allclose(step_v, step[::2], rtol=0, atol=1e-15)


@pytest.mark.parametrize("backend", ["default", "numpy"])
def test_signed_row_sums(backend, monkeypatch):
    if backend == "numpy":
        monkeypatch.setattr(_fused, "USE_NUMBA", False)
    rng = np.random.default_rng(2)
    a = rng.standard_normal((130, 77))
    for arr in (a, np.asfortranarray(a), a[::3], a.astype(np.float32)):
        total, l1 = _fused.signed_row_sums(arr)
        exact = arr.astype(np.float64)
        tol = 1e-12 if arr.dtype == np.float64 else 1e-5
        np.testing.assert_allclose(total, exact.sum(axis=1), rtol=tol, atol=tol)
        np.testing.assert_allclose(l1, np.abs(exact).sum(axis=1), rtol=tol)
    bad = a.copy()
    bad[4, 7] = np.nan
    bad[9, 0] = np.inf
    total, l1 = _fused.signed_row_sums(bad)
    assert np.isnan(l1[4]) and np.isinf(l1[9]) and np.all(np.isfinite(np.delete(l1, [4, 9])))
    with pytest.raises(ValueError, match="finite"):
        weighted_frechet_mean(Sphere(2), Sphere(2).random_points(rng, 77), np.abs(bad))


def test_estimator_prediction_is_the_same_on_both_paths(monkeypatch):
    s2 = Sphere(2, radius=1.0)
    t, p = sphere_u_demos(s2, n_points=60)
    ref, _ = fit_manifold_reference(s2, t.ravel(), p.reshape(-1, 3), np.linspace(0, 1, 300))
    est = ManifoldStructuredPredictionEstimator(s2, kappa=200.0, reg=1e-10).fit(ref)
    q = np.linspace(0.0, 1.0, 257)
    mu, cov, res = est.predict(q, return_result=True)
    assert res.converged.all()
    monkeypatch.setattr(_fused, "USE_NUMBA", False)
    mu_np, cov_np, res_np = est.predict(q, return_result=True)
    assert res_np.converged.all()
    # both are certified to ||grad|| <= 2e-10, so the means agree to that order
    assert np.max(s2.dist(mu, mu_np)) < 1e-9
    np.testing.assert_allclose(cov, cov_np, rtol=1e-8, atol=1e-14)


def test_environment_variable_disables_the_compiled_loops():
    code = (
        "from spil.imitation.manifolds import _fused, Sphere; import numpy as np, sys;"
        "s = Sphere(2); p = s.random_points(np.random.default_rng(0), 5);"
        "s.weighted_log_sum(p, p, np.ones((5, 5)));"
        "print(_fused.enabled(), 'numba' in sys.modules)"
    )
    env = {"SPIL_DISABLE_NUMBA": "1", "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert out.stdout.split() == ["False", "False"]


def test_small_batches_do_not_import_numba():
    # an environment's prior at reset (721 x 200 pairs) must not pay numba's import
    code = (
        "from spil.imitation.manifolds import _fused, Sphere; import numpy as np, sys;"
        "s = Sphere(2); rng = np.random.default_rng(0);"
        "p, q = s.random_points(rng, 200), s.random_points(rng, 721);"
        "s.weighted_log_sum(q, p, np.ones((721, 200)));"
        "_fused.signed_row_sums(np.ones((721, 200)));"
        "print('numba' in sys.modules, _fused.enabled(721 * 200));"
        "s.weighted_log_sum(q[:1], p, np.ones((1, 200)));"
        "big = s.random_points(rng, 600);"
        "s.weighted_log_sum(big, big, np.ones((600, 600)) / 600);"
        "print('numba' in sys.modules, _fused.enabled(600 * 600))"
    )
    env = {k: v for k, v in os.environ.items() if k != "SPIL_DISABLE_NUMBA"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    has_numba = numba_installed()
    assert out.stdout.split() == ["False", "False", str(has_numba), str(has_numba)]


def test_a_broken_numba_falls_back_with_a_warning(monkeypatch):
    _fused._kernels.cache_clear()
    monkeypatch.setitem(sys.modules, "spil.imitation.manifolds._sphere_kernels", None)
    try:
        if not numba_installed():
            assert not _fused.enabled()
            return
        with pytest.warns(RuntimeWarning, match="numpy path"):
            assert not _fused.enabled()
        s2 = Sphere(2)
        p = s2.random_points(np.random.default_rng(0), 6)
        step, _ = s2.weighted_log_sum(p, p, np.ones((6, 6)))
        assert np.all(np.isfinite(step))
    finally:
        _fused._kernels.cache_clear()


@pytest.mark.parametrize("manifold", [Sphere(2), UnitQuaternions()], ids=repr)
def test_batched_sums_reject_mismatched_shapes(manifold):
    m = manifold
    mu, pts, w, covs = _problem(m, np.random.default_rng(4), antipodal_row=False)
    a = m.ambient_dim
    with pytest.raises(ValueError, match=r"weights must have shape \(Q, N\) = \(9, 40\)"):
        m.weighted_log_sum(mu, pts, w[:, :-1])
    with pytest.raises(ValueError, match=r"weights must have shape"):
        m.weighted_transported_covariance(mu, pts, covs, w[:-1])
    with pytest.raises(ValueError, match=rf"covs must have shape \(N, A, A\) = \(40, {a}, {a}\)"):
        m.weighted_transported_covariance(mu, pts, covs[:-1], w)
    with pytest.raises(ValueError, match=rf"mu must have shape \(Q, {a}\)"):
        m.weighted_log_sum(mu[0], pts, w)
    with pytest.raises(ValueError, match=rf"points must have shape \(N, {a}\)"):
        Manifold.weighted_log_sum(m, mu, pts[:, :-1], w)


@needs_numba
def test_signed_transport_terms_match_the_numpy_formula():
    rng = np.random.default_rng(7)
    k, n, m = 5, 37, 10
    c = rng.uniform(-1.0, 1.0, (k, n))
    c[0, :3] = [0.0, -0.0, -1e-300]  # the representative of a zero cosine is the one given
    w = rng.normal(size=(k, n))
    uu, flat_t = rng.normal(size=(k, m)), rng.normal(size=(m, n))
    sign = np.where(c < 0, -1.0, 1.0)
    g = 1.0 / (1.0 + np.abs(c))
    expected_c = sign * w * g
    expected_h = (uu @ flat_t) * g * (w * g)
    h = np.empty((k, n))
    _fused.transport_terms_signed(c, w, uu, flat_t, h)
    np.testing.assert_allclose(c, expected_c, rtol=1e-14, atol=0)
    np.testing.assert_allclose(h, expected_h, rtol=1e-12, atol=1e-14)
    assert np.array_equal(np.sign(c[0, :3]), np.sign(w[0, :3]) * [1.0, 1.0, -1.0])
