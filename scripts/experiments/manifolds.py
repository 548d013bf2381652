"""Thesis Figure 9.4 analogue: imitation and via-point adaptation on manifolds.

Three experiments, each demonstrations -> Riemannian GMM/GMR reference (N points) ->
manifold structured-prediction estimator (Algorithm 3) -> reproduction and adaptation:

* ``sphere``: S^2 of radius 1 cm at the origin, four U-shaped demonstrations (LASA
  ``CShape`` rotated into a U and wrapped onto the sphere by Exp at [0 0 1], 1 s each),
  via-point [-0.199 -0.98 0] cm at t = 0.35 s. The thesis's via-point is rounded to three
  digits (its norm is 1.0000005 cm), so it is projected onto the sphere (``project=True``).
* ``cylinder``: R^2 x S^1 in (r, z, phi), four demonstrations along the axis (1 cm in 1 s),
  via-point (1.51 cm, 0.5 cm, 0.863 rad) at t = 0.5 s.
* ``quaternion`` (beyond the thesis): the orientation of a polishing tool as unit
  quaternions (q ~ -q), four demonstrations, via-orientation at t = 0.6 s equal to the
  reproduced orientation turned by 0.15 rad about the tool's x axis.

Reported per experiment (keys of the JSON):

* ``max_on_manifold_err``: max over every predicted mean of the constraint violation
  (sphere: | ||p - c|| - r |; quaternion: | ||q|| - 1 |; cylinder: | ||(cos, sin)|| - 1 |);
* ``via_geodesic_err_rel``: geodesic distance of the adapted mean at the via input to the
  via-point, divided by the length scale (radius; 1 for the others);
* ``via_far_field_dev_rel`` (extra): the largest geodesic distance, relative to the length
  scale, between the adapted and the unadapted means at queries more than 0.15 s from the
  via input: the Gaussian kernel's ringing, which the via weight hardly changes;
* ``C_m``: sqrt(sum_n dist^2(s_m(x_n), mu_n)) against the Riemannian GMR reference (9.1.1
  with the geodesic distance);
* ``predict_1000_s``: batched prediction (weights, Frechet means, transported covariances)
  of 1000 queries from N = 1000 reference points, median of repeats, one BLAS thread, with
  the sphere's compiled loops when numba is installed (``compiled_loops``; the ``fast``
  extra, part of ``bench``); ``predict_1000_numpy_s`` (extra) is the same prediction on
  the numpy path, in the same run;
* ``predict_1000_cpu_s`` (extra): the same prediction in CPU seconds of the process
  (median), the steadier figure when other processes load the machine;
* ``predict_loop_s``: the per-query loop of Algorithm 3 as written (weights per query,
  fixed step eta = 0.01 on the raw weights, covariance per query), timed on
  ``loop_queries_timed`` evenly spaced queries and extrapolated to 1000
  (``loop_extrapolated``); ``loop_vs_batched_max_dist`` checks both give the same means.

Kernel: k(t, t') = exp(-kappa (t - t')^2) with t in seconds over a 1 s motion. The timed
run uses ``KAPPA = 200`` (length scale 0.05 s; ``--kappa`` to change it): it reproduces the
reference closely, and the adapted mean oscillates (rings) within a few kernel widths of the
via-point while staying close to the reproduction further away. Each
experiment is repeated, untimed, under ``protocol`` with kappa chosen by the protocol of
``benchmark_lasa.py``: leave-one-demonstration-out over ``KAPPA_GRID`` (6 candidates),
scored by the held-out geodesic RMSE (``protocol.kappa_selection``). The held-out scores
differ by well under 1 % across the grid (the spread of the demonstrations dominates them)
and the smoothest kernel wins: the via-point then moves a broad stretch of the motion (a
larger ``via_far_field_dev_rel``, side lobes rather than a narrow ringing bump), and C_m
against the reference is larger. The figures show the
protocol's run (``--quick``: the timed run, no selection). lambda = 1e-10, via weight 1e8
(via residual ~1/w, see ``with_via_points``). Figures: ``figure_9_4_sphere.png``,
``figure_9_4_cylinder.png``, ``figure_manifold_orientation.png``.

The experiment is :func:`run` (a :class:`Config` -> a dict) and :func:`plot`; the command
line is ``scripts/benchmark_manifolds.py``::

    python scripts/benchmark_manifolds.py [--json PATH] [--out DIR] [--quick]
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from spil.imitation.manifolds import (
    GeneralizedCylinder,
    ManifoldStructuredPredictionEstimator,
    Sphere,
    UnitQuaternions,
    _fused,
    fit_manifold_reference,
    quaternion_from_rotvec,
    quaternion_multiply,
    quaternion_to_matrix,
)
from spil.imitation.manifolds.demos import cylinder_demos, orientation_demos, sphere_u_demos
from spil.imitation.manifolds.frechet import frechet_mean_fixed_step, weighted_frechet_mean

KAPPA, REG, VIA_WEIGHT, ETA = 200.0, 1e-10, 1e8, 0.01
# Kernel parameters tried by the leave-one-demonstration-out selection (same budget as the
# LASA protocol: 6 candidates), in 1/s^2 on the 1-s motions.
KAPPA_GRID = (6.0, 12.0, 25.0, 50.0, 100.0, 200.0)


def select_kappa(manifold, times, points, *, n_ref, n_components=8, grid=KAPPA_GRID) -> dict:
    """Leave-one-demonstration-out choice of kappa (the protocol of ``benchmark_lasa.py``).

    For each held-out demonstration, a Riemannian GMR reference of the others (``n_ref``
    points) is fitted once and the estimator, for every ``kappa`` of ``grid``, predicts the
    held-out demonstration at its times; the score is the geodesic RMSE relative to the
    manifold's length scale, averaged over the folds. Returns the chosen ``kappa`` and the
    scores.
    """
    n_demos = points.shape[0]
    t_ref = np.linspace(0.0, 1.0, n_ref)
    scores = np.zeros((n_demos, len(grid)))
    for h in range(n_demos):
        keep = np.arange(n_demos) != h
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            reference, _ = fit_manifold_reference(
                manifold,
                times[keep].ravel(),
                points[keep].reshape(-1, points.shape[-1]),
                t_ref,
                n_components=n_components,
            )
        for j, kappa in enumerate(grid):
            est = ManifoldStructuredPredictionEstimator(manifold, kappa=kappa, reg=REG)
            pred = est.fit(reference).predict_mean(times[h])
            err = manifold.dist(pred, points[h]) / manifold.length_scale
            scores[h, j] = np.sqrt(np.mean(err**2))
    mean = scores.mean(axis=0)
    return {
        "kappa": float(grid[int(np.argmin(mean))]),
        "grid": [float(k) for k in grid],
        "cv_rmse_rel": [float(v) for v in mean],
        "folds": int(n_demos),
    }


def _experiment(
    manifold,
    times,
    points,
    via_input,
    via_point,
    *,
    project_via,
    n_ref,
    n_query,
    n_loop,
    repeats,
    kappa=KAPPA,
    n_components=8,
    timed=True,
):
    """Fit, reproduce, adapt and (``timed``) time one manifold experiment."""
    t_ref = np.linspace(0.0, 1.0, n_ref)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # slow EM convergence is reported below
        reference, gmr = fit_manifold_reference(
            manifold,
            times.ravel(),
            points.reshape(-1, points.shape[-1]),
            t_ref,
            n_components=n_components,
        )
    est = ManifoldStructuredPredictionEstimator(manifold, kappa=kappa, reg=REG, solver="auto")
    est.fit(reference)
    queries = np.linspace(0.0, 1.0, n_query)
    mu_rep, cov_rep, res = est.predict(reference.inputs, return_result=True)
    c_m = float(np.sqrt(np.sum(manifold.dist(mu_rep, reference.means) ** 2)))
    if via_point is None:  # quaternion: a via-orientation relative to the reproduction
        base = est.predict_mean([via_input])[0]
        via_point = quaternion_multiply(base, quaternion_from_rotvec([0.15, 0.0, 0.0]))
    via = manifold.check_points(np.atleast_2d(via_point), "via_point", project=project_via)
    adapted = est.with_via_points([via_input], via, weight=VIA_WEIGHT)
    mu_ad, cov_ad = adapted.predict(np.r_[via_input, queries])
    via_err = float(manifold.dist(mu_ad[0], via[0]) / manifold.length_scale)
    far = np.abs(queries - via_input) > 0.15
    far_dev = manifold.dist(mu_ad[1:][far], est.predict_mean(queries[far]))
    far_dev = float(np.max(far_dev) / manifold.length_scale)
    means = np.concatenate([mu_rep, mu_ad])
    covs = np.concatenate([cov_rep, cov_ad])
    lam_min, leak = manifold.tangent_spd_error(means, covs)
    arrays = {
        "times": times, "points": points, "reference": reference, "queries": queries,
        "reproduction": mu_rep, "reproduction_cov": cov_rep, "adapted": mu_ad[1:],
        "via": via[0], "via_input": via_input, "kappa": float(kappa),
    }  # fmt: skip
    if not timed:
        return {
            "kappa": float(kappa),
            "C_m": c_m,
            "via_geodesic_err_rel": via_err,
            "via_far_field_dev_rel": far_dev,
            "max_on_manifold_err": float(np.max(manifold.on_manifold_error(means))),
        }, arrays

    predict_s = _bench.median_time(lambda: est.predict(queries), repeats=repeats)
    predict_cpu_s = _bench.median_cpu_time(lambda: est.predict(queries), repeats=repeats)
    compiled = _fused.enabled(n_query * n_ref)
    _fused.USE_NUMBA = False  # the same prediction on the numpy path, for comparison
    try:
        predict_numpy_s = _bench.median_time(lambda: est.predict(queries), repeats=repeats)
    finally:
        _fused.USE_NUMBA = True
    wbar = est.effective_weights(queries)
    mean_q = weighted_frechet_mean(manifold, reference.means, wbar).means
    breakdown = {
        "weights": _bench.median_time(lambda: est.effective_weights(queries), repeats=repeats),
        "frechet_mean": _bench.median_time(
            lambda: weighted_frechet_mean(manifold, reference.means, wbar), repeats=repeats
        ),
        "transported_covariance": _bench.median_time(
            lambda: manifold.weighted_transported_covariance(
                mean_q, reference.means, reference.covariances, wbar
            ),
            repeats=repeats,
        ),
    }
    # Algorithm 3 as written, one query at a time.
    loop_idx = np.unique(np.linspace(0, n_query - 1, n_loop).round().astype(int))
    loop_means = []
    start = time.perf_counter()
    for x in queries[loop_idx]:
        alpha = est.weights_solver_.weights(np.array([[x]]))[0]
        mu_q, _ = frechet_mean_fixed_step(manifold, reference.means, alpha, eta=ETA, tol=est.tol)
        moved = manifold.transport_covariance(reference.means, mu_q[None], reference.covariances)
        _ = np.einsum("n,nab->ab", alpha, moved) / alpha.sum()
        loop_means.append(mu_q)
    loop_s = (time.perf_counter() - start) / len(loop_idx) * n_query
    batched = est.predict_mean(queries[loop_idx])
    loop_gap = float(np.max(manifold.dist(np.array(loop_means), batched)))
    metrics = {
        "max_on_manifold_err": float(np.max(manifold.on_manifold_error(means))),
        "via_geodesic_err_rel": via_err,
        "via_far_field_dev_rel": far_dev,
        "C_m": c_m,
        "kappa": float(kappa),
        "predict_1000_s": predict_s,
        "predict_1000_numpy_s": predict_numpy_s,
        "predict_1000_cpu_s": predict_cpu_s,
        "compiled_loops": compiled,
        "predict_loop_s": loop_s,
        "predict_breakdown_s": breakdown,
        "loop_extrapolated": bool(len(loop_idx) < n_query),
        "loop_queries_timed": int(len(loop_idx)),
        "loop_vs_batched_max_dist": loop_gap,
        "speedup_loop_over_batched": loop_s / predict_s,
        "n_reference": int(n_ref),
        "n_inducing": int(len(getattr(est.weights_solver_, "inducing_", est.reference_.inputs))),
        "n_queries": int(n_query),
        "frechet_iterations": int(res.n_iter),
        "frechet_max_grad_norm": float(res.grad_norm.max()),
        "min_tangent_eigenvalue": float(lam_min.min()),
        "max_normal_leak": float(leak.max()),
        "gmm_converged": bool(gmr.gmm.converged_),
    }
    return metrics, arrays


# ----------------------------------------------------------------------- figures
def _panel_axes(n, width=4.6, height=4.2, title=""):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n, figsize=(width * n, height), layout="constrained", squeeze=False)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig, axes[0]


def _legend_below(fig, axes):
    handles, labels = {}, {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
            labels[lab] = lab
    fig.legend(
        list(handles.values()), list(labels), loc="outside lower center", ncol=5, fontsize=8,
        frameon=False,
    )  # fmt: skip


def _sphere_figure(sphere, a, path):
    """Three panels in geodesic (azimuthal-equidistant) coordinates around the centre of
    the demonstrations: Log at that point, expressed in a tangent basis, in cm."""

    pts = a["points"].reshape(-1, 3)
    centre = sphere.project(pts.mean(axis=0))
    basis = sphere.tangent_basis(centre)  # (3, 2)

    def flat(q):
        q = np.atleast_2d(q)
        return sphere.log(np.broadcast_to(centre, q.shape), q) @ basis

    kappa = a.get("kappa")
    fig, axes = _panel_axes(
        3,
        title="Figure 9.4 analogue, sphere S^2 (radius 1 cm): geodesic coordinates around "
        f"the demonstrations' centre (kappa = {kappa:g} 1/s^2 by leave-one-out)",
    )
    titles = ("demonstrations", "reproduction", "adaptation (via-point at t = 0.35 s)")
    for ax, title in zip(axes, titles):
        for i, demo in enumerate(a["points"]):
            ax.plot(*flat(demo).T, color="0.6", lw=1, label="demonstrations" if i == 0 else None)
        if title == "reproduction":
            ax.plot(*flat(a["reference"].means).T, color="k", ls="--", lw=2,
                    label="Riemannian GMR reference")  # fmt: skip
            ax.plot(*flat(a["reproduction"]).T, color="#1b9e77", lw=1.6, label="SP (ours)")
            _sphere_ellipses(ax, sphere, a["reproduction"], a["reproduction_cov"], flat)
        if title.startswith("adaptation"):
            ax.plot(*flat(a["reproduction"]).T, color="#1b9e77", lw=1.0, ls=":",
                    label="SP, before adaptation")  # fmt: skip
            ax.plot(*flat(a["adapted"]).T, color="#1b9e77", lw=2, label="SP, adapted")
            ax.plot(*flat(a["via"]).T, "*", color="#e31a1c", ms=14, label="via-point")
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("geodesic u (cm)", fontsize=8)
        ax.set_ylabel("geodesic v (cm)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3, color="0.9")
    _legend_below(fig, axes)
    _bench.save_plot(fig, path, dpi=110)


def _sphere_ellipses(ax, sphere, means, covs, flat, n_ellipses=12):
    """One-sigma ellipses of tangent covariances, drawn on the sphere by Exp and flattened."""
    angle = np.linspace(0, 2 * np.pi, 60)
    circle = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    every = max(1, len(means) // n_ellipses)
    for k, (mu, cov) in enumerate(zip(means[::every], covs[::every])):
        chol = np.linalg.cholesky(sphere.covariance_to_intrinsic(mu, cov))
        ring = sphere.exp(mu[None], sphere.from_intrinsic(np.tile(mu, (60, 1)), circle @ chol.T))
        ax.fill(*flat(ring).T, color="#1b9e77", alpha=0.2, lw=0,
                label="SP 1-sigma" if k == 0 else None)  # fmt: skip


def _cylinder_figure(cyl, a, path):
    """R^2 x S^1 unrolled: angle phi against height z, and radius r against time."""

    def rzphi(q):
        return cyl.to_cylindrical(np.atleast_2d(q))

    kappa = a.get("kappa")
    fig, axes = _panel_axes(
        3,
        width=4.4,
        height=3.8,
        title="Figure 9.4 analogue, generalised cylinder R^2 x S^1 in (r, z, phi) "
        f"(kappa = {kappa:g} 1/s^2 by leave-one-out)",
    )
    t_ref = a["reference"].inputs[:, 0]
    t_q = a["queries"]
    for i, (demo, t) in enumerate(zip(a["points"], a["times"])):
        c = rzphi(demo)
        lab = "demonstrations" if i == 0 else None
        for ax in axes[:2]:
            ax.plot(c[:, 1], c[:, 2], color="0.6", lw=1, label=lab)
        axes[2].plot(t, c[:, 0], color="0.6", lw=1, label=lab)
    ref, rep, ad = rzphi(a["reference"].means), rzphi(a["reproduction"]), rzphi(a["adapted"])
    via = rzphi(a["via"])[0]
    axes[0].plot(ref[:, 1], ref[:, 2], "k--", lw=2, label="Riemannian GMR reference")
    axes[0].plot(rep[:, 1], rep[:, 2], color="#1b9e77", lw=1.6, label="SP (ours)")
    axes[1].plot(rep[:, 1], rep[:, 2], color="#1b9e77", lw=1.0, ls=":",
                 label="SP, before adaptation")  # fmt: skip
    axes[1].plot(ad[:, 1], ad[:, 2], color="#1b9e77", lw=2, label="SP, adapted")
    axes[1].plot(via[1], via[2], "*", color="#e31a1c", ms=14, label="via-point")
    axes[2].plot(t_ref, ref[:, 0], "k--", lw=2)
    axes[2].plot(t_ref, rep[:, 0], color="#1b9e77", lw=1.0, ls=":")
    axes[2].plot(t_q, ad[:, 0], color="#1b9e77", lw=2)
    axes[2].plot(a["via_input"], via[0], "*", color="#e31a1c", ms=14)
    titles = ("reproduction", "adaptation (via-point at t = 0.5 s)", "radius over time")
    for ax, title in zip(axes, titles):
        ax.set_title(title, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3, color="0.9")
    for ax in axes[:2]:
        ax.set_xlabel("z (cm)", fontsize=8)
        ax.set_ylabel("phi (rad)", fontsize=8)
    axes[2].set_xlabel("t (s)", fontsize=8)
    axes[2].set_ylabel("r (cm)", fontsize=8)
    _legend_below(fig, axes)
    _bench.save_plot(fig, path, dpi=110)


def _orientation_figure(a, path):
    """Tool axis (third column of R) and tool x axis traced on the unit sphere."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(10, 5))
    for k, (col, name) in enumerate(((2, "tool axis z"), (0, "tool axis x"))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        for demo in a["points"]:
            ax.plot(*quaternion_to_matrix(demo)[:, :, col].T, color="0.5", linewidth=1)
        ax.plot(
            *quaternion_to_matrix(a["reproduction"])[:, :, col].T,
            "b--",
            linewidth=1.5,
            label="reproduction",
        )
        ax.plot(*quaternion_to_matrix(a["adapted"])[:, :, col].T, "g", linewidth=2, label="adapted")
        ax.scatter(
            *quaternion_to_matrix(a["via"])[:, col],
            color="r",
            marker="*",
            s=250,
            label="via-orientation",
        )
        ax.set_title(name)
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=110)


@dataclass(frozen=True)
class Config:
    """``quick``: small run for tests (N = 200, 200 queries, 3 loop queries, ``KAPPA`` fixed
    instead of selected); ``kappa``: kernel parameter (1/s^2) of the timed run (``None``:
    ``KAPPA``); the figures use the kappa chosen by leave-one-demonstration-out."""

    quick: bool = False
    kappa: float | None = None

    def __post_init__(self) -> None:
        if self.kappa is not None and not (np.isfinite(self.kappa) and self.kappa > 0):
            raise ValueError(f"kappa must be a positive finite number, got {self.kappa!r}")


def run(config: Config) -> dict:
    """Sphere, cylinder and quaternion experiments plus ``meta``; ``_arrays`` (the curves of
    the figures) stays in memory for :func:`plot`."""
    size = (
        dict(n_ref=200, n_query=200, n_loop=3, repeats=2)
        if config.quick
        else dict(n_ref=1000, n_query=1000, n_loop=10, repeats=7)
    )
    n_demo = 50 if config.quick else 200

    result, arrays = {}, {}
    n_ref_select = 200  # reference points of the selection folds

    def one(name, manifold, t, p, via_input, via_point, project_via):
        fixed = KAPPA if config.kappa is None else config.kappa
        result[name], arrays[name] = _experiment(
            manifold, t, p, via_input, via_point, project_via=project_via, kappa=fixed, **size
        )
        if config.quick:
            return
        chosen = select_kappa(manifold, t, p, n_ref=n_ref_select)
        metrics, arrays[name] = _experiment(
            manifold, t, p, via_input, via_point, project_via=project_via,
            kappa=chosen["kappa"], timed=False, **size,
        )  # fmt: skip
        result[name]["protocol"] = {"kappa_selection": chosen, **metrics}

    sphere = Sphere(2, radius=1.0)
    t, p = sphere_u_demos(sphere, n_points=n_demo)
    one("sphere", sphere, t, p, 0.35, [-0.199, -0.98, 0.0], True)
    cyl = GeneralizedCylinder()
    t, p = cylinder_demos(n_points=n_demo)
    one("cylinder", cyl, t, p, 0.5, cyl.from_cylindrical([1.51, 0.5, 0.863]), False)
    quat = UnitQuaternions()
    t, q = orientation_demos(n_points=n_demo)
    one("quaternion", quat, t, q, 0.6, None, False)

    # Machine-load calibration: one float64 arctan over 1e6 entries is about a third of one
    # Frechet pass on the sphere, so the timings above scale with this number.
    calib = np.random.default_rng(0).uniform(-1, 1, (1000, 1000))
    result["meta"] = {
        **_bench.machine_notes(),
        "calibration_arctan_1e6_s": _bench.median_time(lambda: np.arctan(calib), repeats=7),
        "kappa": config.kappa
        if config.kappa is not None
        else "selected per experiment "
        "(leave-one-demonstration-out over kappa_grid, geodesic RMSE; see kappa_selection)",
        "kappa_grid": list(KAPPA_GRID),
        "reg": REG,
        "via_weight": VIA_WEIGHT,
        "loop_eta": ETA,
        "solver": "auto (exact Cholesky up to N = 200, adaptive Nystrom beyond: n_inducing)",
        "frechet_tol": "||grad Fbar|| <= 2e-10 L (normalised weights)",
        "predict_1000_s": "est.predict(1000 queries): weights + Frechet means + covariances, "
        "with the compiled loops when compiled_loops (numba), else numpy",
        "predict_1000_numpy_s": "the same prediction on the numpy path",
        "predict_loop_s": "Algorithm 3 per query (eta = 0.01), timed on loop_queries_timed "
        "queries and extrapolated to n_queries",
        "quick": bool(config.quick),
    }
    result["_arrays"] = {"manifolds": (sphere, cyl), **arrays}
    return result


def plot(result: dict, out: str | Path) -> list[Path]:
    """Figure 9.4 analogues (sphere, cylinder) and the orientation figure under ``out``."""
    out, arrays = Path(out), result["_arrays"]
    sphere, cyl = arrays["manifolds"]
    paths = [
        out / "figure_9_4_sphere.png",
        out / "figure_9_4_cylinder.png",
        out / "figure_manifold_orientation.png",
    ]
    _sphere_figure(sphere, arrays["sphere"], paths[0])
    _cylinder_figure(cyl, arrays["cylinder"], paths[1])
    _orientation_figure(arrays["quaternion"], paths[2])
    return paths


def report(result: dict) -> str:
    """One console line per manifold."""
    lines = []
    for name in ("sphere", "cylinder", "quaternion"):
        r = result[name]
        lines.append(
            f"{name:10s} on-manifold {r['max_on_manifold_err']:.1e}"
            f"  via {r['via_geodesic_err_rel']:.1e}"
            f"  C_m {r['C_m']:.2e}  predict {r['predict_1000_s'] * 1e3:.1f} ms"
            f" (cpu {r['predict_1000_cpu_s'] * 1e3:.1f} ms)"
            f" (numpy path {r['predict_1000_numpy_s'] * 1e3:.1f} ms)"
            f"  loop {r['predict_loop_s']:.1f} s"
        )
    return "\n".join(lines)
