"""The main job: every experiment, table and figure of spil, written to ``results/``.

Runs the experiment scripts in the order of the data flow (imitation -> adaptation ->
manifolds -> DMP/CDMP -> environments -> policy search), the step list of
``experiments/steps.py``. Each step is a script in this folder exposing
``main(argv) -> dict``; its JSON and figures land in ``results/``, and a
summary with the wall-clock of every step goes to ``results/reproduce_summary.json``.

Usage::

    python scripts/reproduce.py                # everything (policy search at a reduced budget)
    python scripts/reproduce.py --only imitation,cdmp
    python scripts/reproduce.py --list
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments.steps import STEPS

from spil.io import save_json

HERE = Path(__file__).resolve().parent


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default="", help="comma-separated step names to run")
    parser.add_argument("--skip", default="", help="comma-separated step names to skip")
    parser.add_argument("--list", action="store_true", help="list the steps and exit")
    args = parser.parse_args(argv)
    names = [s.name for s in STEPS]
    if args.list:
        for step in STEPS:
            print(f"{step.name:14s} {step.command}")
        return {}
    only = {s for s in args.only.split(",") if s}
    skip = {s for s in args.skip.split(",") if s}
    unknown = (only | skip) - set(names)
    if unknown:
        parser.error(f"unknown step(s) {sorted(unknown)}; choose from {names}")
    summary = {}
    start_all = time.perf_counter()
    for i, step in enumerate(STEPS, 1):
        if (only and step.name not in only) or step.name in skip:
            continue
        print(f"\n=== [{i}/{len(STEPS)}] {step.name}: {step.command}", flush=True)
        start = time.perf_counter()
        load_script(step.script).main(list(step.argv))
        summary[step.name] = {
            "script": f"scripts/{step.script}.py",
            "wall_s": time.perf_counter() - start,
        }
    summary["total_wall_s"] = time.perf_counter() - start_all
    save_json("results/reproduce_summary.json", summary)
    print(f"\nall done in {summary['total_wall_s']:.0f} s; results in results/")
    return summary


if __name__ == "__main__":
    main()
