"""EM speed of :class:`spil.imitation.gmm.GaussianMixture` against its previous E/M steps.

The previous steps (scipy's ``logsumexp``, one triangular solve per component, a Python
loop over the components' covariances) are kept below as the in-run peer. Both fits start
from the same k-means initialisation and run the same number of iterations (``tol = 0``),
so the ratio is per EM iteration; ``max_param_diff`` is the largest relative difference of
the fitted parameters (equal iterates up to rounding). scikit-learn's ``GaussianMixture``
from the same start is timed too when it is installed.

The experiment is :func:`run` (a :class:`Config` -> a dict); the command line is
``scripts/benchmark_gmm.py``::

    python scripts/benchmark_gmm.py [--repeats 5] [--n-iter 50] [--json PATH]
"""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass

import _bench
import numpy as np
from scipy.linalg import solve_triangular
from scipy.special import logsumexp

from spil._util.linalg import symmetrize
from spil.imitation import gmm as gmm_module
from spil.imitation.data import load_lasa
from spil.imitation.gmm import GaussianMixture

LOG_2PI = np.log(2.0 * np.pi)


def previous_e_step(X, weights, means, chols):
    """The E-step as it was: a triangular solve per component and scipy's logsumexp."""
    k, d = means.shape
    z = np.empty((k, X.shape[0], d))
    for j in range(k):
        z[j] = solve_triangular(chols[j], (X - means[j]).T, lower=True, check_finite=False).T
    half_logdet = np.sum(np.log(np.diagonal(chols, axis1=-2, axis2=-1)), axis=-1)
    maha = np.einsum("knd,knd->nk", z, z)
    log_prob = -0.5 * (d * LOG_2PI + maha) - half_logdet + np.log(weights)
    log_norm = logsumexp(log_prob, axis=1)
    return log_norm, log_prob - log_norm[:, None]


def previous_m_step(X, w, resp, reg_covar):
    """The M-step as it was: a Python loop over the components' covariances."""
    wr = resp * w[:, None]
    nk = wr.sum(axis=0) + gmm_module._EPS
    means = (wr.T @ X) / nk[:, None]
    k, d = means.shape
    covs = np.empty((k, d, d))
    for j in range(k):
        diff = X - means[j]
        covs[j] = (wr[:, j] * diff.T) @ diff / nk[j]
    covs = symmetrize(covs)
    covs[:, np.arange(d), np.arange(d)] += reg_covar
    return nk / nk.sum(), means, covs


@contextlib.contextmanager
def previous_steps():
    saved = gmm_module._e_step, gmm_module._m_step
    gmm_module._e_step, gmm_module._m_step = previous_e_step, previous_m_step
    try:
        yield
    finally:
        gmm_module._e_step, gmm_module._m_step = saved


def lasa_data(shapes=("Sshape", "WShape")) -> np.ndarray:
    """``[t, x, y]`` rows of LASA letters side by side (2 x 7 x 200 = 2800 points)."""
    rows = [load_lasa(s, n_points=200).stack() for s in shapes]
    return np.concatenate([r + [0.0, 200.0 * i, 0.0] for i, r in enumerate(rows)])


def em_timings(repeats: int, n_components: int = 10, n_iter: int = 50) -> dict:
    X = lasa_data()
    # one EM iteration from the k-means start: the common starting point of every fit
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gmm_module.ConvergenceWarning)
        start = GaussianMixture(n_components, random_state=0, max_iter=1).fit(X)
    init = {"weights_init": start.weights_, "means_init": start.means_}
    init["covariances_init"] = start.covariances_

    def fit():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", gmm_module.ConvergenceWarning)
            return GaussianMixture(n_components, tol=0.0, max_iter=n_iter, **init).fit(X)

    def fit_previous():
        with previous_steps():
            return fit()

    new, old = fit(), fit_previous()
    diff = max(
        float(np.abs(a - b).max() / np.abs(b).max())
        for a, b in (
            (new.weights_, old.weights_),
            (new.means_, old.means_),
            (new.covariances_, old.covariances_),
        )
    )
    out = {
        "n_points": int(X.shape[0]),
        "dim": int(X.shape[1]),
        "n_components": n_components,
        "n_iter": n_iter,
        "fit_s": _bench.median_time(fit, repeats),
        "previous_fit_s": _bench.median_time(fit_previous, repeats),
        "max_param_diff": diff,
    }
    out["speedup_vs_previous"] = out["previous_fit_s"] / out["fit_s"]
    try:
        from sklearn.mixture import GaussianMixture as Peer
    except ImportError:
        return out
    precisions = np.linalg.inv(start.covariances_)

    def fit_sklearn():
        return Peer(
            n_components, tol=0.0, max_iter=n_iter, reg_covar=1e-6,
            weights_init=start.weights_, means_init=start.means_, precisions_init=precisions,
        ).fit(X)  # fmt: skip

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out["sklearn_fit_s"] = _bench.median_time(fit_sklearn, repeats)
    out["speedup_vs_sklearn"] = out["sklearn_fit_s"] / out["fit_s"]
    return out


@dataclass(frozen=True)
class Config:
    """``repeats``: timing repeats (median); ``n_iter``: EM iterations per fit."""

    repeats: int = 5
    n_iter: int = 50

    def __post_init__(self) -> None:
        for name in ("repeats", "n_iter"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")


def run(config: Config) -> dict:
    """``{"em": ..., "settings": ...}``: the timings of :func:`em_timings`."""
    return {
        "em": em_timings(config.repeats, n_iter=config.n_iter),
        "settings": _bench.machine_notes(),
    }


def plot(result: dict, out) -> list:
    """No figure: the benchmark is a table of ratios."""
    return []


def report(result: dict) -> str:
    em = result["em"]
    return (
        f"EM, {em['n_iter']} iterations, N = {em['n_points']}, K = {em['n_components']}: "
        f"{1e3 * em['fit_s']:.1f} ms, previous steps {1e3 * em['previous_fit_s']:.1f} ms "
        f"({em['speedup_vs_previous']:.2f}x), max relative parameter difference "
        f"{em['max_param_diff']:.1e}"
        + (f", scikit-learn {em['speedup_vs_sklearn']:.2f}x" if "sklearn_fit_s" in em else "")
    )
