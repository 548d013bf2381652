"""RL benchmark: residual vs from-scratch RL, five learners, one result file per cell, on Ray.

What the structured-prediction prior buys an RL agent: every cell (task, mode, learner,
seed) trains one SB3 learner (``spil.policy_search.sb3_baselines.train_sb3``: SAC, TQC,
TD3, PPO, ARS; SAC, TQC and TD3 with HER on goal-conditioned ids) with the hyperparameters
of the shipped rl-zoo3 files (``spil/envs/hyperparams/<algo>.yml``, the same for every
task and both modes), for the grid's step budget, and evaluates its deterministic policy
every 10% of the budget on 20 held-out tasks (reset seeds disjoint from the training and
tuning seeds, ``spil.policy_search.rl_seeds``). Modes are env kwargs: ``residual`` (the
action is added to the prior's command) and ``scratch`` (``prior=None``).

Grids (``scripts/experiments/rl_grid.py``): ``families`` (the registered task families,
``spil.envs.families.family_entries()``, with the goal variants for SAC with HER),
``varied`` (the varied ids, both modes), ``quick`` (``--quick``: the main job's smoke run,
one small SAC cell per family in both modes, written outside ``results/``). ``--plan``
lists the cells still missing and their core-hours at the learners' env steps per
core-second (``--rates``, or measured from the cell files already there).

Cells: each is a Ray task (``--backend ray``, the default: a local Ray runtime, or the
cluster at ``--address``), a process of a pool (``--backend process``) or a call in this
process (``--backend serial``). A finished cell writes ``<cells-dir>/<cell key>.json`` at
once (atomic): a rerun runs only the cells without a file (or whose budget or
hyperparameters changed), so a grid can be finished over several sessions. A cell killed
mid-way resumes from its checkpoint in ``--work-dir``.

Aggregate (``--json``; ``--aggregate-only`` builds it from the cell files without
training): format 2 of ``spil.policy_search.rl_aggregate`` -- per cell the seeds' curves
and the IQM of final success with its 95% stratified-bootstrap CI (rliable), per level the
IQM over tasks and the performance profiles, per task the steps to 80% success of both
modes and their ratio with a CI (censored where a mode does not get there), the budget
and the core-hours, and the no-learning references of ``--references`` (when that file
exists). Figures (``--out``): ``benchmark_rl_curves.png`` (IQM learning curves with CI
bands, per task, both modes) and ``benchmark_rl_profiles.png`` (performance profiles).

Examples::

    python scripts/benchmark_rl.py --grid varied --plan
    python scripts/benchmark_rl.py --grid families --plan --rates sac=48,ppo=500
    python scripts/benchmark_rl.py --grid families --json results/benchmark_rl.json --out results
    python scripts/benchmark_rl.py --grid families --address auto        # on a Ray cluster
    python scripts/benchmark_rl.py --grid families --aggregate-only --json results/benchmark_rl.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _bench  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np  # noqa: E402
from _runs import int_at_least  # noqa: E402
from experiments import rl_grid  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CELLS_DIR = ROOT / "results" / "rl_cells"
WORK_DIR = ROOT / "runs" / "benchmark_rl_work"
REFERENCES = ROOT / "results" / "benchmark_rl_references.json"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=(__doc__ or "\n\n").split("\n\n")[0],
        epilog=(__doc__ or "\n\n").split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--grid", choices=("families", "varied", "quick"), default="families")
    p.add_argument("--quick", action="store_true", help="the main job's smoke run (--grid quick)")
    p.add_argument("--steps", type=int_at_least(1), default=None, help="env steps per cell")
    p.add_argument("--seeds", type=int_at_least(1), default=None, help="seeds of every block")
    p.add_argument("--evaluations", type=int_at_least(1), default=None, help="points per cell")
    p.add_argument("--eval-episodes", type=int_at_least(1), default=None, help="tasks per point")
    p.add_argument("--ids", default="", help="comma-separated ids: only their cells")
    p.add_argument("--algos", default="", help="comma-separated learners: only their cells")
    p.add_argument("--modes", default="", help="comma-separated modes: only their cells")
    p.add_argument("--backend", choices=("ray", "process", "serial"), default="ray")
    p.add_argument("--workers", type=int_at_least(1), default=None, help="cells at once")
    p.add_argument("--address", default=None, help="Ray cluster address (e.g. auto)")
    p.add_argument("--minutes", type=float, default=None, help="start no cell after this")
    p.add_argument("--cells-dir", type=Path, default=None, help="cell files (results/rl_cells)")
    p.add_argument("--work-dir", type=Path, default=None, help="training runs (runs/...)")
    p.add_argument("--references", type=Path, default=REFERENCES, help="references JSON")
    p.add_argument("--plan", action="store_true", help="list the cells and what is missing")
    p.add_argument(
        "--rates",
        type=parse_rates,
        default=None,
        help="with --plan: env steps per core-second per learner, e.g. sac=48,ppo=400 "
        "(default: measured from the cell files already there)",
    )
    p.add_argument("--aggregate-only", action="store_true", help="aggregate the cell files only")
    p.add_argument("--reps", type=int_at_least(100), default=None, help="bootstrap replicates")
    p.add_argument("--json", type=Path, default=None, help="write the aggregate JSON here")
    p.add_argument(
        "--references-only",
        action="store_true",
        help="only the no-learning references of the families (experiments/rl_references.py)",
    )
    p.add_argument("--episodes", type=int_at_least(1), default=50, help="episodes per reference")
    p.add_argument("--out", type=Path, default=None, help="write the figures here")
    return p


def select(cells: list, args: argparse.Namespace, parser: argparse.ArgumentParser) -> list:
    """The cells ``--ids``, ``--algos`` and ``--modes`` keep (each checked against the grid)."""
    for flag, attr in (("--ids", "env_id"), ("--algos", "algo"), ("--modes", "mode")):
        wanted = [s for s in getattr(args, flag[2:]).split(",") if s]
        if not wanted:
            continue
        have = {c.task.env_id if attr == "env_id" else getattr(c, attr) for c in cells}
        unknown = sorted(set(wanted) - have)
        if unknown:
            parser.error(f"{flag}: {unknown} are not in the grid; it has {sorted(have)}")
        cells = [
            c for c in cells if (c.task.env_id if attr == "env_id" else getattr(c, attr)) in wanted
        ]
    return cells


def parse_rates(text: str) -> dict[str, float]:
    """``"sac=48,ppo=400"`` -> ``{"sac": 48.0, "ppo": 400.0}`` (env steps per core-second)."""
    rates = {}
    for item in (s for s in text.split(",") if s):
        algo, sep, value = item.partition("=")
        try:
            rate = float(value) if sep and algo else float("nan")
        except ValueError:
            rate = float("nan")
        if not rate > 0 or rate == float("inf"):
            raise argparse.ArgumentTypeError(f"expected ALGO=STEPS_PER_S (> 0), got {item!r}")
        rates[algo] = rate
    return rates


def measured_rates(cells_dir: Path) -> dict[str, float]:
    """Env steps per CPU second of each learner, over the cell files in ``cells_dir``."""
    from spil.policy_search.rl_cells import read_cell

    steps: dict[str, float] = {}
    cpu: dict[str, float] = {}
    for path in sorted(cells_dir.glob("*.json")) if cells_dir.is_dir() else []:
        record = read_cell(path)
        if record.get("cpu_s", 0) > 0:
            algo = record["algo"]
            steps[algo] = steps.get(algo, 0.0) + record["steps"]
            cpu[algo] = cpu.get(algo, 0.0) + record["cpu_s"]
    return {algo: steps[algo] / cpu[algo] for algo in steps}


def plan(cells: list, cells_dir: Path, rates: dict[str, float] | None = None) -> dict:
    """Cells done and missing, the env steps still to run, and per learner the core-hours
    they take at ``rates`` (env steps per core-second; default those of the cell files
    already in ``cells_dir``; a learner without a rate has no estimate)."""
    from spil.policy_search.rl_cells import is_done
    from spil.policy_search.sb3_baselines import episode_length

    lengths: dict = {}
    missing = [c for c in cells if not is_done(cells_dir, c)]
    rates = {**measured_rates(cells_dir), **(rates or {})}
    per_algo: dict[str, dict] = {}
    steps = 0
    for c in missing:
        T = lengths.setdefault(c.task.env_id, episode_length(c.task.env_id))
        n = c.budget.episodes(T) * T
        steps += n
        entry = per_algo.setdefault(c.algo, {"cells": 0, "steps": 0})
        entry["cells"] += 1
        entry["steps"] += n
    for algo, entry in per_algo.items():
        rate = rates.get(algo)
        entry["steps_per_s"] = rate
        entry["core_hours"] = None if rate is None else entry["steps"] / rate / 3600
        entry["core_hours_per_cell"] = (
            None if rate is None else entry["core_hours"] / entry["cells"]
        )
    known = [e["core_hours"] for e in per_algo.values() if e["core_hours"] is not None]
    return {
        "cells": len(cells),
        "missing": [c.key for c in missing],
        "missing_steps": steps,
        "per_algo": per_algo,
        "core_hours": sum(known) if len(known) == len(per_algo) else None,
    }


def _print_plan(info: dict) -> None:
    print(
        f"{info['cells']} cells, {len(info['missing'])} missing "
        f"({info['missing_steps']:,} env steps)"
    )
    for algo, e in info["per_algo"].items():
        rate = "no rate" if e["steps_per_s"] is None else f"{e['steps_per_s']:.3g} steps/s"
        hours = "" if e["core_hours"] is None else (
            f", {e['core_hours']:.3g} core-hours ({e['core_hours_per_cell']:.3g} per cell)"
        )  # fmt: skip
        print(f"  {algo}: {e['cells']} cells, {e['steps']:,} steps, {rate}{hours}")
    if info["core_hours"] is not None:
        print(f"  total: {info['core_hours']:.3g} core-hours")
    for key in info["missing"]:
        print(f"  {key}")


def aggregate_cells(cells: list, cells_dir: Path, references: Path, reps: int | None) -> dict:
    from spil.io import load_json
    from spil.policy_search import rl_aggregate
    from spil.policy_search.rl_cells import is_done

    refs = load_json(references) if references.is_file() else None
    # only the cells run with the protocol asked for (another budget's file is missing)
    current = [c.key for c in cells if is_done(cells_dir, c)]
    records = rl_aggregate.load_cells(cells_dir, current)
    budget = cells[0].budget if cells else None
    nominal = {}
    if budget is not None:
        nominal = {
            "steps": budget.steps,
            "evaluations": budget.evaluations,
            "eval_every": budget.steps / budget.evaluations,
            "eval_episodes": budget.eval_episodes,
        }
    kwargs = {} if reps is None else {"reps": reps}
    out = rl_aggregate.aggregate(
        records, expected=[c.key for c in cells], references=refs, budget=nominal, **kwargs
    )
    out["references_file"] = references.name if refs is not None else None
    return out


# --- figures ------------------------------------------------------------------------------

_STYLE = {"residual": "-", "scratch": "--"}
_COLOURS = {
    "sac": "tab:orange",
    "tqc": "tab:green",
    "td3": "tab:purple",
    "ppo": "tab:blue",
    "ars": "tab:brown",
}


def _reference_lines(ax, agg: dict, label: str, env_id: str) -> None:
    refs = (agg.get("references") or {}).get("envs", {})
    entry = refs.get(label) or refs.get(env_id)
    if not entry:
        return
    for name, style, colour in (
        ("prior", ":", "black"),
        ("constant", "-.", "dimgrey"),
        ("oracle", "--", "tab:red"),
    ):
        if name in entry:
            rate = entry[name]["success_rate"]
            ax.axhline(rate, color=colour, ls=style, lw=1, label=f"{name} ({rate:.0%})")


def plot_curves(agg: dict, path: Path) -> None:
    """IQM success curves with their 95% bands, one panel per task (family x level order)."""
    from spil.io import save_figure

    plt = _bench.pyplot()
    labels = sorted(
        agg["cells"], key=lambda t: (agg["tasks"][t]["family"], agg["tasks"][t]["level"], t)
    )
    n = len(labels)
    cols = min(n, 2)
    rows = int(np.ceil(n / cols)) if n else 1
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 3.9 * rows), squeeze=False)
    for ax, label in zip(axes.flat, labels):
        task = agg["tasks"][label]
        for mode, algos in agg["cells"][label].items():
            for algo, cell in algos.items():
                c = cell["curve"]
                colour = _COLOURS.get(algo, "grey")
                n_seeds = len(cell["per_seed"])
                ax.plot(
                    c["steps"],
                    c["iqm"],
                    ls=_STYLE.get(mode, ":"),
                    color=colour,
                    marker="o",
                    ms=3,
                    label=f"{algo} {mode} ({n_seeds} seeds)",
                )
                ax.fill_between(c["steps"], c["lo"], c["hi"], color=colour, alpha=0.18, lw=0)
        _reference_lines(ax, agg, label, task["env_id"])
        ax.axhline(0.8, color="grey", lw=0.7, alpha=0.6)
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel("env steps")
        ax.set_ylabel("success rate (IQM over seeds)")
        ax.set_title(f"{task['family']} / {task['level']}: {label}", fontsize=9)
        ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    episodes = agg["budget"].get("eval_episodes", "the")
    fig.suptitle(
        f"Deterministic policy on {episodes} held-out tasks per point; bands: 95% "
        "stratified-bootstrap CI over seeds; grey line: 80%",
        fontsize=9,
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_profiles(agg: dict, path: Path) -> None:
    """Performance profiles of the final success rate, one panel per level."""
    from spil.io import save_figure

    plt = _bench.pyplot()
    levels = sorted(agg["performance_profile"])
    fig, axes = plt.subplots(
        1, max(1, len(levels)), figsize=(5.6 * max(1, len(levels)), 4.0), squeeze=False
    )
    for ax, level in zip(axes.flat, levels):
        prof = agg["performance_profile"][level]
        tau = prof["tau"]
        keys = [k for k in prof if k != "tau"]
        for i, key in enumerate(keys):
            entry = prof[key]
            mode, algo = key.split("/")
            colour = _COLOURS.get(algo, "grey")
            width = 1.2 + 1.5 * (len(keys) - 1 - i) / max(1, len(keys) - 1)  # overlaps stay visible
            ax.plot(
                tau, entry["profile"], ls=_STYLE.get(mode, ":"), color=colour, lw=width, label=key
            )
            ax.fill_between(tau, entry["lo"], entry["hi"], color=colour, alpha=0.18, lw=0)
        tasks = max(len(e["tasks"]) for m in agg["aggregate"][level].values() for e in m.values())
        ax.set_title(f"level {level} ({tasks} tasks)", fontsize=9)
        ax.set_xlabel(r"final success rate $\tau$")
        ax.set_ylabel(r"fraction of runs with success > $\tau$")
        ax.set_ylim(-0.03, 1.03)
        ax.legend(fontsize=7)
    fig.suptitle("Performance profiles (rliable), bands: 95% stratified-bootstrap CI", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


# --- main -------------------------------------------------------------------------------


def _dirs(args: argparse.Namespace) -> tuple[Path, Path]:
    if args.grid != "quick":
        return args.cells_dir or CELLS_DIR, args.work_dir or WORK_DIR
    base = args.out or (args.json.parent if args.json is not None else ROOT / "runs")
    return args.cells_dir or base / "rl_cells_quick", args.work_dir or base / "rl_work_quick"


def report(agg: dict) -> str:
    lines = [f"{agg['budget']['cells']} cells, {agg['budget']['core_hours']:.3g} core-hours"]
    if agg["missing"]:
        lines.append(f"{len(agg['missing'])} cells missing (rerun to finish the grid)")
    for label, modes in agg["cells"].items():
        for mode, algos in modes.items():
            for algo, cell in algos.items():
                lo, hi = cell["ci95"]
                lines.append(
                    f"{label} {mode} {algo}: IQM success {cell['iqm_success']:.2f} "
                    f"[{lo:.2f}, {hi:.2f}] ({len(cell['per_seed'])} seeds)"
                )
    for label, entry in agg["steps_to_80"].items():
        lines.append(
            f"{label} steps to 80%: ratio {entry['ratio']} {entry['ci95']} {entry['note']}"
        )
    return "\n".join(lines)


def references_only(args: argparse.Namespace, parser: argparse.ArgumentParser) -> dict:
    """``--references-only``: the part files of ``--ids`` (every family id if none), the
    assembled ``--references`` JSON and its figure beside it (``--aggregate-only``: only
    the assembly and the figure, from the part files present)."""
    from experiments import rl_references

    try:
        selected = rl_references.entries(args.ids.split(","))
    except ValueError as exc:
        parser.error(f"--ids: {exc}")
    parts = args.references.parent / "rl_references"
    if not args.aggregate_only:  # with it: assemble and plot the part files present
        rl_references.write_parts(selected, parts, args.episodes)
    refs = rl_references.assemble(parts)
    from spil.io import save_json

    save_json(args.references, refs)
    if refs["envs"]:
        rl_references.plot(refs, args.references.with_suffix(".png"))
    for line in rl_references.misses(refs):
        print(f"target missed: {line}")
    return refs


def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.quick:
        args.grid = "quick"
    if args.minutes is not None and not args.minutes > 0:
        parser.error(f"--minutes must be > 0, got {args.minutes}")
    import spil.envs  # noqa: F401  (registers the ids)

    if args.references_only:
        return references_only(args, parser)
    try:
        grid = rl_grid.grid(
            args.grid,
            steps=args.steps,
            seeds=args.seeds,
            evaluations=args.evaluations,
            eval_episodes=args.eval_episodes,
        )
    except ValueError as exc:
        parser.error(f"--grid {args.grid}: {exc}")
    cells = select(grid.cells(), args, parser)
    cells_dir, work_dir = _dirs(args)
    if args.plan:
        info = plan(cells, cells_dir, args.rates)
        _print_plan(info)
        return info
    if not args.aggregate_only:
        from spil.policy_search.rl_cells import run_cells

        deadline = None if args.minutes is None else time.time() + 60 * args.minutes
        status = run_cells(
            cells,
            cells_dir,
            work_dir,
            backend=args.backend,
            n_workers=args.workers,
            ray_address=args.address,
            deadline=deadline,
            on_record=lambda r: print(
                f"cell {r['key']}: final success {r['curve']['success_rate'][-1]:.2f} "
                f"({r['wall_s']:.0f} s)",
                flush=True,
            ),
        )
        print(
            f"{len(status['done_before'])} cells were done, {len(status['ran'])} ran, "
            f"{len(status['failed'])} failed, {len(status['skipped'])} not started"
        )
        for key, error in status["failed"].items():
            print(f"  failed: {key}: {error}")
    agg = aggregate_cells(cells, cells_dir, args.references, args.reps)
    agg["grid"] = args.grid
    agg["quick"] = args.grid == "quick"
    if args.json is not None:
        from spil.io import save_json

        save_json(args.json, agg)
    if args.out is not None and agg["cells"]:
        plot_curves(agg, args.out / "benchmark_rl_curves.png")
        if agg["performance_profile"]:
            plot_profiles(agg, args.out / "benchmark_rl_profiles.png")
    print(report(agg))
    return agg


if __name__ == "__main__":
    main()
