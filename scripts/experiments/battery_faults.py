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
  non-JSON tokens ``NaN`` / ``Infinity``;
* ``policy_search_faults``: a planted ``.lock`` (symlink, dangling symlink, hard link, other
  file, directory) is refused without writing outside its folder, a second thread is
  refused like a second process, range-normalised weights of costs near the float limits
  stay finite, ``PI2.set_state`` refuses non-finite or unreachable states (NaN weights
  after an update, finite ones before any) and
  ``run_policy_search`` a seed that is not a non-negative int;
* ``cli``: the training, replay, benchmark and battery command lines refuse every bad flag
  value with argparse's one-line error (exit 2, no traceback), before any run starts.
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


# ------------------------------------------------------------------- policy search
def _lock_plant(root: Path, plant: str):
    """A run folder with a planted ``.lock`` and the file outside it the plant aims at."""
    import os

    run_dir, victim = root / f"lock_{plant}", root / f"victim_{plant}"
    run_dir.mkdir()
    victim.write_text("precious\n")
    lock = run_dir / ".lock"
    if plant == "symlink":
        lock.symlink_to(Path("..") / victim.name)
    elif plant == "dangling":
        lock.symlink_to(root / f"not_there_{plant}")
    elif plant == "hardlink":
        os.link(victim, lock)
    elif plant == "other_file":
        lock.write_text("not a pid\n")
    else:
        lock.mkdir()
    return run_dir, victim


def _planted_lock_call(root: Path, plant: str):
    """Enter the lock of a folder with a planted ``.lock``: the refusal counts only if the
    file outside the folder is untouched (else an ``AssertionError``, an unclear crash)."""
    from spil.policy_search._files import DirectoryLock

    run_dir, victim = _lock_plant(root, plant)

    def call():
        try:
            with DirectoryLock(run_dir):
                pass
        finally:
            intact = victim.read_text() == "precious\n"
            intact &= not (root / f"not_there_{plant}").exists()
            if not intact:
                raise AssertionError(f"the planted {plant} lock wrote outside its folder")

    return call


def _second_thread_refused(root: Path) -> bool:
    """A second thread entering a folder's lock while the first holds it is refused."""
    import threading

    from spil.policy_search._files import DirectoryLock, RunDirectoryBusy

    entered, release, outcome = threading.Event(), threading.Event(), {}

    def holder():
        with DirectoryLock(root):
            entered.set()
            release.wait(10)

    def intruder():
        try:
            with DirectoryLock(root):
                outcome["intruder"] = "entered"
        except RunDirectoryBusy:
            outcome["intruder"] = "refused"

    first = threading.Thread(target=holder)
    first.start()
    entered.wait(10)
    second = threading.Thread(target=intruder)
    second.start()
    second.join(10)
    release.set()
    first.join(10)
    return outcome.get("intruder") == "refused"


def policy_search_cases(w: World) -> list[Case]:
    from spil.policy_search.pi2 import PI2
    from spil.policy_search.runner import run_policy_search
    from spil.policy_search.weighting import RangeNormalizedWeighting

    root = Path(w.tmp) / "policy_search"
    root.mkdir()
    cases = []
    for plant in ("symlink", "dangling", "hardlink", "other_file", "directory"):
        cases.append(
            Case("policy_search_faults", f"lock({plant})", _planted_lock_call(root, plant))
        )
    threads = root / "threads"
    cases.append(
        Case("policy_search_faults", "lock(two threads)", lambda: _second_thread_refused(threads),
             False, bool)
    )  # fmt: skip
    for costs in ([-1.7e308, 1.7e308, 0.0], [1.7e308, 1.7e308, -1.7e308], [1e308, -1e308]):

        def weights_ok(res) -> bool:
            return bool(np.all(np.isfinite(res)) and abs(res.sum() - 1.0) < 1e-9)

        cases.append(
            Case("policy_search_faults", f"RangeNormalizedWeighting({costs})",
                 lambda c=costs: RangeNormalizedWeighting()(np.array(c)), False, weights_ok)
        )  # fmt: skip
    arrays, meta = PI2(np.zeros(3), 0.1).get_state()
    bad_states = {
        "mean=nan": {"mean": np.full(3, np.nan)},
        "mean=inf": {"mean": np.full(3, np.inf)},
        "mean=wrong_shape": {"mean": np.zeros(4)},
        "covariance=inf": {"covariance": np.full((3, 3), np.inf)},
        "covariance=indefinite": {"covariance": -np.eye(3)},
    }
    for name, edit in bad_states.items():
        state = {**arrays, **edit}
        cases.append(
            Case("policy_search_faults", f"PI2.set_state({name})",
                 lambda a=state: PI2(np.zeros(3), 0.1).set_state(a, meta))
        )  # fmt: skip
    updated = PI2(np.zeros(3), 0.1, seed=0)
    updated.tell(updated.ask(), np.arange(5.0))
    after, after_meta = updated.get_state()
    for name, weights in {
        "weights=nan after an update": np.full(5, np.nan),
        "weights=one nan after an update": np.array([np.nan, 0.25, 0.25, 0.25, 0.25]),
    }.items():
        cases.append(
            Case("policy_search_faults", f"PI2.set_state({name})",
                 lambda a={**after, "weights": weights}: PI2(np.zeros(3), 0.1).set_state(
                     a, after_meta))
        )  # fmt: skip
    cases.append(
        Case("policy_search_faults", "PI2.set_state(weights=finite before any update)",
             lambda: PI2(np.zeros(3), 0.1).set_state({**arrays, "weights": np.full(5, 0.2)},
                                                     meta))
    )  # fmt: skip
    cases.append(
        Case("policy_search_faults", "PI2.set_state(iteration=-1)",
             lambda: PI2(np.zeros(3), 0.1).set_state(arrays, {**meta, "iteration": -1}))
    )  # fmt: skip

    def search(seed):
        return run_policy_search(PI2(np.zeros(2), 0.1), _quadratic, 1, seed=seed, progress=False)

    for seed in (1.5, True, "1", -1, None, float("nan")):
        cases.append(Case("policy_search_faults", f"run_policy_search(seed={seed!r})",
                          lambda s=seed: search(s)))  # fmt: skip
    return cases


def _quadratic(theta, seed) -> float:
    return float(theta @ theta)


# ------------------------------------------------------------------------------ cli
_INT_FLAG_BAD = ("0", "-1", "1.5", "abc", "", "1e999")
_SEED_BAD = ("-1", "1.5", "abc", "")
_FLOAT_FLAG_BAD = ("-1", "nan", "inf", "abc", "", "1e999")


def _cli_argvs(out: Path) -> dict[str, list[list[str]]]:
    """``script -> argv lists`` each with one bad flag (the rest valid)."""
    icub = ["--env", "spil/ICubSequencing-v0", "--out", str(out / "run")]
    argvs: dict[str, list[list[str]]] = {"train_pi2": [], "train_sb3": [], "enjoy": []}
    for flag in ("--samples", "--budget", "--workers"):
        argvs["train_pi2"] += [[*icub, flag, v] for v in _INT_FLAG_BAD]
    argvs["train_pi2"] += [[*icub, "--covariance", v] for v in (*_FLOAT_FLAG_BAD, "0")]
    argvs["train_pi2"] += [[*icub, "--algo", "nope"], [*icub, "--env-kwargs", "nokey"]]
    argvs["train_pi2"] += [["--env", "spil/Nope-v0", "--out", str(out / "run")]]
    argvs["train_sb3"] += [[*icub, "--algo", "sac", "--episodes", v] for v in _INT_FLAG_BAD]
    argvs["train_sb3"] += [[*icub, "--algo", "nope"], [*icub, "--algo", "sac", "--hp", "nokey"]]
    for script in ("train_pi2", "train_sb3"):
        argvs[script] += [[*icub, "--seed", v] for v in _SEED_BAD]
    model = ["--env", "spil/ICubSequencing-v0", "--model", str(out / "missing.zip")]
    for flag in ("--episodes", "--frame-skip", "--n-basis"):
        argvs["enjoy"] += [[*model, flag, v] for v in _INT_FLAG_BAD]
    argvs["enjoy"] += [[*model, "--seed", v] for v in _SEED_BAD]
    argvs["enjoy"] += [["--model", str(out / "missing.zip")], []]
    argvs["benchmark_gmm"] = [["--repeats", v] for v in _INT_FLAG_BAD]
    argvs["benchmark_gmm"] += [["--n-iter", "0"], ["--sizes", "100"], ["--sizes", "abc"]]
    argvs["bad_input_battery"] = [["--sample", v] for v in _INT_FLAG_BAD]
    argvs["bad_input_battery"] += [["--timeout", v] for v in ("0", *_FLOAT_FLAG_BAD)]
    argvs["bad_input_battery"] += [["--memory-gib", v] for v in ("0", *_FLOAT_FLAG_BAD)]
    return argvs


def _cli_call(script: str, argv: list[str]):
    """Run ``script``'s ``main(argv)``: a refusal is ``SystemExit(2)`` whose last stderr line
    is argparse's one-line error; that becomes a :class:`CliRefused` for the classifier."""
    import contextlib
    import importlib
    import io

    main = importlib.import_module(script).main
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            main(argv)
    except SystemExit as exc:
        text = err.getvalue()
        lines = text.strip().splitlines()
        if exc.code == 2 and lines and ": error: " in lines[-1] and "Traceback" not in text:
            raise CliRefused(lines[-1]) from None
        raise RuntimeError(f"exit {exc.code} without a one-line argparse error") from None
    return "accepted"


class CliRefused(ValueError):
    """A command line refused with argparse's one-line error (classified as clear)."""


def cli_cases(w: World) -> list[Case]:
    out = Path(w.tmp) / "cli"
    cases = []
    for script, argvs in _cli_argvs(out).items():
        for argv in argvs:
            name = f"{script} {' '.join(a if a else repr(a) for a in argv)}"
            cases.append(
                Case("cli", name.replace(str(out), "OUT"), lambda s=script, a=argv: _cli_call(s, a))
            )
    return cases


def all_cases(w: World) -> list[Case]:
    return (
        via_reach_cases(w)
        + gmm_load_cases(w)
        + icub_load_cases(w)
        + json_cases(w)
        + policy_search_cases(w)
        + cli_cases(w)
    )
