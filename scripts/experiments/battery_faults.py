"""Fault cases of the bad-input battery (:mod:`experiments.battery`) that are properties of
one feature rather than one bad argument:

* ``via_reach``: reverse-KL (and Jeffreys) via-points stay local and continuous and are met
  (:mod:`spil.imitation.via_reach`): on LASA NShape (N = 1000, Nystrom) and the battery's
  small reference, for via covariances 1e-16 to 1e4, the mean moves by less than 1 % of the
  letter three kernel widths from the via time, ``|mean(t_v +- 1 ms) - mean(t_v)|`` stays
  below twice the letter's peak speed times 1 ms, and a hard via-point is met within its
  standard deviation;
* ``gmm_load``: :meth:`spil.imitation.GaussianMixture.load` refuses stored scalars that do not
  match the arrays or are not of their kind;
* ``icub_load``: :func:`spil.envs.icub.demonstrations.load_demonstrations` refuses NaN, inf,
  missing or mismatched arrays;
* ``json``: :func:`spil.io.load_json` refuses numbers a float cannot hold (``1e999``) and the
  non-JSON tokens ``NaN`` / ``Infinity``.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from experiments.battery import Case, World

VIA_VARIANCES = tuple(10.0**k for k in (-16, -14, -12, -10, -8, -6, -5, -4, -2, -1, 0, 1, 2, 3, 4))
MS = 1e-3


# ------------------------------------------------------------------------ via_reach
@functools.cache
def _nshape():
    """The reported setting: NShape, 10 components, 1000 points in seconds, SP-RKL."""
    from spil.imitation import fit_reference, load_lasa

    demos = load_lasa("NShape", n_points=100)
    size = float(np.linalg.norm(np.ptp(np.concatenate(demos.positions), axis=0)))
    ref = fit_reference(demos, n_components=10, n_points=1000).in_seconds()
    return ref, size


def _letter_speed(ref) -> float:
    return float(np.linalg.norm(np.gradient(ref.means, ref.inputs[:, 0], axis=0), axis=1).max())


def _via_property(est, ref, size, t_v, target, variance, weight):
    """``call, check`` of one via-point: adapt, then test the three properties."""
    from spil.imitation import ViaPoint

    width = 1.0 / np.sqrt(est.kernel_.kappa)
    t = np.linspace(0.0, ref.duration, 300)
    far = t[np.abs(t - t_v) > 3.0 * width]
    queries = np.r_[far, t_v - MS, t_v, t_v + MS]
    speed = _letter_speed(ref)

    def call():
        vp = ViaPoint(t_v, position=target, covariance=variance * np.eye(2), weight=weight)
        return est.with_via_points(vp).predict(queries)

    def check(res) -> bool:
        mean, cov = res
        np.linalg.cholesky(cov)
        moved = np.linalg.norm(mean[: far.size] - est.predict(far)[0], axis=1)
        if moved.max(initial=0.0) >= 0.01 * size:
            return False
        near, at = mean[far.size :][[0, 2]], mean[-2]
        if np.linalg.norm(near - at, axis=1).max() >= 2.0 * speed * MS:
            return False
        return not np.isinf(weight) or np.linalg.norm(at - target) <= np.sqrt(variance)

    return call, check


def via_reach_cases(w: World) -> list[Case]:
    from spil.imitation import StructuredPredictionEstimator

    ref, size = _nshape()
    rkl = StructuredPredictionEstimator(mode="rkl").fit(ref)
    cases = []
    settings = [(2.5, np.array([-30.0, 20.0]), np.inf), (2.5, np.array([-30.0, 20.0]), 10.0)]
    for t_v in (1.0, 4.0):
        settings.append((t_v, rkl.predict([t_v])[0][0] + [0.2 * size, -0.1 * size], np.inf))
    for t_v, target, weight in settings:
        for var in VIA_VARIANCES:
            call, check = _via_property(rkl, ref, size, t_v, target, var, weight)
            name = f"nshape/rkl/t={t_v:g}/w={weight:g}/via_cov={var:g}"
            cases.append(Case("via_reach", name, call, False, check))
    small_size = float(np.linalg.norm(np.ptp(w.ref.means, axis=0)))
    for mode in ("rkl", "jeffreys"):
        est = StructuredPredictionEstimator(mode=mode, solver="exact").fit(w.ref)
        t_v = 0.5 * float(w.ref.inputs[-1, 0])  # the small reference is in seconds
        target = est.predict([t_v])[0][0] + 0.3 * small_size
        for var in VIA_VARIANCES:
            call, check = _via_property(est, w.ref, small_size, t_v, target, var, np.inf)
            cases.append(Case("via_reach", f"small/{mode}/via_cov={var:g}", call, False, check))
    return cases


# ------------------------------------------------------------------------- gmm_load
_INT_BAD = {
    "fraction": np.float64(2.5),
    "integral_float": np.float64(2.0),
    "negative": np.int64(-1),
    "zero": np.int64(0),
    "array": np.array([1, 2]),
    "string": np.str_("2"),
    "bool": np.bool_(True),
}
_FLOAT_BAD = {
    "nan": np.float64(np.nan),
    "inf": np.float64(np.inf),
    "negative": np.float64(-1.0),
    "string": np.str_("1e-3"),
    "array": np.array([1.0, 2.0]),
    "bool": np.bool_(True),
    "complex": np.complex128(1.0),
}
_OTHER_BAD = {
    "init_params": {"unknown": np.str_("bogus"), "int": np.int64(1), "array": np.array(["a"])},
    "converged": {"int": np.int64(1), "string": np.str_("yes"), "array": np.array([True])},
}
# (key, label) pairs a mixture may legitimately hold
_GMM_VALID = {("n_iter", "zero"), ("random_state", "zero"), ("lower_bound", "negative")}
_GMM_VALID |= {("lower_bound", "-inf")}


def _gmm_variants(k: int) -> dict[tuple[str, str], object]:
    out: dict[tuple[str, str], object] = {}
    for key in ("n_components", "max_iter", "n_init", "n_iter", "random_state"):
        out.update({(key, label): v for label, v in _INT_BAD.items()})
    for key in ("tol", "reg_covar", "lower_bound"):
        out.update({(key, label): v for label, v in _FLOAT_BAD.items()})
    out[("lower_bound", "-inf")] = np.float64(-np.inf)
    for key, bad in _OTHER_BAD.items():
        out.update({(key, label): v for label, v in bad.items()})
    out[("n_components", "one_more")] = np.int64(k + 1)
    out[("n_components", "one_less")] = np.int64(k - 1)
    out[("weights", "nan")] = np.array([np.nan, 1.0])
    out[("weights", "sum_2")] = np.array([1.0, 1.0])
    out[("means", "wrong_dim")] = np.zeros((k, 3))
    out[("covariances", "indefinite")] = -np.tile(np.eye(2), (k, 1, 1))
    out[("covariances", "asymmetric")] = np.tile([[1.0, 0.5], [0.0, 1.0]], (k, 1, 1))
    return out


def gmm_load_cases(w: World) -> list[Case]:
    from spil.imitation import GaussianMixture
    from spil.io import load_npz, save_npz

    good = w.tmp / "gmm_good.npz"
    w.gmm.save(good)
    arrays = load_npz(good)
    cases = []
    for (key, label), value in _gmm_variants(w.gmm.n_components).items():
        path = w.tmp / f"gmm_{key}_{label}.npz"
        save_npz(path, **{**arrays, key: value})
        valid = (key, label) in _GMM_VALID

        def check(res) -> bool:
            return isinstance(res, GaussianMixture) and res.n_components == w.gmm.n_components

        cases.append(
            Case(
                "gmm_load",
                f"GaussianMixture.load({key}={label})",
                lambda p=path: GaussianMixture.load(p),
                not valid,
                check,
            )
        )
    return cases


# ------------------------------------------------------------------------ icub_load
def _icub_edits(arrays: dict) -> dict[str, dict]:
    from spil.envs.icub.demonstrations import TASKS

    edits: dict[str, dict] = {}
    for task in TASKS:
        for part in ("times", "positions", "joints"):
            key = f"{task}_{part}"
            for label, bad in (("nan", np.nan), ("inf", np.inf)):
                arr = np.array(arrays[key], dtype=float)
                arr.reshape(-1)[arr.size // 2] = bad
                edits[f"{key}={label}"] = {key: arr}
            edits[f"{key}=missing"] = {key: None}
            edits[f"{key}=one_short"] = {key: np.array(arrays[key])[..., :-1]}
            edits[f"{key}=strings"] = {key: np.array(arrays[key]).astype(str)}
        edits[f"{task}_times=decreasing"] = {f"{task}_times": arrays[f"{task}_times"][::-1]}
        edits[f"{task}_times=single"] = {f"{task}_times": arrays[f"{task}_times"][:1]}
    names = arrays["joint_names"]
    edits["joint_names=reversed"] = {"joint_names": names[::-1]}
    edits["joint_names=truncated"] = {"joint_names": names[:-1]}
    edits["joint_names=numbers"] = {"joint_names": np.arange(len(names))}
    edits["joint_names=missing"] = {"joint_names": None}
    return edits


def icub_load_cases(w: World) -> list[Case]:
    from spil.envs.icub.demonstrations import DATA_FILE, TaskDemonstrations, load_demonstrations
    from spil.io import load_npz, save_npz

    arrays = load_npz(DATA_FILE)
    cases = []
    for name, edit in _icub_edits(arrays).items():
        edited = {k: v for k, v in {**arrays, **edit}.items() if v is not None}
        path = w.tmp / f"icub_{name.replace('=', '_')}.npz"
        save_npz(path, **edited)
        cases.append(
            Case(
                "icub_load",
                f"load_demonstrations({name})",
                lambda p=path: load_demonstrations(p),
            )
        )

    def shipped_ok(res) -> bool:
        return all(isinstance(d, TaskDemonstrations) for d in res.values())

    cases.append(
        Case("icub_load", "load_demonstrations(shipped)", load_demonstrations, False, shipped_ok)
    )
    return cases


# ----------------------------------------------------------------------------- json
_JSON_TEXTS = {
    "1e999": ("1e999", True),
    "-1e999": ("-1e999", True),
    "nested_1E309": ('{"a": {"b": [1, 1E309]}}', True),
    "1e400_in_list": ("[0.5, 1e400]", True),
    "NaN": ("NaN", True),
    "list_NaN": ("[1, NaN]", True),
    "Infinity": ('{"a": Infinity}', True),
    "-Infinity": ("-Infinity", True),
    "versioned_1e999": ('{"format_version": 1, "x": 1e999}', True),
    "1e308": ("1e308", False),
    "underflow_1e-400": ("1e-400", False),
    "big_int_40_digits": ("1" * 40, False),
}


def json_cases(w: World) -> list[Case]:
    from spil.io import load_json

    cases = []
    for name, (text, must_fail) in _JSON_TEXTS.items():
        path = Path(w.tmp) / f"number_{name}.json"
        path.write_text(text)
        cases.append(Case("json", f"load_json({name})", lambda p=path: load_json(p), must_fail))
    return cases


def all_cases(w: World) -> list[Case]:
    return via_reach_cases(w) + gmm_load_cases(w) + icub_load_cases(w) + json_cases(w)
