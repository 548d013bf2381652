"""The RL benchmark's aggregate (``results/benchmark_rl.json``, format 2) from its cell files.

:func:`aggregate` reads nothing but cell records (:mod:`spil.policy_search.rl_cells`) and the
no-learning references, and computes (:mod:`spil.policy_search.rl_stats`):

* per cell (task, mode, algorithm): the seeds' curves, the IQM of the final success rate
  with its 95% stratified-bootstrap CI, the same for the return, and the IQM curve with
  its band;
* per level (over the tasks of that level): the IQM of final success over all runs and
  tasks, its CI, and rliable's performance profile;
* per task: the steps to 80% success of the ``residual`` and ``scratch`` modes of the
  headline learner and their ratio, censored where a mode does not get there.

Layout::

    {"format": 2,
     "budget": {"steps", "evaluations", "eval_every", "eval_episodes", "seeds": {algo: n},
                "core_hours", "wall_core_hours", "cells", "steps_per_task": {task: steps}},
     "hyperparameters": {algo: "spil/envs/hyperparams/<algo>.yml"},
     "tasks": {task: {"env_id", "kwargs", "family", "level"}},
     "cells": {task: {mode: {algo: {"per_seed": [{"seed", "curve": {"steps",
               "success_rate", "return"}, "final", "wall_s", "cpu_s"}], "iqm_success",
               "ci95", "iqm_return", "return_ci95", "curve": {"steps", "iqm", "lo", "hi"}}}}},
     "aggregate": {level: {mode: {algo: {"iqm_success", "ci95", "tasks", "seeds"}}}},
     "performance_profile": {level: {"tau": [...], "<mode>/<algo>": {"profile", "lo", "hi"}}},
     "steps_to_80": {task: {"algo", "residual", "scratch", "ratio", "ratio_lower_bound",
                    "ci95", "censored", "note"}},
     "references": <results/benchmark_rl_references.json, or null>,
     "complete", "missing": [cell keys]}

``task`` is the task's label (the id, with its kwargs in brackets if it has any). The final
success of a run is its last evaluation (after the whole budget).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from spil.policy_search import rl_stats
from spil.policy_search.rl_cells import read_cell

#: Format of the aggregate.
AGGREGATE_FORMAT = 2
#: The learner whose two modes give ``steps_to_80`` when it ran in both (else the first
#: learner that did, alphabetically).
HEADLINE_ALGO = "sac"


def load_cells(cells_dir: str | Path, keys: Sequence[str] | None = None) -> list[dict]:
    """The cell records of ``cells_dir`` (only ``keys`` if given; missing ones are left out)."""
    folder = Path(cells_dir)
    paths = (
        sorted(folder.glob("*.json"))
        if keys is None
        else [folder / f"{k}.json" for k in keys if (folder / f"{k}.json").is_file()]
    )
    return [read_cell(p) for p in paths]


def _group(records: Sequence[Mapping]) -> dict:
    """``{task: {mode: {algo: [records by seed]}}}``."""
    tree: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in records:
        tree[r["task"]["label"]][r["mode"]][r["algo"]].append(r)
    for modes in tree.values():
        for algos in modes.values():
            for algo, runs in algos.items():
                algos[algo] = sorted(runs, key=lambda r: r["seed"])
                steps = {tuple(r["curve"]["steps"]) for r in runs}
                if len(steps) != 1:
                    raise ValueError(f"the seeds of a cell ({runs[0]['key']}) differ in steps")
    return tree


def _cell(runs: Sequence[Mapping], reps: int, seed: int) -> dict:
    success = np.array([[r["curve"]["success_rate"][-1]] for r in runs])
    returns = np.array([[r["curve"]["return"][-1]] for r in runs])
    curves = np.array([[r["curve"]["success_rate"]] for r in runs])
    iqm_s, ci_s = rl_stats.iqm_interval(success, reps, seed)
    iqm_r, ci_r = rl_stats.iqm_interval(returns, reps, seed)
    band = rl_stats.iqm_curve(curves, reps, seed)
    return {
        "per_seed": [
            {
                "seed": r["seed"],
                "curve": r["curve"],
                "final": r.get("final"),
                "wall_s": r["wall_s"],
                "cpu_s": r["cpu_s"],
            }
            for r in runs
        ],
        "iqm_success": iqm_s,
        "ci95": ci_s,
        "iqm_return": iqm_r,
        "return_ci95": ci_r,
        "curve": {"steps": runs[0]["curve"]["steps"], **band},
    }


def _levels(tree: Mapping, tasks: Mapping, reps: int, seed: int) -> tuple[dict, dict]:
    """Per level: IQM of final success over tasks and runs, and the performance profiles."""
    by_level: dict = defaultdict(lambda: defaultdict(dict))  # level -> key -> task -> finals
    for label, modes in tree.items():
        for mode, algos in modes.items():
            for algo, runs in algos.items():
                finals = {r["seed"]: r["curve"]["success_rate"][-1] for r in runs}
                by_level[tasks[label]["level"]][(mode, algo)][label] = finals
    aggregate: dict = {}
    profiles: dict = {}
    for level, entries in sorted(by_level.items()):
        scores = {}
        for (mode, algo), per_task in sorted(entries.items()):
            seeds = sorted(set.intersection(*(set(f) for f in per_task.values())))
            if not seeds:
                continue
            labels = sorted(per_task)
            matrix = np.array([[per_task[t][s] for t in labels] for s in seeds])
            value, ci = rl_stats.iqm_interval(matrix, reps, seed)
            aggregate.setdefault(level, {}).setdefault(mode, {})[algo] = {
                "iqm_success": value,
                "ci95": ci,
                "tasks": labels,
                "seeds": seeds,
            }
            scores[f"{mode}/{algo}"] = matrix
        if scores:
            profiles[level] = rl_stats.performance_profile(scores, reps=reps, seed=seed)
    return aggregate, profiles


def _steps_to_80(tree: Mapping, reps: int, seed: int) -> dict:
    out = {}
    for label, modes in sorted(tree.items()):
        if "residual" not in modes or "scratch" not in modes:
            continue
        both = sorted(set(modes["residual"]) & set(modes["scratch"]))
        if not both:
            continue
        algo = HEADLINE_ALGO if HEADLINE_ALGO in both else both[0]
        res, scr = modes["residual"][algo], modes["scratch"][algo]
        steps = res[0]["curve"]["steps"]
        if scr[0]["curve"]["steps"] != steps:
            raise ValueError(f"{label}: the two modes of {algo} were evaluated at other steps")
        entry = rl_stats.steps_to_threshold(
            steps,
            [r["curve"]["success_rate"] for r in res],
            [r["curve"]["success_rate"] for r in scr],
            budget=float(res[0]["steps"]),
            reps=reps,
            seed=seed,
        )
        out[label] = {"algo": algo, **entry}
    return out


def aggregate(
    records: Sequence[Mapping],
    *,
    expected: Sequence[str] = (),
    references: Mapping | None = None,
    budget: Mapping | None = None,
    reps: int = rl_stats.BOOTSTRAP_REPS,
    seed: int = 0,
) -> dict:
    """The format-2 aggregate of cell ``records`` (see the module notes).

    ``expected`` lists the keys of the grid's cells: those without a record are reported
    as ``missing`` (and ``complete`` is false). ``budget`` adds the grid's nominal budget.
    """
    tree = _group(records)
    tasks = {
        r["task"]["label"]: {k: r["task"][k] for k in ("env_id", "kwargs", "family", "level")}
        for r in records
    }
    cells = {
        label: {
            mode: {algo: _cell(runs, reps, seed) for algo, runs in sorted(algos.items())}
            for mode, algos in sorted(modes.items())
        }
        for label, modes in sorted(tree.items())
    }
    levels, profiles = _levels(tree, tasks, reps, seed)
    seeds: dict = defaultdict(set)
    for r in records:
        seeds[r["algo"]].add(r["seed"])
    have = {r["key"] for r in records}
    missing = [k for k in expected if k not in have]
    return {
        "format": AGGREGATE_FORMAT,
        "budget": {
            **dict(budget or {}),
            "seeds": {a: len(s) for a, s in sorted(seeds.items())},
            "core_hours": sum(r["cpu_s"] for r in records) / 3600,
            "wall_core_hours": sum(r["wall_s"] for r in records) / 3600,
            "cells": len(records),
            "steps_per_task": {r["task"]["label"]: r["steps"] for r in records},
        },
        "hyperparameters": {
            r["algo"]: "spil/envs/hyperparams/"
            + r.get("protocol", {}).get("hyperparameters", {}).get("file", f"{r['algo']}.yml")
            for r in sorted(records, key=lambda r: r["algo"])
        },
        "tasks": dict(sorted(tasks.items())),
        "cells": cells,
        "aggregate": levels,
        "performance_profile": profiles,
        "steps_to_80": _steps_to_80(tree, reps, seed),
        "references": None if references is None else dict(references),
        "complete": not missing,
        "missing": missing,
    }
