"""Every LASA shape, every method, scored on the demonstration it was not fitted on.

Protocol (written to the JSON's ``protocol``):

* **Data.** Each LASA shape's 7 demonstrations resampled to ``N_DEMO_POINTS`` samples
  (positions in mm, time in s).
* **Outer leave-one-demonstration-out.** For each held-out demonstration ``h`` (the first
  ``folds`` of the 7) every method sees the other 6 only; every score is on ``h``. The fit
  receives a fold without the held-out demonstration; the prediction receives its
  normalised times (the query clock: ``t = z T`` with ``T`` the training demonstrations'
  mean duration) and, for the conditional scores, only the two observed points.
* **Nested selection.** The hyperparameters of fold ``h`` are chosen by an inner
  leave-one-out over its 6 training demonstrations (:func:`select_all`), by the inner mean
  held-out Gaussian NLL (LPV-DS: the mixture's held-out NLL, i.e. ``K`` by cross-validated
  likelihood; DMP, which has no covariance: the held-out RMSE), on grids that widen until
  the choice is interior (:mod:`grid_search`; an *edge hit* is a choice at the end of a
  ladder).
* **Scores** (:mod:`spil.imitation.scores`). ``nll``: held-out negative log-likelihood
  under the predicted per-time Gaussian, mean per time step, nats, positions in mm (SP,
  ProMP, KMP, GMR). ``rmse``: on the same clock, mm (time-driven methods). ``dtw`` and
  ``frechet``: between the predicted mean path and the held-out demonstration, both resampled
  to ``N_PATH`` points equally spaced in arc length (time-free, fair to the autonomous
  LPV-DS, whose path is a rollout of ``LPVDSMethod.horizon`` training durations); ``dtw`` is
  dtaidistance's (square root of the summed squared distances along the warping path),
  ``frechet`` the discrete Frechet distance, both mm. ``cond_nll`` / ``cond_rmse``: given
  the held-out demonstration's first point and its point at ``VIA_AT`` of its duration,
  the prediction of the rest (:meth:`lasa_methods.Method.condition`), scored on the
  remaining samples.
* **Statistics** (:mod:`stats`). Per shape: the mean over folds with a bootstrap interval,
  and against SP-KL a paired bootstrap interval of the ratio (win / loss / tie). Across
  shapes: the median ratio to SP-KL with a bootstrap interval and the Wilcoxon
  signed-rank p-value.
* **In-sample** (secondary, thesis 9.1.1): ``C_m`` / ``C_cov`` against the GMR reference
  of all 7 demonstrations, the reference SP and KMP are fitted to, with each method fitted
  on all 7 at the fold-median of its selected hyperparameters.

The experiment is :func:`run` (a :class:`Config` -> a dict) and :func:`plot`; the command
line is ``scripts/benchmark_lasa.py``.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from experiments import stats
from experiments.grid_search import Selection, search
from experiments.lasa_methods import (
    METHODS,
    N_REF,
    N_STATES,
    Fold,
    Method,
    leave_one_out,
    lyapunov_rate_on_grid,
    make_fold,
)
from spil.imitation.data import Demonstrations, lasa_names, load_lasa
from spil.imitation.metrics import covariance_error, mean_error
from spil.imitation.scores import arc_length_resample, discrete_frechet, gaussian_nll, rmse

N_DEMO_POINTS = 100
N_PATH = 200
VIA_AT = 0.4
REFERENCE = "sp_kl"
TABLE_9_1_SHAPES = ("NShape", "Sshape", "WShape", "PShape")
# score -> how it compares with the reference (stats.ratio) and its unit
SCORES = {
    "nll": ("log", "nats/step"),
    "rmse": ("ratio", "mm"),
    "dtw": ("ratio", "mm"),
    "frechet": ("ratio", "mm"),
    "cond_nll": ("log", "nats/step"),
    "cond_rmse": ("ratio", "mm"),
}
FIGURE_SHAPES = ("CShape", "GShape", "Multi_Models_1", "Snake", "Sine", "heee")


# -- selection ---------------------------------------------------------------------------
def select_all(methods: list[Method], train: Demonstrations) -> dict[str, Selection]:
    """Every method's nested selection on ``train`` alone (inner leave-one-out)."""
    inner = leave_one_out(train)
    out = {}
    for m in methods:
        sel = search(lambda cands, m=m: m.inner_scores(cands, inner), m.axes, m.tol)
        sel.params = m.finalize(sel.params, inner)
        out[m.name] = sel
    return out


def select_params(name: str, demos: Demonstrations) -> dict:
    """The protocol's choice for method ``name`` on ``demos`` (leave-one-out over them),
    with the method's fixed settings."""
    method = METHODS[name]
    return {**method.fixed, **select_all([method], demos)[name].params}


def fit_method(name: str, params: dict, demos: Demonstrations, ref=None):
    """Method ``name`` fitted on ``demos`` with ``params`` (fixed settings included or not);
    SP and KMP on ``ref`` (inputs in seconds) if given, else on the demonstrations' GMR
    reference (``N_STATES`` states, ``N_REF`` points)."""
    method = METHODS[name]
    free = {k: v for k, v in params.items() if k not in method.fixed}
    fold = make_fold(demos)
    if ref is not None:
        fold = replace(fold, ref=ref)
    return method.fit(free, fold)


# -- scores of one outer fold -------------------------------------------------------------
def _path_distances(path: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    from dtaidistance import dtw_ndim

    p, q = arc_length_resample(path, N_PATH), arc_length_resample(y, N_PATH)
    return float(dtw_ndim.distance(p, q, use_c=True)), discrete_frechet(p, q)


def via_index(n_samples: int) -> int:
    """The sample at ``VIA_AT`` of a demonstration's duration."""
    return int(round(VIA_AT * (n_samples - 1)))


def evaluate(method: Method, model, fold: Fold, held) -> tuple[dict, dict]:
    """Scores of a fitted ``model`` on the held-out demonstration, and its curves."""
    z, y = held.normalized_times, np.asarray(held.positions)
    out: dict = dict.fromkeys(SCORES)
    curves: dict = {}
    if method.clock or method.has_cov:
        means, covs = method.predict(model, fold, z)
        curves["mean"], curves["covs"] = means, covs
        if covs is not None:
            out["nll"] = float(np.mean(gaussian_nll(y, means, covs)))
        if method.clock:
            out["rmse"] = rmse(y, means)
    path = method.path(model, fold, z)
    curves["path"] = path
    out["dtw"], out["frechet"] = _path_distances(path, y)
    iv = via_index(len(z))
    z_via, y_via, rest = z[[0, iv]], y[[0, iv]], slice(iv + 1, None)
    cond = method.condition(model, fold, z_via, y_via, z[rest])
    if cond is not None:
        cm, cc = cond
        curves["cond_mean"], curves["cond_covs"] = cm, cc
        out["cond_rmse"] = rmse(y[rest], cm)
        if cc is not None:
            out["cond_nll"] = float(np.mean(gaussian_nll(y[rest], cm, cc)))
    return out, curves


# -- one shape ----------------------------------------------------------------------------
def outer_folds(demos: Demonstrations, n_folds: int):
    """``(h, training demonstrations, held-out demonstration)`` for the first ``n_folds``."""
    for h in range(n_folds):
        yield h, demos.select([i for i in range(demos.n_demos) if i != h]), demos[h]


def run_shape(shape: str, n_folds: int, names: tuple[str, ...]) -> dict:
    """Every method on one shape: per-fold scores, selections, in-sample fidelity."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    methods = [METHODS[n] for n in names]
    demos = load_lasa(shape, n_points=N_DEMO_POINTS)
    folds = {
        m.name: {"scores": [], "selected": [], "edge": [], "tie": [], "extra": []} for m in methods
    }
    figure: dict = {"demos": demos, "curves": {}}
    for h, train, held in outer_folds(demos, n_folds):
        chosen = select_all(methods, train)
        fold = make_fold(train)  # the fit never sees the held-out demonstration
        for m in methods:
            sel = chosen[m.name]
            model = m.fit(sel.params, fold)
            scores, curves = evaluate(m, model, fold, held)
            rec = folds[m.name]
            rec["scores"].append(scores)
            rec["selected"].append(sel.params)
            rec["edge"].append(sel.edge)
            rec["tie"].append(sel.tie_decided)
            rec["extra"].append(_extra(m, model, train))
            if h == 0:
                figure["curves"][m.name] = curves
        if h == 0:
            figure["held"] = 0
    in_sample, figure["in_sample"] = _in_sample(methods, demos, folds)
    rows = {m.name: _row(m, folds[m.name]) for m in methods}
    return {
        "rows": rows,
        "in_sample": in_sample,
        "figure": figure,
        "cpu_s": time.process_time() - cpu0,
        "wall_s": time.perf_counter() - wall0,
    }


def _extra(method: Method, model, train: Demonstrations) -> dict:
    """LPV-DS: the largest ``dV/dt / V`` on a grid (negative: stable everywhere)."""
    if method.name != "lpvds":
        return {}
    rate = lyapunov_rate_on_grid(model, np.concatenate(train.positions))
    return {"lyapunov_rate_max": rate, "stable_on_grid": bool(rate < 0)}


def _row(method: Method, rec: dict) -> dict:
    per_fold = {s: [f[s] for f in rec["scores"]] for s in SCORES}
    row: dict = {}
    for s in SCORES:
        vals = per_fold[s]
        row[s] = None if vals[0] is None else float(np.mean(vals))
    ci: dict = {
        s: (None if per_fold[s][0] is None else stats.fold_mean_ci(per_fold[s])) for s in SCORES
    }
    ci["folds"] = per_fold
    row["ci95"] = ci
    row["selected"] = {
        "folds": rec["selected"],
        "edge_axes": rec["edge"],
        "tie_decided": rec["tie"],
        "inner_score": method.inner_score_name,
    }
    if any(rec["extra"]):
        row["selected"]["lpvds_stability"] = rec["extra"]
    row["edge_hit"] = any(bool(e) for e in rec["edge"])
    return row


def consensus(method: Method, selections: list[dict]) -> dict:
    """Per axis the fold-median rung (categorical axes: the most frequent value; values
    fitted after the search, e.g. a covariance scale: their median)."""
    out = {}
    for a in method.axes:
        values = [s[a.name] for s in selections]
        if a.categorical:
            out[a.name] = max(a.ladder, key=values.count)
        else:
            ranks = sorted(a.ladder.index(v) for v in values)
            out[a.name] = a.ladder[ranks[(len(ranks) - 1) // 2]]
    for key in set(selections[0]) - set(out):  # fitted after the search: the median
        out[key] = float(np.median([s[key] for s in selections]))
    return out


def _in_sample(methods: list[Method], demos: Demonstrations, folds: dict) -> tuple[dict, dict]:
    """Thesis 9.1.1 against the reference of all demonstrations (SP and KMP's target)."""
    fold = make_fold(demos)
    ref = fold.ref
    z = ref.inputs[:, 0] / fold.duration
    table, curves = {}, {}
    for m in methods:
        if m.name == "gmr":
            continue
        params = consensus(m, folds[m.name]["selected"])
        model = m.fit(params, fold)
        if m.name == "lpvds":  # from the reference's initial point (thesis 9.1.1)
            means, covs = model.predict(z * fold.duration, start=ref.means[0]), None
        else:
            means, covs = m.predict(model, fold, z)
        table[m.name] = {
            "C_m": mean_error(means, ref.means),
            "C_cov": None if covs is None else covariance_error(covs, ref.covariances),
            "params": {**m.fixed, **params},
        }
        curves[m.name] = (means, covs)
    return table, {"reference": ref, "curves": curves, "demos": demos}


# -- across shapes ------------------------------------------------------------------------
def compare(shapes: dict) -> dict:
    """Per shape the paired comparison with SP-KL (into each row's ``ci95["vs_sp_kl"]``),
    and across shapes the aggregate of every method and score."""
    names = list(next(iter(shapes.values())))
    aggregate = {}
    for name in names:
        if name == REFERENCE:
            continue
        per_score = {}
        for score, (kind, _) in SCORES.items():
            if any(
                rows[name][score] is None or rows[REFERENCE][score] is None
                for rows in shapes.values()
            ):
                continue
            ratios, outcomes = [], []
            for rows in shapes.values():
                mine = rows[name]["ci95"]["folds"][score]
                ref = rows[REFERENCE]["ci95"]["folds"][score]
                cmp = stats.compare_folds(mine, ref, kind)
                rows[name]["ci95"].setdefault("vs_sp_kl", {})[score] = cmp
                ratios.append(cmp["log_ratio"])
                outcomes.append(cmp["outcome"])
            agg = stats.across_units(ratios, outcomes)
            agg["median"] = float(np.median([rows[name][score] for rows in shapes.values()]))
            per_score[score] = agg
        nll = per_score.get("nll", {})
        aggregate[name] = {
            "median_ratio_nll": nll.get("median_ratio"),
            "ci95": nll.get("ci95"),
            "wilcoxon_p": nll.get("wilcoxon_p"),
            "wins": nll.get("wins"),
            "losses": nll.get("losses"),
            "ties": nll.get("ties"),
            "edge_hits": sum(rows[name]["edge_hit"] for rows in shapes.values()),
            "tie_decided": sum(
                sum(rows[name]["selected"]["tie_decided"]) for rows in shapes.values()
            ),
            "scores": per_score,
        }
    return aggregate


@dataclass(frozen=True)
class Config:
    """One run: ``shapes`` (empty: all 30), held-out ``folds`` (1-7), worker processes
    ``jobs`` (parallel over shapes) and the ``methods`` (default all; must include SP-KL)."""

    shapes: tuple[str, ...] = ()
    folds: int = 7
    jobs: int = 2
    methods: tuple[str, ...] = tuple(METHODS)

    def __post_init__(self) -> None:
        available = lasa_names()
        unknown = [s for s in self.shapes if s not in available]
        if unknown:
            raise ValueError(
                f"shapes: unknown LASA shape(s) {unknown}; available: {', '.join(available)}"
            )
        if not isinstance(self.folds, int) or not 1 <= self.folds <= 7:
            raise ValueError(f"folds must be between 1 and 7, got {self.folds!r}")
        if not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs!r}")
        bad = [m for m in self.methods if m not in METHODS]
        if bad or REFERENCE not in self.methods:
            raise ValueError(
                f"methods must be among {list(METHODS)} and include {REFERENCE!r}, "
                f"got {list(self.methods)}"
            )

    @property
    def shape_list(self) -> list[str]:
        return list(self.shapes) or lasa_names()


def _run_one(args: tuple) -> dict:
    return run_shape(*args)


def run(config: Config) -> dict:
    """The JSON (``format``, ``protocol``, ``shapes``, ``aggregate``, ``in_sample``) plus
    ``_figure`` (curves for :func:`plot`)."""
    start, load0 = time.perf_counter(), os.getloadavg()
    jobs = [(s, config.folds, config.methods) for s in config.shape_list]
    if config.jobs == 1 or len(jobs) == 1:
        results = [_run_one(j) for j in jobs]
    else:
        with ProcessPoolExecutor(max_workers=config.jobs) as pool:
            results = list(pool.map(_run_one, jobs))
    shapes = {s: r["rows"] for s, r in zip(config.shape_list, results)}
    aggregate = compare(shapes)
    runtime = {
        "wall_s": time.perf_counter() - start,
        "cpu_s": float(sum(r["cpu_s"] for r in results)),
        "jobs": config.jobs,
        # 1-minute load averages at the start and the end: above the core count, the run
        # shared the machine and its wall clock is longer than the CPU time per process
        "load_average_1min": [load0[0], os.getloadavg()[0]],
        "per_shape_cpu_s": {s: r["cpu_s"] for s, r in zip(config.shape_list, results)},
    }
    return {
        "format": 2,
        "protocol": {**protocol(config), "runtime": runtime},
        "shapes": shapes,
        "aggregate": aggregate,
        "in_sample": {
            "note": "in-sample, against the reference SP and KMP are fitted to (thesis 9.1.1)",
            "shapes": {s: r["in_sample"] for s, r in zip(config.shape_list, results)},
        },
        "_figure": {s: r["figure"] for s, r in zip(config.shape_list, results)},
    }


def protocol(config: Config) -> dict:
    methods = {
        m.name: {
            "label": m.label,
            "fixed": m.fixed,
            "inner_score": m.inner_score_name,
            "tie_tolerance": m.tol,
            "axes": [
                {
                    "name": a.name,
                    "ladder": list(a.ladder),
                    "start": list(a.window()),
                    "categorical": a.categorical,
                }
                for a in m.axes
            ],
        }
        for m in (METHODS[n] for n in config.methods)
    }
    return {
        "data": f"LASA, 7 demonstrations per shape resampled to {N_DEMO_POINTS} samples (mm, s)",
        "outer": f"leave-one-demonstration-out, the first {config.folds} of 7 held out",
        "folds": config.folds,
        "inner": "leave-one-out over the 6 training demonstrations; grids widen until the "
        "choice is interior (edge hit: a choice at a ladder's end); candidates within "
        "max(tolerance, paired standard error) of the best mean are ties, and among ties "
        "the choice is the one at no ladder's end, then nearest the starting window's "
        "centre, then the lower mean",
        "reference_method": REFERENCE,
        "gmr": f"{N_STATES} GMM states, {N_REF} points, inputs in seconds (SP, KMP)",
        "clock": "the held-out demonstration's normalised times times the training mean duration",
        "scores": {s: {"compare": k, "unit": u} for s, (k, u) in SCORES.items()},
        "path_points": N_PATH,
        "via_at": VIA_AT,
        "statistics": f"percentile bootstrap ({stats.N_BOOT} resamples, seeded), paired over "
        "folds within a shape (win/loss only where the interval excludes 1) and over shapes "
        "for the median ratio; two-sided Wilcoxon signed-rank of the log ratios",
        "methods": methods,
        **_bench.machine_notes(),
    }


def plot(result: dict, out: str | Path) -> list[Path]:
    """The figures (see :mod:`lasa_figures`) under ``out``."""
    from experiments import lasa_figures

    return lasa_figures.plot_all(result, Path(out))


def report(result: dict) -> str:
    from experiments import lasa_figures

    rt = result["protocol"]["runtime"]
    return lasa_figures.markdown(result) + (
        f"\nwall clock {rt['wall_s']:.0f} s, CPU {rt['cpu_s']:.0f} s over "
        f"{len(result['shapes'])} shape(s), {rt['jobs']} process(es); 1-minute load "
        f"average {rt['load_average_1min'][0]:.1f} at the start, "
        f"{rt['load_average_1min'][1]:.1f} at the end"
    )
