"""Manifold operations against independent references (ODE integration, rotation matrices,
cylindrical coordinates) and the identities they must satisfy. Budget: ~5 s."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from spil.imitation.manifolds import (
    Euclidean,
    GeneralizedCylinder,
    ProductManifold,
    Sphere,
    UnitQuaternions,
    quaternion_from_rotvec,
    quaternion_multiply,
    quaternion_to_matrix,
)

RTOL = 1e-9

MANIFOLDS = [
    Sphere(2),
    Sphere(2, radius=0.3, center=[0.1, -0.2, 0.5]),
    Sphere(4, radius=2.5),
    Sphere(1, radius=1.5),
    UnitQuaternions(),
    GeneralizedCylinder(),
    Euclidean(3),
    ProductManifold([Euclidean(3), UnitQuaternions()]),
    ProductManifold([Sphere(2, radius=0.3), Sphere(1)]),
]


def _ids(m):
    return repr(m)


def _sphere_ode_exp_transport(center, radius, p, v, w):
    """Integrate the embedded geodesic ODE x'' = -|x'|^2 (x - c)/r^2 together with the
    parallel-transport ODE W' = -(W . x')(x - c)/r^2 for t in [0, 1]."""
    a = p.size

    def rhs(_, y):
        x, dx, ww = y[:a], y[a : 2 * a], y[2 * a :]
        n = (x - center) / radius**2
        return np.concatenate([dx, -np.dot(dx, dx) * n, -np.dot(ww, dx) * n])

    sol = solve_ivp(
        rhs, (0.0, 1.0), np.concatenate([p, v, w]), method="DOP853", rtol=1e-13, atol=1e-15
    )
    y = sol.y[:, -1]
    return y[:a], y[2 * a :]


def _product_ode(manifold, p, v, w):
    """ODE oracle for products of spheres and Euclidean factors (straight lines there)."""
    factors = manifold.factors if isinstance(manifold, ProductManifold) else [manifold]
    split = np.cumsum([f.ambient_dim for f in factors])[:-1]
    xs, ws = [], []
    for f, pp, vv, ww in zip(factors, np.split(p, split), np.split(v, split), np.split(w, split)):
        if isinstance(f, Euclidean):
            xs.append(pp + vv)
            ws.append(ww)
        else:
            x, t = _sphere_ode_exp_transport(f.center, f.radius, pp, vv, ww)
            xs.append(x)
            ws.append(t)
    return np.concatenate(xs), np.concatenate(ws)


@pytest.mark.parametrize("manifold", MANIFOLDS, ids=_ids)
def test_exp_and_transport_match_ode_integration(manifold):
    rng = np.random.default_rng(1)
    scale = manifold.length_scale
    for _ in range(4):
        p = manifold.random_points(rng)
        v = manifold.random_tangent(rng, p, scale=1.0)
        # Stay inside the injectivity radius of every factor (pi/2 for quaternions) so the
        # ODE's geodesic is the minimising one that transport() uses.
        factors = manifold.factors if isinstance(manifold, ProductManifold) else [manifold]
        v *= 0.45 * np.pi * min(f.length_scale for f in factors) / np.linalg.norm(v)
        w = manifold.random_tangent(rng, p, scale=scale)
        q_ref, w_ref = _product_ode(manifold, p, v, w)
        q = manifold.exp(p, v)
        np.testing.assert_allclose(q, q_ref, atol=RTOL * scale, rtol=0)
        moved = manifold.transport(p, q, w)
        np.testing.assert_allclose(moved, w_ref, atol=RTOL * scale, rtol=0)


@pytest.mark.parametrize("manifold", MANIFOLDS, ids=_ids)
def test_identities_on_random_points(manifold):
    rng = np.random.default_rng(2)
    p = manifold.random_points(rng, 200)
    q = manifold.random_points(rng, 200)
    scale = manifold.length_scale
    v = manifold.log(p, q)
    # Exp(Log) round trip and |Log| = dist, dist symmetric.
    np.testing.assert_allclose(manifold.dist(manifold.exp(p, v), q), 0.0, atol=1e-9 * scale)
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), manifold.dist(p, q), atol=1e-12 * scale)
    np.testing.assert_allclose(manifold.dist(p, q), manifold.dist(q, p), atol=1e-12 * scale)
    # Log is tangent; retraction and exp stay on the manifold.
    np.testing.assert_allclose(manifold.project_tangent(p, v), v, atol=1e-12 * scale)
    assert np.max(manifold.on_manifold_error(manifold.exp(p, v))) < 1e-12 * scale
    assert np.max(manifold.on_manifold_error(manifold.retract(p, v))) < 1e-12 * scale
    # Transport: tangent at q, inner products kept, inverse transport returns the vector.
    a = manifold.random_tangent(rng, p, scale)
    b = manifold.random_tangent(rng, p, scale)
    ta, tb = manifold.transport(p, q, a), manifold.transport(p, q, b)
    np.testing.assert_allclose(manifold.project_tangent(q, ta), ta, atol=1e-12 * scale)
    np.testing.assert_allclose(
        manifold.inner(q, ta, tb), manifold.inner(p, a, b), atol=1e-10 * scale**2
    )
    np.testing.assert_allclose(manifold.transport(q, p, ta), a, atol=1e-9 * scale)
    # The transported Log_p(q) is -Log_q(p) (velocity of the geodesic at its end).
    np.testing.assert_allclose(manifold.transport(p, q, v), -manifold.log(q, p), atol=1e-9 * scale)
    # Gradient of the squared distance against central finite differences along a tangent.
    h = 1e-6 * scale
    direction = manifold.random_tangent(rng, p[:5], 1.0)
    fd = (
        manifold.dist(manifold.exp(p[:5], h * direction), q[:5]) ** 2
        - manifold.dist(manifold.exp(p[:5], -h * direction), q[:5]) ** 2
    ) / (2 * h)
    grad = manifold.grad_sq_dist(p[:5], q[:5])
    np.testing.assert_allclose(np.sum(grad * direction, -1), fd, atol=1e-6 * scale)


@pytest.mark.parametrize("manifold", MANIFOLDS, ids=_ids)
def test_tangent_basis_and_covariance_helpers(manifold):
    rng = np.random.default_rng(3)
    p = manifold.random_points(rng, 50)
    q = manifold.random_points(rng, 50)
    basis = manifold.tangent_basis(p)
    assert basis.shape == (50, manifold.ambient_dim, manifold.dim)
    gram = np.swapaxes(basis, -1, -2) @ basis
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(manifold.dim), gram.shape), atol=1e-12)
    np.testing.assert_allclose(
        manifold.project_tangent(p[:, None, :].repeat(manifold.dim, 1), np.swapaxes(basis, -1, -2)),
        np.swapaxes(basis, -1, -2),
        atol=1e-12,
    )
    # Eq. (8.10)-(8.11): transporting the scaled eigenvectors equals Gamma S Gamma^T.
    factor = rng.standard_normal((50, manifold.dim, manifold.dim))
    intrinsic = factor @ np.swapaxes(factor, -1, -2) + 0.1 * np.eye(manifold.dim)
    cov = manifold.covariance_from_intrinsic(p, intrinsic)
    np.testing.assert_allclose(manifold.covariance_to_intrinsic(p, cov), intrinsic, atol=1e-12)
    lam, vec = np.linalg.eigh(cov)
    u = vec * np.sqrt(np.clip(lam, 0, None))[:, None, :]  # columns u_j, S = sum u_j u_j^T
    moved_u = manifold.transport(p[:, None, :], q[:, None, :], np.swapaxes(u, -1, -2))
    eigen_form = np.swapaxes(moved_u, -1, -2) @ moved_u
    moved = manifold.transport_covariance(p, q, cov)
    np.testing.assert_allclose(moved, eigen_form, atol=1e-10)
    lam_min, leak = manifold.tangent_spd_error(q, moved)
    assert np.all(lam_min > 0) and np.max(leak) < 1e-12
    # The batched weighted sum agrees with the per-pair transport.
    weights = rng.standard_normal((7, 50))
    fast = manifold.weighted_transported_covariance(q[:7], p, cov, weights)
    slow = np.einsum(
        "qn,qnab->qab", weights, manifold.transport_covariance(p[None], q[:7, None], cov[None])
    )
    np.testing.assert_allclose(fast, slow, atol=1e-10)
    step, objective = manifold.weighted_log_sum(q[:7], p, weights)
    logs = manifold.log(q[:7, None], p[None])
    np.testing.assert_allclose(step, np.einsum("qn,qna->qa", weights, logs), atol=1e-10)
    np.testing.assert_allclose(
        objective,
        np.einsum("qn,qn->q", weights, manifold.dist(q[:7, None], p[None]) ** 2),
        atol=1e-9,
    )


def test_sphere_matches_table_8_1_closed_forms():
    s2 = Sphere(2, radius=0.7)
    rng = np.random.default_rng(4)
    mu_n, mu = s2.random_points(rng, 100), s2.random_points(rng, 100)
    r = s2.radius
    cos = np.sum(mu_n * mu, -1) / r**2
    np.testing.assert_allclose(s2.dist(mu_n, mu), r * np.arccos(cos), atol=1e-9)
    # Table 8.1 gradient of dist^2(mu_n, .) at mu (N = 1, alpha = 1).
    proj = mu[:, :, None] * mu[:, None, :] / r**2 - np.eye(3)
    grad_table = (
        2 * np.einsum("nab,nb->na", proj, mu_n) * (np.arccos(cos) / np.sqrt(1 - cos**2))[:, None]
    )
    np.testing.assert_allclose(s2.grad_sq_dist(mu, mu_n), grad_table, atol=1e-9)
    # Table 8.1 parallel transport.
    u = s2.random_tangent(rng, mu_n, 1.0)
    log_nm, log_mn = s2.log(mu_n, mu), s2.log(mu, mu_n)
    table = u - (np.sum(log_nm * u, -1) / s2.dist(mu_n, mu) ** 2)[:, None] * (log_nm + log_mn)
    np.testing.assert_allclose(s2.transport(mu_n, mu, u), table, atol=1e-9)
    # Table 8.1 retraction.
    v = s2.random_tangent(rng, mu, 0.3)
    np.testing.assert_allclose(
        s2.retract(mu, v), r * (mu + v) / np.linalg.norm(mu + v, axis=-1, keepdims=True)
    )


@pytest.mark.parametrize("manifold", [Sphere(2), Sphere(3, 2.0, [1, 0, 0, 1]), Sphere(1)], ids=_ids)
def test_sphere_cut_locus_is_defined(manifold):
    rng = np.random.default_rng(5)
    p = manifold.random_points(rng, 20)
    antipode = 2 * manifold.center - p
    v = manifold.log(p, antipode)
    assert np.all(np.isfinite(v))
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), np.pi * manifold.radius, rtol=1e-12)
    np.testing.assert_allclose(manifold.project_tangent(p, v), v, atol=1e-12)
    np.testing.assert_allclose(manifold.exp(p, v), antipode, atol=1e-12 * manifold.radius)
    np.testing.assert_allclose(manifold.dist(p, antipode), np.pi * manifold.radius, rtol=1e-12)
    # Deterministic: same answer twice, and transport along that geodesic keeps norms.
    np.testing.assert_array_equal(v, manifold.log(p, antipode))
    a = manifold.random_tangent(rng, p, 1.0)
    moved = manifold.transport(p, antipode, a)
    assert np.all(np.isfinite(moved))
    np.testing.assert_allclose(np.linalg.norm(moved, axis=-1), np.linalg.norm(a, axis=-1))
    np.testing.assert_allclose(manifold.project_tangent(antipode, moved), moved, atol=1e-12)
    # Nearly antipodal points stay finite and continuous in length.
    near = manifold.exp(antipode, manifold.random_tangent(rng, antipode, 1e-9))
    assert np.all(np.isfinite(manifold.log(p, near)))
    np.testing.assert_allclose(manifold.dist(p, near), np.pi * manifold.radius, atol=1e-8)


def test_quaternion_sign_identification_and_rotation_oracle():
    sq = UnitQuaternions()
    rng = np.random.default_rng(6)
    p, q = sq.random_points(rng, 300), sq.random_points(rng, 300)
    np.testing.assert_allclose(sq.dist(p, q), sq.dist(p, -q), atol=1e-15)
    np.testing.assert_allclose(sq.dist(p, -p), 0.0, atol=1e-15)
    np.testing.assert_allclose(sq.log(p, -p), 0.0, atol=1e-15)
    assert np.max(sq.dist(p, q)) <= np.pi / 2 + 1e-15
    # Rotation-matrix oracle: the relative rotation angle is twice the distance.
    rel = np.swapaxes(quaternion_to_matrix(p), -1, -2) @ quaternion_to_matrix(q)
    angle = np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    np.testing.assert_allclose(2 * sq.dist(p, q), angle, atol=1e-7)
    # Transport to -q is the sign-flipped transport to q; covariances do not care.
    a = sq.random_tangent(rng, p, 1.0)
    np.testing.assert_allclose(sq.transport(p, -q, a), -sq.transport(p, q, a), atol=1e-14)
    # Left-trivialised basis: Exp_q(q (0, w/2)) rotates q by w in the body frame.
    w = rng.standard_normal((300, 3)) * 0.5
    moved = sq.exp(p, sq.from_intrinsic(p, w / 2))
    np.testing.assert_allclose(moved, quaternion_multiply(p, quaternion_from_rotvec(w)), atol=1e-12)
    # Cut locus of RP^3 (p . q = 0): q is kept as given, the distance is pi/2, nothing is NaN.
    basis = sq.tangent_basis(p)
    orth = basis[..., 0]
    np.testing.assert_allclose(sq.dist(p, orth), np.pi / 2, atol=1e-12)
    np.testing.assert_allclose(sq.exp(p, sq.log(p, orth)), orth, atol=1e-12)


def test_cylinder_matches_cylindrical_coordinates():
    cyl = GeneralizedCylinder()
    rng = np.random.default_rng(7)
    a = np.column_stack([rng.uniform(0.5, 2, 100), rng.uniform(0, 1, 100), rng.uniform(-4, 4, 100)])
    b = np.column_stack([rng.uniform(0.5, 2, 100), rng.uniform(0, 1, 100), rng.uniform(-4, 4, 100)])
    pa, pb = cyl.from_cylindrical(a), cyl.from_cylindrical(b)
    dphi = np.angle(np.exp(1j * (b[:, 2] - a[:, 2])))
    expected = np.sqrt((b[:, 0] - a[:, 0]) ** 2 + (b[:, 1] - a[:, 1]) ** 2 + dphi**2)
    np.testing.assert_allclose(cyl.dist(pa, pb), expected, atol=1e-12)
    intrinsic_log = cyl.to_intrinsic(pa, cyl.log(pa, pb))
    np.testing.assert_allclose(
        intrinsic_log, np.column_stack([b[:, :2] - a[:, :2], dphi]), atol=1e-12
    )
    np.testing.assert_allclose(
        cyl.to_cylindrical(pa)[:, 2], np.angle(np.exp(1j * a[:, 2])), atol=1e-12
    )
    xyz = cyl.to_cartesian(pa)
    np.testing.assert_allclose(np.hypot(xyz[:, 0], xyz[:, 1]), np.abs(a[:, 0]), atol=1e-12)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="dim"):
        Sphere(0)
    with pytest.raises(ValueError, match="radius"):
        Sphere(2, radius=-1.0)
    with pytest.raises(ValueError, match="center"):
        Sphere(2, center=[0, 0])
    with pytest.raises(TypeError, match="factors"):
        ProductManifold([])
    s2 = Sphere(2, radius=2.0)
    with pytest.raises(ValueError, match=r"via.*\(\.\.\., 3\)"):
        s2.check_points(np.ones((4, 2)), "via")
    with pytest.raises(ValueError, match="lie on"):
        s2.check_points([[0.0, 0.0, 1.0]], "via")
    np.testing.assert_allclose(
        s2.check_points([[0.0, 0.0, 1.0]], "via", project=True), [[0, 0, 2.0]]
    )
    with pytest.raises(ValueError, match="NaN"):
        s2.check_points([[np.nan, 0.0, 2.0]])
    with pytest.raises(ValueError, match="centre"):
        s2.project([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"rzphi"):
        GeneralizedCylinder.from_cylindrical([1.0, 2.0])


def test_sphere_fast_covariance_sum_at_the_cut_locus():
    s2 = Sphere(2, radius=0.5, center=[0.0, 1.0, 0.0])
    rng = np.random.default_rng(8)
    p = s2.random_points(rng, 20)
    mu = np.stack([2 * s2.center - p[0], p[3]])  # first query antipodal to p[0]
    a = rng.standard_normal((20, 2, 2))
    cov = s2.covariance_from_intrinsic(p, a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(2))
    w = rng.random((2, 20))
    fast = s2.weighted_transported_covariance(mu, p, cov, w)
    slow = np.einsum("qn,qnab->qab", w, s2.transport_covariance(p[None], mu[:, None], cov[None]))
    assert np.all(np.isfinite(fast))
    np.testing.assert_allclose(fast, slow, atol=1e-12)
