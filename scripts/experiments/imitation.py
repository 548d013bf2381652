"""Thesis Table 9.1 / Figure 9.1 analogue: imitation fidelity and speed on LASA letters.

Per shape: a GMM on the 7 demonstrations -> GMR reference (1000 points) -> ProMP (ours and
movement_primitives'), KMP, LPV-DS, SP-KL and SP-RKL, all with the same hyperparameters for
every shape (the thesis's setting; :mod:`experiments.lasa` selects them per shape under one
protocol instead). Reports C_m and C_cov (thesis 9.1.1) against the GMR reference, and fit / predict
times (median of repeats, one BLAS thread). Also measures

* ``speed``: fit + predict at N = 1000 reference points and 1000 queries for SP-KL, SP-RKL
  (Nystrom), SP-KL with the exact dense solve, and both ProMPs;
* ``scale``: SP-KL fit + 1000-query predict at N = 100,000 reference points, with the
  peak traced memory;
* ``generic_decoding`` (extra): seconds of the generic decoding (Jeffreys mode) for 10,
  40, 160 and 1000 queries at N = 1000, to show it grows linearly with the queries, and
  ``ratio_vs_kl``: its 1000-query time over the KL closed form's in the same run.

Time convention: the estimators see time in seconds (LASA recordings last about 5 s), so
the thesis's kernel parameter kappa = 6 applies to seconds. ProMP works on normalised
time (its basis is defined on [0, 1]); KMP uses its own time scale (see its docstring).
LPV-DS (``LPVDS_PARAMS``; the thesis gives no setting) is fitted on the demonstrations and
integrated from the reference's initial point, read at the reference's times in seconds
(thesis 9.1.1); it has no covariance (C_cov n/a).

The experiment is :func:`run` (a :class:`Config` -> a dict) and :func:`plot` (the dict ->
``table_9_1.md`` and ``figure_9_1.png``); the command line is ``scripts/benchmark_imitation.py``::

    python scripts/benchmark_imitation.py [--shapes NShape,Sshape,WShape,PShape] [--json PATH]
        [--out DIR]   # DIR/table_9_1.md and DIR/figure_9_1.png only with --out
"""

from __future__ import annotations

import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from spil._util.linalg import is_spd
from spil.imitation.baselines import KMP, LPVDS, ProMP
from spil.imitation.data import lasa_names, load_lasa
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.gmr import fit_reference
from spil.imitation.metrics import covariance_error, mean_error
from spil.imitation.reference import ReferenceTrajectory
from spil.io import save_text

DEFAULT_SHAPES = ("NShape", "Sshape", "WShape", "PShape")
N_STATES = 10  # GMM states per letter (the thesis does not say); same for every shape
N_REF = 1000
N_DEMO_POINTS = 200
SP_PARAMS = {"kappa": 6.0, "reg": 1e-8}
LPVDS_PARAMS = {"n_components": 6}
METHODS = ("promp", "promp_peer", "kmp", "lpvds", "sp_kl", "sp_rkl")
LABELS = {
    "promp": "ProMP",
    "promp_peer": "ProMP (movement_primitives)",
    "kmp": "KMP",
    "lpvds": "LPV-DS",
    "sp_kl": "SP-KL (ours)",
    "sp_rkl": "SP-RKL (ours)",
}
# one hue per method, the two SP modes clearly apart (thesis: yellow, blue, red, green)
COLORS = {
    "promp": "#e6ab02",
    "promp_peer": "#a6761d",
    "kmp": "#1f78b4",
    "lpvds": "#e31a1c",
    "sp_kl": "#1b9e77",
    "sp_rkl": "#7570b3",
}


def reference_in_seconds(ref: ReferenceTrajectory) -> ReferenceTrajectory:
    return ref.in_seconds()


class PeerProMP:
    """movement_primitives' ProMP behind our fit/predict interface (bench/test-only peer)."""

    def __init__(self, n_basis: int = 30) -> None:
        self.n_basis = n_basis

    def fit(self, demos):
        from movement_primitives.promp import ProMP as _Peer

        self.model_ = _Peer(n_dims=demos.dim, n_weights_per_dim=self.n_basis)
        ts = np.array([t.copy() for t in demos.normalized_times])  # the peer rescales in place
        ys = np.array(list(demos.positions))
        self.model_.imitate(ts, ys)
        return self

    def predict(self, t):
        t = np.asarray(t, dtype=float).copy()
        mean = self.model_.mean_trajectory(t.copy())
        full = self.model_.cov_trajectory(t.copy())
        d, n = mean.shape[1], len(t)
        cov = np.einsum("aqbq->qab", full.reshape(d, n, d, n))
        return mean, cov


def make_method(name: str):
    """(fit(demos, ref_norm, ref_sec) -> model, query(model) -> (means, covs))."""
    if name == "promp":
        return (lambda demos, rn, rs: ProMP(n_basis=30).fit(demos)), (
            lambda m, rn, rs: m.predict(rn.inputs[:, 0])
        )
    if name == "promp_peer":
        return (lambda demos, rn, rs: PeerProMP(30).fit(demos)), (
            lambda m, rn, rs: m.predict(rn.inputs[:, 0])
        )
    if name == "kmp":
        return (lambda demos, rn, rs: KMP().fit(rn)), (lambda m, rn, rs: m.predict(rn.inputs))
    if name == "lpvds":
        return (lambda demos, rn, rs: LPVDS(**LPVDS_PARAMS).fit(demos)), (
            lambda m, rn, rs: (m.predict(rs.inputs[:, 0], start=rs.means[0]), None)
        )
    mode = {"sp_kl": "kl", "sp_rkl": "rkl"}[name]
    return (lambda demos, rn, rs: StructuredPredictionEstimator(mode=mode, **SP_PARAMS).fit(rs)), (
        lambda m, rn, rs: m.predict(rs.inputs)
    )


def _median_time(fn, repeats):
    return _bench.median_time(fn, repeats=repeats, warmup=1)


def run_shape(shape: str, methods, repeats: int) -> tuple[dict, dict]:
    demos = load_lasa(shape, n_points=N_DEMO_POINTS)
    ref_norm = fit_reference(demos, n_components=N_STATES, n_points=N_REF, random_state=0)
    ref_sec = reference_in_seconds(ref_norm)
    rows, curves = {}, {}
    for name in methods:
        fit, query = make_method(name)
        model = fit(demos, ref_norm, ref_sec)
        means, covs = query(model, ref_norm, ref_sec)
        spd = covs is not None and is_spd(covs)
        rows[name] = {
            "C_m": mean_error(means, ref_norm.means),
            "C_cov": covariance_error(covs, ref_norm.covariances) if spd else None,
            "fit_s": _median_time(lambda fit=fit: fit(demos, ref_norm, ref_sec), repeats),
            "predict_s": _median_time(lambda q=query, m=model: q(m, ref_norm, ref_sec), repeats),
        }
        curves[name] = (means, covs)
    return rows, {"reference": ref_norm, "demos": demos, "curves": curves}


def speed_section(repeats: int) -> dict:
    demos = load_lasa("NShape", n_points=N_DEMO_POINTS)
    ref = reference_in_seconds(fit_reference(demos, n_components=N_STATES, n_points=N_REF))
    queries = np.linspace(0.0, ref.duration, 1000)
    t_norm = np.linspace(0.0, 1.0, 1000)

    def sp(mode, solver):
        est = StructuredPredictionEstimator(mode=mode, solver=solver, **SP_PARAMS).fit(ref)
        return est.predict(queries)

    return {
        "n_ref": N_REF,
        "n_query": len(queries),
        "sp_kl_s": _median_time(lambda: sp("kl", "nystrom"), repeats),
        "sp_rkl_s": _median_time(lambda: sp("rkl", "nystrom"), repeats),
        "sp_kl_exact_s": _median_time(lambda: sp("kl", "exact"), repeats),
        "promp_s": _median_time(lambda: ProMP(30).fit(demos).predict(t_norm), repeats),
        "promp_peer_s": _median_time(lambda: PeerProMP(30).fit(demos).predict(t_norm), repeats),
    }


def exact_vs_nystrom() -> dict:
    """C_m / C_cov of the Nystrom solver relative to the exact solve, per letter."""
    out = {}
    for shape in DEFAULT_SHAPES:
        demos = load_lasa(shape, n_points=N_DEMO_POINTS)
        ref = reference_in_seconds(fit_reference(demos, n_components=N_STATES, n_points=N_REF))
        res = {}
        for solver in ("exact", "nystrom"):
            m, c = (
                StructuredPredictionEstimator(solver=solver, **SP_PARAMS)
                .fit(ref)
                .predict(ref.inputs)
            )
            res[solver] = (mean_error(m, ref.means), covariance_error(c, ref.covariances))
        out[shape] = {
            "C_m_rel_diff": abs(res["nystrom"][0] / res["exact"][0] - 1.0),
            "C_cov_rel_diff": abs(res["nystrom"][1] / res["exact"][1] - 1.0),
        }
    return out


def generic_scaling(query_counts=(10, 40, 160, 1000), repeats: int = 5) -> dict:
    """Seconds of the generic decoding, Jeffreys mode, against the number of queries at
    N = 1000 (Sshape): it grows linearly. ``ratio_vs_kl`` divides the 1000-query time by the
    KL closed form's on the same estimator settings and queries (medians of ``repeats``)."""
    demos = load_lasa("Sshape", n_points=N_DEMO_POINTS)
    ref = reference_in_seconds(fit_reference(demos, n_components=N_STATES, n_points=N_REF))
    est = StructuredPredictionEstimator(mode="jeffreys", **SP_PARAMS).fit(ref)
    kl = StructuredPredictionEstimator(mode="kl", **SP_PARAMS).fit(ref)
    seconds = [
        _median_time(lambda n=n: est.predict(np.linspace(0.0, ref.duration, n)), repeats)
        for n in query_counts
    ]
    queries = np.linspace(0.0, ref.duration, 1000)
    kl_s = _median_time(lambda: kl.predict(queries), repeats)
    jeffreys_s = _median_time(lambda: est.predict(queries), repeats)
    return {
        "n_ref": N_REF,
        "mode": "jeffreys",
        "n_query": list(query_counts),
        "seconds": seconds,
        "kl_closed_form_1000_s": kl_s,
        "ratio_vs_kl": jeffreys_s / kl_s,
    }


def scale_section(n_ref: int = 100_000, repeats: int = 3) -> dict:
    demos = load_lasa("NShape", n_points=N_DEMO_POINTS)
    ref = reference_in_seconds(fit_reference(demos, n_components=N_STATES, n_points=n_ref))
    queries = np.linspace(0.0, ref.duration, 1000)

    def run():
        return (
            StructuredPredictionEstimator(solver="nystrom", **SP_PARAMS).fit(ref).predict(queries)
        )

    seconds = _median_time(run, repeats)
    tracemalloc.start()
    run()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"n_ref": n_ref, "sp_kl_s": seconds, "peak_mb": peak / 2**20}


def frame_panel(ax, lo, hi, pad: float, shape: str, *, bottom: bool, left: bool, size=8.0):
    """One panel of a shapes x methods grid: equal axes over the data's box ``lo``-``hi``
    (mm) with ``pad``, the x label on the ``bottom`` row, the shape and y label on the
    ``left`` column."""
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.tick_params(labelsize=size - 1)
    if bottom:
        ax.set_xlabel("x (mm)", fontsize=size)
    if left:
        ax.set_ylabel(f"{shape}\ny (mm)", fontsize=size)


def draw_figure(
    per_shape: dict,
    shapes: dict,
    path: Path,
    setting: str = "thesis setting",
    n_ref: int = N_REF,
) -> None:
    """Rows: letters; columns: methods. Each panel: demonstrations (light grey), the GMR
    reference mean and its 1-sigma ellipses (black, dashed), the method's mean and 1-sigma
    ellipses (colour), C_m / C_cov in the corner; axes in mm. ``per_shape[shape]`` holds
    ``demos``, ``reference`` (on the reported grid) and ``curves[method] = (means, covs)``
    (``covs`` ``None`` for LPV-DS); ``setting`` and ``n_ref`` go to the title."""
    plt = _bench.pyplot()
    from matplotlib.patches import Patch

    available = next(iter(per_shape.values()))["curves"]
    shown = [m for m in METHODS if m in available]
    names = list(per_shape)
    fig, axes = plt.subplots(
        len(names),
        len(shown),
        figsize=(2.9 * len(shown), 2.9 * len(names) + 0.9),
        layout="constrained",
        squeeze=False,
    )
    theta = np.linspace(0, 2 * np.pi, 48)
    circle = np.c_[np.cos(theta), np.sin(theta)]

    def ellipse(mean, cov):
        w, v = np.linalg.eigh(cov)
        return mean + circle @ (v * np.sqrt(np.maximum(w, 0))).T

    for i, shape in enumerate(names):
        data = per_shape[shape]
        ref = data["reference"]
        pts = np.concatenate(data["demos"].positions)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.08 * (hi - lo).max()
        for j, name in enumerate(shown):
            ax = axes[i, j]
            for pos in data["demos"].positions:
                ax.plot(pos[:, 0], pos[:, 1], color="0.82", lw=0.7, zorder=1)
            means, covs = data["curves"][name]
            step = max(1, len(means) // 25)
            for k in range(0, len(means), step):
                e = ellipse(ref.means[k], ref.covariances[k])
                ax.plot(e[:, 0], e[:, 1], color="0.35", lw=0.4, ls=":", zorder=2)
                if covs is not None:
                    e = ellipse(means[k], covs[k])
                    ax.fill(e[:, 0], e[:, 1], color=COLORS[name], alpha=0.28, lw=0, zorder=3)
            ax.plot(ref.means[:, 0], ref.means[:, 1], color="k", lw=1.6, ls="--", zorder=4)
            ax.plot(means[:, 0], means[:, 1], color=COLORS[name], lw=1.6, zorder=5)
            row = shapes[shape][name]
            cov = "n/a" if row["C_cov"] is None else f"{row['C_cov']:.1f}"
            metrics = f"C_m {row['C_m']:.1f}, C_cov {cov}"
            header = f"{LABELS[name]}\n" if i == 0 else ""
            ax.set_title(header + metrics, fontsize=8.5, color=COLORS[name])
            frame_panel(ax, lo, hi, pad, shape, bottom=i == len(names) - 1, left=j == 0)
    handles = [
        plt.Line2D([], [], color="0.82", lw=0.7, label="demonstrations"),
        plt.Line2D([], [], color="k", lw=1.6, ls="--", label="GMR reference mean"),
        plt.Line2D([], [], color="0.35", lw=0.6, ls=":", label="GMR reference 1-sigma"),
    ]
    handles += [
        Patch(color=COLORS[m], alpha=0.6, label=f"{LABELS[m]} mean, 1-sigma") for m in shown
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle(
        f"Figure 9.1 analogue ({setting}): means and 1-sigma ellipses against the GMR "
        f"reference; C_m (mm), C_cov over N = {n_ref} points (LPV-DS: no covariance)",
        fontsize=10,
    )
    _bench.save_plot(fig, path, dpi=100)


def markdown_table(shapes: dict) -> str:
    names = list(next(iter(shapes.values())))
    lines = [
        "| method | "
        + " | ".join(f"{s} C_m | {s} C_cov | {s} fit (ms) | {s} predict (ms)" for s in shapes)
        + " |",
        "|---|" + "---|" * (4 * len(shapes)),
    ]
    for name in names:
        cells = []
        for rows in shapes.values():
            r = rows[name]
            cov = "n/a" if r["C_cov"] is None else f"{r['C_cov']:.2f}"
            cells += [
                f"{r['C_m']:.2f}",
                cov,
                f"{1e3 * r['fit_s']:.1f}",
                f"{1e3 * r['predict_s']:.1f}",
            ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Config:
    """What one run of the Table 9.1 experiment measures.

    ``shapes``: LASA letters (rows of the table); ``repeats``: timing repeats (median);
    ``scale``: include the N = 100,000 run.
    """

    shapes: tuple[str, ...] = DEFAULT_SHAPES
    repeats: int = 5
    scale: bool = True

    def __post_init__(self) -> None:
        if not self.shapes:
            raise ValueError("shapes must name at least one LASA shape")
        unknown = [s for s in self.shapes if s not in lasa_names()]
        if unknown:
            raise ValueError(f"shapes: unknown LASA shape(s) {unknown}")
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats must be an int >= 1, got {self.repeats!r}")


def run(config: Config) -> dict:
    """Every section of the module docstring; ``_per_shape`` (demonstrations, references,
    curves) is kept in memory for :func:`plot` and never written."""
    from tqdm import tqdm

    per_shape, table = {}, {}
    for shape in tqdm(config.shapes, desc="Table 9.1", unit="shape"):
        table[shape], per_shape[shape] = run_shape(shape, METHODS, config.repeats)
    return {
        "shapes": table,
        "speed": speed_section(config.repeats),
        "scale": scale_section() if config.scale else None,
        "nystrom_vs_exact": exact_vs_nystrom(),
        "generic_decoding": generic_scaling(repeats=config.repeats),
        "settings": {
            "gmm_states": N_STATES,
            "n_ref": N_REF,
            "demo_points": N_DEMO_POINTS,
            "sp": SP_PARAMS,
            "time_unit_sp": "seconds",
            **_bench.machine_notes(),
        },
        "_per_shape": per_shape,
    }


def plot(result: dict, out: str | Path) -> list[Path]:
    """``out/table_9_1.md`` and ``out/figure_9_1.png`` from a :func:`run` result."""
    out = Path(out)
    table = result["shapes"]
    save_text(out / "table_9_1.md", markdown_table(table))
    draw_figure(result["_per_shape"], table, out / "figure_9_1.png")
    return [out / "table_9_1.md", out / "figure_9_1.png"]


def report(result: dict) -> str:
    """The console summary of a run."""
    lines = [markdown_table(result["shapes"])]
    speed = {k: round(v, 5) if isinstance(v, float) else v for k, v in result["speed"].items()}
    lines.append(f"speed: {speed}")
    lines.append(f"scale: {result['scale']}")
    g = result["generic_decoding"]
    lines.append(
        "generic (Jeffreys) decoding: "
        + ", ".join(f"{q} queries {t:.4f} s" for q, t in zip(g["n_query"], g["seconds"]))
        + f" ({g['ratio_vs_kl']:.1f}x the KL closed form at 1000 queries)"
    )
    lines.append(f"BLAS threads: {_bench.machine_notes()['blas_threads']}")
    return "\n".join(lines)
