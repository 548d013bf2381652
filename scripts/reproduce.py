"""The main job: every experiment, table and figure of spil, written to ``results/``.

Runs the experiment scripts in the order of the data flow (imitation -> adaptation ->
manifolds -> DMP/CDMP -> environments -> policy search). Each step is a script in this
folder exposing ``main(argv) -> dict``; its JSON and figures land in ``results/``, and a
summary with the wall-clock of every step goes to ``results/reproduce_summary.json``.

Usage::

    python scripts/reproduce.py                # everything (policy search at a reduced budget)
    python scripts/reproduce.py --only imitation,cdmp
    python scripts/reproduce.py --list
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)

from spil.imitation.io import save_json

HERE = Path(__file__).resolve().parent

# (step name, script, argv) in data-flow order
STEPS: list[tuple[str, str, list[str]]] = [
    (
        "imitation",
        "benchmark_imitation",
        ["--json", "results/benchmark_imitation.json", "--out", "results"],
    ),
    # reduced to the four letters of Table 9.1 (about 2 minutes); all 30 shapes (about 20
    # minutes, the committed results/benchmark_lasa.json): python scripts/benchmark_lasa.py
    (
        "lasa",
        "benchmark_lasa",
        [
            "--shapes",
            "NShape,Sshape,WShape,PShape",
            "--json",
            "results/benchmark_lasa_letters.json",
            "--out",
            "results/lasa_letters",
        ],
    ),
    ("adaptation", "benchmark_adaptation", ["--json", "results/benchmark_adaptation.json"]),
    ("manifolds", "benchmark_manifolds", ["--json", "results/benchmark_manifolds.json"]),
    ("cdmp", "figure_cdmp", ["--json", "results/figure_cdmp.json"]),
    ("kuka", "figure_kuka", ["--out", "results"]),
    ("icub", "figure_icub", ["--json", "results/figure_icub.json", "--out", "results/icub"]),
    ("envs", "benchmark_envs", ["--json", "results/benchmark_envs.json"]),
    # reduced budget in the main job; the full sweep: python scripts/compare_policy_search.py
    ("policy_search", "compare_policy_search", ["--quick"]),
    # a smoke run in the main job (a few CPU minutes); the committed full run
    # (results/benchmark_rl.json): python scripts/benchmark_rl.py --json ... --out results
    (
        "rl",
        "benchmark_rl",
        [
            "--quick",
            "--json",
            "results/benchmark_rl_quick.json",
            "--out",
            "results/benchmark_rl_quick",
        ],
    ),
    ("summary", "summarize_results", []),
]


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
    names = [s[0] for s in STEPS]
    if args.list:
        for name, script, extra in STEPS:
            print(f"{name:14s} scripts/{script}.py {' '.join(extra)}")
        return {}
    only = {s for s in args.only.split(",") if s}
    skip = {s for s in args.skip.split(",") if s}
    unknown = (only | skip) - set(names)
    if unknown:
        parser.error(f"unknown step(s) {sorted(unknown)}; choose from {names}")
    summary = {}
    start_all = time.perf_counter()
    for i, (name, script, extra) in enumerate(STEPS, 1):
        if (only and name not in only) or name in skip:
            continue
        print(f"\n=== [{i}/{len(STEPS)}] {name}: scripts/{script}.py {' '.join(extra)}", flush=True)
        start = time.perf_counter()
        load_script(script).main(list(extra))
        summary[name] = {"script": f"scripts/{script}.py", "wall_s": time.perf_counter() - start}
    summary["total_wall_s"] = time.perf_counter() - start_all
    save_json("results/reproduce_summary.json", summary)
    print(f"\nall done in {summary['total_wall_s']:.0f} s; results in results/")
    return summary


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    main()
