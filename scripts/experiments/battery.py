"""A battery of bad inputs across spil's public API, with totals by outcome.

Every case calls one public entry point with one bad (or borderline) argument -- or checks
one documented fault property -- and is classified as

- ``clear``: a ``TypeError`` / ``ValueError`` / ``RuntimeError`` / ``FloatingPointError``
  raised from spil's own code (the innermost frame inside the package), not a numpy/scipy
  exception type passing through (``LinAlgError``, ``UFuncTypeError``, ``JSONDecodeError``,
  ``BadZipFile``, ``UnicodeDecodeError``, ...);
- ``valid``: a result that passes the case's check (finite values, covariances that pass
  Cholesky, the documented mean bound, strict JSON on disk...) for an input that may be
  accepted;
- ``unclear``: any other exception (a raw library error, ``KeyError``, ``ZeroDivisionError``,
  ``MemoryError`` under the battery's address-space limit...);
- ``wrong``: a result for an input that must be refused, or a result failing its check;
- ``hang``: no answer within the per-case time limit.

The groups: ``scalar``, ``count``, ``array``, ``guarantee``, ``size`` and ``file`` here
(spil.imitation's estimators, references, via-points, files); ``scalar2``, ``count2``,
``choice``, ``array2`` and ``policy_search`` in :mod:`experiments.battery_api` (the DMP,
manifold, sequencing and kernel helpers, the optimisers and weightings); ``via_reach``,
``gmm_load``, ``icub_load``, ``json``, ``policy_search_faults`` and ``cli`` in
:mod:`experiments.battery_faults` (reverse-KL via-points that stay local and continuous,
the loaders' refusals, locks that hold, the command lines' argparse errors); ``goal_env``,
``reset_options`` and ``env_ids`` in :mod:`experiments.battery_envs` (non-finite goals,
reset options, the deprecated id aliases). The report's
``totals`` and ``by_group`` count the five outcomes.

The experiment is :func:`run` (a :class:`Config` -> the report); the command line is
``scripts/bad_input_battery.py``::

    python scripts/bad_input_battery.py --json results/bad_input_battery.json
    python scripts/bad_input_battery.py --sample 100 --seed 0      # a random subset

Nothing is written except the ``--json`` report (files the probes need live in a temporary
directory that is removed).
"""

from __future__ import annotations

import json  # noqa: E402
import math  # noqa: E402
import os
import random  # noqa: E402
import signal  # noqa: E402
import tempfile  # noqa: E402
import traceback  # noqa: E402
import warnings  # noqa: E402
import zipfile  # noqa: E402
from collections import Counter  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import _bench  # noqa: F401  (the scripts' bootstrap: BLAS threads, sys.path)
import numpy as np  # noqa: E402

import spil as _pkg  # noqa: E402

PACKAGE_DIR = str(Path(_pkg.__file__).resolve().parent)
CLEAR_TYPES = (TypeError, ValueError, RuntimeError, FloatingPointError)
UNCLEAR_SUBTYPES = (
    np.linalg.LinAlgError,
    json.JSONDecodeError,
    zipfile.BadZipFile,
    UnicodeDecodeError,
    KeyError,
    IndexError,
)
OUTCOMES = ("clear", "valid", "unclear", "wrong", "hang")


@dataclass
class Case:
    """One probe: ``call()`` runs it; ``must_fail`` inputs must be refused; ``check(result)``
    says whether an accepted result is right."""

    group: str
    name: str
    call: Callable[[], object]
    must_fail: bool = True
    check: Callable[[object], bool] | None = None
    setup: Callable[[], object] | None = None  # run before the clock starts


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout


def _raised_in_package(exc: BaseException) -> bool:
    frames = traceback.extract_tb(exc.__traceback__)
    return bool(frames) and str(Path(frames[-1].filename).resolve()).startswith(PACKAGE_DIR)


def classify(case: Case, timeout: float) -> tuple[str, str]:
    """``(outcome, detail)`` of one case."""
    if case.setup is not None:
        case.setup()
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with np.errstate(all="ignore"):
                result = case.call()
    except _Timeout:
        return "hang", f"> {timeout} s"
    except MemoryError:
        return "unclear", "MemoryError"
    except Exception as exc:  # noqa: BLE001 - classifying is the point
        detail = f"{type(exc).__name__}: {str(exc)[:160]}"
        if type(exc).__name__ == "CliRefused":  # a command line's one-line argparse error
            return "clear", detail
        module = type(exc).__module__ or ""
        clear = (
            isinstance(exc, CLEAR_TYPES)
            and not isinstance(exc, UNCLEAR_SUBTYPES)
            and (module == "builtins" or module.startswith("spil."))
        )
        return ("clear" if clear and _raised_in_package(exc) else "unclear"), detail
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    if case.must_fail:
        return "wrong", f"accepted, returned {type(result).__name__}"
    try:
        ok = True if case.check is None else bool(case.check(result))
    except Exception as exc:  # noqa: BLE001
        ok, result = False, exc
    return ("valid", "") if ok else ("wrong", f"check failed on {type(result).__name__}")


# --------------------------------------------------------------------------- fixtures
def _finite(x) -> bool:
    if isinstance(x, tuple):
        return all(_finite(v) for v in x)
    if isinstance(x, np.ndarray):
        return bool(np.isfinite(x).all()) if x.dtype.kind in "fc" else True
    if isinstance(x, float):
        return math.isfinite(x)
    return True


def _finite_spd(res) -> bool:
    if not isinstance(res, tuple):
        return _finite(res)
    if not _finite(res):
        return False
    for v in res:
        if isinstance(v, np.ndarray) and v.ndim == 3 and v.shape[-1] == v.shape[-2]:
            np.linalg.cholesky(v)
    return True


class World:
    """Small fitted objects the cases share (built once)."""

    def __init__(self, tmp: Path) -> None:
        from spil.imitation import GaussianMixture, ReferenceTrajectory, load_lasa
        from spil.imitation.gmr import fit_reference

        self.tmp = tmp
        self.demos = load_lasa("NShape", n_points=60)
        self.ref = fit_reference(self.demos, n_components=4, n_points=80).in_seconds()
        t = np.linspace(0.0, 1.0, 40)
        self.small = ReferenceTrajectory(
            t, np.c_[np.sin(3 * t), np.cos(2 * t)], np.tile(0.01 * np.eye(2), (40, 1, 1))
        )
        self.x = np.random.default_rng(0).normal(size=(80, 2))
        self.gmm = GaussianMixture(2, random_state=0).fit(self.x)


def _sp(**kw):
    from spil.imitation import StructuredPredictionEstimator

    return StructuredPredictionEstimator(**kw)


# ---------------------------------------------------------------------- bad values
NOT_NUMBERS = {
    "str": "2",
    "str_float": "1e-2",
    "bytes": b"2",
    "bool_true": True,
    "bool_false": False,
    "np_bool": np.bool_(True),
    "complex": 1 + 2j,
    "np_complex": np.complex128(2.0),
    "none": None,
    "list": [1.0],
    "array": np.array([1.0, 2.0]),
    "dict": {},
    "object": object(),
}
NON_FINITE = {"nan": float("nan"), "inf": float("inf"), "-inf": float("-inf")}
NON_POSITIVE = {"zero": 0.0, "negative": -1.0, "tiny_negative": -1e-300}
BAD_COUNTS = {
    "zero": 0,
    "negative": -2,
    "float": 2.5,
    "float_integral": 2.0,
    "str": "2",
    "bool": True,
    "none_": None,
    "np_negative": np.int64(-1),
}


def scalar_cases(w: World) -> list[Case]:
    """Every scalar hyperparameter of the public constructors, with every kind of bad value."""
    from spil.imitation import GaussianMixture
    from spil.imitation.adaptation import KinematicEstimator, ViaPoint, transfer_reference
    from spil.imitation.adaptation.phase import LinearPhase
    from spil.imitation.baselines.kmp import KMP
    from spil.imitation.baselines.promp import ProMP
    from spil.imitation.dmp import DMP
    from spil.imitation.solvers import ExactKernelWeights, NystromKernelWeights

    t = np.linspace(0.0, 1.0, 30)
    y = np.c_[np.sin(3 * t), t]
    slots = {
        "SP.kappa": lambda v: _sp(kappa=v).fit(w.small).predict([0.5]),
        "SP.reg": lambda v: _sp(reg=v).fit(w.small).predict([0.5]),
        "SP.max_cancellation": lambda v: _sp(max_cancellation=v).fit(w.small).predict([0.5]),
        "SP.eig_margin": lambda v: _sp(eig_margin=v).fit(w.small).predict([0.5]),
        "SP.gate": lambda v: _sp(gate=v).fit(w.small).predict([0.5]),
        "Kinematic.kappa": lambda v: KinematicEstimator(kappa=v).fit(w.small).predict([0.5]),
        "Kinematic.reg": lambda v: KinematicEstimator(reg=v).fit(w.small).predict([0.5]),
        "ViaPoint.weight": lambda v: ViaPoint(0.5, position=[0.0, 0.0], weight=v),
        "LinearPhase.rate": lambda v: LinearPhase(v),
        "LinearPhase.offset": lambda v: LinearPhase(1.0, v)(np.array([0.5])),
        "ExactKernelWeights.kappa": lambda v: ExactKernelWeights(v).fit(t),
        "ExactKernelWeights.reg": lambda v: ExactKernelWeights(reg=v).fit(t),
        "Nystrom.rank_tol": lambda v: NystromKernelWeights(rank_tol=v).fit(t),
        "GMM.tol": lambda v: GaussianMixture(2, tol=v).fit(w.x),
        "GMM.reg_covar": lambda v: GaussianMixture(2, reg_covar=v).fit(w.x),
        "ProMP.ridge": lambda v: ProMP(ridge=v).fit(w.demos).predict([0.5]),
        "ProMP.cov_reg": lambda v: ProMP(cov_reg=v).fit(w.demos).predict([0.5]),
        "ProMP.width": lambda v: ProMP(width=v).fit(w.demos).predict([0.5]),
        "KMP.kernel_h": lambda v: KMP(kernel_h=v).fit(w.small).predict([0.5]),
        "KMP.lambda1": lambda v: KMP(lambda1=v).fit(w.small).predict([0.5]),
        "DMP.alpha": lambda v: DMP(n_basis=10, alpha=v).fit(t, y).rollout(20),
        "DMP.reg": lambda v: DMP(n_basis=10, reg=v).fit(t, y).rollout(20),
        "DMP.overlap": lambda v: DMP(n_basis=10, overlap=v).fit(t, y).rollout(20),
        "Kinematic.velocity_weight": lambda v: (
            KinematicEstimator(velocity_weight=v).fit(w.small).predict([0.5])
        ),
        "KMP.lambda2": lambda v: KMP(lambda2=v).fit(w.small).predict([0.5]),
        "transfer_reference.smoothing": lambda v: transfer_reference(
            w.ref, [0, 40, 79], w.ref.means[[0, 40, 79]] + 1.0, smoothing=v
        )[0],
    }
    # slots where the value may legitimately be zero / negative / inf / None
    may_be_nonpositive = {"LinearPhase.offset"}
    may_be_zero = {
        "SP.gate",
        "GMM.tol",
        "GMM.reg_covar",
        "ProMP.cov_reg",
        "DMP.reg",
        "Kinematic.velocity_weight",
        "transfer_reference.smoothing",
    }
    may_be_inf = {"ViaPoint.weight"}
    may_be_none = {"SP.gate", "ProMP.width"}
    cases = []
    for slot, fn in slots.items():
        for label, value in NOT_NUMBERS.items():
            ok = label == "none" and slot in may_be_none
            cases.append(
                Case("scalar", f"{slot}={label}", lambda fn=fn, v=value: fn(v), not ok, _finite)
            )
        for label, value in NON_FINITE.items():
            ok = slot in may_be_inf and label == "inf"
            cases.append(
                Case("scalar", f"{slot}={label}", lambda fn=fn, v=value: fn(v), not ok, _finite)
            )
        for label, value in NON_POSITIVE.items():
            ok = slot in may_be_nonpositive or (slot in may_be_zero and value == 0)
            cases.append(
                Case("scalar", f"{slot}={label}", lambda fn=fn, v=value: fn(v), not ok, _finite)
            )
    return cases


def count_cases(w: World) -> list[Case]:
    """Every count argument with zero, negative, fractional, string, bool, None."""
    from spil.imitation import GaussianMixture
    from spil.imitation.baselines.promp import ProMP
    from spil.imitation.dmp import DMP
    from spil.imitation.gmr import fit_reference
    from spil.imitation.manifolds import Euclidean, Sphere, learn_manifold_prior
    from spil.imitation.solvers import NystromKernelWeights

    ph = np.linspace(0, 1, 30)
    pts = np.c_[np.cos(ph), np.sin(ph), 0 * ph]
    t = np.linspace(0.0, 1.0, 30)
    slots = {
        "ReferenceTrajectory.subsample": lambda v: w.small.subsample(v),
        "learn_manifold_prior.n_reference": lambda v: learn_manifold_prior(
            Sphere(2), ph, pts, n_components=2, n_reference=v
        ),
        "learn_manifold_prior.n_components": lambda v: learn_manifold_prior(
            Sphere(2), ph, pts, n_components=v, n_reference=20
        ),
        "Demonstrations.resample": lambda v: w.demos.resample(v),
        "fit_reference.n_points": lambda v: fit_reference(w.demos, n_components=2, n_points=v),
        "fit_reference.n_components": lambda v: fit_reference(w.demos, n_components=v),
        "GMM.n_components": lambda v: GaussianMixture(v).fit(w.x),
        "GMM.max_iter": lambda v: GaussianMixture(2, max_iter=v).fit(w.x),
        "GMM.n_init": lambda v: GaussianMixture(2, n_init=v).fit(w.x),
        "GMM.sample": lambda v: w.gmm.sample(v),
        "SP.max_iter": lambda v: _sp(max_iter=v, mode="jeffreys").fit(w.small),
        "SP.n_alternations": lambda v: _sp(n_alternations=v, mode="jeffreys").fit(w.small),
        "SP.n_inducing": lambda v: _sp(n_inducing=v, solver="nystrom").fit(w.small),
        "ProMP.n_basis": lambda v: ProMP(n_basis=v).fit(w.demos),
        "DMP.n_basis": lambda v: DMP(n_basis=v).fit(t, np.c_[t, t]),
        "Sphere.dim": lambda v: Sphere(v),
        "Euclidean.dim": lambda v: Euclidean(v),
        # hyperparameters are checked where they enter, in fit (spil.imitation.base)
        "Nystrom.n_inducing": lambda v: NystromKernelWeights(n_inducing=v).fit(t),
        "Nystrom.block_size": lambda v: NystromKernelWeights(block_size=v).fit(t),
    }
    cases = []
    for slot, fn in slots.items():
        for label, value in BAD_COUNTS.items():
            if slot in ("SP.n_inducing", "Nystrom.n_inducing") and label == "none_":
                continue  # None is the documented default there
            cases.append(Case("count", f"{slot}={label}", lambda fn=fn, v=value: fn(v)))
    return cases


def bad_arrays(shape: tuple[int, ...]) -> dict[str, object]:
    """Arrays that must be refused where a finite real array of ``shape`` is expected."""
    good = np.ones(shape)
    out = {
        "nan": np.where(np.arange(good.size).reshape(shape) == 0, np.nan, good),
        "inf": np.where(np.arange(good.size).reshape(shape) == 0, np.inf, good),
        "complex": good + 1e-3j,
        "strings": good.astype(str),
        "bools": good.astype(bool),
        "none": None,
        "str": "abc",
        "empty": np.zeros((0,) + shape[1:]),
        "wrong_ndim": good[None],
        "object_mixed": np.array([1.0, "a"] + [1.0] * (good.size - 2), dtype=object).reshape(shape)
        if good.size >= 2
        else np.array(["a"], dtype=object),
        "huge_1e200": good * 1e200,
        "huge_1e300": good * 1e300,
    }
    if len(shape) >= 2:
        out["wrong_width"] = np.ones(shape[:-1] + (shape[-1] + 1,))
        out["ragged"] = [[1.0] * shape[-1], [1.0] * (shape[-1] + 1)]
    return out


def array_cases(w: World) -> list[Case]:
    """Array arguments of fit / predict / metrics / via-points with bad contents and shapes."""
    from spil.imitation import GaussianMixture, ReferenceTrajectory, metrics
    from spil.imitation.adaptation import KinematicEstimator, ViaPoint
    from spil.imitation.baselines.kmp import KMP
    from spil.imitation.baselines.promp import ProMP
    from spil.imitation.dmp import DMP

    sp = _sp().fit(w.small)
    kin = KinematicEstimator().fit(w.small)
    promp = ProMP(n_basis=10).fit(w.demos)
    kmp = KMP().fit(w.small)
    t = np.linspace(0.0, 1.0, 30)
    eye = np.tile(np.eye(2), (40, 1, 1))
    n = w.small.n_points
    slots = {
        "SP.predict": ((5,), lambda a: sp.predict(a)),
        "SP.fit.sample_weight": ((n,), lambda a: _sp().fit(w.small, sample_weight=a)),
        "Kinematic.predict": ((5,), lambda a: kin.predict(a)),
        "ProMP.predict": ((5,), lambda a: promp.predict(a)),
        "KMP.predict": ((5,), lambda a: kmp.predict(a)),
        "GMM.fit": ((80, 2), lambda a: GaussianMixture(2).fit(a)),
        "GMM.predict": ((5, 2), lambda a: w.gmm.predict(a)),
        "Reference.means": ((40, 2), lambda a: ReferenceTrajectory(t[:1].repeat(40), a, eye)),
        "Reference.inputs": ((40,), lambda a: ReferenceTrajectory(a, np.ones((40, 2)), eye)),
        "Reference.covariances": (
            (40, 2, 2),
            lambda a: ReferenceTrajectory(np.linspace(0, 1, 40), np.ones((40, 2)), a),
        ),
        "mean_error": ((40, 2), lambda a: metrics.mean_error(a, np.ones((40, 2)))),
        "covariance_error": ((40, 2, 2), lambda a: metrics.covariance_error(a, eye)),
        "ViaPoint.position": ((2,), lambda a: ViaPoint(0.5, position=a)),
        "ViaPoint.covariance": ((2, 2), lambda a: ViaPoint(0.5, position=[0, 0], covariance=a)),
        "ViaPoint.input": ((1,), lambda a: ViaPoint(a, position=[0.0, 0.0])),
        "DMP.fit.y": ((30, 2), lambda a: _rollout(DMP(n_basis=10).fit(t, a))),
        "DMP.fit.t": ((30,), lambda a: _rollout(DMP(n_basis=10).fit(a, np.c_[t, t]))),
    }
    # (slot, label) pairs that are legitimate inputs: the result is checked instead
    accepted = {
        *[(s, "huge_1e200") for s in ("mean_error", "covariance_error", "GMM.predict")],
        *[(s, "huge_1e300") for s in ("mean_error", "covariance_error", "GMM.predict")],
        ("Reference.covariances", "huge_1e200"),
        ("Reference.covariances", "huge_1e300"),
        ("ViaPoint.covariance", "huge_1e200"),
        ("ViaPoint.covariance", "huge_1e300"),
        ("SP.fit.sample_weight", "huge_1e200"),
        ("SP.fit.sample_weight", "huge_1e300"),
        ("SP.fit.sample_weight", "none"),
        ("ViaPoint.covariance", "none"),
        ("DMP.fit.y", "huge_1e200"),
        ("DMP.fit.y", "huge_1e300"),
        *[(s, "empty") for s in ("SP.predict", "Kinematic.predict", "GMM.predict")],
        *[(s, "empty") for s in ("ProMP.predict", "KMP.predict")],
    }
    cases = []
    for slot, (shape, fn) in slots.items():
        for label, arr in bad_arrays(shape).items():
            # far-but-finite queries are legitimate where they are not squared to overflow
            must_fail = (slot, label) not in accepted and (slot, "*") not in accepted
            if label == "wrong_width" and slot in ("GMM.fit", "DMP.fit.y"):
                continue  # any dimension D is a valid data set there
            cases.append(
                Case("array", f"{slot}={label}", lambda fn=fn, a=arr: fn(a), must_fail, _finite_spd)
            )
    return cases


def _rollout(dmp) -> tuple[np.ndarray, np.ndarray]:
    r = dmp.rollout(20)
    return r.position, r.velocity


def _guarantee_check(est, mode: str) -> Callable[[object], bool]:
    def check(res) -> bool:
        m, c = res
        if not (np.isfinite(m).all() and np.isfinite(c).all()):
            return False
        np.linalg.cholesky(c)
        means, covs = est.reference_.means, est.reference_.covariances
        z = 0.5 * (means.max(axis=0) + means.min(axis=0))
        ev = np.linalg.eigvalsh(covs)
        kappa = 1.0 if mode == "kl" else float((ev[:, -1] / ev[:, 0]).max())
        bound = est.max_cancellation * np.sqrt(kappa) * np.linalg.norm(means - z, axis=1).max()
        return bool(np.linalg.norm(m - z, axis=1).max() <= bound * (1 + 1e-9))

    return check


def _guarantee_case(name: str, est, mode: str, via: tuple, q: np.ndarray) -> Case:
    """Adapt ``est`` to the via-point ``(input, position, covariance)`` and predict at ``q``;
    the result must keep the documented mean bound and SPD covariances."""
    from spil.imitation.adaptation import ViaPoint

    box: dict = {}

    def call():
        t_via, pos, cov = via
        box["adapted"] = est.with_via_points(ViaPoint(t_via, position=pos, covariance=cov))
        return box["adapted"].predict(q)

    def check(res) -> bool:
        return _guarantee_check(box["adapted"], mode)(res)

    return Case("guarantee", name, call, False, check)


def guarantee_cases(w: World) -> list[Case]:
    """Via covariances at relative scales 1e-16..1e6 in every mode: bounded means, SPD covs."""
    from spil.imitation.adaptation import ViaPoint

    cases = []
    duration = float(w.ref.inputs[-1, 0])  # the reference is in seconds
    q = np.linspace(0.0, duration, 120)
    lam = float(np.mean(np.linalg.eigvalsh(w.ref.covariances)))
    for mode in ("kl", "rkl"):
        for solver in ("exact", "nystrom"):
            est = _sp(mode=mode, solver=solver).fit(w.ref)
            for rel in (1e-16, 1e-12, 1e-8, 1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6):
                for offset in (0.0, 30.0, -60.0):
                    pos = w.ref.means[len(w.ref.means) // 2] + offset
                    via = (0.5 * duration, pos, rel * lam * np.eye(2))
                    name = f"{mode}/{solver}/via_cov={rel:g}/offset={offset:g}"
                    cases.append(_guarantee_case(name, est, mode, via, q))
    est = _sp(mode="jeffreys", solver="exact").fit(w.small)
    q = np.linspace(-0.2, 1.2, 8)
    for rel in (1e-16, 1e-4, 1e6):
        via = (0.5, np.array([1.0, -1.0]), rel * 0.01 * np.eye(2))
        cases.append(_guarantee_case(f"jeffreys/via_cov={rel:g}", est, "jeffreys", via, q))
    # two contradictory hard via-points at one input: both solvers must refuse
    for solver in ("exact", "nystrom", "auto"):
        for dx in (0.0, 1e-9):
            est = _sp(solver=solver).fit(w.ref)
            vps = [ViaPoint(1.0, position=[0.0, 0.0]), ViaPoint(1.0 + dx, position=[9.0, 9.0])]
            cases.append(
                Case(
                    "guarantee",
                    f"contradictory/{solver}/dx={dx:g}",
                    lambda e=est, v=vps: e.with_via_points(v),
                )
            )
    return cases


def size_cases(w: World) -> list[Case]:
    from spil.imitation import load_lasa
    from spil.imitation.gmr import fit_reference

    return [
        Case("size", "load_lasa(n_points=10**9)", lambda: load_lasa("NShape", n_points=10**9)),
        Case("size", "resample(10**10)", lambda: w.demos.resample(10**10)),
        Case("size", "fit_reference(n_points=10**10)", lambda: fit_reference(w.demos, 2, 10**10)),
        Case("size", "GMM.sample(10**11)", lambda: w.gmm.sample(10**11)),
    ]


def _probe_files(w: World) -> dict[str, Path]:
    tmp = w.tmp
    good = tmp / "good.npz"
    w.small.save(good)
    raw = good.read_bytes()
    rng = np.random.default_rng(1)
    files = {
        "empty": b"",
        "text": b"hello\n",
        "random": rng.bytes(2048),
        "truncated_half": raw[: len(raw) // 2],
        "truncated_tail": raw[:-20],
        "json_text": b'{"a": 1}',
        "npy": None,
        "latin1": "caf\xe9".encode("latin-1"),
    }
    for i in range(12):
        flipped = bytearray(raw)
        flipped[int(rng.integers(0, len(raw)))] ^= 0xFF
        files[f"bitflip{i}"] = bytes(flipped)
    out = {}
    for name, data in files.items():
        path = tmp / f"{name}.npz"
        if data is None:
            np.save(tmp / "x.npy", np.zeros(3))
            path = tmp / "x.npy"
        else:
            path.write_bytes(data)
        out[name] = path
    np.savez(tmp / "pickled.npz", a=np.array([{"x": 1}], dtype=object))
    out["pickled"] = tmp / "pickled.npz"
    np.savez(tmp / "other.npz", something=np.ones(3))
    out["other_arrays"] = tmp / "other.npz"
    np.savez(
        tmp / "bad_values.npz",
        inputs=np.ones(3),
        means=np.ones((3, 2)),
        covariances=-np.ones((3, 2, 2)),
    )
    out["invalid_reference"] = tmp / "bad_values.npz"
    out["zip_bomb_1.1GiB"] = tmp / "bomb.npz"  # written on first use (_zip_bomb)
    out["missing"] = tmp / "missing.npz"
    out["directory"] = tmp
    return out


def _zip_bomb(path: Path) -> Path:
    """An ``.npz`` of about 5 MB that decompresses to 1.1 GiB of zeros (the fastest deflate
    level: the archive is 220 times smaller than its contents and written in seconds)."""
    if not path.exists():
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            with zf.open("a.npy", "w", force_zip64=True) as fh:
                fh.write(np.lib.format.magic(1, 0))
                header = "{'descr': '<f8', 'fortran_order': False, 'shape': (144179200,), }"
                fh.write(len(header + "\n").to_bytes(2, "little") + (header + "\n").encode())
                block = bytes(2**20)
                for _ in range(1100):
                    fh.write(block)
    return path


def file_cases(w: World) -> list[Case]:
    from spil.imitation import GaussianMixture, ReferenceTrajectory
    from spil.io import load_json, load_npz, save_json

    probes = _probe_files(w)
    loaders = {
        "ReferenceTrajectory.load": ReferenceTrajectory.load,
        "GaussianMixture.load": GaussianMixture.load,
        "load_npz": load_npz,
        "load_json": load_json,
    }
    cases = []
    for lname, loader in loaders.items():
        for pname, path in probes.items():
            if lname == "load_json" and pname.startswith("bitflip"):
                continue
            if pname.startswith("bitflip") and lname == "load_npz":
                # a flip in padding may leave a readable archive; then the data must be intact
                check = _finite
                cases.append(
                    Case("file", f"{lname}({pname})", lambda f=loader, p=path: f(p), False, check)
                )
                continue
            if pname.startswith("bitflip") and lname == "ReferenceTrajectory.load":
                cases.append(
                    Case("file", f"{lname}({pname})", lambda f=loader, p=path: f(p), False, None)
                )
                continue
            if lname == "load_npz" and pname in ("other_arrays", "invalid_reference"):
                # the generic loader returns whatever arrays a valid archive holds
                cases.append(
                    Case("file", f"{lname}({pname})", lambda p=path: load_npz(p), False, None)
                )
                continue
            if lname == "load_json" and pname == "json_text":
                cases.append(Case("file", f"{lname}({pname})", lambda p=path: load_json(p), False))
                continue
            if pname.startswith("zip_bomb"):
                cases.append(
                    Case(
                        "file",
                        f"{lname}({pname})",
                        lambda f=loader, p=path: f(p),
                        setup=lambda p=path: _zip_bomb(p),
                    )
                )
                continue
            cases.append(Case("file", f"{lname}({pname})", lambda f=loader, p=path: f(p)))

    def strict_json(path: object) -> bool:
        json.loads(
            Path(str(path)).read_text(),
            parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)),
        )
        return True

    def nan_json(value, name):
        def call():
            path = save_json(w.tmp / f"{name}.json", {"v": value})
            return Path(path)

        return Case("file", f"save_json({name})", call, False, strict_json)

    cases += [
        nan_json(float("nan"), "nan"),
        nan_json([1.0, float("inf")], "inf"),
        nan_json(np.array([np.nan]), "np_nan"),
        nan_json(np.float32("-inf"), "np_ninf"),
    ]
    fifo = w.tmp / "fifo"
    os.mkfifo(fifo)
    (w.tmp / "adir").mkdir()
    cases += [
        Case("file", "save_json(fifo)", lambda: save_json(fifo, {"a": 1})),
        Case("file", "save_json(directory)", lambda: save_json(w.tmp / "adir", {"a": 1})),
    ]
    return cases


def all_cases(w: World) -> list[Case]:
    from experiments import battery_api, battery_envs, battery_faults

    return (
        scalar_cases(w)
        + count_cases(w)
        + array_cases(w)
        + guarantee_cases(w)
        + size_cases(w)
        + file_cases(w)
        + battery_api.all_cases(w)
        + battery_faults.all_cases(w)
        + battery_envs.all_cases(w)
    )


def run_battery(
    sample: int | None = None,
    seed: int = 0,
    timeout: float = 20.0,
    verbose: bool = False,
    exclude: tuple[str, ...] = (),
):
    """Run the battery (or a seeded ``sample`` of it); returns the report dict.

    ``exclude``: substrings of case names to leave out (e.g. ``"zip_bomb"``, whose setup
    compresses 1.1 GiB).
    """
    with tempfile.TemporaryDirectory(prefix="spil_battery_") as tmp:
        w = World(Path(tmp))
        cases = [c for c in all_cases(w) if not any(x in c.name for x in exclude)]
        n_total = len(cases)
        if sample is not None and sample < n_total:
            cases = random.Random(seed).sample(cases, sample)
        totals: Counter = Counter()
        by_group: dict[str, Counter] = {}
        problems = []
        for case in cases:
            outcome, detail = classify(case, timeout)
            totals[outcome] += 1
            by_group.setdefault(case.group, Counter())[outcome] += 1
            if outcome in ("unclear", "wrong", "hang"):
                problems.append(
                    {"case": f"{case.group}:{case.name}", "outcome": outcome, "detail": detail}
                )
            if verbose:
                print(f"{outcome:8s} {case.group}:{case.name}  {detail}", flush=True)
    return {
        "n_cases": len(cases),
        "n_cases_in_battery": n_total,
        "totals": {k: totals.get(k, 0) for k in OUTCOMES},
        "by_group": {g: {k: c.get(k, 0) for k in OUTCOMES} for g, c in by_group.items()},
        "problems": problems,
    }


@dataclass(frozen=True)
class Config:
    """``sample``: a seeded random subset of this size (``None``: every case); ``seed``;
    ``timeout``: seconds per case; ``verbose``: print every case; ``exclude``: substrings
    of case names to leave out."""

    sample: int | None = None
    seed: int = 0
    timeout: float = 20.0
    verbose: bool = False
    exclude: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.sample is not None and (not isinstance(self.sample, int) or self.sample < 1):
            raise ValueError(f"sample must be an int >= 1, got {self.sample!r}")
        ok = isinstance(self.timeout, (int, float)) and not isinstance(self.timeout, bool)
        if not (ok and math.isfinite(self.timeout) and self.timeout > 0):
            raise ValueError(
                f"timeout must be a positive, finite number of seconds, got {self.timeout!r}"
            )


def run(config: Config) -> dict:
    """The report of :func:`run_battery` for ``config``."""
    return run_battery(
        config.sample, config.seed, config.timeout, config.verbose, tuple(config.exclude)
    )


def report(result: dict) -> str:
    """Totals and the first 40 problems (the command line prints them to stderr)."""
    lines = [json.dumps(result["totals"])]
    lines += [f"  {p['outcome']:8s} {p['case']}: {p['detail']}" for p in result["problems"][:40]]
    return "\n".join(lines)
