"""Every LASA shape under one protocol: ProMP, KMP, LPV-DS, SP-KL and SP-RKL.

Protocol (written to the JSON's ``protocol``):

* **Data.** Each LASA shape's 7 demonstrations resampled to ``N_DEMO_POINTS`` samples
  (positions in mm, time in s). The reported target is the GMR reference (``N_STATES``
  time-indexed GMM states, ``N_REF`` points) of all 7 demonstrations, as in Table 9.1.
* **One clock.** Every method is queried at the reference's times in seconds
  (``t_n = z_n T``, ``z_n`` normalised time, ``T`` the demonstrations' mean duration). SP and
  KMP are fitted on that reference in seconds (KMP ``time_scale = 1``, so ``kernel_h`` and
  SP's ``kappa`` are both in 1/s^2); ProMP is fitted on the demonstrations and read at the
  phase ``t / T`` (its basis lives on [0, 1]); LPV-DS (autonomous) is integrated from the
  reference's initial point and read at the same ``t_n`` counted from the start.
* **Selection, same procedure and budget for every method.** Leave-one-demonstration-out:
  for each held-out demonstration ``h`` (the first ``folds`` of the 7), the method is fitted
  on the other 6 (through their own GMR reference for SP and KMP) and predicts the held-out
  demonstration at its normalised times on the training clock. Stage 1 picks, among
  ``MEAN_GRID[method]`` (6 candidates each), the parameters of the mean by the mean
  held-out RMSE (mm). Stage 2 picks the covariance-only parameters (ProMP ``cov_reg``,
  KMP ``lambda2``; 3 candidates each) by the mean held-out Gaussian negative log-likelihood
  at the stage-1 parameters; SP's kappa and lambda move both moments and are chosen in stage
  1 only, LPV-DS has no covariance. The reported fit on all 7 demonstrations never enters
  the selection.
* **Metrics.** ``C_m`` and ``C_cov`` of thesis 9.1.1 against the reference (sums over the
  ``N_REF`` points, so they grow like sqrt(N_REF)); ``rmse`` = ``C_m / sqrt(N_REF)`` (mm,
  independent of ``N_REF``); ``dtw`` = the mean over the 7 demonstrations of the DTW
  distance (dtaidistance, Euclidean local cost, sqrt of the summed squared costs along the
  path, mm) between the reproduced mean path and the demonstration, the "DTWD" of the
  DS-learning literature on LASA. ``fit_s`` / ``predict_s``: median of ``--repeats`` runs of
  the final fit / prediction, one BLAS thread.

The experiment is :func:`run` (a :class:`Config` -> a dict) and :func:`plot` (the dict ->
the figures); the command line is ``scripts/benchmark_lasa.py``::

    python scripts/benchmark_lasa.py [--shapes NShape,Sshape] [--folds 7] [--json PATH]
        [--out DIR] [--repeats 3]

All 30 shapes took 571 s wall clock (niced, on the shared 2-core machine; LPV-DS's
semidefinite programs and rollouts and the Multi_Models shapes dominate); the main job runs
the four letters of Table 9.1 (about 2 minutes).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from spil._util.linalg import is_spd
from spil.imitation.baselines import KMP, LPVDS, ProMP
from spil.imitation.data import Demonstrations, lasa_names, load_lasa
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.gmr import fit_reference
from spil.imitation.metrics import covariance_error, mean_error
from spil.imitation.reference import ReferenceTrajectory
from spil.io import save_text

N_STATES = 10
N_REF = 200
TABLE_9_1_SHAPES = ("NShape", "Sshape", "WShape", "PShape")
N_DEMO_POINTS = 200
METHODS = ("promp", "kmp", "lpvds", "sp_kl", "sp_rkl")
LABELS = {
    "promp": "ProMP",
    "kmp": "KMP",
    "lpvds": "LPV-DS",
    "sp_kl": "SP-KL",
    "sp_rkl": "SP-RKL",
}
COLORS = {
    "promp": "#e6ab02",
    "kmp": "#1f78b4",
    "lpvds": "#e31a1c",
    "sp_kl": "#1b9e77",
    "sp_rkl": "#7570b3",
}

# Stage 1: parameters that move the mean, 6 candidates per method.
MEAN_GRID: dict[str, list[dict]] = {
    "promp": [{"n_basis": n} for n in (10, 15, 20, 30, 45, 60)],
    "kmp": [
        {"kernel_h": h, "lambda1": lam}
        for h, lam in itertools.product((1.5, 6.0, 24.0), (1e-3, 1.0))
    ],
    "lpvds": [{"n_components": k} for k in (2, 3, 4, 6, 8, 10)],
    "sp_kl": [{"kappa": k, "reg": r} for k, r in itertools.product((1.5, 6.0, 24.0), (1e-8, 1e-6))],
}
MEAN_GRID["sp_rkl"] = list(MEAN_GRID["sp_kl"])
# Stage 2: covariance-only parameters, 3 candidates where a method has any.
COV_GRID: dict[str, list[dict]] = {
    "promp": [{"cov_reg": c} for c in (1e-6, 1e-3, 1e-1)],
    "kmp": [{"lambda2": c} for c in (6.0, 60.0, 600.0)],
}
# Fixed (not selected) settings of each method, part of the protocol.
FIXED: dict[str, dict] = {
    "promp": {},
    "kmp": {"time_scale": 1.0},
    "lpvds": {"lyapunov": "learned"},
    "sp_kl": {"mode": "kl"},
    "sp_rkl": {"mode": "rkl"},
}


# -- methods behind one interface ------------------------------------------------------
def fit_method(name: str, params: dict, demos: Demonstrations, ref: ReferenceTrajectory):
    """Fit ``name`` with ``params`` on training ``demos`` and their reference (seconds)."""
    if name == "promp":
        return ProMP(**params).fit(demos)
    if name == "kmp":
        return KMP(**FIXED["kmp"], **params).fit(ref)
    if name == "lpvds":
        return LPVDS(**{**FIXED["lpvds"], **params}).fit(demos)
    return StructuredPredictionEstimator(**FIXED[name], **params).fit(ref)


def predict_method(name: str, model, ref: ReferenceTrajectory, t_sec: np.ndarray):
    """Means ``(T, D)`` and covariances ``(T, D, D)`` (``None`` for LPV-DS) at ``t_sec``."""
    if name == "promp":
        return model.predict(t_sec / ref.duration)
    if name == "kmp":
        return model.predict(t_sec[:, None])
    if name == "lpvds":
        return model.predict(t_sec - t_sec[0], start=ref.means[0]), None
    return model.predict(t_sec[:, None])


def _gaussian_nll(y: np.ndarray, means: np.ndarray, covs: np.ndarray) -> float:
    """Mean negative log-likelihood of rows ``y`` under ``N(means, covs)`` (up to a constant)."""
    chol = np.linalg.cholesky(covs)
    white = np.linalg.solve(chol, (y - means)[..., None])[..., 0]
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    return float(np.mean(0.5 * (logdet + np.sum(white**2, axis=1))))


# -- protocol --------------------------------------------------------------------------
def make_folds(demos: Demonstrations, n_folds: int) -> list[dict]:
    """Training demonstrations, their reference and the held-out demonstration per fold."""
    folds = []
    for h in range(n_folds):
        train = demos.select([i for i in range(demos.n_demos) if i != h])
        ref = fit_reference(train, n_components=N_STATES, n_points=N_REF).in_seconds()
        held = demos[h]
        folds.append(
            {
                "train": train,
                "ref": ref,
                "t_sec": held.normalized_times * ref.duration,
                "y": np.asarray(held.positions),
            }
        )
    return folds


# A candidate that fails on a fold (e.g. a singular system) scores +inf there.
_FIT_ERRORS = (ValueError, RuntimeError, np.linalg.LinAlgError)


def _fold_scores(name: str, params: dict, folds: list[dict]) -> tuple[float, float]:
    rmse, nll = [], []
    for fold in folds:
        try:
            model = fit_method(name, params, fold["train"], fold["ref"])
            means, covs = predict_method(name, model, fold["ref"], fold["t_sec"])
        except _FIT_ERRORS:
            return float("inf"), float("inf")
        rmse.append(float(np.sqrt(np.mean(np.sum((means - fold["y"]) ** 2, axis=1)))))
        if covs is not None:
            nll.append(_gaussian_nll(fold["y"], means, covs))
    return float(np.mean(rmse)), (float(np.mean(nll)) if nll else float("nan"))


def _lpvds_with_shared_lyapunov(folds: list[dict]) -> list[dict]:
    """LPV-DS's learned P depends on the data only (not on the number of components):
    learn it once per fold and pass it to every candidate (identical results, less work)."""
    shared = []
    for fold in folds:
        train = fold["train"]
        probe = LPVDS(n_components=1).fit(train)
        shared.append({**fold, "lyapunov": probe.P_})
    return shared


def select(name: str, folds: list[dict]) -> dict:
    """Two-stage leave-one-demonstration-out selection (module docstring)."""
    if name == "lpvds":
        lpv_folds = _lpvds_with_shared_lyapunov(folds)
        stage1 = []
        for cand in MEAN_GRID[name]:
            scores = []
            for fold in lpv_folds:
                try:
                    model = LPVDS(**cand, lyapunov=fold["lyapunov"]).fit(fold["train"])
                    path, _ = predict_method(name, model, fold["ref"], fold["t_sec"])
                except _FIT_ERRORS:
                    scores.append(float("inf"))
                    continue
                scores.append(float(np.sqrt(np.mean(np.sum((path - fold["y"]) ** 2, axis=1)))))
            stage1.append({"params": cand, "cv_rmse": float(np.mean(scores))})
    else:
        stage1 = [
            {"params": cand, "cv_rmse": _fold_scores(name, cand, folds)[0]}
            for cand in MEAN_GRID[name]
        ]
    best = dict(min(stage1, key=lambda r: r["cv_rmse"])["params"])
    stage2 = []
    for cand in COV_GRID.get(name, []):
        _, nll = _fold_scores(name, {**best, **cand}, folds)
        stage2.append({"params": cand, "cv_nll": nll})
    if stage2:
        best.update(min(stage2, key=lambda r: r["cv_nll"])["params"])
    return {"params": best, "stage1": stage1, "stage2": stage2}


def dtw_to_demos(path: np.ndarray, demos: Demonstrations) -> float:
    """Mean DTW distance (mm) between ``path (T, D)`` and every demonstration."""
    from dtaidistance import dtw_ndim

    p = np.array(path, dtype=np.double, order="C")  # writable copies for the C extension
    demo_arrays = [np.array(d, dtype=np.double, order="C") for d in demos.positions]
    dists = [dtw_ndim.distance(p, d, use_c=True) for d in demo_arrays]
    return float(np.mean(dists))


def run_shape(shape: str, n_folds: int, repeats: int, methods=METHODS) -> tuple[dict, dict]:
    demos = load_lasa(shape, n_points=N_DEMO_POINTS)
    ref = fit_reference(demos, n_components=N_STATES, n_points=N_REF).in_seconds()
    t_sec = ref.inputs[:, 0]
    folds = make_folds(demos, n_folds)
    rows, curves = {}, {}
    for name in methods:
        chosen = select(name, folds)
        params = chosen["params"]
        model = fit_method(name, params, demos, ref)
        means, covs = predict_method(name, model, ref, t_sec)
        c_m = mean_error(means, ref.means)
        c_cov = (
            covariance_error(covs, ref.covariances) if covs is not None and is_spd(covs) else None
        )
        rows[name] = {
            "C_m": c_m,
            "C_cov": c_cov,
            "fit_s": _bench.median_time(
                lambda n=name, p=params: fit_method(n, p, demos, ref), repeats=repeats
            ),
            "predict_s": _bench.median_time(
                lambda n=name, m=model: predict_method(n, m, ref, t_sec), repeats=repeats
            ),
            "params": {**FIXED[name], **params},
            "rmse": c_m / np.sqrt(N_REF),
            "dtw": dtw_to_demos(means, demos),
            "selection": {"stage1": chosen["stage1"], "stage2": chosen["stage2"]},
        }
        curves[name] = (means, covs)
    return rows, {"demos": demos, "reference": ref, "curves": curves}


def summarize(shapes: dict) -> dict:
    methods = list(next(iter(shapes.values())))
    summary = {}
    for name in methods:
        c_m = [rows[name]["C_m"] for rows in shapes.values()]
        c_cov = [rows[name]["C_cov"] for rows in shapes.values() if rows[name]["C_cov"] is not None]
        wins_m = sum(min(rows, key=lambda m: rows[m]["C_m"]) == name for rows in shapes.values())
        wins_cov = 0
        for rows in shapes.values():
            have = [m for m in rows if rows[m]["C_cov"] is not None]
            if have and min(have, key=lambda m: rows[m]["C_cov"]) == name:
                wins_cov += 1
        beats = {
            other: sum(rows[name]["C_m"] < rows[other]["C_m"] for rows in shapes.values())
            for other in methods
            if other != name
        }
        summary[name] = {
            "median_C_m": float(np.median(c_m)),
            "wins_C_m": int(wins_m),
            "median_C_cov": float(np.median(c_cov)) if c_cov else None,
            "wins_C_cov": int(wins_cov) if c_cov else None,
            "median_rmse": float(np.median([rows[name]["rmse"] for rows in shapes.values()])),
            "median_dtw": float(np.median([rows[name]["dtw"] for rows in shapes.values()])),
            "beats_C_m": beats,
            "n_shapes": len(shapes),
        }
    return summary


def protocol(n_folds: int, repeats: int) -> dict:
    return {
        "data": f"LASA, 7 demonstrations per shape resampled to {N_DEMO_POINTS} samples (mm, s)",
        "reference": f"GMR of all 7 demonstrations, {N_STATES} GMM states, {N_REF} points",
        "clock": "seconds on the reference's clock (normalised time x mean duration) for "
        "every method; ProMP reads it as phase t/T, LPV-DS integrates it from the "
        "reference's initial point",
        "selection": "leave-one-demonstration-out: fit on the other 6 demonstrations (their "
        "own GMR reference for SP/KMP), predict the held-out one at its normalised times on "
        "the training clock; stage 1: mean held-out RMSE (mm) over mean_grid; stage 2: mean "
        "held-out Gaussian NLL over cov_grid at the stage-1 choice",
        "folds": n_folds,
        "budget": {
            m: {"stage1": len(MEAN_GRID[m]), "stage2": len(COV_GRID.get(m, []))} for m in METHODS
        },
        "mean_grid": MEAN_GRID,
        "cov_grid": COV_GRID,
        "fixed": FIXED,
        "metrics": {
            "C_m": "thesis 9.1.1, sqrt(sum_n ||mu_hat_n - mu_n||^2) over the reference points",
            "C_cov": "thesis 9.1.1, affine-invariant distance summed in quadrature; "
            "null for LPV-DS (no covariance)",
            "rmse": "C_m / sqrt(N_REF), mm",
            "dtw": "mean over the 7 demonstrations of the DTW distance (dtaidistance "
            "dtw_ndim, Euclidean) between the reproduced mean path and the demonstration, mm",
        },
        "timing": f"median of {repeats} runs after one warm-up, one BLAS thread",
        **_bench.machine_notes(),
    }


# -- figure ----------------------------------------------------------------------------
def draw_figure(per_shape: dict, shapes: dict, path: Path) -> None:
    plt = _bench.pyplot()

    names = list(per_shape)
    n_cols = min(6, len(names))
    n_rows = int(np.ceil(len(names) / n_cols))
    fig, axes = plt.subplots(
        n_rows, n_cols, figsize=(3.1 * n_cols + 0.5, 3.0 * n_rows + 1.0), layout="constrained"
    )
    axes = np.atleast_1d(axes).ravel()
    for ax, shape in zip(axes, names):
        data = per_shape[shape]
        for pos in data["demos"].positions:
            ax.plot(pos[:, 0], pos[:, 1], color="0.8", lw=0.8, zorder=1)
        ref = data["reference"].means
        ax.plot(ref[:, 0], ref[:, 1], color="k", lw=2.2, ls="--", zorder=2)
        for name, (means, _) in data["curves"].items():
            lw = 1.8 if name == "sp_kl" else 1.2
            ax.plot(means[:, 0], means[:, 1], color=COLORS[name], lw=lw, zorder=3)
        rows = shapes[shape]
        winner = min(rows, key=lambda m: rows[m]["C_m"])
        ax.set_title(
            f"{shape}\nbest C_m: {LABELS[winner]} {rows[winner]['C_m']:.2g}"
            f" (SP-KL {rows['sp_kl']['C_m']:.2g})"
            if "sp_kl" in rows
            else shape,
            fontsize=8.5,
        )
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x (mm)", fontsize=7, labelpad=1)
        ax.set_ylabel("y (mm)", fontsize=7, labelpad=1)
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    handles = [plt.Line2D([], [], color="0.8", lw=0.8, label="demonstrations")]
    handles.append(plt.Line2D([], [], color="k", lw=2.2, ls="--", label="GMR reference"))
    handles += [
        plt.Line2D([], [], color=COLORS[m], lw=1.8, label=LABELS[m])
        for m in METHODS
        if m in next(iter(per_shape.values()))["curves"]
    ]
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncol=min(len(handles), 2 * n_cols),
        fontsize=9,
        frameon=False,
    )
    fig.suptitle(
        f"LASA, one protocol: mean paths; C_m (mm) against the GMR reference, N = {N_REF}",
        fontsize=11,
    )
    _bench.save_plot(fig, path, dpi=100)


def draw_figure_9_1(per_shape: dict, shapes: dict, path: Path) -> None:
    """Figure 9.1's layout (letters x methods, means and 1-sigma ellipses) under the
    protocol: the same drawing as :mod:`experiments.imitation`'s thesis-setting figure."""
    from experiments import imitation

    letters = {s: per_shape[s] for s in TABLE_9_1_SHAPES}
    rows = {s: shapes[s] for s in TABLE_9_1_SHAPES}
    imitation.draw_figure(
        letters, rows, path, setting="the protocol's selected parameters", n_ref=N_REF
    )


def markdown(result: dict) -> str:
    """README tables: the summary and C_m shape by shape (best per row in bold)."""
    shapes, summary = result["shapes"], result["summary"]
    methods = list(summary)
    head = "| | " + " | ".join(LABELS[m] for m in methods) + " |"
    rule = "|---|" + "---|" * len(methods)
    lines = [head, rule]
    rows = [
        ("median C_m", "median_C_m", "{:.1f}"),
        ("lowest C_m (shapes)", "wins_C_m", "{}"),
        ("median C_cov", "median_C_cov", "{:.1f}"),
        ("lowest C_cov (shapes)", "wins_C_cov", "{}"),
        ("median RMSE (mm)", "median_rmse", "{:.2f}"),
        ("median DTW (mm)", "median_dtw", "{:.1f}"),
    ]
    for label, key, fmt in rows:
        cells = ["n/a" if summary[m][key] is None else fmt.format(summary[m][key]) for m in methods]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "| shape | " + " | ".join(LABELS[m] for m in methods) + " |", rule]
    for shape, row in shapes.items():
        best = min(row, key=lambda m: row[m]["C_m"])
        cells = [
            f"**{row[m]['C_m']:.3g}**" if m == best else f"{row[m]['C_m']:.3g}" for m in methods
        ]
        lines.append(f"| {shape} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Config:
    """One run of the protocol: ``shapes`` (empty: all 30), held-out ``folds`` (1-7),
    timing ``repeats`` (median)."""

    shapes: tuple[str, ...] = ()
    folds: int = 7
    repeats: int = 3

    def __post_init__(self) -> None:
        available = lasa_names()
        unknown = [s for s in self.shapes if s not in available]
        if unknown:
            raise ValueError(
                f"shapes: unknown LASA shape(s) {unknown}; available: {', '.join(available)}"
            )
        if not isinstance(self.folds, int) or not 1 <= self.folds <= 7:
            raise ValueError(f"folds must be between 1 and 7, got {self.folds!r}")
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {self.repeats!r}")

    @property
    def shape_list(self) -> list[str]:
        return list(self.shapes) or lasa_names()


def run(config: Config) -> dict:
    """``{"protocol", "shapes", "summary"}`` (the JSON) plus ``_per_shape`` (demonstrations,
    references and predicted curves, for :func:`plot`)."""
    from tqdm import tqdm

    start = time.perf_counter()
    table, per_shape = {}, {}
    for shape in tqdm(config.shape_list, desc="LASA", unit="shape"):
        table[shape], per_shape[shape] = run_shape(shape, config.folds, config.repeats)
    return {
        "protocol": {
            **protocol(config.folds, config.repeats),
            "wall_s": time.perf_counter() - start,
        },
        "shapes": table,
        "summary": summarize(table),
        "_per_shape": per_shape,
    }


def plot(result: dict, out: str | Path) -> list[Path]:
    """``out/benchmark_lasa.png`` (every shape of the run), and ``out/figure_9_1_protocol.png``
    when the run holds the four letters of Table 9.1."""
    out = Path(out)
    per_shape, table = result["_per_shape"], result["shapes"]
    paths = [out / "benchmark_lasa.png"]
    draw_figure(per_shape, table, paths[0])
    if all(s in per_shape for s in TABLE_9_1_SHAPES):
        paths.append(out / "figure_9_1_protocol.png")
        draw_figure_9_1(per_shape, table, paths[-1])
        paths.append(out / "table_9_1_protocol.md")
        save_text(paths[-1], table_9_1_markdown(table))
    return paths


def table_9_1_markdown(shapes: dict) -> str:
    """Table 9.1's letters under the protocol: C_m / C_cov per method (N = ``N_REF``)."""
    letters = [s for s in TABLE_9_1_SHAPES if s in shapes]
    methods = list(shapes[letters[0]])
    lines = [
        "| method | " + " | ".join(f"{s} C_m / C_cov" for s in letters) + " |",
        "|---|" + "---|" * len(letters),
    ]
    for m in methods:
        cells = []
        for s in letters:
            row = shapes[s][m]
            cov = "n/a" if row["C_cov"] is None else f"{row['C_cov']:.3g}"
            cells.append(f"{row['C_m']:.3g} / {cov}")
        lines.append(f"| {LABELS[m]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def report(result: dict) -> str:
    """The console summary: the README tables and the wall clock."""
    n = len(result["shapes"])
    return markdown(result) + f"\nwall clock {result['protocol']['wall_s']:.0f} s for {n} shape(s)"
