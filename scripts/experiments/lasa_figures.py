"""Tables and figures of the LASA benchmark (:mod:`experiments.lasa`).

* ``markdown(result)``: the median score of every method, the comparison with SP-KL
  (median ratio, interval, Wilcoxon p, wins / losses / ties) and the in-sample table of the
  Table 9.1 letters;
* ``benchmark_lasa_<score>.png``: per method, the shapes as paired points (SP-KL's score
  against the method's), coloured by the per-shape outcome;
* ``benchmark_lasa_grid.png`` / ``benchmark_lasa_conditional.png``: on six shapes, the
  held-out demonstration against every method's prediction (and the conditional one);
* ``figure_9_1_protocol.png`` and ``table_9_1_protocol.md`` (the in-sample fits) when the
  run holds the four letters of Table 9.1.
"""

from __future__ import annotations

from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from experiments.lasa import FIGURE_SHAPES, REFERENCE, SCORES, TABLE_9_1_SHAPES, via_index
from experiments.lasa_methods import METHODS
from spil.io import save_text

TITLES = {
    "nll": "held-out NLL",
    "rmse": "held-out RMSE",
    "dtw": "DTW of the mean path",
    "frechet": "discrete Frechet of the mean path",
    "cond_nll": "conditional NLL (last 60 %)",
    "cond_rmse": "conditional RMSE (last 60 %)",
}
OUTCOME_COLORS = {"win": "#1f78b4", "loss": "#e31a1c", "tie": "0.6"}
NLL_LINEAR = 12.0  # nats/step: the paired NLL axes are linear up to here, logarithmic above
NLL_TICKS = (-10, -5, 0, 2, 4, 6, 8, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000)


def _label(name: str) -> str:
    return METHODS[name].label


def _methods(result: dict) -> list[str]:
    return list(next(iter(result["shapes"].values())))


def _fmt(x, digits: int = 3) -> str:
    return "n/a" if x is None else f"{x:.{digits}g}"


def markdown(result: dict) -> str:
    """The report of a run: :func:`scores_table`, :func:`comparison_table` and, when the run
    holds the Table 9.1 letters, :func:`table_9_1_markdown` of the in-sample fits."""
    lines = [
        f"Median over {len(result['shapes'])} shapes of the per-shape mean over folds:",
        "",
        scores_table(result),
        "Against SP-KL (ratio > 1: worse than SP-KL):",
        "",
        comparison_table(result),
    ]
    letters = [s for s in TABLE_9_1_SHAPES if s in result["in_sample"]["shapes"]]
    if letters:
        lines += [f"In-sample ({result['in_sample']['note']}): C_m / C_cov", ""]
        lines.append(table_9_1_markdown(result["in_sample"]["shapes"]))
    return "\n".join(lines)


def scores_table(result: dict) -> str:
    """Per method the median over shapes of every score (``n/a``: the method has no
    covariance or no clock), its edge hits (shapes with a choice at a ladder's end) and how
    many of its choices the tie rule decided (of shapes x folds)."""
    shapes = result["shapes"]
    names = _methods(result)
    n_sel = sum(len(rows[names[0]]["selected"]["folds"]) for rows in shapes.values())
    head = "| method | " + " | ".join(f"{s} ({u})" for s, (_, u) in SCORES.items())
    lines = [
        head + f" | edge hits | tie-decided (of {n_sel}) |",
        "|---|" + "---|" * (len(SCORES) + 2),
    ]
    for m in names:
        cells = []
        for s in SCORES:
            vals = [rows[m][s] for rows in shapes.values()]
            cells.append("n/a" if vals[0] is None else f"{np.median(vals):.3g}")
        hits = sum(rows[m]["edge_hit"] for rows in shapes.values())
        ties = sum(sum(rows[m]["selected"]["tie_decided"]) for rows in shapes.values())
        lines.append(f"| {_label(m)} | " + " | ".join(cells) + f" | {hits} | {ties} |")
    return "\n".join(lines) + "\n"


def comparison_table(result: dict, scores: tuple[str, ...] = tuple(SCORES)) -> str:
    """Per score of ``scores`` and method, against SP-KL: the median ratio over shapes
    [95% CI], the Wilcoxon p and wins / losses / ties (a win needs the shape's interval
    below 1; NLL: the per-step likelihood ratio ``exp(NLL - NLL_SP-KL)``); scores a method
    has not (no covariance, no clock) are left out."""
    agg = result["aggregate"]
    head = "| score | method | median ratio to SP-KL [95% CI] | Wilcoxon p | wins / losses / ties |"
    lines = [head, "|---|---|---|---|---|"]
    for s in scores:
        for m in _methods(result):
            a = None if m == REFERENCE else agg[m]["scores"].get(s)
            if a is None:
                continue
            lo, hi = a["ci95"]
            lines.append(
                f"| {s} | {_label(m)} | {a['median_ratio']:.3f} [{lo:.3f}, {hi:.3f}] | "
                f"{_fmt(a['wilcoxon_p'], 2)} | {a['wins']} / {a['losses']} / {a['ties']} |"
            )
    return "\n".join(lines) + "\n"


def table_9_1_markdown(in_sample: dict) -> str:
    """C_m / C_cov of the Table 9.1 letters from the in-sample fits."""
    letters = [s for s in TABLE_9_1_SHAPES if s in in_sample]
    lines = [
        "| method | " + " | ".join(f"{s} C_m / C_cov" for s in letters) + " |",
        "|---|" + "---|" * len(letters),
    ]
    for m in in_sample[letters[0]]:
        cells = [
            f"{in_sample[s][m]['C_m']:.3g} / {_fmt(in_sample[s][m]['C_cov'])}" for s in letters
        ]
        lines.append(f"| {_label(m)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_all(result: dict, out: Path) -> list[Path]:
    paths = []
    for score in SCORES:
        path = out / f"benchmark_lasa_{score}.png"
        if draw_paired(result, score, path):
            paths.append(path)
    figure = result["_figure"]
    shown = [s for s in FIGURE_SHAPES if s in figure] or list(figure)[:6]
    for conditional, name in ((False, "grid"), (True, "conditional")):
        paths.append(out / f"benchmark_lasa_{name}.png")
        draw_grid(result, shown, paths[-1], conditional)
    in_sample = result["in_sample"]["shapes"]
    if all(s in in_sample for s in TABLE_9_1_SHAPES):
        paths.append(out / "figure_9_1_protocol.png")
        draw_figure_9_1(result, paths[-1])
        paths.append(out / "table_9_1_protocol.md")
        save_text(paths[-1], table_9_1_markdown(in_sample))
    return paths


def draw_paired(result: dict, score: str, path: Path) -> bool:
    """One panel per method: the shapes as paired points (SP-KL's score, the method's)."""
    plt = _bench.pyplot()
    shapes, agg = result["shapes"], result["aggregate"]
    names = [m for m in _methods(result) if m != REFERENCE and score in agg[m]["scores"]]
    if not names:
        return False
    kind, unit = SCORES[score]
    n_cols = min(3, len(names))
    n_rows = int(np.ceil(len(names) / n_cols))
    fig, axes = plt.subplots(
        n_rows, n_cols, figsize=(4.2 * n_cols, 4.0 * n_rows + 0.6), layout="constrained",
        squeeze=False,
    )  # fmt: skip
    x = np.array([rows[REFERENCE][score] for rows in shapes.values()])
    for ax, m in zip(axes.ravel(), names):
        y = np.array([rows[m][score] for rows in shapes.values()])
        outcome = [rows[m]["ci95"]["vs_sp_kl"][score]["outcome"] for rows in shapes.values()]
        for o in ("tie", "loss", "win"):
            sel = np.array([c == o for c in outcome])
            if sel.any():
                ax.scatter(x[sel], y[sel], s=22, color=OUTCOME_COLORS[o], zorder=3,
                           label=f"{o} ({int(sel.sum())})")  # fmt: skip
        lo, hi = min(x.min(), y.min()), max(x.max(), y.max())
        if kind == "ratio":  # errors in mm: log axes, a factor 1.15 of margin
            from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

            ax.set_xscale("log")
            ax.set_yscale("log")
            for axis in (ax.xaxis, ax.yaxis):
                axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
                axis.set_major_formatter(FormatStrFormatter("%g"))
                axis.set_minor_formatter(NullFormatter())
            lo, hi = lo / 1.15, hi * 1.15
        else:  # nats: linear up to NLL_LINEAR, logarithmic beyond (a catastrophic fold)
            pad = 0.06 * (min(hi, NLL_LINEAR) - lo) + 1e-3 * max(abs(lo), 1.0)
            lo, hi = lo - pad, hi + pad if hi <= NLL_LINEAR else hi * 1.15
            if hi > NLL_LINEAR:
                from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullLocator

                ticks = [t for t in NLL_TICKS if lo <= t <= hi]
                ax.set_xscale("symlog", linthresh=NLL_LINEAR)
                ax.set_yscale("symlog", linthresh=NLL_LINEAR)
                for axis in (ax.xaxis, ax.yaxis):
                    axis.set_major_locator(FixedLocator(ticks))
                    axis.set_major_formatter(FormatStrFormatter("%g"))
                    axis.set_minor_locator(NullLocator())
        ax.plot([lo, hi], [lo, hi], color="k", lw=0.8, ls="--", zorder=2, label="equal")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        a = agg[m]["scores"][score]
        ax.set_title(
            f"{_label(m)}: median ratio {a['median_ratio']:.3f} "
            f"[{a['ci95'][0]:.3f}, {a['ci95'][1]:.3f}]\nWilcoxon p = {_fmt(a['wilcoxon_p'], 2)}",
            fontsize=9,
        )
        ax.set_xlabel(f"SP-KL {score} ({unit})", fontsize=8)
        ax.set_ylabel(f"{_label(m)} {score} ({unit})", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc="upper left", frameon=False)
    for ax in axes.ravel()[len(names) :]:
        ax.set_visible(False)
    n_folds = len(next(iter(shapes.values()))[REFERENCE]["ci95"]["folds"][score])
    fig.suptitle(
        f"LASA, {TITLES[score]}: one point per shape (mean over {n_folds} folds); win: the "
        "method beats SP-KL with the shape's 95% interval excluding a tie",
        fontsize=10,
    )
    _bench.save_plot(fig, path, dpi=100)
    return True


def _ellipse(mean: np.ndarray, cov: np.ndarray, k: float = 2.0) -> np.ndarray:
    theta = np.linspace(0.0, 2.0 * np.pi, 40)
    w, v = np.linalg.eigh(cov)
    return mean + k * np.c_[np.cos(theta), np.sin(theta)] @ (v * np.sqrt(np.maximum(w, 0))).T


def draw_grid(result: dict, shown: list[str], path: Path, conditional: bool) -> None:
    """Rows: shapes; columns: methods. The held-out demonstration (fold 1) in black, the
    training demonstrations in grey, the method's mean (and 2-sigma ellipses)."""
    from experiments.imitation import frame_panel

    plt = _bench.pyplot()
    figure, shapes = result["_figure"], result["shapes"]
    key = "cond_mean" if conditional else "path"
    names = [m for m in _methods(result) if not conditional or key in figure[shown[0]]["curves"][m]]
    fig, axes = plt.subplots(
        len(shown), len(names), figsize=(2.5 * len(names), 2.5 * len(shown) + 0.8),
        layout="constrained", squeeze=False,
    )  # fmt: skip
    for i, shape in enumerate(shown):
        data = figure[shape]
        demos = data["demos"]
        held = np.asarray(demos[data["held"]].positions)
        iv = via_index(len(held))
        pts = np.concatenate(demos.positions)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.08 * (hi - lo).max()
        for j, m in enumerate(names):
            ax = axes[i, j]
            for k, pos in enumerate(demos.positions):
                if k != data["held"]:
                    ax.plot(pos[:, 0], pos[:, 1], color="0.82", lw=0.7, zorder=1)
            ax.plot(held[:, 0], held[:, 1], color="k", lw=1.3, zorder=4)
            curves = data["curves"][m]
            mean = curves.get(key)
            covs = curves.get("cond_covs" if conditional else "covs")
            if mean is not None:
                if covs is not None:
                    for k in range(0, len(mean), max(1, len(mean) // 12)):
                        e = _ellipse(mean[k], covs[k])
                        ax.fill(
                            e[:, 0], e[:, 1], color=METHODS[m].color, alpha=0.25, lw=0, zorder=2
                        )
                ax.plot(mean[:, 0], mean[:, 1], color=METHODS[m].color, lw=1.5, zorder=5)
            if conditional:
                ax.plot(held[[0, iv], 0], held[[0, iv], 1], "kx", ms=6, mew=1.6, zorder=6)
            s = "cond_nll" if conditional else "nll"
            r = "cond_rmse" if conditional else ("rmse" if METHODS[m].clock else "dtw")
            fold0 = shapes[shape][m]["ci95"]["folds"]
            text = [f"{s} {fold0[s][0]:.2f}" if fold0[s][0] is not None else None,
                    f"{r} {fold0[r][0]:.2f}" if fold0[r][0] is not None else None]  # fmt: skip
            header = f"{METHODS[m].label}\n" if i == 0 else ""
            ax.set_title(header + ", ".join(t for t in text if t), fontsize=7.5,
                         color=METHODS[m].color)  # fmt: skip
            frame_panel(ax, lo, hi, pad, shape, bottom=i == len(shown) - 1, left=j == 0, size=7)
    what = (
        "conditional prediction from the first point and the point at 40 % (x); "
        "ellipses: 2 sigma of the rest"
        if conditional
        else "predicted mean path (LPV-DS: rollout from the training mean start), 2-sigma ellipses"
    )
    fig.suptitle(
        f"LASA, held-out demonstration 1 (black) against each method fitted on the other 6 "
        f"(grey): {what}; scores of this fold (nats/step, mm)",
        fontsize=9,
    )
    _bench.save_plot(fig, path, dpi=100)


def draw_figure_9_1(result: dict, path: Path) -> None:
    """Figure 9.1's layout from the in-sample fits (the thesis's figure, under the protocol's
    selected hyperparameters)."""
    from experiments import imitation

    figure = result["_figure"]
    in_sample = result["in_sample"]["shapes"]
    letters = {s: figure[s]["in_sample"] for s in TABLE_9_1_SHAPES}
    rows = {s: in_sample[s] for s in TABLE_9_1_SHAPES}
    imitation.draw_figure(
        letters, rows, path, setting="in sample, fold-median selected parameters",
        n_ref=len(next(iter(letters.values()))["reference"].means),
    )  # fmt: skip
