"""GMM-based linear-parameter-varying dynamical system (LPV-DS, Figueroa and Billard, 2018).

The thesis's autonomous baseline (Table 9.1, Figure 9.1, section 9.1.1). The model is

``xdot = f(x) = sum_k gamma_k(x) A_k (x - x*)``,

with ``gamma_k(x)`` the posterior of component ``k`` of a Gaussian mixture fitted on the
demonstrated positions and ``x*`` the attractor. Global asymptotic stability comes from a
quadratic Lyapunov function ``V(x) = (x - x*)^T P (x - x*)``: the matrices are learned by the
semidefinite program

``min_A  sum_n ||xdot_n - f(x_n)||^2 + ridge sum_k ||A_k||_F^2``
``s.t.   A_k^T P + P A_k <= -2 margin P``  for every ``k``,

so that ``dV/dt = sum_k gamma_k e^T (A_k^T P + P A_k) e <= -2 margin V`` everywhere
(``e = x - x*``, ``gamma_k >= 0``, ``sum_k gamma_k = 1``): ``V`` decays at least like
``exp(-2 margin t)`` from any start, i.e. every rollout converges to ``x*``.

Decisions (the thesis only cites the authors' code):

* **Position only**, first order: ``xdot = f(x)``; velocities are the demonstrations'
  finite differences in real time (mm/s on LASA), so ``f`` acts on seconds.
* **Mixture**: this package's EM :class:`~spil.imitation.gmm.GaussianMixture` (k-means
  initialisation, seeded) on the positions, with a fixed number of components chosen by
  the caller. :func:`mixture_nll` is the held-out likelihood of that mixture, the
  criterion to choose ``K`` by leave-one-demonstration-out (BIC, which the authors' code
  offers beside their prior, assumes independent samples: on densely sampled
  demonstrations it keeps falling past 20 components). Figueroa and Billard's
  physically-consistent Bayesian non-parametric mixture (which also picks the number of
  components) is not reproduced.
* **Lyapunov matrix** ``P`` (``lyapunov="learned"``, default): the convex problem
  ``min_P mean_n relu(cos_n + cos_margin) + 1e-3 ||P - I||_F^2`` with
  ``cos_n = e_n^T P xdot_n / (||e_n|| ||xdot_n||)``, ``P >= p_min I`` and ``trace P = D``,
  i.e. the fraction of demonstrated velocities that point "uphill" of ``V``, in the spirit
  of the authors' P-QLF estimate but solved as an SDP instead of by non-convex local
  search; the small pull towards ``I`` picks one ``P`` among the many with zero loss.
  ``lyapunov="identity"`` uses ``P = I`` (the authors' O1 variant); an SPD array fixes ``P``.
* **Numerics**: positions and velocities are divided by one scalar (the RMS distance to
  the attractor) before solving, which leaves every ``A_k`` unchanged (the system is
  linear in ``x``) and keeps the SDP well scaled; the least-squares term is reduced
  through a QR factorisation, so the SDP's size does not grow with the data. The solver's
  tolerance can leave a constraint violated by round-off: each ``A_k`` is then shifted by
  ``-delta_k I`` with the smallest ``delta_k`` that restores ``A_k^T P + P A_k <= -2 margin
  P`` exactly, so the stability guarantee holds for the returned matrices, not only for
  the solver's.
* **Time alignment**: the system is autonomous; :meth:`LPVDS.predict` integrates it (RK4,
  step at most ``max_step`` seconds) from a start point (default: the demonstrations' mean
  start, the thesis's "initial point of the reference") and reads the state at the
  requested times in seconds, counted from the start. The benchmark compares it to the
  reference on the reference's own clock in seconds. LPV-DS has no covariance (C_cov N/A).

References
----------
N. Figueroa and A. Billard, "A physically-consistent Bayesian non-parametric mixture model
for dynamical system learning", Conference on Robot Learning (CoRL), PMLR 87, 2018.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int, check_positive
from spil._util.linalg import is_spd, symmetrize
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.data import Demonstrations
from spil.imitation.gmm import GaussianMixture

__all__ = ["LPVDS", "mixture_nll"]

_P_PULL = 1e-3  # weight of ||P - I||_F^2 in the Lyapunov-matrix problem


def _cvxpy():
    try:
        import cvxpy
    except ImportError:
        raise ImportError(
            "LPVDS solves semidefinite programs with cvxpy: pip install 'spil-robotics[lpvds]'"
        ) from None
    return cvxpy


_MIN_SPEED = 1e-6  # relative speed / distance below which a sample is ignored for P


@dataclass(eq=False, repr=False)
class LPVDS(BaseEstimator):
    """Stable GMM-based LPV dynamical system ``xdot = sum_k gamma_k(x) A_k (x - x*)``.

    Parameters
    ----------
    n_components : int
        Mixture components ``K``.
    attractor : array_like (D,), optional
        Target ``x*``; default the mean end point of the demonstrations.
    lyapunov : {"learned", "identity"} or array_like (D, D)
        How ``P`` of ``V = e^T P e`` is obtained (see the module docstring).
    margin : float
        Decay rate (1/s) imposed on the Lyapunov function: ``dV/dt <= -2 margin V``.
    cos_margin : float
        Angular margin of the learned ``P``: samples with ``cos_n > -cos_margin`` count as
        violations (0 <= cos_margin < 1).
    p_min : float
        Lower bound on the eigenvalues of the learned ``P`` (with ``trace P = D``).
    ridge : float
        Ridge weight on ``||A_k||_F^2`` (in the normalised units), which fixes the matrices
        of components that hardly any sample activates.
    max_points : int
        Samples used for fitting (uniform subsample of the stacked demonstrations).
    max_step : float
        Largest RK4 step (s) of :meth:`rollout` / :meth:`predict`.
    random_state : int
        Seed of the mixture's initialisation and of nothing else.
    solver : str
        cvxpy solver name (default ``"CLARABEL"``, an interior-point SDP solver).

    Attributes
    ----------
    A_ : ndarray (K, D, D)
    b_ : ndarray (K, D)
        ``-A_k x*``, so that ``f(x) = sum_k gamma_k (A_k x + b_k)``.
    P_ : ndarray (D, D)
    attractor_ : ndarray (D,)
    start_ : ndarray (D,)
        Mean start point of the demonstrations (default start of :meth:`predict`).
    weights_, means_, covariances_ : ndarray
        The mixture of the activations ``gamma_k``.
    train_rmse_ : float
        RMS velocity error ``sqrt(mean_n ||xdot_n - f(x_n)||^2)`` on the fitted samples.

    Examples
    --------
    >>> from spil.imitation.data import load_lasa
    >>> demos = load_lasa("CShape")
    >>> ds = LPVDS(n_components=4).fit(demos)                  # doctest: +SKIP
    >>> path = ds.predict(np.linspace(0.0, demos.duration, 200))   # (200, 2), mm
    """

    n_components: int = 5
    _: KW_ONLY
    attractor: ArrayLike | None = None
    lyapunov: str | ArrayLike = "learned"
    margin: float = 1e-3
    cos_margin: float = 0.0
    p_min: float = 1e-2
    ridge: float = 1e-6
    max_points: int = 1500
    max_step: float = 0.01
    random_state: int = 0
    solver: str = "CLARABEL"

    _fitted_attribute = "A_"

    # -- fitting ------------------------------------------------------------------------
    def fit(self, demos: Demonstrations) -> LPVDS:
        """Fit the mixture, ``P`` and the ``A_k`` to demonstrations (positions, real time).

        Parameters
        ----------
        demos : spil.imitation.data.Demonstrations
            Velocities are taken in the demonstrations' time unit (seconds on LASA).

        Returns
        -------
        self
        """
        if not isinstance(demos, Demonstrations):
            raise TypeError(
                f"demos must be an spil.imitation.data.Demonstrations, got {type(demos).__name__}"
            )
        ends = np.array([p[-1] for p in demos.positions])
        starts = np.array([p[0] for p in demos.positions])
        attractor = ends.mean(axis=0) if self.attractor is None else self.attractor
        self.fit_samples(
            np.concatenate(demos.positions),
            np.concatenate(demos.velocities),
            attractor=attractor,
        )
        self.start_ = starts.mean(axis=0)
        return self

    def fit_samples(
        self, positions: ArrayLike, velocities: ArrayLike, *, attractor: ArrayLike | None = None
    ) -> LPVDS:
        """Fit on position / velocity samples ``(N, D)`` (velocities per second).

        Parameters
        ----------
        positions, velocities : array_like, shape (N, D)
        attractor : array_like (D,), optional
            Overrides the constructor's ``attractor``; one of the two must be given.

        Returns
        -------
        self
        """
        x = as_float_array(positions, "positions", ndim=2)
        xdot = as_float_array(velocities, "velocities", shape=x.shape)
        n, dim = x.shape
        if dim < 1:
            raise ValueError(f"positions must have shape (N, D) with D >= 1, got {x.shape}")
        k = self._check_hyperparameters()
        if n < k + 1:
            raise ValueError(f"positions must have more than n_components = {k} rows, got {n}")
        target = attractor if attractor is not None else self.attractor
        if target is None:
            raise ValueError("give attractor (D,) to fit_samples or to the constructor")
        target = as_float_array(target, "attractor", shape=(dim,))
        if n > self.max_points:
            idx = np.unique(np.linspace(0, n - 1, self.max_points).round().astype(int))
            x, xdot = x[idx], xdot[idx]

        err = x - target
        scale = _scale(err)
        z, zdot = err / scale, xdot / scale
        gmm = _fit_mixture(z, k, self.random_state)
        self._set_mixture(gmm.weights_, gmm.means_, gmm.covariances_)
        gamma = self._activations(z)
        p = self._lyapunov_matrix(z, zdot, dim)
        a = self._solve_matrices(z, zdot, gamma, p)

        self.attractor_ = target
        self.scale_ = scale
        self.P_ = p
        self.A_ = a
        self._a_stack = np.swapaxes(a, 1, 2).transpose(1, 0, 2).reshape(dim, -1)
        self.b_ = -np.einsum("kij,j->ki", a, target)
        self.start_ = x[0]
        resid = xdot - self.velocity(x)
        self.train_rmse_ = float(np.sqrt(np.mean(np.sum(resid**2, axis=1))))
        return self

    def _set_mixture(self, weights, means, covs) -> None:
        # mixture stored in the normalised units z = (x - x*) / scale
        self.weights_ = np.asarray(weights)
        self._means_z = np.asarray(means)
        self._covs_z = np.asarray(covs)
        chol = np.linalg.cholesky(self._covs_z)
        prec_chol = np.linalg.inv(chol)  # L_k^{-1}, (K, D, D)
        k, dim = self._means_z.shape
        self._white_map = np.swapaxes(prec_chol, 1, 2).transpose(1, 0, 2).reshape(dim, k * dim)
        self._white_means = np.einsum("kij,kj->ki", prec_chol, self._means_z)
        self._log_norm = np.log(self.weights_) - np.sum(
            np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1
        )

    def _activations(self, z: np.ndarray) -> np.ndarray:
        """Posterior ``gamma (M, K)`` of the mixture at normalised points ``z (M, D)``."""
        # whitened differences L_k^{-1} (z - m_k) = z L_k^{-T} - m_k L_k^{-T}, (M, K, D)
        white = (z @ self._white_map).reshape(len(z), *self._white_means.shape)
        white -= self._white_means
        logp = self._log_norm - 0.5 * np.einsum("mkd,mkd->mk", white, white)
        logp -= logp.max(axis=1, keepdims=True)
        g = np.exp(logp)
        return g / g.sum(axis=1, keepdims=True)

    def _lyapunov_matrix(self, z: np.ndarray, zdot: np.ndarray, dim: int) -> np.ndarray:
        if isinstance(self.lyapunov, str):
            if self.lyapunov == "identity":
                return np.eye(dim)
            if self.lyapunov != "learned":
                raise ValueError(
                    f"lyapunov must be 'learned', 'identity' or an SPD (D, D) array, got "
                    f"{self.lyapunov!r}"
                )
        else:
            p = as_float_array(self.lyapunov, "lyapunov", shape=(dim, dim))
            if not is_spd(p[None]):
                raise ValueError("lyapunov must be symmetric positive definite")
            return symmetrize(p)
        cp = _cvxpy()

        dist = np.linalg.norm(z, axis=1)
        speed = np.linalg.norm(zdot, axis=1)
        keep = (dist > _MIN_SPEED * dist.max()) & (speed > _MIN_SPEED * speed.max())
        if not np.any(keep):
            return np.eye(dim)
        u = z[keep] / dist[keep, None]
        v = zdot[keep] / speed[keep, None]
        # cos_n = u_n^T P v_n = <P, sym(v_n u_n^T)>: linear in P
        outer = 0.5 * (u[:, :, None] * v[:, None, :] + v[:, :, None] * u[:, None, :])
        var = cp.Variable((dim, dim), symmetric=True)
        cos = outer.reshape(len(u), -1) @ cp.vec(var, order="C")
        objective = cp.sum(cp.pos(cos + self.cos_margin)) / len(u)
        objective += _P_PULL * cp.sum_squares(var - np.eye(dim))
        constraints = [var >> self.p_min * np.eye(dim), cp.trace(var) == dim]
        self._solve(cp.Problem(cp.Minimize(objective), constraints), "Lyapunov matrix P")
        p = symmetrize(np.asarray(var.value))
        w, vecs = np.linalg.eigh(p)
        return (vecs * np.maximum(w, self.p_min)) @ vecs.T

    def _solve_matrices(self, z, zdot, gamma, p) -> np.ndarray:
        cp = _cvxpy()

        n, dim = z.shape
        k = gamma.shape[1]
        feats = (gamma[:, :, None] * z[:, None, :]).reshape(n, k * dim)  # (N, K D)
        # ||zdot - feats W^T||^2 = ||R W^T - Q^T zdot||^2 + const (reduced QR)
        q, r = np.linalg.qr(np.vstack([feats, np.sqrt(self.ridge) * np.eye(k * dim)]))
        rhs = q.T @ np.vstack([zdot, np.zeros((k * dim, dim))])
        w = cp.Variable((dim, k * dim))
        objective = cp.sum_squares(r @ w.T - rhs)
        # solve with a slightly larger margin so round-off rarely needs the final shift
        rate = 2.0 * self.margin * (1.0 + 1e-3) + 1e-9
        constraints = []
        for j in range(k):
            a = w[:, j * dim : (j + 1) * dim]
            lyap = a.T @ p + p @ a
            constraints.append(0.5 * (lyap + lyap.T) << -rate * p)
        self._solve(cp.Problem(cp.Minimize(objective), constraints), "matrices A_k")
        mats = np.asarray(w.value).reshape(dim, k, dim).transpose(1, 0, 2).copy()
        return _enforce_decay(mats, p, self.margin)

    def _solve(self, problem, what: str) -> None:
        try:
            problem.solve(solver=self.solver)
        except Exception as exc:  # cvxpy raises SolverError and friends
            raise RuntimeError(f"LPVDS: the {what} problem failed in {self.solver}: {exc}") from exc
        if problem.status not in ("optimal", "optimal_inaccurate"):
            raise RuntimeError(f"LPVDS: the {what} problem ended with status {problem.status!r}")

    # -- evaluation ---------------------------------------------------------------------
    def velocity(self, x: ArrayLike) -> np.ndarray:
        """``f(x)``, shape ``(M, D)`` for ``x`` of shape ``(M, D)`` (or ``(D,)`` -> ``(D,)``)."""
        check_is_fitted(self)
        dim = self.attractor_.shape[0]
        arr = as_float_array(x, "x", ndim=(1, 2))
        single = arr.ndim == 1
        arr = arr.reshape(-1, dim) if single else arr
        if arr.shape[1] != dim:
            raise ValueError(f"x must have shape (M, {dim}), got {arr.shape}")
        out = self._velocity(arr)
        return out[0] if single else out

    def _velocity(self, x: np.ndarray) -> np.ndarray:
        err = x - self.attractor_
        gamma = self._activations(err / self.scale_)
        k, dim = self.A_.shape[:2]
        per_component = (err @ self._a_stack).reshape(len(err), k, dim)  # A_k e, (M, K, D)
        return np.einsum("mk,mkd->md", gamma, per_component)

    def lyapunov_derivative(self, x: ArrayLike) -> np.ndarray:
        """``dV/dt = 2 (x - x*)^T P f(x)`` along the flow, shape ``(M,)`` for ``x (M, D)``.

        The constraint of the module docstring makes it at most ``-2 margin V(x)`` at every
        ``x``; checking that on a grid is the test of global asymptotic stability.
        """
        check_is_fitted(self)
        arr = as_float_array(x, "x", ndim=2)
        err = arr - self.attractor_
        return 2.0 * np.einsum("mi,ij,mj->m", err, self.P_, self.velocity(arr))

    def lyapunov_value(self, x: ArrayLike) -> np.ndarray:
        """``V(x) = (x - x*)^T P (x - x*)``, shape ``(M,)``."""
        check_is_fitted(self)
        err = as_float_array(x, "x", ndim=2) - self.attractor_
        return np.einsum("mi,ij,mj->m", err, self.P_, err)

    def rollout(self, starts: ArrayLike, times: ArrayLike) -> np.ndarray:
        """Integrate from ``starts (M, D)`` and return the states at ``times``, ``(M, T, D)``.

        ``times`` (s) are non-decreasing and counted from the start (``times[0] >= 0``);
        RK4 with steps of at most ``max_step`` seconds.
        """
        check_is_fitted(self)
        dim = self.attractor_.shape[0]
        x = as_float_array(starts, "starts", ndim=2)
        if x.shape[1] != dim:
            raise ValueError(f"starts must have shape (M, {dim}), got {x.shape}")
        t = as_float_array(times, "times", ndim=1)
        if t.size and (t[0] < 0 or np.any(np.diff(t) < 0)):
            raise ValueError("times must be non-decreasing and >= 0 (seconds from the start)")
        out = np.empty((x.shape[0], t.size, dim))
        now = 0.0
        x = x.copy()
        for i, target in enumerate(t):
            span = target - now
            if span > 0:
                n_sub = int(np.ceil(span / self.max_step))
                h = span / n_sub
                for _ in range(n_sub):
                    k1 = self._velocity(x)
                    k2 = self._velocity(x + 0.5 * h * k1)
                    k3 = self._velocity(x + 0.5 * h * k2)
                    k4 = self._velocity(x + h * k3)
                    x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                now = target
            out[:, i] = x
        return out

    def predict(self, times: ArrayLike, start: ArrayLike | None = None) -> np.ndarray:
        """Positions ``(T, D)`` at ``times`` (s from the start) from ``start`` (default
        :attr:`start_`, the demonstrations' mean start)."""
        check_is_fitted(self)
        x0 = self.start_ if start is None else start
        x0 = as_float_array(x0, "start", shape=self.attractor_.shape)
        return self.rollout(x0[None], times)[0]

    # -- checks -------------------------------------------------------------------------
    def _check_hyperparameters(self) -> int:
        k = check_int(self.n_components, "n_components", 1)
        check_positive(self.margin, "margin")
        check_positive(self.p_min, "p_min")
        check_positive(self.ridge, "ridge", allow_zero=True)
        check_positive(self.max_step, "max_step")
        check_int(self.max_points, "max_points", 2)
        cos_margin = check_positive(self.cos_margin, "cos_margin", allow_zero=True)
        if cos_margin >= 1:
            raise ValueError(f"cos_margin must be in [0, 1), got {self.cos_margin!r}")
        return k


def _scale(err: np.ndarray) -> float:
    """The RMS distance to the attractor, the one scalar positions are divided by."""
    scale = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    if not scale > 0:
        raise ValueError("positions all coincide with the attractor; nothing to learn")
    return scale


def _fit_mixture(z: np.ndarray, k: int, random_state: int) -> GaussianMixture:
    """The activation mixture of :meth:`LPVDS.fit_samples` on normalised positions ``z``."""
    return GaussianMixture(
        k, reg_covar=1e-6, init_params="kmeans", random_state=random_state, n_init=1
    ).fit(z)


def mixture_nll(
    train: Demonstrations, held_out: ArrayLike, n_components: int, *, random_state: int = 0
) -> float:
    """Mean negative log-likelihood of held-out positions under the activation mixture.

    The mixture is the one :meth:`LPVDS.fit` would fit to ``train`` with ``n_components``
    components (positions relative to the mean end point, divided by their RMS distance to
    it); ``held_out (T, D)`` is scored in the same normalised units (nats per sample; in
    millimetres it is this plus ``D log(scale)``, the same for every ``n_components``).
    All training positions are used (:meth:`LPVDS.fit_samples` subsamples beyond
    ``max_points``). Averaged over held-out demonstrations it chooses ``K`` by
    cross-validated likelihood (module docstring).
    """
    if not isinstance(train, Demonstrations):
        raise TypeError(f"train must be an spil.imitation.data.Demonstrations, got {type(train)}")
    k = check_int(n_components, "n_components", 1)
    x = np.concatenate(train.positions)
    held = as_float_array(held_out, "held_out", shape=(None, x.shape[1]))
    target = np.mean([p[-1] for p in train.positions], axis=0)
    scale = _scale(x - target)
    gmm = _fit_mixture((x - target) / scale, k, random_state)
    return -gmm.score((held - target) / scale)


def _enforce_decay(mats: np.ndarray, p: np.ndarray, margin: float) -> np.ndarray:
    """Shift each ``A_k`` by ``-delta_k I`` (smallest ``delta_k >= 0``) so that
    ``A_k^T P + P A_k + 2 margin P <= 0`` holds in floating point.

    With ``P = L L^T``, ``A^T P + P A + 2 m P - 2 delta P`` is congruent to
    ``L^{-1}(A^T P + P A)L^{-T} + 2 (m - delta) I``, so ``delta`` is half the largest
    eigenvalue of the congruent matrix plus ``margin`` (and a hair more for round-off).
    """
    chol = np.linalg.cholesky(p)
    lyap = np.swapaxes(mats, 1, 2) @ p + p @ mats
    tmp = np.linalg.solve(chol, lyap)
    cong = np.linalg.solve(chol, np.swapaxes(tmp, 1, 2))
    top = np.linalg.eigvalsh(symmetrize(cong))[:, -1]
    delta = 0.5 * (top + 2.0 * margin)
    delta = np.where(delta > 0, delta * (1 + 1e-9) + 1e-12 * (1.0 + np.abs(top)), 0.0)
    return mats - delta[:, None, None] * np.eye(p.shape[0])
