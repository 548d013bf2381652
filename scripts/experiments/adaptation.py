"""Trajectory adaptation: thesis Figures 9.2, 9.3 and 12.1 analogues and online via-point timing.

Cases (``cases`` in the JSON), each with ProMP (Gaussian conditioning), KMP (via-point
insertion) and SP-KL (weighted via-point rows, :func:`spil.imitation.adaptation.with_via_points`):

* ``cshape_start`` / ``cshape_mid`` / ``cshape_end`` (Fig. 9.2): LASA CShape, a position
  via-point at t = 0, 0.5, 1.0 s (the thesis's [5 6], [-5 0], [10 -9] cm; the C lasts 1 s).
* ``jshape_pos_vel`` (Fig. 9.3): LASA JShape lasting 2 s, at t = 1 s the position [5 -12] cm
  and the velocity [-25 -30] cm/s. SP uses the position+velocity estimator with derivative
  kernels (:class:`spil.imitation.adaptation.KinematicEstimator`), KMP its position+velocity
  form, ProMP conditions on position and velocity features.

Scaling the thesis's via-points to LASA. LASA is in millimetres with its own frame, and the
thesis's letters are not published; its via-points lie within a 20 cm box, so we map the
thesis's coordinates affinely onto each letter's bounding box: ``p_mm = c + s p_cm`` with
``c`` the centre of the GMR reference's bounding box and ``s = extent_mm / 20 cm``
(``extent`` = the larger side of the box; about 2.3 mm per thesis-cm for both letters).
Velocities scale by the same ``s`` (cm/s -> mm/s on the 2-s clock).

Metrics. ``via_pos_err_rel`` = ``||mu(t_v) - p_v|| / extent``; ``via_vel_err_rel`` =
``||dmu/dt(t_v) - v_v|| / extent_vel`` with ``extent_vel`` the larger side of the reference
velocities' bounding box; ``fidelity_outside`` = ``C_m`` (thesis 9.1.1,
:mod:`spil.imitation.metrics`) between the adapted mean and the *unadapted GMR reference*
on the reference grid restricted to ``|z - z_v| > 0.1`` in normalised time (= seconds for
the C, +-0.2 s for the J).

Hyperparameters. SP: the thesis's ``kappa = 6`` on time in seconds (9.1.1) and
``lambda = 1e-8`` (as in ``benchmark_imitation.py``), hard via-points (``weight = inf``). For
the J-shape the velocity rows are weighted by ``1e-2 s^2`` relative to the position rows:
(7.16) weighs position residuals (mm) and velocity residuals (mm/s) equally, which makes every
*local* deviation expensive (a bump of height h and width l costs velocity residuals ~ h / l)
and turns a via-point into a shift of the whole trajectory (``variants`` reports the
equal-weight result, and ``sp_kl_min_jerk`` the jerk-minimising variant of 7.4 with
zero-acceleration rows weighted ``1e-4 s^4``, with the integrated squared jerk of both).
ProMP: 30 basis functions; KMP: the baseline's defaults (Huang et al.).

Read the numbers with ``unadapted_fidelity_outside`` (the same C_m before adaptation): most
of KMP's ``fidelity_outside`` at its defaults is its reproduction error on millimetre data
(``lambda1 Sigma`` shrinks the mean), not the via-point. ``variants`` therefore repeats the
comparison with matched kernel widths and KMP's ``lambda1 = 1e-3``: there the gap narrows,
and with the narrowest kernel KMP can edge SP in the mid-point case; we report it as is.

Online (``online``): an SP-KL model (exact solver) fitted on a CShape reference of
``n_ref = 1000`` points; ``add_via_point_s`` is the median time of adding one via-point to
the fitted model (bordered Cholesky, no refit), ``refit_s`` the median time of fitting the
same adapted model from scratch (``sample_weight`` with the equivalent ``reg``). Both with
one BLAS thread. The via-points carry a covariance; ``add_via_point_default_covariance_s``
times the same without one (the estimator's prediction at ``t_v`` is then computed, one extra
``predict`` call).

Figure 12.1 analogue (``transfer``): a 3-D probabilistic trajectory (GMR on synthetic
demonstrations of a helix) bent by moving four control points with the covariance-weighted
thin-plate spline (:func:`spil.imitation.adaptation.transfer_reference`, kernel ``-r``). Five
more landmarks stay in place: in 3-D four landmarks alone fix an affine map exactly, which
would not bend anything.

Usage::

    python scripts/benchmark_adaptation.py [--json PATH] [--out DIR] [--quick]

(the command line of this experiment: :func:`run` a :class:`Config`, :func:`plot` the result)

Figures only with ``--out``; ``--json PATH`` writes only that file.

Protocol (``protocol.cshape``): Figure 9.2's three cases again with the hyperparameters the
LASA benchmark's selection (:func:`experiments.lasa.select_params`) picks on the CShape by
leave-one-demonstration-out over its 7 demonstrations, by the held-out Gaussian NLL (ProMP
basis count and covariance regulariser, KMP kernel width, lambda1 and lambda2, SP kappa,
lambda and covariance form), every method on the reference's clock in seconds, the
via-points at the same normalised times; figure ``figure_9_2_adaptation_protocol.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import numpy as np

from spil._util.linalg import is_spd
from spil.imitation.adaptation import (
    KinematicEstimator,
    ViaPoint,
    integrated_squared_jerk,
    transfer_reference,
    with_via_points,
)
from spil.imitation.baselines import KMP, ProMP
from spil.imitation.data import Demonstrations, load_lasa
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.gmr import fit_reference
from spil.imitation.metrics import mean_error
from spil.imitation.reference import ReferenceTrajectory

THESIS_BOX_CM = 20.0
C_CASES = {
    "cshape_start": (0.0, (5.0, 6.0)),
    "cshape_mid": (0.5, (-5.0, 0.0)),
    "cshape_end": (1.0, (10.0, -9.0)),
}
C_DURATION = 1.0
J_DURATION = 2.0
J_TIME = 1.0  # seconds
J_POSITION_CM = (5.0, -12.0)
J_VELOCITY_CM_S = (-25.0, -30.0)
WINDOW = 0.1  # normalised time
SP_KAPPA = 6.0  # on seconds (thesis 9.1.1)
SP_REG = 1e-8
SP_VELOCITY_WEIGHT = 1e-2
SP_ACCELERATION_WEIGHT = 1e-4  # zero-acceleration rows of the jerk variant (7.25), in s^4
N_STATES = 10
METHODS = ("promp", "kmp", "sp_kl")
# ProMP's weight-covariance regulariser for adaptation. With the 1e-6 default the 7-demo
# weight covariance is nearly singular, and conditioning on an end point outside the
# demonstrated variability excites unconstrained weight directions (C-shape end point:
# fidelity 809); 1e-2 removes that artefact (fidelity 34) and changes the other cases by
# under 2%, so the comparison is against a sanely regularised ProMP.
PROMP_COV_REG = 1e-2
# Sensitivity (``variants``): SP and KMP with matched kernel widths (KMP's h acts on a 2-s
# clock, so h = kappa_normalised / 4) and KMP's lambda1 lowered for millimetre data.
C_VARIANTS = {
    "matched_kernel_100": (100.0, {"kernel_h": 25.0, "lambda1": 1e-3}),
    "matched_kernel_400": (400.0, {"kernel_h": 100.0, "lambda1": 1e-3}),
}
J_VARIANTS = {"matched_kernel_100": (25.0, {"kernel_h": 25.0, "lambda1": 1e-3})}


# ----------------------------------------------------------------------------- utilities
def thesis_frame(means: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Centre, mm-per-thesis-cm scale and extent of a reference's bounding box."""
    lo, hi = means.min(axis=0), means.max(axis=0)
    extent = float((hi - lo).max())
    return 0.5 * (lo + hi), extent / THESIS_BOX_CM, extent


def outside(z: np.ndarray, z_v: float) -> np.ndarray:
    return np.abs(z - z_v) > WINDOW


def c_shape(n_ref: int, n_demo_points: int) -> tuple[dict, dict]:
    demos = load_lasa("CShape", n_points=n_demo_points)
    ref = fit_reference(demos, n_components=N_STATES, n_points=n_ref)
    ref = ReferenceTrajectory(ref.inputs, ref.means, ref.covariances, C_DURATION)
    center, scale, extent = thesis_frame(ref.means)
    targets = {case: center + scale * np.asarray(p) for case, (_, p) in C_CASES.items()}
    promp = ProMP(n_basis=30, cov_reg=PROMP_COV_REG).fit(demos)
    main_cases, unadapted, plot = _c_cases(ref, targets, extent, promp, SP_KAPPA, {})
    variants = {}
    for label, (sp_kappa, kmp_params) in C_VARIANTS.items():
        cases, unad, _ = _c_cases(ref, targets, extent, None, sp_kappa, kmp_params)
        variants[label] = {"cases": cases, "unadapted_fidelity_outside": unad}
    meta = {"extent_mm": extent, "mm_per_thesis_cm": scale, "center_mm": center.tolist()}
    plot["reference"] = ref.means
    return {
        "cases": main_cases,
        "unadapted": unadapted,
        "variants": variants,
        "meta": meta,
    }, plot


PROTOCOL_METHODS = ("promp", "kmp", "sp_kl")


def c_shape_protocol(n_ref: int, n_demo_points: int) -> tuple[dict, dict]:
    """Figure 9.2's cases under the LASA protocol (:mod:`experiments.lasa`): every method on the
    reference's own clock in seconds (``T`` = the demonstrations' mean duration), with the
    hyperparameters that the protocol's selection picks on the CShape (leave-one-out over
    its 7 demonstrations by the held-out Gaussian NLL, the grids widened until the choice is
    interior). The via-points sit at the same normalised times (``t_v = z_v T``) and
    targets as in :func:`c_shape`; ProMP's covariance regulariser is the protocol's too (no
    hand-set ``PROMP_COV_REG``)."""
    from experiments import lasa

    demos = load_lasa("CShape", n_points=n_demo_points)
    ref = fit_reference(demos, n_components=N_STATES, n_points=n_ref).in_seconds()
    duration = ref.duration
    z = ref.inputs[:, 0] / duration
    center, scale, extent = thesis_frame(ref.means)
    cases, unadapted, params = {}, {}, {}
    plot = {"reference": ref.means, "cases": {}}
    models = {}
    for name in PROTOCOL_METHODS:
        params[name] = lasa.select_params(name, demos)
        models[name] = lasa.fit_method(name, params[name], demos, ref)
    for case, (z_v, p_cm) in C_CASES.items():
        target = center + scale * np.asarray(p_cm)
        t_v = z_v * duration
        mask = outside(z, z_v)
        cases[case], unadapted[case] = {}, {}
        plot["cases"][case] = {"target": target, "means": {}, "fidelity": {}}
        for name, model in models.items():
            if name == "promp":
                adapted = model.with_via_points([z_v], positions=[target])
                query, at_via = z, np.array([z_v])
            elif name == "kmp":
                adapted = model.with_via_points([t_v], positions=[target])
                query, at_via = z[:, None] * duration, np.array([[t_v]])
            else:
                adapted = with_via_points(model, ViaPoint(t_v, position=target))
                query, at_via = z[:, None] * duration, np.array([[t_v]])
            mean = adapted.predict(query)[0]
            mean_v = adapted.predict(at_via)[0][0]
            cases[case][name] = {
                "via_pos_err_rel": float(np.linalg.norm(mean_v - target) / extent),
                "fidelity_outside": mean_error(mean[mask], ref.means[mask]),
            }
            unadapted[case][name] = mean_error(model.predict(query)[0][mask], ref.means[mask])
            plot["cases"][case]["means"][name] = mean
            plot["cases"][case]["fidelity"][name] = cases[case][name]["fidelity_outside"]
    result = {
        "cases": cases,
        "unadapted_fidelity_outside": unadapted,
        "params": params,
        "duration_s": duration,
        "folds": demos.n_demos,
        "setting": "benchmark_lasa.py's selection on the CShape: leave-one-demonstration-out "
        "by the held-out Gaussian NLL over widening grids, every method on the reference's "
        "clock in seconds",
    }
    return result, plot


def _c_cases(ref, targets, extent, promp, sp_kappa, kmp_params):
    """Metrics of every C case for ProMP (if given), KMP and SP-KL with these settings."""
    z = ref.inputs[:, 0]
    models = {
        "kmp": KMP(**kmp_params).fit(ref),
        "sp_kl": StructuredPredictionEstimator(
            kappa=sp_kappa, reg=SP_REG, mode="kl", solver="exact"
        ).fit(ref.in_seconds()),
    }
    if promp is not None:
        models = {"promp": promp, **models}
    inputs = {"promp": z, "kmp": z, "sp_kl": z * C_DURATION}
    cases, unadapted, plot = {}, {}, {"cases": {}}
    for case, (t_v, _) in C_CASES.items():
        z_v = t_v / C_DURATION
        target = targets[case]
        mask = outside(z, z_v)
        cases[case], unadapted[case] = {}, {}
        plot["cases"][case] = {"target": target, "means": {}, "fidelity": {}}
        for name, model in models.items():
            if name == "sp_kl":
                adapted = with_via_points(model, ViaPoint(t_v, position=target))
                at_via = [t_v]
            else:
                adapted = model.with_via_points([z_v], positions=[target])
                at_via = [z_v]
            mean = adapted.predict(inputs[name])[0]
            mean_v = adapted.predict(np.asarray(at_via))[0][0]
            cases[case][name] = {
                "via_pos_err_rel": float(np.linalg.norm(mean_v - target) / extent),
                "fidelity_outside": mean_error(mean[mask], ref.means[mask]),
            }
            base = model.predict(inputs[name])[0]
            unadapted[case][name] = mean_error(base[mask], ref.means[mask])
            plot["cases"][case]["means"][name] = mean
            plot["cases"][case]["fidelity"][name] = cases[case][name]["fidelity_outside"]
    return cases, unadapted, plot


def j_shape(n_ref: int, n_demo_points: int) -> tuple[dict, dict]:
    lasa = load_lasa("JShape", n_points=n_demo_points)
    times = [z * J_DURATION for z in lasa.normalized_times]
    positions = list(lasa.positions)
    velocities = [np.gradient(p, t, axis=0) for p, t in zip(positions, times)]
    demos = Demonstrations(positions, times, name="JShape")
    pv_demos = Demonstrations([np.hstack([p, v]) for p, v in zip(positions, velocities)], times)
    ref_pv = fit_reference(pv_demos, n_components=N_STATES, n_points=n_ref)
    ref_pv = ReferenceTrajectory(ref_pv.inputs, ref_pv.means, ref_pv.covariances, J_DURATION)
    z = ref_pv.inputs[:, 0]
    mu, vel = ref_pv.means[:, :2], ref_pv.means[:, 2:]
    ref_pos_s = ReferenceTrajectory(z * J_DURATION, mu, ref_pv.covariances[:, :2, :2], J_DURATION)
    center, scale, extent = thesis_frame(mu)
    extent_vel = float(np.ptp(vel, axis=0).max())
    target_p = center + scale * np.asarray(J_POSITION_CM)
    target_v = scale * np.asarray(J_VELOCITY_CM_S)
    z_v = J_TIME / J_DURATION
    mask = outside(z, z_v)
    via = ViaPoint(J_TIME, position=target_p, velocity=target_v)

    def metrics(pos, pos_v, vel_v):
        return {
            "via_pos_err_rel": float(np.linalg.norm(pos_v - target_p) / extent),
            "via_vel_err_rel": float(np.linalg.norm(vel_v - target_v) / extent_vel),
            "fidelity_outside": mean_error(pos[mask], mu[mask]),
        }

    def run_promp():
        base = ProMP(n_basis=30, cov_reg=PROMP_COV_REG).fit(demos)
        adapted = base.with_via_points([z_v], positions=[target_p], velocities=[target_v])
        full = adapted.predict(z, velocity=True)[0]
        at_v = adapted.predict([z_v], velocity=True)[0][0]
        return metrics(full[:, :2], at_v[:2], at_v[2:]), base.predict(z)[0], full

    def run_kmp(params):
        base = KMP(velocity=True, duration=J_DURATION, **params).fit(ref_pv)
        adapted = base.with_via_points([z_v], positions=[target_p], velocities=[target_v])
        full = adapted.predict(z)[0]
        at_v = adapted.predict([z_v])[0][0]
        return metrics(full[:, :2], at_v[:2], at_v[2:]), base.predict(z)[0][:, :2], full

    def run_sp(kappa, velocity_weight, minimize_jerk=False):
        base = KinematicEstimator(
            kappa=kappa,
            reg=SP_REG,
            velocity_weight=velocity_weight,
            minimize_jerk=minimize_jerk,
            acceleration_weight=SP_ACCELERATION_WEIGHT,
        )
        base.fit(ref_pos_s, velocities=vel)
        adapted = base.with_via_points(via)
        t = z * J_DURATION
        full = np.hstack([adapted.predict_derivative(t, 0), adapted.predict_derivative(t, 1)])
        m = metrics(
            full[:, :2],
            adapted.predict_derivative(J_TIME)[0],
            adapted.predict_derivative(J_TIME, 1)[0],
        )
        m["integrated_squared_jerk"] = integrated_squared_jerk(adapted, t)
        return m, base.predict_derivative(t), full

    runs = {
        "promp": run_promp(),
        "kmp": run_kmp({}),
        "sp_kl": run_sp(SP_KAPPA, SP_VELOCITY_WEIGHT),
    }
    variant_runs = {
        "sp_kl_equal_weights": run_sp(SP_KAPPA, 1.0),
        "sp_kl_min_jerk": run_sp(SP_KAPPA, SP_VELOCITY_WEIGHT, minimize_jerk=True),
        **{f"{label}_kmp": run_kmp(kmp_params) for label, (_, kmp_params) in J_VARIANTS.items()},
        **{
            f"{label}_sp_kl": run_sp(sp_kappa, SP_VELOCITY_WEIGHT)
            for label, (sp_kappa, _) in J_VARIANTS.items()
        },
    }
    case = {
        name: {k: v for k, v in r[0].items() if k != "integrated_squared_jerk"}
        for name, r in runs.items()
    }
    unadapted = {name: mean_error(r[1][mask], mu[mask]) for name, r in runs.items()}
    variants = {
        name: dict(r[0], unadapted_fidelity_outside=mean_error(r[1][mask], mu[mask]))
        for name, r in variant_runs.items()
    }
    variants["sp_kl_integrated_squared_jerk"] = runs["sp_kl"][0]["integrated_squared_jerk"]
    shown = {**runs, "sp_kl_equal_weights": variant_runs["sp_kl_equal_weights"]}
    plot = {
        "reference": mu,
        "reference_velocity": vel,
        "means": {name: r[2][:, :2] for name, r in shown.items()},
        "vel": {name: r[2][:, 2:] for name, r in shown.items()},
        "fidelity": {name: r[0]["fidelity_outside"] for name, r in shown.items()},
        "target_p": target_p,
        "target_v": target_v,
        "z": z,
    }
    meta = {
        "extent_mm": extent,
        "extent_vel_mm_s": extent_vel,
        "mm_per_thesis_cm": scale,
        "target_position_mm": target_p.tolist(),
        "target_velocity_mm_s": target_v.tolist(),
        "sp_velocity_weight_s2": SP_VELOCITY_WEIGHT,
    }
    return {"case": case, "unadapted": unadapted, "variants": variants, "meta": meta}, plot


def online(n_ref: int, n_demo_points: int, repeats: int) -> dict:
    demos = load_lasa("CShape", n_points=n_demo_points)
    ref = fit_reference(demos, n_components=N_STATES, n_points=n_ref)
    ref = ReferenceTrajectory(ref.inputs, ref.means, ref.covariances, C_DURATION).in_seconds()
    params = {"kappa": SP_KAPPA, "reg": SP_REG, "mode": "kl"}
    est = StructuredPredictionEstimator(solver="exact", **params).fit(ref)
    rng = np.random.default_rng(0)
    t_vias = rng.uniform(0.05, 0.95, size=repeats)
    offsets = rng.normal(scale=5.0, size=(repeats, 2))
    mean_v, cov_v = est.predict(t_vias)
    vias = [
        ViaPoint(t, position=m + off, covariance=c, weight=1e6)
        for t, m, off, c in zip(t_vias, mean_v, offsets, cov_v)
    ]
    vias_no_cov = [ViaPoint(v.input, position=v.position, weight=v.weight) for v in vias]

    def adder(points):
        counter = iter(range(10**9))
        return lambda: with_via_points(est, points[next(counter) % repeats])

    add_s = _bench.median_time(adder(vias), repeats=repeats, warmup=3)
    add_default_s = _bench.median_time(adder(vias_no_cov), repeats=repeats, warmup=3)
    batch = 5
    add_batch_s = _bench.median_time(
        lambda: with_via_points(est, vias[:batch]), repeats=max(3, repeats // 4), warmup=2
    )

    via = vias[0]
    x_aug = np.r_[ref.inputs[:, 0], via.input]
    weights = np.r_[np.ones(n_ref), via.weight]
    ref_aug = ReferenceTrajectory(
        x_aug,
        np.vstack([ref.means, via.position]),
        np.concatenate([ref.covariances, via.covariance[None]]),
    )
    # reg' = lambda N / N' makes the refit the same model as the update (tested).
    refit_params = dict(params, reg=SP_REG * n_ref / weights.sum())

    def refit():
        StructuredPredictionEstimator(solver="exact", **refit_params).fit(
            ref_aug, sample_weight=weights
        )

    refit_s = _bench.median_time(refit, repeats=max(3, repeats // 10), warmup=1)
    q = np.linspace(0, 1, 500)
    same = float(
        np.abs(
            with_via_points(est, via).predict(q)[0]
            - StructuredPredictionEstimator(solver="exact", **refit_params)
            .fit(ref_aug, sample_weight=weights)
            .predict(q)[0]
        ).max()
    )
    nys = StructuredPredictionEstimator(solver="nystrom", **params).fit(ref)
    nys_add_s = _bench.median_time(lambda: with_via_points(nys, via), repeats=repeats, warmup=3)
    nys_refit_s = _bench.median_time(
        lambda: StructuredPredictionEstimator(solver="nystrom", **refit_params).fit(
            ref_aug, sample_weight=weights
        ),
        repeats=max(3, repeats // 10),
        warmup=1,
    )
    return {
        "n_ref": n_ref,
        "add_via_point_s": add_s,
        "add_via_point_default_covariance_s": add_default_s,
        "add_5_via_points_at_once_per_point_s": add_batch_s / batch,
        "refit_s": refit_s,
        "speedup": refit_s / add_s,
        "update_vs_refit_max_abs_diff_mm": same,
        "nystrom_add_via_point_s": nys_add_s,
        "nystrom_refit_s": nys_refit_s,
        "repeats": repeats,
    }


def transfer(n_ref: int) -> tuple[dict, dict]:
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 150)
    demos = []
    for _ in range(6):
        r = 1.0 + 0.05 * rng.normal()
        phase = 0.1 * rng.normal()
        wobble = 0.03 * rng.normal(size=3)
        demos.append(
            np.stack(
                [
                    r * np.cos(2 * np.pi * s + phase) + wobble[0] * np.sin(7 * s),
                    r * np.sin(2 * np.pi * s + phase) + wobble[1] * np.sin(5 * s),
                    1.5 * s + wobble[2] * np.sin(3 * s),
                ],
                axis=1,
            )
        )
    ref = fit_reference(Demonstrations(demos), n_components=8, n_points=n_ref)
    # In 3-D four landmarks determine an affine map exactly (zero bending), so the four moved
    # control points are complemented by anchors that keep their place.
    moved_at = np.array([0.15, 0.4, 0.65, 0.9])
    anchors_at = np.array([0.0, 0.275, 0.525, 0.775, 1.0])
    idx = np.round(np.r_[moved_at, anchors_at] * (n_ref - 1)).astype(int)
    moves = np.array([[0.0, 0.0, -0.3], [0.4, 0.2, 0.0], [-0.3, 0.3, 0.2], [0.2, -0.3, 0.4]])
    targets = ref.means[idx].copy()
    targets[: len(moved_at)] += moves
    smoothing = 1e-3
    out, warp = transfer_reference(ref, idx, targets, smoothing=smoothing)
    extent = float(np.ptp(ref.means, axis=0).max())
    dev = np.linalg.norm(out.means[idx] - targets, axis=1) / extent
    sd = np.sqrt(np.trace(ref.covariances[idx], axis1=1, axis2=2))
    result = {
        "n_ref": n_ref,
        "kernel": warp.kernel_,
        "smoothing": smoothing,
        "n_moved": len(moved_at),
        "n_anchors": len(anchors_at),
        "landmark_err_rel": dev.tolist(),
        "landmark_sd": sd.tolist(),
        "covariances_spd": bool(is_spd(out.covariances)),
        "bending_energy": warp.bending_energy(),
        "max_displacement_rel": float(np.linalg.norm(out.means - ref.means, axis=1).max() / extent),
    }
    return result, {"ref": ref, "out": out, "idx": idx, "targets": targets}


# ----------------------------------------------------------------------------- figures
COLORS = {"promp": "#e6ab02", "kmp": "#1f78b4", "sp_kl": "#33a02c"}
LABELS = {"promp": "ProMP", "kmp": "KMP", "sp_kl": "SP-KL"}


def figure_c(plot: dict, path: Path, setting: str = "thesis setting") -> None:
    """Fig. 9.2 analogue: the three C-shape via-point cases; each panel's title gives each
    method's fidelity (C_m outside the via-point window, mm); one legend below."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6), layout="constrained")
    for ax, (case, data) in zip(axes, plot["cases"].items()):
        ref = plot["reference"]
        ax.plot(ref[:, 0], ref[:, 1], color="0.6", lw=3, label="GMR reference")
        for name in METHODS:
            m = data["means"][name]
            ax.plot(m[:, 0], m[:, 1], color=COLORS[name], lw=1.6, label=LABELS[name])
        ax.plot(*data["target"], "r*", ms=14, label="via-point", zorder=5)
        fid = data.get("fidelity", {})
        scores = ", ".join(f"{LABELS[n]} {fid[n]:.0f}" for n in METHODS if n in fid)
        title = case.replace("cshape_", "via-point at the ") + " point"
        ax.set_title(f"{title}\nfidelity (mm): {scores}" if scores else title, fontsize=10)
        ax.set_xlabel("x (mm)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].set_ylabel("y (mm)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), frameon=False)
    fig.suptitle(f"Position adaptation on the C-shape (thesis Fig. 9.2 analogue, {setting})")
    _bench.save_plot(fig, path, dpi=120)


def figure_j(plot: dict, path: Path) -> None:
    """Fig. 9.3 analogue with both SP velocity weights: the 1e-2 s^2 default and the
    thesis's equal weighting of (7.16); the legend gives each method's fidelity (C_m
    outside the via-point window, mm)."""
    import matplotlib.pyplot as plt

    fig, (ax, axv) = plt.subplots(1, 2, figsize=(12, 4.8), layout="constrained")
    ref, tp, tv = plot["reference"], plot["target_p"], plot["target_v"]
    ax.plot(ref[:, 0], ref[:, 1], "--", color="0.5", lw=2, label="GMR reference")
    styles = {name: (COLORS[name], "-", LABELS[name]) for name in METHODS}
    styles["sp_kl"] = (COLORS["sp_kl"], "-", f"SP-KL, velocity weight {SP_VELOCITY_WEIGHT:g} s^2")
    styles["sp_kl_equal_weights"] = ("#7570b3", "-.", "SP-KL, equal weights (7.16)")
    for name, (colour, ls, label) in styles.items():
        m = plot["means"][name]
        fid = plot["fidelity"][name]
        ax.plot(m[:, 0], m[:, 1], ls, color=colour, lw=1.6, label=f"{label}: fidelity {fid:.0f}")
    ax.plot(*tp, "r*", ms=14, label="via-point")
    direction = tv / np.linalg.norm(tv) * 0.15 * np.ptp(ref, axis=0).max()
    segment = np.stack([tp - direction, tp + direction])
    ax.plot(segment[:, 0], segment[:, 1], "r--", lw=1.5, label="desired velocity")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7.5, loc="best")
    t = plot["z"] * J_DURATION
    for k, style in ((0, "-"), (1, ":")):
        axv.plot(t, plot["reference_velocity"][:, k], style, color="0.5", lw=2)
        for name, (colour, _, _) in styles.items():
            axv.plot(t, plot["vel"][name][:, k], style, color=colour, lw=1.3)
        axv.plot(J_TIME, tv[k], "r*", ms=12)
    axv.set_xlabel("t (s)")
    axv.set_ylabel("velocity (mm/s): x solid, y dotted")
    fig.suptitle("Position and velocity adaptation (thesis Fig. 9.3 analogue), J-shape over 2 s")
    _bench.save_plot(fig, path, dpi=120)


def figure_transfer(plot: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    ref, out, idx, targets = plot["ref"], plot["out"], plot["idx"], plot["targets"]
    fig = plt.figure(figsize=(6.5, 6))
    ax = fig.add_subplot(projection="3d")
    for traj, color, label in ((ref, "#33a02c", "demonstrated"), (out, "#1f78b4", "transferred")):
        m = traj.means
        ax.plot(m[:, 0], m[:, 1], m[:, 2], color=color, lw=2, label=label)
        sd = np.sqrt(np.linalg.eigvalsh(traj.covariances)[:, -1])
        for i in range(0, len(m), max(1, len(m) // 25)):
            ax.plot([m[i, 0]] * 2, [m[i, 1]] * 2, [m[i, 2] - sd[i], m[i, 2] + sd[i]],
                    color=color, alpha=0.35, lw=1)  # fmt: skip
    n_moved = 4
    src, targets = ref.means[idx[:n_moved]], targets[:n_moved]
    anchors = ref.means[idx[n_moved:]]
    ax.scatter(*anchors.T, marker="o", s=20, color="k", label="fixed landmarks")
    ax.scatter(*src.T, marker="*", s=120, color="r", label="old control points")
    ax.scatter(*targets.T, marker="o", s=50, facecolors="none", edgecolors="r",
               label="new control points")  # fmt: skip
    d = targets - src
    ax.quiver(*src.T, *d.T, color="r", arrow_length_ratio=0.2)
    ax.legend(fontsize=8)
    ax.set_title("Probabilistic trajectory transfer (thesis Fig. 12.1 analogue)")
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=120)


# ----------------------------------------------------------------------------- main
@dataclass(frozen=True)
class Config:
    """``quick``: small references and few timing repeats (for tests)."""

    quick: bool = False

    @property
    def sizes(self) -> tuple[int, int, int]:
        """``(n_ref, n_demo_points, repeats)``."""
        return (200, 100, 10) if self.quick else (1000, 200, 200)


def run(config: Config) -> dict:
    """Every case of the module docstring; ``_plots`` (curves for :func:`plot`) stays in
    memory."""
    n_ref, n_demo, repeats = config.sizes
    c_result, c_plot = c_shape(n_ref, n_demo)
    c_protocol, c_protocol_plot = c_shape_protocol(n_ref, n_demo)
    j_result, j_plot = j_shape(n_ref, n_demo)
    online_result = online(n_ref, n_demo, repeats)
    transfer_result, transfer_plot = transfer(n_ref if config.quick else 400)

    cases = dict(c_result["cases"])
    cases["jshape_pos_vel"] = j_result["case"]
    checks = {
        "sp_via_errors_below_1e-3": all(
            cases[c]["sp_kl"][k] < 1e-3 for c in cases for k in cases[c]["sp_kl"] if "err" in k
        ),
        "sp_fidelity_best_in_every_case": all(
            cases[c]["sp_kl"]["fidelity_outside"]
            < min(cases[c]["promp"]["fidelity_outside"], cases[c]["kmp"]["fidelity_outside"])
            for c in cases
        ),
        "online_add_at_most_1ms": online_result["add_via_point_s"] <= 1e-3,
    }
    return {
        "cases": cases,
        "online": online_result,
        "transfer": transfer_result,
        "unadapted_fidelity_outside": {
            **c_result["unadapted"],
            "jshape_pos_vel": j_result["unadapted"],
        },
        "variants": {"cshape": c_result["variants"], "jshape_pos_vel": j_result["variants"]},
        "protocol": {"cshape": c_protocol},
        "meta": {
            "cshape": c_result["meta"],
            "jshape": j_result["meta"],
            "window_normalised_time": WINDOW,
            "sp": {"kappa_per_s2": SP_KAPPA, "reg": SP_REG, "via_weight": "inf"},
            "kmp": "baseline defaults (h = 6 on a 2-s clock, lambda1 = 1, lambda2 = 60)",
            "promp": "30 normalised RBFs, conditioning with the default via covariance",
            "checks": checks,
            "quick": bool(config.quick),
            "machine": _bench.machine_notes(),
        },
        "_plots": {
            "c": c_plot,
            "c_protocol": c_protocol_plot,
            "j": j_plot,
            "transfer": transfer_plot,
        },
    }


def plot(result: dict, out: str | Path) -> list[Path]:
    """Figures 9.2 (thesis setting and protocol), 9.3 and 12.1 analogues under ``out``."""
    out, plots = Path(out), result["_plots"]
    paths = [
        out / "figure_9_2_adaptation.png",
        out / "figure_9_2_adaptation_protocol.png",
        out / "figure_9_3_adaptation.png",
        out / "figure_12_1_transfer.png",
    ]
    figure_c(plots["c"], paths[0])
    figure_c(plots["c_protocol"], paths[1], setting="the LASA protocol's selected parameters")
    figure_j(plots["j"], paths[2])
    figure_transfer(plots["transfer"], paths[3])
    return paths


def report(result: dict) -> str:
    """The console summary of a run."""
    lines = []
    for case, methods in result["cases"].items():
        row = "  ".join(
            f"{m}: fid {v['fidelity_outside']:7.2f} pos {v['via_pos_err_rel']:.1e}"
            + (f" vel {v['via_vel_err_rel']:.1e}" if "via_vel_err_rel" in v else "")
            for m, v in methods.items()
        )
        lines.append(f"{case:16s} {row}")
    for case, methods in result["protocol"]["cshape"]["cases"].items():
        row = "  ".join(f"{m}: fid {v['fidelity_outside']:7.2f}" for m, v in methods.items())
        lines.append(f"protocol {case:16s} {row}")
    o = result["online"]
    lines.append(
        f"online N={o['n_ref']}: add {o['add_via_point_s'] * 1e3:.3f} ms, refit "
        f"{o['refit_s'] * 1e3:.1f} ms ({o['speedup']:.0f}x); checks {result['meta']['checks']}"
    )
    return "\n".join(lines)
