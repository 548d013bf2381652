"""Side-by-side comparison of PI^BB, CMA-ES, PPO and SAC on the iCub sequencing cost.

Thesis Figures 10.5-10.6 analogues. Every method optimises the same ``J_KL`` (10.6) of
``spil/ICubSequencing-v0`` from the same seeds; budgets are counted in rollouts (episodes
of ``T`` steps), and the reported cost is that of the *deterministic* policy (the PI^BB /
CMA-ES mean, SB3 ``deterministic=True``), evaluated apart from the budget.

Plan (``--budget-scale 1``, the full run):

* 100 rollouts (the thesis budget): every method, 10 seeds (SAC: ``--sac-seeds-100``);
* 1,000: pi2_thesis, pi2_best, cma and ppo with 10 seeds, SAC with ``--sac-seeds-1000``;
* 10,000: pi2_best and cma with 5 seeds, ppo with ``--ppo-seeds-10000`` (>= 3).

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

Usage::

    python scripts/compare_policy_search.py --quick   # reduced budget: *_quick.json, runs_quick/
    python scripts/compare_policy_search.py --json results/compare_policy_search.json
    python scripts/compare_policy_search.py --aggregate-only --archive runs.tar.gz
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from spil.imitation.io import save_figure, save_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BLACK_BOX = ("pi2_thesis", "pi2_best", "cma")
ALL_METHODS = ("pi2_thesis", "pi2_best", "cma", "ppo", "sac")
COLORS = {
    "pi2_thesis": "tab:blue",
    "pi2_best": "tab:green",
    "cma": "tab:orange",
    "ppo": "tab:red",
    "sac": "tab:purple",
    "cma_diag": "tab:brown",
}


def _range(**kw):
    return {"kind": "range", "eliteness": 10.0, **kw}


def _block(lr):
    return {"kind": "block", "learning_rate": lr, "floor": 1e-4}


#: PI^BB variants tried for "pi2_best" (100 rollouts; Sigma_0 = 1e-2 I and L = 5 unless a
#: variant sets "covariance" or "n_samples").
VARIANTS = {
    "range_fixed": {"weighting": _range(), "exploration": {"kind": "fixed"}},
    "range_block_lr0.2": {"weighting": _range(), "exploration": _block(0.2)},
    "range_block_lr0.5": {"weighting": _range(), "exploration": _block(0.5)},
    "range_block_lr1": {"weighting": _range(), "exploration": _block(1.0)},
    "range_diag_lr0.5": {
        "weighting": _range(),
        "exploration": {"kind": "diagonal", "learning_rate": 0.5, "floor": 1e-4},
    },
    "range_decay0.9": {
        "weighting": _range(),
        "exploration": {"kind": "decay", "decay": 0.9, "floor": 1e-4},
    },
    "range_decay0.8": {
        "weighting": _range(),
        "exploration": {"kind": "decay", "decay": 0.8, "floor": 1e-4},
    },
    "range_h5_block_lr0.5": {"weighting": _range(eliteness=5.0), "exploration": _block(0.5)},
    "exp0.3_block_lr0.5": {
        "weighting": {"kind": "exponential", "temperature": 0.3},
        "exploration": _block(0.5),
    },
    "range_full_lr0.5": {
        "weighting": _range(),
        "exploration": {"kind": "full", "learning_rate": 0.5, "floor": 1e-4},
    },
    # Larger initial exploration (the best parameters L-BFGS-B found in
    # policy_class_floor.py have max |Theta| of 1.9-4.6) and more samples per update.
    "range_block_lr0.5_cov0.04": {
        "weighting": _range(),
        "exploration": _block(0.5),
        "covariance": 0.04,
    },
    "range_block_lr0.5_cov0.1": {
        "weighting": _range(),
        "exploration": _block(0.5),
        "covariance": 0.1,
    },
    "range_block_lr1_cov0.04": {
        "weighting": _range(),
        "exploration": _block(1.0),
        "covariance": 0.04,
    },
    "range_block_lr1_cov0.1": {
        "weighting": _range(),
        "exploration": _block(1.0),
        "covariance": 0.1,
    },
    "range_block_lr0.5_L10": {"weighting": _range(), "exploration": _block(0.5), "n_samples": 10},
}


def variant_study(args, problem, n_seeds: int = 5, budget: int = 100) -> dict:
    """Run every :data:`VARIANTS` entry for ``budget`` rollouts x ``n_seeds`` seeds."""
    from spil.policy_search.sweep import Job, run_sweep

    root = str(args.runs_dir / "variant_study")
    jobs = [
        Job("pi2_best", s, budget, problem, root, options=tuple(v.items()), label=name)
        for name, v in VARIANTS.items()
        for s in range(n_seeds)
    ]
    results = run_sweep(
        jobs, backend=args.backend, n_workers=args.workers, progress=not args.no_progress
    )
    out = {}
    for name, options in VARIANTS.items():
        finals = [r["cost"][-1] for r, j in zip(results, jobs) if j.label == name and "cost" in r]
        out[name] = {
            "options": options,
            "per_seed_final": finals,
            "median": float(np.median(finals)) if finals else None,
        }
    save_json(args.runs_dir / "variant_study" / f"{problem.name}_summary.json", out)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--env",
        default="spil/ICubSequencing-v0",
        help="problem: a registered spil/ env id, or 'toy' (synthetic, no SB3)",
    )
    p.add_argument("--env-kwargs", default="", help="env options as key=value,key=value")
    p.add_argument(
        "--json",
        type=Path,
        default=None,
        help="where to write the summary JSON (default: results/compare_policy_search.json, "
        "or results/compare_policy_search_quick.json with --quick)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="figure directory (default: the JSON's directory)"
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
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 at the 100/1,000 budgets")
    p.add_argument(
        "--budget-scale",
        type=float,
        default=1.0,
        help="multiply every budget (e.g. 0.1 for a smoke run); rounded to x5",
    )
    p.add_argument(
        "--max-budget", type=int, default=10_000, help="drop budgets above this (before scaling)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="reduced run for the main job: budget 100 only, 3 seeds, no SAC",
    )
    p.add_argument("--sac-seeds-100", type=int, default=10, help="SAC seeds at budget 100")
    p.add_argument("--sac-seeds-1000", type=int, default=2, help="SAC seeds at budget 1,000")
    p.add_argument("--ppo-seeds-1000", type=int, default=10, help="PPO seeds at budget 1,000")
    p.add_argument("--seeds-10000", type=int, default=5, help="pi2_best / cma seeds at 10,000")
    p.add_argument("--ppo-seeds-10000", type=int, default=3, help="PPO seeds at 10,000")
    p.add_argument("--workers", type=int, default=2, help="parallel jobs (one per core)")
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
        type=float,
        default=None,
        help="start no new job after this many minutes (running ones finish)",
    )
    p.add_argument(
        "--variant-study",
        action="store_true",
        help="first run the PI^BB variant study (VARIANTS, 100 rollouts x 5 seeds)",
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
    return p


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


def _parse_kwargs(text: str) -> dict:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, _, value = item.partition("=")
        try:
            out[key] = float(value) if any(c in value for c in ".e") else int(value)
        except ValueError:
            out[key] = value
    return out


def plan(args) -> dict[int, dict[str, list[int]]]:
    """``{budget: {method: [seeds]}}`` after --quick / --budget-scale / --methods."""
    methods = [m for m in args.methods.split(",") if m]
    unknown = set(methods) - set(ALL_METHODS) - {"cma_diag"}
    if unknown:
        raise SystemExit(f"unknown methods {sorted(unknown)}")
    seeds = list(range(args.seeds))
    full = {
        100: {m: seeds for m in ALL_METHODS} | {"sac": list(range(args.sac_seeds_100))},
        1000: {m: seeds for m in ("pi2_thesis", "pi2_best", "cma")}
        | {"sac": list(range(args.sac_seeds_1000)), "ppo": list(range(args.ppo_seeds_1000))},
        10000: {
            "pi2_best": list(range(args.seeds_10000)),
            "cma": list(range(args.seeds_10000)),
            "ppo": list(range(args.ppo_seeds_10000)),
        },
    }
    if "cma_diag" in methods:
        for b in full:
            full[b]["cma_diag"] = full[b].get("cma", [])
    if args.quick:
        full = {100: {m: list(range(min(3, args.seeds))) for m in ALL_METHODS if m != "sac"}}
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
    from spil.policy_search.sweep import Job

    root = str(args.runs_dir)
    order = {"pi2_thesis": 0, "pi2_best": 1, "cma": 2, "cma_diag": 3, "ppo": 4, "sac": 5}
    longest: dict[tuple[str, int], int] = {}
    for b, table in budgets.items():
        for m, seeds in table.items():
            for s in seeds:
                longest[(m, s)] = max(longest.get((m, s), 0), b)
    sorted_budgets = sorted(budgets)
    stages: list[list] = []
    sac_stage = [Job(m, s, b, problem, root) for (m, s), b in sorted(longest.items()) if m == "sac"]
    for i, b in enumerate(sorted_budgets):
        stage = [
            Job(m, s, b, problem, root)
            for m, seeds in budgets[b].items()
            for s in seeds
            if m not in ("ppo", "sac")
        ]
        stage += [
            Job(m, s, b, problem, root) for (m, s), lb in longest.items() if m == "ppo" and lb == b
        ]
        # SB3 jobs (the longest) start first so the pool stays busy to the end; the black-box
        # jobs follow seed-major, so an interrupted stage leaves them with the same seeds.
        stage.sort(key=lambda j: (j.method not in ("ppo", "sac"), j.seed, order[j.method]))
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


def _stale(curve: dict, plain_cost: float, probe_cost: float | None) -> bool:
    if not np.isclose(curve["cost"][0], plain_cost, rtol=1e-9, atol=0.0):
        return True
    logged = curve.get("probe_cost")
    return (
        probe_cost is not None
        and logged is not None
        and not np.isclose(logged, probe_cost, rtol=1e-9, atol=0.0)
    )


def aggregate(
    budgets,
    problem,
    runs_dir: Path,
    plain_cost: float,
    stale: list | None = None,
    probe_cost: float | None = None,
):
    """Per-budget statistics and the curves used. Black-box runs whose first point (the cost
    at Theta = 0) differs from ``plain_cost`` were made with another version of the cost
    and are left out (listed in ``stale``)."""
    from spil.policy_search.sweep import read_curve

    curves: dict[str, dict[int, dict]] = {}
    for b in budgets:
        for m, seeds in budgets[b].items():
            for s in seeds:
                c = read_curve(runs_dir / problem.name / m / f"seed_{s}")
                if c is None:
                    continue
                if m not in ("ppo", "sac") and _stale(c, plain_cost, probe_cost):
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
            entry[m] = {
                "median": float(np.median(costs)),
                "iqr": [float(np.percentile(costs, 25)), float(np.percentile(costs, 75))],
                "per_seed_final": costs.tolist(),
                "wall_s": float(np.median(walls)),
                "seeds": [s for s, _ in vals],
                "n_seeds_planned": len(seeds),
            }
        table[str(b)] = entry
    return table, curves


def figure_learning_curves(curves, plain_cost, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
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
        ax.plot(keep, med, color=COLORS.get(m), label=f"{m} ({len(by_seed)} seeds)")
        ax.fill_between(keep, lo, hi, color=COLORS.get(m), alpha=0.2, linewidth=0)
    ax.axhline(plain_cost, color="k", ls="--", lw=1, label="plain IK (Theta = 0)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("rollouts (episodes; the start, 0, is drawn at 1)")
    ax.set_ylabel("J_KL of the deterministic policy")
    ax.set_title("Median and IQR over the seeds that reached each budget", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def mahalanobis_to_mixture(q, weights, means, covariances) -> np.ndarray:
    """Activation-weighted Mahalanobis distance of ``q (T, d)`` to the joint GMM (10.5).

    ``sum_k pi_k(t) sqrt((q_t - mu_k)^T Sigma_k^{-1} (q_t - mu_k))`` per step, shape (T,).
    """
    T, K, _ = means.shape
    out = np.zeros(T)
    for k in range(K):  # K = number of tasks (2); the time axis is vectorised below
        diff = q - means[:, k]
        chol = np.linalg.cholesky(covariances[:, k])
        z = np.linalg.solve(chol, diff[..., None])[..., 0]
        out += weights[:, k] * np.sqrt(np.sum(z**2, axis=1))
    return out


def figure_joints(problem, theta, path: Path, label: str = "optimised") -> dict:
    """Figure 10.5 analogue: optimised vs plain-IK joints against the task references."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    task = problem.task()
    plain = task.rollout(task.actions_from_parameters(np.zeros(task.n_parameters)))
    best = task.rollout(task.actions_from_parameters(np.asarray(theta)))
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
    m_plain = mahalanobis_to_mixture(plain["q"], mix.weights, mix.means, mix.covariances)
    m_best = mahalanobis_to_mixture(best["q"], mix.weights, mix.means, mix.covariances)
    fig.suptitle(
        f"{label}: J_KL {plain['J_KL']:.0f} (plain IK) -> {best['J_KL']:.0f}; mean Mahalanobis "
        f"distance to the joint GMM {m_plain.mean():.2f} -> {m_best.mean():.2f}",
        fontsize=9,
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return {
        "mean_mahalanobis_plain_ik": float(m_plain.mean()),
        "mean_mahalanobis_optimised": float(m_best.mean()),
        "J_KL_plain_ik": plain["J_KL"],
        "J_KL_optimised": best["J_KL"],
        "max_cartesian_error_m_optimised": float(best["cartesian_error"].max()),
    }


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    suffix = "_quick" if args.quick else ""
    if args.json is None:
        args.json = ROOT / "results" / f"compare_policy_search{suffix}.json"
    if args.runs_dir is None:
        args.runs_dir = ROOT / "results" / f"policy_search_runs{suffix}"
    from spil.policy_search.problems import make_problem
    from spil.policy_search.sweep import run_sweep

    problem = make_problem(args.env, _parse_kwargs(args.env_kwargs))
    budgets = plan(args)
    out_dir = args.out or args.json.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.time()
    deadline = None if args.deadline_min is None else t_start + 60.0 * args.deadline_min
    errors = []
    if args.archive is not None:
        unpacked = unpack_archive(args.archive, args.runs_dir)
        print(
            f"{args.archive}: verified {len(unpacked['manifest']['files'])} files, "
            f"{len(unpacked['written'])} written to {args.runs_dir}"
        )
    if args.variant_study and not args.aggregate_only:
        variant_study(args, problem)
    if not args.aggregate_only:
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
    rollout = problem.make_rollout()
    plain_cost = float(rollout(np.zeros(int(np.prod(problem.theta_shape))), 0))
    stale: list = []
    from spil.policy_search.runner import probe_theta, rollout_seed

    probe_cost = float(
        rollout(probe_theta(np.zeros(problem.theta_shape)).ravel(), rollout_seed(0, 0, -1))
    )
    table, curves = aggregate(budgets, problem, args.runs_dir, plain_cost, stale, probe_cost)
    summary = {
        "plain_ik_cost": plain_cost,
        "T": int(problem.T),
        "budgets": table,
        "problem": problem.name,
        "env_kwargs": problem.kwargs if hasattr(problem, "kwargs") else {},
        "methods": {m: _describe(m) for m in {m for b in budgets.values() for m in b}},
        "notes": (
            "J_KL of the deterministic policy (PI^BB/CMA-ES mean, SB3 deterministic=True). "
            "A seed's value at budget B is read off its longest run's learning curve. "
            "wall_s: median over seeds of the wall-clock seconds to reach B, including the "
            "mean evaluations, on a shared 2-core machine (indicative only). Budgets with "
            "fewer 'seeds' than 'n_seeds_planned' did not finish in the time available."
        ),
        "errors": [{k: e.get(k) for k in ("method", "seed", "error")} for e in errors],
        "pi2_variant_study": _load_study(args.runs_dir, problem),
        "stale_runs_excluded": [f"{m} seed {s}" for m, s in stale],
        "elapsed_s": time.time() - t_start,
    }
    figure_learning_curves(curves, plain_cost, out_dir / f"{args.json.stem}_curves.png")
    best_theta = _best_theta(curves)
    if best_theta is not None and hasattr(problem, "task"):
        summary["figure_10_5"] = figure_joints(
            problem, best_theta[1], out_dir / f"{args.json.stem}_joints.png", best_theta[0]
        )
        summary["figure_10_5"]["from"] = best_theta[0]
    save_json(args.json, summary)
    if args.write_archive is not None:
        pack_archive(args.write_archive, args.runs_dir)
    return summary


def _load_study(runs_dir: Path, problem):
    from spil.imitation.io import load_json

    path = runs_dir / "variant_study" / f"{problem.name}_summary.json"
    return load_json(path) if path.exists() else None


def _best_theta(curves):
    """The pi2_best (else pi2_thesis) run with the most rollouts; median-cost seed."""
    for m in ("pi2_best", "pi2_thesis", "cma"):
        runs = [(s, c) for s, c in curves.get(m, {}).items() if "final_theta" in c]
        if runs:
            longest = max(c["rollouts"][-1] for _, c in runs)
            runs = sorted([(c["cost"][-1], s, c) for s, c in runs if c["rollouts"][-1] == longest])
            cost, s, c = runs[len(runs) // 2]
            return f"{m} seed {s} after {longest} rollouts", np.asarray(c["final_theta"])
    return None


def _describe(method: str):
    from spil.policy_search.sweep import method_options

    return repr(method_options(method))


if __name__ == "__main__":
    result = main()
    for budget, entry in result["budgets"].items():
        for m, v in entry.items():
            print(
                f"{budget:>6} {m:<11} median {v['median']} iqr {v['iqr']} "
                f"seeds {len(v['per_seed_final'])}/{v['n_seeds_planned']}"
            )
    print("plain IK:", result["plain_ik_cost"])
