"""The main job: every experiment, table and figure of spil, written to a run folder.

Runs the experiment scripts in the order of the data flow (imitation -> adaptation ->
manifolds -> DMP/CDMP -> environments -> policy search), the step list of
``experiments/steps.py``. Each step is a script in this folder exposing
``main(argv) -> dict``; its JSON and figures land in the run's folder, ``runs/<date-time>/``
by default (``--out DIR`` to choose; git ignores ``runs/``), with ``summary.md`` (the run's
tables) and ``reproduce_summary.json`` (the wall-clock of every step). The job never
writes into ``results/``, ``README.md`` or any other tracked file: refreshing the committed
results is the maintainer's ``scripts/refresh_results.py``.

``--compare [RUN_DIR]`` runs nothing and prints each headline figure of a run (default: the
newest under ``runs/``) beside the committed one in ``results/``, with their ratio; a
finished run prints the same table.

Usage::

    python scripts/reproduce.py                # everything (policy search at a reduced budget)
    python scripts/reproduce.py --only imitation,cdmp --out /tmp/run
    python scripts/reproduce.py --list
    python scripts/reproduce.py --compare      # the newest run against results/
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from datetime import datetime
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import build_docs_tables
from experiments.steps import STEPS

from spil.io import save_json

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RUNS = ROOT / "runs"
# folders of the checkout whose files git tracks: a run folder may not lie in them
TRACKED = ("results", "spil", "scripts", "tests", "docs", ".ci")


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def default_out() -> Path:
    """``runs/<date-time>`` (a new folder per second; a suffix if it exists already)."""
    stamp = datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    out, n = RUNS / stamp, 1
    while out.exists():
        n += 1
        out = RUNS / f"{stamp}_{n}"
    return out


def check_out(out: Path) -> str | None:
    """Why ``out`` cannot be a run folder (None if it can)."""
    out = out.resolve()
    if out == ROOT:
        return f"{out} is the checkout itself; choose a new folder (default runs/<date-time>)"
    for name in TRACKED:
        if out == ROOT / name or (ROOT / name) in out.parents:
            return (
                f"{out} lies in {name}/, which git tracks; the main job writes only into its "
                "own folder (refresh the committed results with scripts/refresh_results.py)"
            )
    if out.exists() and not out.is_dir():
        return f"{out} exists and is not a folder"
    return None


def newest_run() -> Path | None:
    runs = sorted(p for p in RUNS.glob("*") if p.is_dir()) if RUNS.is_dir() else []
    return max(runs, key=lambda p: p.stat().st_mtime) if runs else None


def compare(run: Path, committed: Path = ROOT / "results") -> str:
    """The headline figures of ``run`` beside the committed ones, as a text table."""
    rows = build_docs_tables.compare(
        build_docs_tables.Results(run), build_docs_tables.Results(committed)
    )
    return f"{run} against {committed}:\n" + build_docs_tables.compare_text(rows)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--only", default="", help="comma-separated step names to run")
    parser.add_argument("--skip", default="", help="comma-separated step names to skip")
    parser.add_argument("--list", action="store_true", help="list the steps and exit")
    parser.add_argument(
        "--out", type=Path, default=None, help="the run's folder (default runs/<date-time>)"
    )
    parser.add_argument(
        "--compare",
        nargs="?",
        type=Path,
        const=Path(""),
        default=None,
        metavar="RUN_DIR",
        help="run nothing; print a run's headline figures beside the committed ones "
        "(default: the newest run under runs/)",
    )
    args = parser.parse_args(argv)
    names = [s.name for s in STEPS]
    if args.list:
        for step in STEPS:
            print(f"{step.name:14s} {step.command}")
        return {}
    if args.compare is not None:
        run = args.compare if str(args.compare) not in ("", ".") else (args.out or newest_run())
        if run is None or not Path(run).is_dir():
            parser.error(f"--compare: no run folder {run or 'under runs/'}")
        text = compare(Path(run))
        print(text)
        return {"compare": text}
    only = {s for s in args.only.split(",") if s}
    skip = {s for s in args.skip.split(",") if s}
    unknown = (only | skip) - set(names)
    if unknown:
        parser.error(f"unknown step(s) {sorted(unknown)}; choose from {names}")
    out = (args.out or default_out()).resolve()
    problem = check_out(out)
    if problem:
        parser.error(f"--out: {problem}")
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"out": str(out), "steps": {}}
    start_all = time.perf_counter()
    for i, step in enumerate(STEPS, 1):
        if (only and step.name not in only) or step.name in skip:
            continue
        step_argv = step.argv_in(out)
        print(f"\n=== [{i}/{len(STEPS)}] {step.name}: {' '.join(step_argv)}", flush=True)
        start = time.perf_counter()
        load_script(step.script).main(step_argv)
        summary["steps"][step.name] = {
            "script": f"scripts/{step.script}.py",
            "argv": step_argv,
            "wall_s": time.perf_counter() - start,
        }
    summary["total_wall_s"] = time.perf_counter() - start_all
    save_json(out / "reproduce_summary.json", summary)
    print(f"\nall done in {summary['total_wall_s']:.0f} s; results in {out}\n")
    print(compare(out))
    return summary


if __name__ == "__main__":
    main()
