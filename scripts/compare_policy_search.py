"""Side-by-side comparison of PI^BB, CMA-ES, PPO and SAC on the iCub sequencing cost.

Thesis Figures 10.5-10.6 analogues. Every method optimises the same ``J_KL`` (10.6) of
``spil/ICubSequencing-v0`` from the same seeds; budgets are counted in rollouts (episodes
of ``T`` steps), and the reported cost is that of the *deterministic* policy (the PI^BB /
CMA-ES mean, SB3 ``deterministic=True``), evaluated apart from the budget.

``pi2_best`` and ``cma`` are the settings chosen by the tuning study (``--tune``:
:data:`PI2_GRID` and :data:`CMA_GRID`, 34 settings each, :data:`TUNING_BUDGET` rollouts on
:data:`TUNING_SEEDS` 100-109, written to ``<json stem>_tuning.json``); ``pi2_zero`` and
``cma_zero`` are the choices among the settings that start at ``Theta_0 = 0``. The
comparison reports seeds 0..N-1 (``--seeds``), never a tuning seed, and records both lists
in the JSON (``"tuning_seeds"``, ``"eval_seeds"``). Each method runs on its own policy class
and start (``spil.policy_search.sweep.METHOD_TASKS`` and ``METHOD_STARTS``).

Plan (``--budget-scale 1``, the full run):

* 100 rollouts (the thesis budget): every method, 10 seeds (SAC: ``--sac-seeds-100``);
* 1,000: the black-box methods and ppo with 10 seeds, SAC with ``--sac-seeds-1000``;
* 10,000: the black-box methods but pi2_thesis with ``--seeds-10000`` (10), ppo with
  ``--ppo-seeds-10000`` (>= 3).

A seed's result at budget ``B`` is read off the learning curve of that seed's longest run
(hyperparameters do not depend on the budget). Jobs run in stages (100 -> 1,000 -> 10,000)
on a process pool (``--workers``, one job per core) or Ray (``--backend ray``); each job
checkpoints into ``--runs-dir`` so an interrupted sweep resumes where it stopped, and
``--aggregate-only`` rebuilds the JSON and figures from whatever has finished.

The runs directory is not in git. ``--write-archive PATH`` packs it into one ``.tar.gz``
and commits-ready ``<runs-dir>_manifest.json`` (sha256 of every file, format version) and
``<runs-dir>_curves.json`` (every finished learning curve); on a fresh clone
``--archive PATH`` verifies such an archive against the committed manifest and unpacks it,
after which the sweep resumes or extends every black-box job bit-identically.

Outputs: the table is printed; the summary JSON is written only to ``--json PATH`` (the
tuning study, with ``--tune``, next to it as ``<json stem>_tuning.json``), the figures
``<stem>_curves.png`` and ``<stem>_joints.png`` only into ``--out DIR`` (``<stem>``: the
JSON's stem; without ``--json``, ``compare_policy_search``, ``_quick`` with ``--quick``).
The jobs' checkpoints go to ``--runs-dir`` (not in git).

``--plot-only SUMMARY`` runs nothing and writes only ``<SUMMARY stem>_curves.png`` into
``--out``: the learning curves of the seeds that ``SUMMARY`` (a JSON this script wrote)
reports at some budget, read from ``<runs-dir>_curves.json`` (``--write-archive``'s
committed curves), so the committed figure can be redrawn on a fresh clone without the runs
directory. The joints figure needs the runs' final parameters, which that file does not
keep; ``--aggregate-only`` on the runs directory redraws both.

Usage::

    python scripts/compare_policy_search.py --json results/compare_policy_search.json --out results
    python scripts/compare_policy_search.py --quick --json results/compare_policy_search_quick.json
    python scripts/compare_policy_search.py --aggregate-only --archive runs.tar.gz --json PATH
    python scripts/compare_policy_search.py --plot-only results/compare_policy_search.json \
        --out results
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _bench  # noqa: E402  (the scripts' bootstrap: BLAS threads, sys.path)
import numpy as np  # noqa: E402
from _runs import (  # noqa: E402
    add_counts,
    int_at_least,
    positive_float,
    problem_from_flags,
    study_parser,
)

from spil.imitation.metrics import iqr_summary, mahalanobis_to_mixture  # noqa: E402
from spil.io import load_json, save_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BLACK_BOX = ("pi2_thesis", "pi2_best", "cma", "pi2_zero", "cma_zero")
SB3 = ("ppo", "sac", "sac_episode")
ALL_METHODS = ("pi2_thesis", "pi2_best", "cma", "pi2_zero", "cma_zero", *SB3)
COLORS = {
    "pi2_thesis": "tab:blue",
    "pi2_best": "tab:green",
    "cma": "tab:orange",
    "ppo": "tab:red",
    "sac": "tab:purple",
    "cma_diag": "tab:brown",
    "pi2_zero": "tab:olive",
    "cma_zero": "tab:pink",
    "sac_episode": "tab:cyan",
}


#: Seeds the settings are chosen on, and seeds the comparison reports (disjoint).
TUNING_SEEDS = tuple(range(100, 110))
EVAL_SEEDS = tuple(range(10))
#: Rollouts per tuning run: the budget of the target (median J_KL at 1,000 rollouts).
TUNING_BUDGET = 1000
#: The target: PPO's median J_KL at 10,000 rollouts in the first comparison.
TARGET_COST = 1438.0


def _pi2(n_basis=20, kind="diagonal", lr=0.5, weighting=None, cov=1e-2, n_samples=5, **extra):
    exploration = {"kind": kind, "learning_rate": lr, "floor": 1e-4}
    return {
        "covariance": cov,
        "n_samples": n_samples,
        "weighting": weighting or {"kind": "range", "eliteness": 10.0},
        "exploration": exploration,
        "reuse": extra.pop("reuse", 0),
        "importance": extra.pop("importance", True),
        "task": {"n_basis": n_basis},
        **extra,
    }


def _cma(n_basis, sigma0, popsize, **extra):
    return {
        "sigma0": sigma0,
        "popsize": popsize,
        "diagonal": False,
        "task": {"n_basis": n_basis},
        **extra,
    }


#: The warm start of the third round: Theta_0 fitted to the null-space feedback towards the
#: joint reference (gain 16 / s, 3 steps of lookahead; SequencingTask.posture_parameters).
POSTURE = {"kind": "posture", "gain": 16.0, "lookahead": 3}


def _warm(options: dict, **theta0) -> dict:
    return {**options, "theta0": {**POSTURE, **theta0}}


#: PI^BB settings tried for "pi2_best" on TUNING_SEEDS (levers: bases per joint, per-joint
#: block vs diagonal covariance adaptation and its learning rate, weighting: range h /
#: adaptive temperature (target ESS) / ranks, reuse of the last K updates' rollouts with
#: importance weights, exploration size and samples per update, and from the third round
#: the start Theta_0).
PI2_GRID = {
    "b5_block": _pi2(5, "block"),
    "b10_block": _pi2(10, "block"),
    "b20_block": _pi2(20, "block"),
    "b20_diag": _pi2(20),
    "b40_diag": _pi2(40),
    "b20_diag_lr1": _pi2(20, lr=1.0),
    "b20_diag_lr0.2": _pi2(20, lr=0.2),
    "b20_diag_cov0.02": _pi2(20, cov=0.02),
    "b20_diag_L10": _pi2(20, n_samples=10),
    "b20_diag_h5": _pi2(20, weighting={"kind": "range", "eliteness": 5.0}),
    "b20_diag_rank": _pi2(20, weighting={"kind": "rank", "fraction": 0.5}),
    "b20_diag_ess0.5": _pi2(20, weighting={"kind": "ess", "target": 0.5}),
    "b20_diag_ess0.3": _pi2(20, weighting={"kind": "ess", "target": 0.3}),
    "b20_diag_reuse2": _pi2(20, reuse=2),
    "b20_block_reuse2": _pi2(20, "block", reuse=2),
    "b20_diag_reuse4_no_is": _pi2(20, reuse=4, importance=False),
    # second round, around the first round's best (b20_block) and CMA-ES's (sigma0 = 0.05)
    "b20_block_cov0.005": _pi2(20, "block", cov=0.005),
    "b20_block_cov0.0025": _pi2(20, "block", cov=0.0025),
    "b20_block_ess0.3": _pi2(20, "block", weighting={"kind": "ess", "target": 0.3}),
    "b20_block_L10": _pi2(20, "block", n_samples=10),
    # third round: Theta_0 from the prior (POSTURE) instead of 0, then the levers again
    "w_b20_block": _warm(_pi2(20, "block")),
    "w_b20_block_L10": _warm(_pi2(20, "block", n_samples=10)),
    "w_b20_block_L10_cov0.003": _warm(_pi2(20, "block", n_samples=10, cov=0.003)),
    "w_b20_block_L10_cov0.001": _warm(_pi2(20, "block", n_samples=10, cov=0.001)),
    "w_b20_block_L20_cov0.003": _warm(_pi2(20, "block", n_samples=20, cov=0.003)),
    "w_b20_block_L10_cov0.003_lr0.2": _warm(_pi2(20, "block", lr=0.2, n_samples=10, cov=0.003)),
    "w_b20_block_L10_cov0.003_h5": _warm(
        _pi2(20, "block", n_samples=10, cov=0.003, weighting={"kind": "range", "eliteness": 5.0})
    ),
    "w_b20_block_L10_cov0.003_reuse2": _warm(_pi2(20, "block", n_samples=10, cov=0.003, reuse=2)),
    "w_b20_diag_L10_cov0.003": _warm(_pi2(20, n_samples=10, cov=0.003)),
    "w_b30_block_L10_cov0.003": _warm(_pi2(30, "block", n_samples=10, cov=0.003)),
    "w_b10_block_L10_cov0.003": _warm(_pi2(10, "block", n_samples=10, cov=0.003)),
    "w_g4_la0_b20_block_L10_cov0.003": _warm(
        _pi2(20, "block", n_samples=10, cov=0.003), gain=4.0, lookahead=0
    ),
    # fourth round, around the third's best (30 bases)
    "w_b30_block_L10_cov0.001": _warm(_pi2(30, "block", n_samples=10, cov=0.001)),
    "w_b40_block_L10_cov0.003": _warm(_pi2(40, "block", n_samples=10, cov=0.003)),
}

#: The same number of settings for CMA-ES: bases per joint, sigma0 and popsize (a grid, then
#: a second round around its best, b20_s0.05_p5).
CMA_GRID = {
    **{
        f"b{nb}_s{s}_p{p}": _cma(nb, s, p)
        for nb in (5, 20)
        for s in (0.05, 0.1, 0.2, 0.4)
        for p in (5, 10)
    },
    "b20_s0.025_p5": _cma(20, 0.025, 5),
    "b20_s0.025_p10": _cma(20, 0.025, 10),
    "b20_s0.05_p20": _cma(20, 0.05, 20),
    "b10_s0.05_p5": _cma(10, 0.05, 5),
    # third round: the same warm start as PI^BB's, then sigma0, popsize and bases again
    **{f"w_b20_s{s}_p5": _warm(_cma(20, s, 5)) for s in (0.005, 0.01, 0.015, 0.02, 0.03, 0.05)},
    "w_b20_s0.01_p10": _warm(_cma(20, 0.01, 10)),
    "w_b20_s0.02_p10": _warm(_cma(20, 0.02, 10)),
    "w_b20_s0.02_p20": _warm(_cma(20, 0.02, 20)),
    "w_b30_s0.02_p5": _warm(_cma(30, 0.02, 5)),
    "w_b10_s0.02_p5": _warm(_cma(10, 0.02, 5)),
    "w_g4_la0_b20_s0.02_p5": _warm(_cma(20, 0.02, 5), gain=4.0, lookahead=0),
    # fourth round, around the third's best
    "w_b30_s0.015_p5": _warm(_cma(30, 0.015, 5)),
    "w_b40_s0.015_p5": _warm(_cma(40, 0.015, 5)),
}


#: Settings tried before the third round in a bare ask/tell loop (the same PI2 / CMAES
#: classes, batched rollouts, seeds 100-109, 1,000 rollouts, the mean's J_KL at the end),
#: kept as records: median J_KL over the tuning seeds. Starts "g<gain>_la<lookahead>" are
#: POSTURE with those options; unless stated, 20 bases, block adaptation (rate 0.5), range
#: weights h = 10, Sigma_0 = 1e-2 I. Levers that only this loop had: a smooth Sigma_0
#: (squared-exponential correlation between the bases of a joint, length ell bases) and
#: per-time-step PI^2 weights (cost-to-go of each step, the update averaged over each
#: basis's activation; PI^2 of Theodorou et al. 2010).
EXPLORATORY = {
    "pi2 g4_la0 L5": 1483.9,
    "pi2 g8_la0 L5": 1484.8,
    "pi2 g16_la0 L5": 1477.1,
    "pi2 g4_la0 L5 cov0.003": 1482.4,
    "pi2 g4_la0 L5 cov0.001": 1484.8,
    "pi2 g4_la0 L5 cov0.03": 1501.2,
    "pi2 g4_la0 L5 ess0.3": 1487.7,
    "pi2 g4_la0 L5 rank0.5": 1484.7,
    "pi2 g4_la0 L10": 1473.5,
    "pi2 g4_la0 L5 diagonal": 1498.1,
    "pi2 g4_la0 L5 b10": 1530.2,
    "pi2 g4_la0 L5 b30": 1478.0,
    "cma g4_la0 s0.05 p5": 1494.7,
    "cma g4_la0 s0.02 p5": 1474.3,
    "cma g4_la0 s0.1 p5": 1563.7,
    "pi2 g16_la3 L10": 1468.4,
    "pi2 g16_la3 L20": 1469.5,
    "pi2 g16_la3 L10 cov0.003": 1464.8,
    "pi2 g16_la3 L10 reuse2": 1467.1,
    "pi2 g16_la3 L10 rank0.5": 1468.4,
    "pi2 g16_la3 L10 cov0.001": 1464.3,
    "pi2 g16_la3 L10 cov0.003 lr0.2": 1466.8,
    "pi2 g16_la3 L10 cov0.003 lr1.0": 1466.5,
    "pi2 g16_la3 L10 smooth Sigma_0 ell1": 1468.7,
    "pi2 g16_la3 L10 smooth Sigma_0 ell2": 1468.3,
    "pi2 g16_la3 L10 per-time-step PI^2 weights": 1472.6,
    # after round 4, around pi2_best (40 bases, L = 10, Sigma_0 = 3e-3 I): the covariance
    # blocks over the 7 joints of one basis (or of two neighbouring bases) instead of over
    # the bases of one joint
    "pi2 g16_la3 b40 L10 cov0.003 blocks per basis (7 x 7)": 1462.5,
    "pi2 g16_la3 b40 L10 cov0.003 blocks per two bases (14 x 14)": 1464.4,
}


def tuning_run(method: str, options: dict, problem, seed: int, budget: int) -> dict:
    """One tuning run: the runner of the comparison without checkpoints, the ``L`` rollouts
    of an update in one batched call (``rollout.map``) when the problem offers it. A
    setting without a ``"theta0"`` starts at 0 (the first two rounds), whatever the
    method's :data:`~spil.policy_search.sweep.METHOD_STARTS` says."""
    from spil.policy_search.runner import run_policy_search
    from spil.policy_search.sweep import make_optimizer

    opt = make_optimizer(method, problem, seed, {"theta0": None, **options})
    n_samples = opt.n_samples
    rollout = problem.make_rollout()
    result = run_policy_search(
        opt,
        rollout,
        budget // n_samples,
        seed=seed,
        map_fn=getattr(rollout, "map", None),
        progress=False,
    )
    curve = dict(zip(result.rollouts.tolist(), result.mean_cost.tolist()))
    return {
        "final": float(result.mean_cost[-1]),
        "at_100": curve.get(100),
        "wall_s": float(result.wall_s[-1]),
    }


def tune(args, base_problem) -> dict:
    """Run every grid setting for :data:`TUNING_BUDGET` rollouts on :data:`TUNING_SEEDS`.

    One process, one run at a time (:func:`tuning_run`); the summary
    (``<json stem>_tuning.json``) is rewritten after every setting, and settings already in
    it are skipped, so an interrupted study resumes at the setting it stopped in. The
    chosen setting of each method is the lowest median ``J_KL`` at the budget over the
    tuning seeds.
    """
    from spil.policy_search.sweep import problem_with_task

    path = args.json.with_name(f"{args.json.stem}_tuning.json")
    out: dict = {"tuning_seeds": list(TUNING_SEEDS), "budget": TUNING_BUDGET, "variants": {}}
    if path.exists():
        old = load_json(path)
        if old.get("tuning_seeds") == out["tuning_seeds"] and old.get("budget") == TUNING_BUDGET:
            out["variants"] = old.get("variants", {})
    for method, grid in (("pi2_best", PI2_GRID), ("cma", CMA_GRID)):
        for name, options in grid.items():
            key = f"{method}/{name}"
            if key in out["variants"] and out["variants"][key]["options"] == options:
                continue
            problem = problem_with_task(base_problem, options["task"])
            runs = [tuning_run(method, options, problem, s, TUNING_BUDGET) for s in TUNING_SEEDS]
            finals = [r["final"] for r in runs]
            out["variants"][key] = {
                "method": method,
                "options": options,
                "per_seed_final": finals,
                "median": float(np.median(finals)),
                "median_at_100": float(np.median([r["at_100"] for r in runs])),
                "median_wall_s": float(np.median([r["wall_s"] for r in runs])),
            }
            save_json(path, out)
            if not args.no_progress:
                print(f"tuning {key}: median {out['variants'][key]['median']:.1f}", flush=True)
    out["exploratory"] = {
        "note": "bare ask/tell loop before the third round (see EXPLORATORY); median J_KL "
        "at 1,000 rollouts over the tuning seeds",
        "median": EXPLORATORY,
    }
    for method in ("pi2_best", "cma"):
        done = {k: v for k, v in out["variants"].items() if v["method"] == method}
        if done:
            best = min(done, key=lambda k: done[k]["median"])
            out[f"chosen_{method}"] = {"variant": best, **done[best]}
    save_json(path, out)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = study_parser(__doc__, "problem: a registered spil/ env id, or 'toy' (synthetic, no SB3)")
    p.add_argument("--env-kwargs", default="", help="env options as key=value,key=value")
    p.add_argument(
        "--json",
        type=Path,
        default=None,
        help="write the summary JSON here (none if omitted; the committed run: "
        "results/compare_policy_search.json)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="figure directory (no figures if omitted)"
    )
    p.add_argument(
        "--plot-only",
        type=Path,
        default=None,
        metavar="SUMMARY",
        help="run nothing: draw <SUMMARY stem>_curves.png into --out from the summary JSON "
        "SUMMARY and the learning curves of <runs-dir>_curves.json",
    )
    p.add_argument(
        "--runs-dir",
        type=Path,
        default=None,
        help="per-job checkpoints and learning curves (default: results/policy_search_runs, "
        "or results/policy_search_runs_quick with --quick)",
    )
    p.add_argument(
        "--methods",
        default=",".join(ALL_METHODS),
        help="comma-separated subset of " + ",".join(ALL_METHODS),
    )
    _budget_flags(p)
    _execution_flags(p)
    return p


def _budget_flags(p: argparse.ArgumentParser) -> None:
    """Seeds and budgets of the study."""
    p.add_argument(
        "--seeds", type=int_at_least(1), default=10, help="seeds 0..N-1 at the 100/1,000 budgets"
    )
    p.add_argument(
        "--budget-scale",
        type=positive_float,
        default=1.0,
        help="multiply every budget (e.g. 0.1 for a smoke run); rounded to x5",
    )
    p.add_argument(
        "--max-budget",
        type=int_at_least(1),
        default=10_000,
        help="drop budgets above this (before scaling)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="reduced run for the main job: budget 100 only, 3 seeds, no SAC",
    )
    seed_counts = (
        ("--sac-seeds-100", 10, "SAC seeds at budget 100"),
        (
            "--sac-seeds-1000",
            5,
            "seeds of sac_episode (SAC, one 20-step update phase per episode) at 1,000",
        ),
        ("--ppo-seeds-1000", 10, "PPO seeds at budget 1,000"),
        ("--seeds-10000", 10, "black-box seeds at 10,000 (not pi2_thesis)"),
        ("--ppo-seeds-10000", 3, "PPO seeds at 10,000"),
    )
    add_counts(p, seed_counts, minimum=0)


def _execution_flags(p: argparse.ArgumentParser) -> None:
    """Where and how the jobs run, and the run archive."""
    p.add_argument(
        "--workers", type=int_at_least(1), default=2, help="parallel jobs (one per core)"
    )
    p.add_argument(
        "--backend",
        choices=("process", "ray", "serial"),
        default="process",
        help="where the jobs run",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="with --backend ray: the cluster to connect to ('auto', 'HOST:PORT'); "
        "--runs-dir must then be a folder every node mounts (default: a local Ray runtime)",
    )
    p.add_argument(
        "--deadline-min",
        type=positive_float,
        default=None,
        help="start no new job after this many minutes (running ones finish)",
    )
    p.add_argument(
        "--tune",
        action="store_true",
        help="first run the tuning study (PI2_GRID and CMA_GRID, 1,000 rollouts on seeds "
        "100-109; writes <json stem>_tuning.json, so it needs --json)",
    )
    p.add_argument(
        "--aggregate-only",
        action="store_true",
        help="run nothing; summarise the runs already in --runs-dir",
    )
    p.add_argument(
        "--archive",
        type=Path,
        default=None,
        help="first verify this run archive (manifest: format version and sha256 of every "
        "file; spil.policy_search.archive) and unpack it into --runs-dir; checked also "
        "against <runs-dir>_manifest.json when that file exists (e.g. on a fresh clone)",
    )
    p.add_argument(
        "--write-archive",
        type=Path,
        default=None,
        help="at the end, pack --runs-dir into this .tar.gz run archive and write its "
        "manifest to <runs-dir>_manifest.json and every finished learning curve to "
        "<runs-dir>_curves.json (the two files git keeps)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def _sidecar(runs_dir: Path, what: str) -> Path:
    """``<runs-dir>_<what>.json`` next to the runs directory (``results/`` by default)."""
    return runs_dir.with_name(f"{runs_dir.name}_{what}.json")


def unpack_archive(archive: Path, runs_dir: Path) -> dict:
    """Verify ``archive`` (against the committed manifest if there is one) into ``runs_dir``."""
    from spil.policy_search._files import CorruptStateError
    from spil.policy_search.archive import extract_archive

    committed = _sidecar(runs_dir, "manifest")
    try:
        return extract_archive(
            archive, runs_dir, expected_manifest=committed if committed.exists() else None
        )
    except (CorruptStateError, ValueError, OSError) as exc:
        raise SystemExit(f"--archive {archive}: {exc}") from None


def pack_archive(archive: Path, runs_dir: Path) -> dict:
    """Write the archive of ``runs_dir`` and its two committed sidecar JSONs."""
    from spil.policy_search.archive import export_curves, write_archive

    manifest = write_archive(runs_dir, archive)
    save_json(_sidecar(runs_dir, "manifest"), manifest)
    export_curves(runs_dir, _sidecar(runs_dir, "curves"))
    return manifest


def plan(args) -> dict[int, dict[str, list[int]]]:
    """``{budget: {method: [seeds]}}`` after --quick / --budget-scale / --methods."""
    methods = [m for m in args.methods.split(",") if m]
    unknown = set(methods) - set(ALL_METHODS) - {"cma_diag"}
    if unknown:
        raise SystemExit(f"unknown methods {sorted(unknown)}")
    seeds = list(range(args.seeds))
    full = {
        100: {m: seeds for m in ALL_METHODS if m != "sac_episode"}
        | {"sac": list(range(args.sac_seeds_100))},
        1000: {m: seeds for m in BLACK_BOX}
        | {
            "sac_episode": list(range(args.sac_seeds_1000)),
            "ppo": list(range(args.ppo_seeds_1000)),
        },
        10000: {m: list(range(args.seeds_10000)) for m in BLACK_BOX if m != "pi2_thesis"}
        | {"ppo": list(range(args.ppo_seeds_10000))},
    }
    if "cma_diag" in methods:
        for b in full:
            full[b]["cma_diag"] = full[b].get("cma", [])
    if args.quick:
        full = {100: {m: list(range(min(3, args.seeds))) for m in ALL_METHODS if "sac" not in m}}
    out = {}
    for budget, table in full.items():
        if budget > args.max_budget:
            continue
        scaled = max(5, int(round(budget * args.budget_scale / 5.0)) * 5)
        # SB3 evaluates every 10 episodes: keep budgets a multiple of 10 for them.
        scaled = scaled if scaled % 10 == 0 or scaled < 10 else scaled + 5
        out[scaled] = {m: s for m, s in table.items() if m in methods and s}
    return out


def make_jobs(args, problem, budgets):
    """Stages of jobs, run one after another; a (method, seed) appears once per stage.

    Black-box runs are extended stage by stage (their resume is bit-identical); an SB3 run
    is scheduled once, straight to its longest budget, in the stage of that budget. Order:
    the smallest budget (black-box, then PPO), SAC, then each larger budget.
    """
    from spil.policy_search.configs import SAC_PER_EPISODE
    from spil.policy_search.sweep import Job, method_problem

    root = str(args.runs_dir)
    base_problem = problem

    def job(m, s, b):
        if m == "sac_episode":  # SAC with its per-episode schedule, in its own directory
            options = tuple(SAC_PER_EPISODE.items())
            return Job("sac", s, b, base_problem, root, options=options, label=m)
        return Job(m, s, b, method_problem(m, base_problem), root)

    order = {m: i for i, m in enumerate((*BLACK_BOX, "cma_diag", *SB3))}
    longest: dict[tuple[str, int], int] = {}
    for b, table in budgets.items():
        for m, seeds in table.items():
            for s in seeds:
                longest[(m, s)] = max(longest.get((m, s), 0), b)
    sorted_budgets = sorted(budgets)
    stages: list[list] = []
    sac_stage = [job(m, s, b) for (m, s), b in sorted(longest.items()) if m.startswith("sac")]
    for i, b in enumerate(sorted_budgets):
        stage = [job(m, s, b) for m, seeds in budgets[b].items() for s in seeds if m not in SB3]
        stage += [job(m, s, b) for (m, s), lb in longest.items() if m == "ppo" and lb == b]
        # SB3 jobs (the longest) start first so the pool stays busy to the end; the black-box
        # jobs follow seed-major, so an interrupted stage leaves them with the same seeds.
        stage.sort(key=lambda j: (j.method not in SB3, j.seed, order[j.label or j.method]))
        stages.append(stage)
        if i == 0 and sac_stage:
            stages.append(sac_stage)
    return [st for st in stages if st]


def _value_at(curve: dict, budget: int):
    rollouts = curve.get("rollouts", [])
    if budget in rollouts:
        i = rollouts.index(budget)
        return float(curve["cost"][i]), float(curve["wall_s"][i])
    return None


def _stale(curve: dict, start_cost: float, probe_cost: float | None) -> bool:
    if not np.isclose(curve["cost"][0], start_cost, rtol=1e-9, atol=0.0):
        return True
    logged = curve.get("probe_cost")
    return (
        probe_cost is not None
        and logged is not None
        and not np.isclose(logged, probe_cost, rtol=1e-9, atol=0.0)
    )


def _start_costs(method: str, problem) -> tuple[float, float]:
    """``(cost at Theta_0, cost at the runner's probe of Theta_0)`` of ``method``'s runs: the
    first point of their curves and the fingerprint of the problem's policy class."""
    from spil.policy_search.problems import initial_parameters
    from spil.policy_search.runner import probe_theta, rollout_seed
    from spil.policy_search.sweep import method_options, method_start

    spec = method_start(method, problem, method_options(method))
    theta0 = initial_parameters(problem, spec).ravel()
    rollout = problem.make_rollout()
    seed = rollout_seed(0, 0, -1)
    return float(rollout(theta0, seed)), float(rollout(probe_theta(theta0), seed))


def _probe_cost(problem) -> float:
    """Cost of the runner's probe of ``Theta = 0`` (a fingerprint of the policy class)."""
    from spil.policy_search.runner import probe_theta, rollout_seed

    rollout = problem.make_rollout()
    theta = probe_theta(np.zeros(problem.theta_shape)).ravel()
    return float(rollout(theta, rollout_seed(0, 0, -1)))


def aggregate(
    budgets,
    problem,
    runs_dir: Path,
    plain_cost: float,
    stale: list | None = None,
    probe_cost: float | None = None,
):
    """Per-budget statistics and the curves used. Black-box runs whose first point (the cost
    at the method's ``Theta_0``: ``plain_cost`` at Theta = 0) or probe cost differs from
    today's were made with another version of the cost or start and are left out (listed in
    ``stale``). A method with its own task options (more bases) is read from, and checked
    against, its own problem (``method_problem``)."""
    from spil.policy_search.sweep import method_options, method_problem, method_start, read_curve

    curves: dict[str, dict[int, dict]] = {}
    starts: dict[str, tuple[float, float | None]] = {}
    for b in budgets:
        for m, seeds in budgets[b].items():
            mp = method_problem(m, problem)
            if m not in starts and m not in SB3:
                if mp is problem and method_start(m, mp, method_options(m)) is None:
                    starts[m] = (plain_cost, probe_cost)
                else:
                    starts[m] = _start_costs(m, mp)
            for s in seeds:
                c = read_curve(runs_dir / mp.name / m / f"seed_{s}")
                if c is None:
                    continue
                if m not in SB3 and _stale(c, *starts[m]):
                    if stale is not None and (m, s) not in stale:
                        stale.append((m, s))
                    continue
                curves.setdefault(m, {})[s] = c
    table = {}
    for b in sorted(budgets):
        entry = {}
        for m, seeds in budgets[b].items():
            vals = [(s, _value_at(curves.get(m, {}).get(s, {}), b)) for s in seeds]
            vals = [(s, v) for s, v in vals if v is not None]
            if not vals:
                entry[m] = {
                    "median": None,
                    "iqr": [None, None],
                    "per_seed_final": [],
                    "wall_s": None,
                    "seeds": [],
                    "n_seeds_planned": len(seeds),
                }
                continue
            costs = np.array([v[0] for _, v in vals])
            walls = np.array([v[1] for _, v in vals])
            spread = iqr_summary(costs)
            entry[m] = {
                "median": spread["median"],
                "iqr": spread["iqr"],
                "per_seed_final": costs.tolist(),
                "wall_s": float(np.median(walls)),
                "seeds": [s for s, _ in vals],
                "n_seeds_planned": len(seeds),
            }
        table[str(b)] = entry
    return table, curves


def curve_label(method: str, by_seed: dict, min_seeds: int = 2) -> str:
    """The legend entry of ``method``'s curves (``{seed: curve}``): the number of seeds, then
    for every later end of a run (its last rollout count) that fewer seeds reach, how many
    reach it, e.g. ``"ppo (10 seeds; 3 at 10,000)"``. An end reached by fewer than
    ``min(min_seeds, n)`` seeds is left out (the curve is not drawn there); a run that
    stopped before its budget (``"complete": False``) adds ``", unfinished"``."""
    ends = [c["rollouts"][-1] for c in by_seed.values() if c.get("rollouts")]
    n = len(by_seed)
    parts = [f"{n} seed{'' if n == 1 else 's'}"]
    for end in sorted(set(ends))[1:]:  # the first end is reached by every seed with a curve
        reached = sum(e >= end for e in ends)
        if reached >= min(min_seeds, n):
            parts.append(f"{reached} at {end:,}")
    unfinished = any(c.get("complete") is False for c in by_seed.values())
    return f"{method} ({'; '.join(parts)}{', unfinished' if unfinished else ''})"


def figure_learning_curves(curves, plain_cost, path: Path) -> list[str]:
    """Median / IQR learning curves: every method (left, log-log) and the end game around
    the target (right, J_KL 1420-1560, linear). Returns the methods' legend entries
    (:func:`curve_label`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    labels = []
    for m, by_seed in curves.items():
        xs = sorted({x for c in by_seed.values() for x in c["rollouts"]})
        med, lo, hi, keep = [], [], [], []
        for x in xs:
            vals = [
                c["cost"][c["rollouts"].index(x)] for c in by_seed.values() if x in c["rollouts"]
            ]
            if len(vals) >= min(2, len(by_seed)):  # seeds that reached x (fewer at 10,000)
                keep.append(max(x, 1))
                med.append(np.median(vals))
                lo.append(np.percentile(vals, 25))
                hi.append(np.percentile(vals, 75))
        if not keep:
            continue
        label = curve_label(m, by_seed)
        labels.append(label)
        for ax in axes:
            ax.plot(keep, med, color=COLORS.get(m), label=label)
            ax.fill_between(keep, lo, hi, color=COLORS.get(m), alpha=0.2, linewidth=0)
    for ax in axes:
        ax.axhline(plain_cost, color="k", ls="--", lw=1, label="plain IK (Theta = 0)")
        ax.axhline(
            TARGET_COST,
            color="0.4",
            ls=":",
            lw=1.2,
            label=f"target {TARGET_COST:.0f} (PPO at 10,000)",
        )
        ax.set_xscale("log")
        ax.set_xlabel("rollouts (episodes; the start, 0, is drawn at 1)")
    axes[0].set_yscale("log")
    axes[0].set_ylabel("J_KL of the deterministic policy")
    axes[0].set_title("Median and IQR over the seeds that reached each budget", fontsize=10)
    axes[1].set_ylim(1420, 1560)
    axes[1].set_title("The same, J_KL 1420-1560 (linear)", fontsize=10)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=120)
    return labels


def figure_joints(problem, theta, path: Path | None, label: str = "optimised") -> dict:
    """Figure 10.5 analogue: optimised vs plain-IK joints against the task references.

    Returns the figure's numbers (J_KL and the activation-weighted mean Mahalanobis
    distance to the joint GMM, plain IK and optimised); the figure is drawn to ``path``
    only when it is given."""
    task = problem.task()
    plain = task.rollout(task.actions_from_parameters(np.zeros(task.n_parameters)))
    best = task.rollout(task.actions_from_parameters(np.asarray(theta)))
    mix = task.reference.joint
    m_plain = mahalanobis_to_mixture(plain["q"], mix.weights, mix.means, mix.covariances)
    m_best = mahalanobis_to_mixture(best["q"], mix.weights, mix.means, mix.covariances)
    if path is not None:
        title = (
            f"{label}: J_KL {plain['J_KL']:.0f} (plain IK) -> {best['J_KL']:.0f}; mean "
            f"Mahalanobis distance to the joint GMM {m_plain.mean():.2f} -> {m_best.mean():.2f}"
        )
        _draw_joints(task, plain, best, title, path)
    return {
        "mean_mahalanobis_plain_ik": float(m_plain.mean()),
        "mean_mahalanobis_optimised": float(m_best.mean()),
        "J_KL_plain_ik": plain["J_KL"],
        "J_KL_optimised": best["J_KL"],
        "max_cartesian_error_m_optimised": float(best["cartesian_error"].max()),
    }


def _draw_joints(task, plain: dict, best: dict, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mix = task.reference.joint
    t = task.times
    d = task.n_joints
    cols = 4
    rows = int(np.ceil(d / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False)
    task_names = ("pick-and-place", "cleaning")
    for j in range(d):
        ax = axes.flat[j]
        for k in range(mix.means.shape[1]):
            active = mix.weights[:, k] > 0.02
            mu = np.where(active, mix.means[:, k, j], np.nan)
            sd = np.sqrt(mix.covariances[:, k, j, j])
            ax.plot(
                t,
                mu,
                color=("tab:blue", "tab:red")[k % 2],
                lw=1,
                label=f"{task_names[k] if k < 2 else k} ref",
            )
            ax.fill_between(
                t,
                mu - 2 * sd,
                mu + 2 * sd,
                color=("tab:blue", "tab:red")[k % 2],
                alpha=0.15,
                linewidth=0,
            )
        ax.plot(t, plain["q"][:, j], "k--", lw=1.2, label="plain IK")
        ax.plot(t, best["q"][:, j], color="tab:green", lw=1.5, label="optimised")
        ax.set_title(task.active_joints[j], fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[d:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.supxlabel("t (s)")
    fig.supylabel("joint angle (rad)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=110)


def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    suffix = "_quick" if args.quick else ""
    if args.runs_dir is None:
        args.runs_dir = ROOT / "results" / f"policy_search_runs{suffix}"
    if args.plot_only is not None:
        return plot_only(parser, args)
    if args.tune and args.json is None:
        parser.error(
            "--tune writes its study next to the summary (<json stem>_tuning.json): "
            "give --json PATH"
        )
    unknown = {m for m in args.methods.split(",") if m} - set(ALL_METHODS) - {"cma_diag"}
    if unknown:
        parser.error(f"--methods: unknown methods {sorted(unknown)} (known: {ALL_METHODS})")
    problem = problem_from_flags(parser, args.env, args.env_kwargs)
    budgets = plan(args)
    t_start = time.time()
    if args.archive is not None:
        unpacked = unpack_archive(args.archive, args.runs_dir)
        print(
            f"{args.archive}: verified {len(unpacked['manifest']['files'])} files, "
            f"{len(unpacked['written'])} written to {args.runs_dir}"
        )
    if args.tune and not args.aggregate_only:
        tune(args, problem)
    errors = [] if args.aggregate_only else run_stages(args, problem, budgets, t_start)
    summary, curves = summarise(args, problem, budgets, errors, t_start)
    stem = args.json.stem if args.json is not None else f"compare_policy_search{suffix}"
    write_figures(args, problem, summary, curves, stem)
    if args.json is not None:
        save_json(args.json, summary)
    if args.write_archive is not None:
        pack_archive(args.write_archive, args.runs_dir)
    print(report(summary))
    return summary


def run_stages(args, problem, budgets, t_start: float) -> list[dict]:
    """Run the jobs stage by stage (:func:`make_jobs`); the failed jobs' results."""
    from spil.policy_search.sweep import run_sweep

    deadline = None if args.deadline_min is None else t_start + 60.0 * args.deadline_min
    errors = []
    for stage in make_jobs(args, problem, budgets):
        results = run_sweep(
            stage,
            backend=args.backend,
            n_workers=args.workers,
            progress=not args.no_progress,
            deadline=deadline,
            ray_address=args.ray_address,
        )
        errors += [r for r in results if r and "error" in r]
    return errors


def summarise(args, problem, budgets, errors: list, t_start: float) -> tuple[dict, dict]:
    """``(summary, curves)`` of the runs in ``--runs-dir`` (:func:`aggregate`)."""
    rollout = problem.make_rollout()
    plain_cost = float(rollout(np.zeros(int(np.prod(problem.theta_shape))), 0))
    stale: list = []
    probe_cost = _probe_cost(problem)
    table, curves = aggregate(budgets, problem, args.runs_dir, plain_cost, stale, probe_cost)
    summary = {
        "plain_ik_cost": plain_cost,
        "T": int(problem.T),
        "budgets": table,
        "problem": problem.name,
        "env_kwargs": problem.kwargs if hasattr(problem, "kwargs") else {},
        "methods": {
            m: _describe(m)
            for m in (*ALL_METHODS, "cma_diag")
            if any(m in b for b in budgets.values())
        },
        "notes": (
            "J_KL of the deterministic policy (PI^BB/CMA-ES mean, SB3 deterministic=True). "
            "A seed's value at budget B is read off its longest run's learning curve. "
            "wall_s: median over seeds of the wall-clock seconds to reach B, including the "
            "mean evaluations, on a shared 2-core machine (indicative only). Budgets with "
            "fewer 'seeds' than 'n_seeds_planned' did not finish in the time available."
        ),
        "errors": [{k: e.get(k) for k in ("method", "seed", "error")} for e in errors],
        "tuning_seeds": list(TUNING_SEEDS),
        "eval_seeds": sorted({s for b in budgets.values() for seeds in b.values() for s in seeds}),
        "pi2_variant_study": None if args.json is None else _load_study(args.json),
        "stale_runs_excluded": [f"{m} seed {s}" for m, s in stale],
        "elapsed_s": time.time() - t_start,
    }
    return summary, curves


def write_figures(args, problem, summary: dict, curves: dict, stem: str) -> None:
    """The learning curves into ``--out``, and the Figure 10.5 record (its figure too)."""
    if args.out is not None:
        figure_learning_curves(curves, summary["plain_ik_cost"], args.out / f"{stem}_curves.png")
    best_theta = _best_theta(curves)
    if best_theta is not None and hasattr(problem, "task"):
        from spil.policy_search.sweep import method_problem

        summary["figure_10_5"] = figure_joints(
            method_problem(best_theta[2], problem),
            best_theta[1],
            None if args.out is None else args.out / f"{stem}_joints.png",
            best_theta[0],
        )
        summary["figure_10_5"]["from"] = best_theta[0]


def report(summary: dict) -> str:
    """The printed table: per budget and method the median, IQR and seeds (of planned)."""
    lines = [
        f"{budget:>6} {m:<11} median {v['median']} iqr {v['iqr']} "
        f"seeds {len(v['per_seed_final'])}/{v['n_seeds_planned']}"
        for budget, entry in summary["budgets"].items()
        for m, v in entry.items()
    ]
    return "\n".join([*lines, f"plain IK: {summary['plain_ik_cost']}"])


def plot_only(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict:
    """``--plot-only SUMMARY``: ``<SUMMARY stem>_curves.png`` into ``--out`` from the summary
    and the committed learning curves ``<runs-dir>_curves.json``; runs and writes nothing
    else. The curves drawn are those of the seeds the summary reports at some budget (the
    runs :func:`aggregate` kept), each method's read from its own problem's directory."""
    from spil.policy_search.archive import CURVES_FORMAT
    from spil.policy_search.sweep import method_problem

    if args.out is None:
        parser.error("--plot-only draws into --out: give --out DIR")
    given = {
        "--json": args.json is not None,
        "--tune": args.tune,
        "--aggregate-only": args.aggregate_only,
        "--archive": args.archive is not None,
        "--write-archive": args.write_archive is not None,
    }
    clash = [flag for flag, on in given.items() if on]
    if clash:
        parser.error(f"--plot-only runs and writes nothing but the figure; drop {', '.join(clash)}")
    curves_path = _sidecar(args.runs_dir, "curves")
    try:
        summary = load_json(args.plot_only)
        runs_file = load_json(curves_path)
    except ValueError as exc:  # FileFormatError: the file and what is wrong with it
        parser.error(f"--plot-only: {exc}")
    if not isinstance(summary, dict) or not {"budgets", "plain_ik_cost", "problem"} <= set(summary):
        parser.error(
            f"--plot-only: {args.plot_only} is not a summary of this script (it needs "
            "'budgets', 'plain_ik_cost' and 'problem')"
        )
    if not isinstance(runs_file, dict) or runs_file.get("format") != CURVES_FORMAT:
        parser.error(f"--plot-only: {curves_path} is not a curves file ({CURVES_FORMAT})")
    problem = problem_from_flags(parser, args.env, args.env_kwargs)
    if problem.name != summary["problem"]:
        parser.error(
            f"--plot-only: {args.plot_only} is of problem {summary['problem']!r}, --env "
            f"{args.env!r} gives {problem.name!r}"
        )
    runs = runs_file["runs"]
    curves: dict[str, dict[int, dict]] = {}
    for entry in summary["budgets"].values():
        for m, stats in entry.items():
            for s in stats.get("seeds", []):
                key = f"{method_problem(m, problem).name}/{m}/seed_{s}"
                if key not in runs:
                    parser.error(f"--plot-only: {curves_path} has no curve {key!r}")
                curves.setdefault(m, {})[s] = runs[key]
    if not curves:
        parser.error(f"--plot-only: {args.plot_only} reports no seeds at any budget")
    path = args.out / f"{args.plot_only.stem}_curves.png"
    labels = figure_learning_curves(curves, float(summary["plain_ik_cost"]), path)
    print(f"{path}:\n  " + "\n  ".join(labels))
    return summary


def _load_study(json_path: Path):
    """The tuning summary written by :func:`tune` next to the JSON, if there is one."""
    path = json_path.with_name(f"{json_path.stem}_tuning.json")
    return load_json(path) if path.exists() else None


def _best_theta(curves):
    """The pi2_best (else pi2_thesis) run with the most rollouts; median-cost seed."""
    for m in ("pi2_best", "pi2_thesis", "cma"):
        runs = [(s, c) for s, c in curves.get(m, {}).items() if "final_theta" in c]
        if runs:
            longest = max(c["rollouts"][-1] for _, c in runs)
            runs = sorted([(c["cost"][-1], s, c) for s, c in runs if c["rollouts"][-1] == longest])
            cost, s, c = runs[len(runs) // 2]
            return f"{m} seed {s} after {longest} rollouts", np.asarray(c["final_theta"]), m
    return None


def _describe(method: str):
    from spil.policy_search.sweep import method_options

    return repr(method_options(method))


if __name__ == "__main__":
    main()
