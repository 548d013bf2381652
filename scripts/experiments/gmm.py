"""EM speed of :class:`spil.imitation.gmm.GaussianMixture` against scikit-learn's, interleaved,
and the page faults of a fit.

Methods, all from the same start (one EM iteration from the k-means initialisation) and for
the same number of iterations (``tol = 0``), so the ratios are per EM iteration:

* ``spil``: ``GaussianMixture.fit`` (work buffers reused across iterations);
* ``allocating``: spil's E/M steps before the work buffers, allocating their temporaries at
  every iteration (kept below as the in-run peer; the same iterates bit for bit,
  ``max_param_diff_allocating = 0``);
* ``sklearn``: scikit-learn's ``GaussianMixture`` with the same weights, means and
  precisions to start from (when installed).

Timing: scikit-learn is imported before anything is timed and every method is run once
(warm-up), so all run in the same process state; then ``repeats`` rounds each run every
method once, in an order rotated from round to round. Reported per size: the median fit
time of each method and the median (and range) over rounds of the paired ratios
``sklearn / spil`` and ``allocating / spil``.

Page faults (``getrusage`` minor faults and system CPU time per fit): in this process after
the warm-up, and in a fresh interpreter that never imports scikit-learn -- the state in
which the allocator maps and unmaps every large temporary, so allocating steps fault.

Sizes: N = 2,800 (Sshape and WShape, 7 demonstrations x 200 points, rows ``[t, x, y]``) and
N = 14,000 (1,000 points per demonstration); K = 10.

The experiment is :func:`run` (a :class:`Config` -> a dict); the command line is
``scripts/benchmark_gmm.py``::

    python scripts/benchmark_gmm.py [--repeats 7] [--n-iter 50] [--json PATH]
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import _bench
import numpy as np

from spil._util.linalg import symmetrize
from spil.imitation import gmm as gmm_module
from spil.imitation.data import load_lasa
from spil.imitation.gmm import GaussianMixture

LOG_2PI = float(np.log(2.0 * np.pi))
POINTS_PER_DEMO = {2800: 200, 14000: 1000}
N_COMPONENTS = 10


# -------------------------------------------------------------- the allocating peer
def allocating_e_step(X, weights, means, chols):
    """spil's E-step before the work buffers (a fresh temporary for every array)."""
    XT = np.ascontiguousarray(X.T)
    d = means.shape[1]
    inv = np.tril(np.linalg.solve(chols, np.broadcast_to(np.eye(d), chols.shape)))
    z = inv @ (XT[None, :, :] - means[:, :, None])
    maha = np.einsum("kdn,kdn->kn", z, z)
    half_logdet = np.sum(np.log(np.diagonal(chols, axis1=1, axis2=2)), axis=1)
    log_prob = (np.log(weights) - half_logdet)[:, None] - 0.5 * (d * LOG_2PI + maha)
    top = np.max(log_prob, axis=0)
    log_norm = top + np.log(np.sum(np.exp(log_prob - top), axis=0))
    return log_norm, (log_prob - log_norm).T


def allocating_m_step(X, w, resp, reg_covar):
    """spil's M-step before the work buffers."""
    wr = np.ascontiguousarray((resp * w[:, None]).T)
    nk = wr.sum(axis=1) + gmm_module._EPS
    means = (wr @ X) / nk[:, None]
    k, d = means.shape
    XT = np.ascontiguousarray(X.T)
    covs = np.empty((k, d, d))
    for j in range(k):
        diff = XT - means[j][:, None]
        covs[j] = (diff * wr[j]) @ diff.T
    covs = symmetrize(covs / nk[:, None, None])
    covs[:, np.arange(d), np.arange(d)] += reg_covar
    return nk / nk.sum(), means, covs


def allocating_em(X, start, n_iter: int, reg_covar: float = 1e-6):
    """The EM loop of ``GaussianMixture._em`` with the allocating steps (unit weights)."""
    weights, means, covs = start
    # as GaussianMixture.fit takes an initialisation: weights renormalised, covariances symmetrised
    weights, covs = weights / weights.sum(), symmetrize(covs)
    w = np.ones(X.shape[0])
    chols = np.linalg.cholesky(covs)
    for _ in range(n_iter):
        _, log_resp = allocating_e_step(X, weights, means, chols)
        weights, means, covs = allocating_m_step(X, w, np.exp(log_resp), reg_covar)
        chols = np.linalg.cholesky(covs)
    return weights, means, covs


# ---------------------------------------------------------------------- the methods
def lasa_data(n_per_demo: int, shapes=("Sshape", "WShape")) -> np.ndarray:
    """``[t, x, y]`` rows of LASA letters side by side (2 x 7 x ``n_per_demo`` points)."""
    rows = [load_lasa(s, n_points=n_per_demo).stack() for s in shapes]
    return np.concatenate([r + [0.0, 200.0 * i, 0.0] for i, r in enumerate(rows)])


def methods(X: np.ndarray, n_iter: int, with_sklearn: bool = True) -> dict:
    """``name -> fit()`` returning ``(weights, means, covariances)``, all from one start."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gmm_module.ConvergenceWarning)
        start = GaussianMixture(N_COMPONENTS, random_state=0, max_iter=1).fit(X)
    params = (start.weights_, start.means_, start.covariances_)
    init = dict(zip(("weights_init", "means_init", "covariances_init"), params))

    def spil():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", gmm_module.ConvergenceWarning)
            g = GaussianMixture(N_COMPONENTS, tol=0.0, max_iter=n_iter, **init).fit(X)
        return g.weights_, g.means_, g.covariances_

    out = {"spil": spil, "allocating": lambda: allocating_em(X, params, n_iter)}
    if with_sklearn:
        from sklearn.mixture import GaussianMixture as Peer

        precisions = np.linalg.inv(start.covariances_)

        def sklearn():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                g = Peer(
                    N_COMPONENTS, tol=0.0, max_iter=n_iter, reg_covar=1e-6,
                    weights_init=start.weights_, means_init=start.means_,
                    precisions_init=precisions,
                ).fit(X)  # fmt: skip
            return g.weights_, g.means_, g.covariances_

        out["sklearn"] = sklearn
    return out


def _usage() -> tuple[int, float]:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_minflt, ru.ru_stime


def measured(fn) -> tuple[float, int, float]:
    """``(wall seconds, minor page faults, system CPU seconds)`` of one call."""
    faults, stime = _usage()
    start = time.perf_counter()
    fn()
    wall = time.perf_counter() - start
    faults2, stime2 = _usage()
    return wall, faults2 - faults, stime2 - stime


def _max_rel_diff(a, b) -> float:
    return max(float(np.abs(x - y).max() / np.abs(y).max()) for x, y in zip(a, b))


def interleaved(fits: dict, repeats: int) -> dict:
    """Warm every method, then ``repeats`` rounds in rotated order; medians and ratios."""
    names = list(fits)
    results = {name: fits[name]() for name in names}  # the warm-up run, also the iterates
    rounds: dict[str, list] = {name: [] for name in names}
    for r in range(repeats):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            rounds[name].append(measured(fits[name]))
    out: dict = {}
    for name in names:
        walls, faults, stimes = zip(*rounds[name])
        out[name] = {
            "fit_s": statistics.median(walls),
            "page_faults_per_fit": int(statistics.median(faults)),
            "system_s_per_fit": statistics.median(stimes),
        }
    spil_walls = [m[0] for m in rounds["spil"]]
    for name in names:
        if name == "spil":
            continue
        ratios = [m[0] / s for m, s in zip(rounds[name], spil_walls)]
        out[f"{name}_over_spil"] = {
            "median": statistics.median(ratios),
            "min": min(ratios),
            "max": max(ratios),
        }
        out[f"max_param_diff_{name}"] = _max_rel_diff(results["spil"], results[name])
    return out


def fresh_process_faults(n_points: int, n_iter: int) -> dict:
    """Page faults per fit of ``spil`` and ``allocating`` in a new interpreter that never
    imports scikit-learn (run by :func:`run` through a subprocess)."""
    X = lasa_data(POINTS_PER_DEMO[n_points])
    fits = methods(X, n_iter, with_sklearn=False)
    out = {}
    for name, fn in fits.items():
        fn()  # the first fit also pays for imports and numpy's caches
        _, faults, stime = measured(fn)
        out[name] = {"page_faults_per_fit": faults, "system_s_per_fit": stime}
    out["sklearn_imported"] = "sklearn" in sys.modules
    return out


def _fresh_process(n_points: int, n_iter: int) -> dict:
    code = (
        "import json, sys; import _bench; from experiments import gmm; "
        "print(json.dumps(gmm.fresh_process_faults(int(sys.argv[1]), int(sys.argv[2]))))"
    )
    env = os.environ.copy()  # the scripts folder first, as the command lines run
    scripts = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (scripts, env.get("PYTHONPATH", "")) if p)
    done = subprocess.run(
        [sys.executable, "-c", code, str(n_points), str(n_iter)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@dataclass(frozen=True)
class Config:
    """``repeats``: interleaved rounds; ``n_iter``: EM iterations per fit; ``sizes``: the
    numbers of points (2,800 and / or 14,000); ``fresh``: also count the page faults in a
    fresh interpreter."""

    repeats: int = 7
    n_iter: int = 50
    sizes: tuple[int, ...] = (2800, 14000)
    fresh: bool = True

    def __post_init__(self) -> None:
        _bench.check_counts(self, "repeats", "n_iter")
        bad = [s for s in self.sizes if s not in POINTS_PER_DEMO]
        if not self.sizes or bad:
            raise ValueError(f"sizes must be among {sorted(POINTS_PER_DEMO)}, got {self.sizes!r}")


def run(config: Config) -> dict:
    """``{"sizes": {N: {...}}, "settings": ...}`` for every size of ``config``."""
    try:
        import sklearn.mixture  # noqa: F401  (imported first: the same state for all)

        with_sklearn = True
    except ImportError:
        with_sklearn = False
    out: dict = {}
    for n in config.sizes:
        X = lasa_data(POINTS_PER_DEMO[n])
        row = interleaved(methods(X, config.n_iter, with_sklearn), config.repeats)
        row.update(n_points=int(X.shape[0]), dim=int(X.shape[1]), n_components=N_COMPONENTS)
        row["n_iter"] = config.n_iter
        if config.fresh:
            row["fresh_process"] = _fresh_process(n, config.n_iter)
        out[str(n)] = row
    notes = _bench.machine_notes()
    notes["timing"] = "interleaved rounds, median of paired ratios, time.perf_counter"
    return {"sizes": out, "repeats": config.repeats, "settings": notes}


def plot(result: dict, out) -> list:
    """No figure: the benchmark is a table of ratios."""
    return []


def report(result: dict) -> str:
    lines = []
    for n, row in result["sizes"].items():
        line = (
            f"N = {n}, K = {row['n_components']}, {row['n_iter']} iterations: spil "
            f"{1e3 * row['spil']['fit_s']:.1f} ms"
        )
        for peer in ("sklearn", "allocating"):
            if f"{peer}_over_spil" in row:
                r = row[f"{peer}_over_spil"]
                line += f", {peer}/spil {r['median']:.2f}x ({r['min']:.2f}-{r['max']:.2f})"
        line += f"; faults per fit spil {row['spil']['page_faults_per_fit']}"
        fresh = row.get("fresh_process")
        if fresh:
            line += (
                f", fresh process spil {fresh['spil']['page_faults_per_fit']} / allocating "
                f"{fresh['allocating']['page_faults_per_fit']}"
            )
        lines.append(line)
    return "\n".join(lines)
