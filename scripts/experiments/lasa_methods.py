"""The methods of the LASA benchmark behind one interface (:class:`Method`).

A :class:`Fold` is what a method may see: the training demonstrations, their GMR (the
reference SP and KMP are fitted to, ``N_REF`` points, inputs in seconds) and, separately,
the held-out demonstration its prediction is scored on. Every method

* is fitted with :meth:`Method.fit` on ``fold.train`` (and ``fold.ref``) only;
* predicts the held-out demonstration at its normalised times ``z`` on the training clock
  (``t = z T``, ``T`` the training demonstrations' mean duration): :meth:`Method.predict`
  gives means ``(T, D)`` and covariances ``(T, D, D)`` (``None`` without a covariance);
* is conditioned on observed points ``(z_j, y_j)`` by :meth:`Method.condition`: hard
  via-points with each method's default covariance (SP: its own prediction at ``z_j``, so
  the mean passes through the point and the spread is kept; ProMP and KMP: ``1e-6`` of
  their own variance there, Gaussian conditioning / point insertion); LPV-DS restarts from
  the last observed point (an autonomous system conditions on its state), the DMP from the
  first (its start);
* has the hyperparameter :attr:`Method.axes` searched by :mod:`grid_search` on the inner
  folds, with :meth:`Method.inner_scores` (the mean held-out score of each candidate over
  the inner folds: the Gaussian NLL where there is a covariance).

ProMP's covariance regulariser and KMP's three parameters are scored through closed forms
that share the expensive part between candidates (one weight fit per basis count, one
eigendecomposition per kernel width), equal to the estimators' own predictions (tested).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from experiments.grid_search import Axis
from spil.imitation.baselines import KMP, LPVDS, ProMP
from spil.imitation.baselines._common import floor_covariances
from spil.imitation.baselines.lpvds import mixture_nll
from spil.imitation.data import Demonstration, Demonstrations
from spil.imitation.dmp import DMP
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.gmr import GaussianMixtureRegression, fit_gmr
from spil.imitation.kernels import GaussianKernel
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.scores import gaussian_nll, rmse
from spil.imitation.via_points import ViaPoint

N_STATES = 10  # GMM states of every GMR reference (the thesis's Table 9.1 setting)
N_REF = 100  # reference points SP and KMP are fitted on
NLL_TOL = 1e-3  # nats per step: inner scores closer than this are ties (grid_search)
RMSE_TOL = 1e-3  # mm
_FIT_ERRORS = (ValueError, RuntimeError, FloatingPointError, np.linalg.LinAlgError)


def _geometric(base: float, lo: int, hi: int, step: float = 2.0) -> tuple[float, ...]:
    return tuple(float(base * step**k) for k in range(lo, hi + 1))


def _decades(lo: int, hi: int, per_decade: int = 1) -> tuple[float, ...]:
    return tuple(
        float(10.0 ** (k / per_decade)) for k in range(lo * per_decade, hi * per_decade + 1)
    )


# ladders (1/s^2 for the kernel widths: SP's kappa and KMP's h act on seconds)
KAPPA = _geometric(1.5, -8, 12)  # 0.0059 ... 6144; index 8 is 1.5
BASIS = (1, 2, 3, 4, 5, 7, 10, 14, 20, 28, 40, 56, 80, 112, 160)
COMPONENTS = (1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 16, 20, 24, 28, 32, 40)


@dataclass(frozen=True)
class Fold:
    """Training demonstrations, their GMR and reference (inputs in seconds), and the
    held-out demonstration (``None`` for a fit on every demonstration)."""

    train: Demonstrations
    gmr: GaussianMixtureRegression
    ref: ReferenceTrajectory
    held: Demonstration | None = None
    cache: dict = field(default_factory=dict, compare=False, repr=False)  # shared fits

    @property
    def duration(self) -> float:
        """The training demonstrations' mean duration (s), the query clock's unit."""
        assert self.ref.duration is not None
        return float(self.ref.duration)


def make_fold(train: Demonstrations, held: Demonstration | None = None) -> Fold:
    """A :class:`Fold` of ``train`` (GMR with ``N_STATES`` states, ``N_REF`` points)."""
    gmr = fit_gmr(train, N_STATES)
    z = np.linspace(0.0, 1.0, N_REF)[:, None]
    return Fold(train, gmr, gmr.reference(z, duration=train.duration).in_seconds(), held)


def leave_one_out(demos: Demonstrations) -> list[Fold]:
    """One fold per demonstration of ``demos``, fitted on the others."""
    n = demos.n_demos
    return [make_fold(demos.select([i for i in range(n) if i != h]), demos[h]) for h in range(n)]


MahalanobisTerms = tuple[np.ndarray, np.ndarray, int]  # (log det, squared distance, D)


class Method:
    """A benchmarked method (module docstring). Subclasses set the class attributes."""

    name = ""
    label = ""
    color = "k"
    has_cov = True  # per-time Gaussian: NLL scores
    clock = True  # time-driven: the RMSE on the held-out clock is meaningful
    axes: tuple[Axis, ...] = ()
    fixed: dict = {}
    tol = NLL_TOL
    inner_score_name = "nll"

    def fit(self, params: dict, fold: Fold):
        raise NotImplementedError

    def predict(self, model, fold: Fold, z: np.ndarray):
        raise NotImplementedError

    def condition(self, model, fold: Fold, z_via, y_via, z_rest) -> tuple | None:
        """Means (and covariances or ``None``) at ``z_rest`` given ``y_via`` at ``z_via``;
        ``None`` if the method cannot condition."""
        return None

    def path(self, model, fold: Fold, z: np.ndarray) -> np.ndarray:
        """The predicted mean path for the time-free distances."""
        return self.predict(model, fold, z)[0]

    def finalize(self, params: dict, folds: list[Fold]) -> dict:
        """The chosen ``params`` plus what is fitted on the inner folds after the search."""
        return params

    def fold_score(self, params: dict, fold: Fold) -> float:
        """The inner held-out score of ``params`` on one fold (``inf`` if the fit fails)."""
        assert fold.held is not None
        z, y = fold.held.normalized_times, np.asarray(fold.held.positions)
        try:
            means, covs = self.predict(self.fit(params, fold), fold, z)
        except _FIT_ERRORS:
            return np.inf
        return float(np.mean(gaussian_nll(y, means, covs))) if self.has_cov else rmse(y, means)

    def inner_scores(self, candidates: list[dict], folds: list[Fold]) -> np.ndarray:
        """Inner held-out score of every candidate on every fold, ``(candidates, folds)``
        (lower is better)."""
        return np.array([[self.fold_score(c, f) for f in folds] for c in candidates])


class GMRReference(Method):
    """The training GMR itself: the per-time Gaussian SP and KMP are fitted to."""

    name, label, color = "gmr", "GMR reference", "#666666"

    def fit(self, params, fold):
        return fold.gmr

    def predict(self, model, fold, z):
        return model.predict(np.asarray(z)[:, None])


class InSeconds(Method):
    """A method fitted on the reference in seconds, queried at ``t = z T``."""

    def predict(self, model, fold, z):
        return model.predict((np.asarray(z) * fold.duration)[:, None])


class SP(InSeconds):
    """The structured-prediction estimator on the reference in seconds (thesis ch. 6-7)."""

    def fit(self, params, fold):
        return StructuredPredictionEstimator(**self.fixed, **params).fit(fold.ref)

    def condition(self, model, fold, z_via, y_via, z_rest):
        t_via = np.asarray(z_via) * fold.duration
        vps = [ViaPoint(t, position=y) for t, y in zip(t_via, y_via)]
        return InSeconds.predict(self, model.with_via_points(vps), fold, z_rest)

    def held_out_terms(self, params: dict, fold: Fold) -> MahalanobisTerms | None:
        """``(log det Sigma_t, r_t^T Sigma_t^{-1} r_t)`` on the fold's held-out demonstration,
        cached in the fold (SP-KL and its calibrated variant share the fits); ``None`` if
        the fit fails."""
        key = ("sp", tuple(sorted(self.fixed.items())), tuple(sorted(params.items())))
        if key not in fold.cache:
            assert fold.held is not None
            z, y = fold.held.normalized_times, np.asarray(fold.held.positions)
            try:
                means, covs = InSeconds.predict(self, SP.fit(self, params, fold), fold, z)
                fold.cache[key] = mahalanobis_terms(y, means, covs)
            except _FIT_ERRORS:
                fold.cache[key] = None
        return fold.cache[key]

    def fold_score(self, params, fold):
        terms = self.held_out_terms(params, fold)
        if terms is None:
            return np.inf
        return float(np.mean(nll_from_terms(*terms, 1.0)))


def mahalanobis_terms(y: np.ndarray, means: np.ndarray, covs: np.ndarray) -> MahalanobisTerms:
    """``(log det Sigma_t, r_t^T Sigma_t^{-1} r_t, D)`` per step, ``r_t = y_t - mu_t``."""
    chol = np.linalg.cholesky(covs)
    white = np.linalg.solve(chol, (y - means)[..., None])[..., 0]
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    return logdet, np.sum(white**2, axis=1), y.shape[1]


def nll_from_terms(logdet: np.ndarray, maha: np.ndarray, d: int, scale: float) -> np.ndarray:
    """Per-step NLL of ``N(mu_t, scale Sigma_t)`` from :func:`mahalanobis_terms`."""
    return 0.5 * (d * np.log(2.0 * np.pi) + logdet + d * np.log(scale) + maha / scale)


class SPKL(SP):
    name, label, color = "sp_kl", "SP-KL", "#1b9e77"
    fixed = {"mode": "kl"}
    axes = (
        Axis("kappa", KAPPA, (8, 13)),
        Axis("reg", _decades(-16, 1), (8, 10)),
        Axis("covariance", ("full", "approx"), categorical=True),
    )


class SPKLCalibrated(SPKL):
    """SP-KL whose predicted covariance is scaled by ``cov_scale``, the maximum-likelihood
    factor on the inner held-out demonstrations: ``N(mu, s Sigma)`` has the inner NLL
    ``0.5 (D log s + m / s) + const`` per step, minimal at ``s = mean(m) / D`` (``m`` the
    squared Mahalanobis distances pooled over the inner folds). A calibration of the
    predictive spread for a new demonstration, selected on the inner folds only; not in
    the thesis."""

    name, label, color = "sp_kl_cal", "SP-KL calibrated", "#66a61e"

    def _scale(self, params, folds) -> float:
        terms = [t for t in (self.held_out_terms(params, f) for f in folds) if t is not None]
        if len(terms) < len(folds):
            return np.nan
        return float(np.mean(np.concatenate([t[1] for t in terms]))) / terms[0][2]

    def inner_scores(self, candidates, folds):
        out = np.full((len(candidates), len(folds)), np.inf)
        for i, c in enumerate(candidates):
            s = self._scale(c, folds)
            if not (np.isfinite(s) and s > 0):
                continue
            for f, fold in enumerate(folds):
                terms = self.held_out_terms(c, fold)
                assert terms is not None  # a finite scale needs every fold's terms
                out[i, f] = np.mean(nll_from_terms(*terms, s))
        return out

    def finalize(self, params, folds):
        return {**params, "cov_scale": self._scale(params, folds)}

    def fit(self, params, fold):
        free = {k: v for k, v in params.items() if k != "cov_scale"}
        return super().fit(free, fold), params["cov_scale"]

    def predict(self, model, fold, z):
        est, s = model
        means, covs = super().predict(est, fold, z)
        return means, s * covs

    def condition(self, model, fold, z_via, y_via, z_rest):
        est, s = model
        means, covs = super().condition(est, fold, z_via, y_via, z_rest)
        return means, s * covs


class SPRKL(SP):
    name, label, color = "sp_rkl", "SP-RKL", "#7570b3"
    fixed = {"mode": "rkl"}
    axes = (Axis("kappa", KAPPA, (8, 13)), Axis("reg", _decades(-16, 1), (8, 10)))


class ProMPMethod(Method):
    """ProMP on the training demonstrations, read at the phase ``z``."""

    name, label, color = "promp", "ProMP", "#e6ab02"
    axes = (
        Axis("n_basis", BASIS, (6, 10)),
        Axis("cov_reg", _decades(-8, 3, 2), (8, 14)),
    )

    def fit(self, params, fold):
        return ProMP(**params).fit(fold.train)

    def predict(self, model, fold, z):
        return model.predict(np.asarray(z))

    def condition(self, model, fold, z_via, y_via, z_rest):
        return model.with_via_points(list(z_via), positions=y_via).predict(np.asarray(z_rest))

    def inner_scores(self, candidates, folds):
        """One weight fit per (basis count, fold); the covariance regulariser enters the
        per-time covariance as ``+ cov_reg * trace(Sigma_w) / n_w * ||phi(z)||^2 I``."""
        out = np.empty((len(candidates), len(folds)))
        by_basis = defaultdict(list)
        for i, c in enumerate(candidates):
            by_basis[c["n_basis"]].append(i)
        for n_basis, idx in by_basis.items():
            regs = np.array([candidates[i]["cov_reg"] for i in idx])
            for f, fold in enumerate(folds):
                assert fold.held is not None
                z, y = fold.held.normalized_times, np.asarray(fold.held.positions)
                key = ("promp", n_basis)
                if key not in fold.cache:
                    fold.cache[key] = ProMP(n_basis=n_basis, cov_reg=0.0).fit(fold.train)
                means, covs = promp_covariances(fold.cache[key], z, regs)
                out[idx, f] = [np.mean(gaussian_nll(y, means, c)) for c in covs]
        return out


def promp_covariances(model: ProMP, z: np.ndarray, cov_regs: np.ndarray):
    """Means ``(T, D)`` and covariances ``(R, T, D, D)`` of ``ProMP(cov_reg=r)`` for every
    ``r`` of ``cov_regs``, from one ``model`` fitted with ``cov_reg = 0``."""
    psi = model.basis(z)  # (T, K)
    d, k = model.n_dims_, psi.shape[1]
    means = psi @ model.weight_mean_.reshape(d, k).T
    w = model.weight_cov_.reshape(d, k, d, k)
    base = np.einsum("tk,dkel,tl->tde", psi, w, psi)
    scale = np.trace(model.weight_cov_) / (d * k)
    reg = scale if scale > 0 else 1.0
    extra = np.sum(psi**2, axis=1)[:, None, None] * np.eye(d)
    covs = np.stack([floor_covariances(base + r * reg * extra) for r in np.asarray(cov_regs)])
    return means, covs


class KMPMethod(InSeconds):
    """KMP on the reference in seconds (``time_scale = 1``: ``kernel_h`` in 1/s^2)."""

    name, label, color = "kmp", "KMP", "#1f78b4"
    fixed = {"time_scale": 1.0}
    axes = (
        Axis("kernel_h", KAPPA, (8, 12)),
        Axis("lambda1", _decades(-6, 8, 2), (6, 12)),
        Axis("lambda2", _geometric(6.0, -12, 16), (10, 14)),
    )

    def fit(self, params, fold):
        return KMP(**self.fixed, **params).fit(fold.ref)

    def condition(self, model, fold, z_via, y_via, z_rest):
        t_via = np.asarray(z_via) * fold.duration
        adapted = model.with_via_points(t_via[:, None], positions=y_via)
        return self.predict(adapted, fold, z_rest)

    def inner_scores(self, candidates, folds):
        """One eigendecomposition per (kernel width, fold) serves every ``lambda1`` and
        ``lambda2`` (:func:`kmp_spectral`)."""
        out = np.empty((len(candidates), len(folds)))
        by_h = defaultdict(list)
        for i, c in enumerate(candidates):
            by_h[c["kernel_h"]].append(i)
        for h, idx in by_h.items():
            lam1 = sorted({candidates[i]["lambda1"] for i in idx})
            lam2 = sorted({candidates[i]["lambda2"] for i in idx})
            for f, fold in enumerate(folds):
                assert fold.held is not None
                t = fold.held.normalized_times * fold.duration
                y = np.asarray(fold.held.positions)
                key = ("kmp", h)
                if key not in fold.cache:
                    fold.cache[key] = kmp_spectrum(fold.ref, h, t)
                means, covs = kmp_spectral(fold.cache[key], lam1, lam2)
                for i in idx:
                    m = means[lam1.index(candidates[i]["lambda1"])]
                    c = covs[lam2.index(candidates[i]["lambda2"])]
                    out[i, f] = np.mean(gaussian_nll(y, m, c))
        return out


def kmp_spectrum(ref: ReferenceTrajectory, h: float, t: np.ndarray) -> tuple:
    """What :func:`kmp_spectral` needs of one kernel width ``h`` and query times ``t``.

    With ``Sigma = L L^T`` block by block and ``L^{-1} K L^{-T} = U diag(w) U^T``,
    ``(K + lambda Sigma)^{-1} = L^{-T} U diag(1 / (w + lambda)) U^T L^{-1}`` for every
    ``lambda``. Returns ``(B, w, g, N)`` with ``B = k* L^{-T} U`` per query ``(Q, D, N D)``
    and ``g = U^T L^{-1} mu``.
    """
    x, mu, cov = ref.inputs, ref.means, ref.covariances
    n, d = mu.shape
    kernel = GaussianKernel(h)
    linv = np.linalg.inv(np.linalg.cholesky(cov))  # (N, D, D)
    gram = np.einsum("nm,nac,mbc->namb", kernel.matrix(x, x), linv, linv).reshape(n * d, n * d)
    w, u = np.linalg.eigh(0.5 * (gram + gram.T))
    g = u.T @ np.einsum("nab,nb->na", linv, mu).reshape(-1)
    cross = np.einsum("qm,mba->qamb", kernel.matrix(np.asarray(t)[:, None], x), linv)
    b = (cross.reshape(len(t) * d, n * d) @ u).reshape(len(t), d, n * d)
    return b, w, g, n


def kmp_spectral(spectrum: tuple, lambda1, lambda2) -> tuple[list, list]:
    """KMP means for every ``lambda1`` and covariances for every ``lambda2``: the mean
    ``k* (K + lambda1 Sigma)^{-1} mu`` and the covariance
    ``(N / lambda2) (k(t, t) - k* (K + lambda2 Sigma)^{-1} k*^T)`` of :class:`KMP`
    (``time_scale = 1``, no velocity), from :func:`kmp_spectrum`, without a factorisation
    per ``lambda``."""
    b, w, g, n = spectrum
    d = b.shape[1]
    means = [b @ (g / (w + lam)) for lam in lambda1]
    covs = [
        floor_covariances(
            (n / lam) * (np.eye(d) - np.einsum("qaj,qbj,j->qab", b, b, 1.0 / (w + lam)))
        )
        for lam in lambda2
    ]
    return means, covs


class LPVDSMethod(Method):
    """LPV-DS (P-QLF constraint), ``K`` by the mixture's held-out likelihood."""

    name, label, color = "lpvds", "LPV-DS", "#e31a1c"
    has_cov, clock = False, False
    axes = (Axis("n_components", COMPONENTS, (1, 5)),)
    inner_score_name = "mixture_nll"
    horizon = 4.0  # rollouts for the path last this many training durations
    path_steps = 800

    def fit(self, params, fold):
        return LPVDS(**params).fit(fold.train)

    def fold_score(self, params, fold):
        assert fold.held is not None
        return mixture_nll(fold.train, fold.held.positions, params["n_components"])

    def predict(self, model, fold, z):
        """The rollout from the training demonstrations' mean start, read at ``z T``."""
        return model.predict(np.asarray(z) * fold.duration), None

    def path(self, model, fold, z):
        times = np.linspace(0.0, self.horizon * fold.duration, self.path_steps + 1)
        return model.predict(times)

    def condition(self, model, fold, z_via, y_via, z_rest):
        """An autonomous system conditions on its state: restart from the last point."""
        t = (np.asarray(z_rest) - z_via[-1]) * fold.duration
        return model.predict(t, start=np.asarray(y_via)[-1]), None


def lyapunov_rate_on_grid(model: LPVDS, positions: np.ndarray, n: int = 41) -> float:
    """``max dV/dt / V`` over an ``n x n`` grid spanning twice the data's box around the
    attractor (points at the attractor left out): negative means V decreases everywhere."""
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    centre, half = 0.5 * (lo + hi), (hi - lo)
    axes = [np.linspace(c - s, c + s, n) for c, s in zip(centre, half)]
    grid = np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, positions.shape[1])
    value = model.lyapunov_value(grid)
    keep = value > 1e-12 * value.max()
    return float(np.max(model.lyapunov_derivative(grid[keep]) / value[keep]))


class DMPMethod(Method):
    """A DMP fitted on the training demonstrations' mean (on their normalised clock)."""

    name, label, color = "dmp", "DMP", "#a6761d"
    has_cov = False
    # the basis count and the ridge of the forcing weights: a large ridge is the limit of
    # no forcing at all (a spring-damper to the goal), which n_basis = 1 cannot reach
    axes = (Axis("n_basis", BASIS, (6, 10)), Axis("reg", _decades(-12, 6), (2, 4)))
    tol = RMSE_TOL
    inner_score_name = "rmse"
    grid_steps = 200

    def fit(self, params, fold):
        z = np.linspace(0.0, 1.0, max(fold.train.lengths))
        mean = np.mean(
            [
                np.column_stack([np.interp(z, zm, p[:, j]) for j in range(p.shape[1])])
                for zm, p in zip(fold.train.normalized_times, fold.train.positions)
            ],
            axis=0,
        )
        return DMP(**params).fit(z * fold.duration, mean)

    def _rollout(self, model, fold, z, start):
        """From rest (LASA demonstrations start almost at rest) at ``start`` (default the
        mean's), on a uniform grid of the training clock, read at ``z T``."""
        grid = np.linspace(0.0, 1.0, self.grid_steps + 1)
        out = model.rollout(
            n_steps=len(grid), dt=fold.duration / self.grid_steps, tau=fold.duration, start=start
        )
        pos = out.position
        return np.column_stack([np.interp(z, grid, pos[:, j]) for j in range(pos.shape[1])])

    def predict(self, model, fold, z):
        return self._rollout(model, fold, np.asarray(z), None), None

    def condition(self, model, fold, z_via, y_via, z_rest):
        """A DMP takes a start point: restart from the first observed point."""
        return self._rollout(model, fold, np.asarray(z_rest), np.asarray(y_via)[0]), None


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        SPKL(),
        SPKLCalibrated(),
        SPRKL(),
        ProMPMethod(),
        KMPMethod(),
        LPVDSMethod(),
        DMPMethod(),
        GMRReference(),
    )
}
