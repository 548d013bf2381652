"""The no-learning references of every task family and level (``benchmark_rl.py
--references-only``).

For each registered :class:`spil.envs.families.FamilyEntry` (an id and a level) the four
references of :mod:`spil.envs.families` (``prior``: zero residual; ``random``: uniform in
the action box; ``constant``: the best time-invariant residual from the episode's observed
task parameters; ``oracle``: privileged, the true scene) each run one episode per reset
seed of :data:`spil.policy_search.rl_seeds.REFERENCE_SEEDS` (the first ``episodes``, the
same tasks for the four: paired), and report the success rate (``info["is_success"]`` at
the episode's end) and the mean return.

Files
    ``results/rl_references/<id>__<level>.json``: one part per (id, level), so that each
    family's owner writes only its own files; ``results/benchmark_rl_references.json``
    (format 1) assembled from every part present::

        {"format": 1, "envs": {"<id>:<level>": {"env_id", "family", "level", "episodes",
         "prior": {"success_rate", "return"}, "random": {...}, "constant": {...},
         "oracle": {...}}}}

    and the figure ``results/benchmark_rl_references.png`` (success of the four per family
    and level, with the issue's targets drawn in).

Targets (each medium and hard level: prior <= 20%, constant <= 30%, random <= 5%; oracle
>= 90% on every level) are checked by :func:`misses`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = 1
#: the issue's targets: (reference, levels, bound, "max"/"min")
TARGETS = (
    ("prior", ("medium", "hard"), 0.20, "max"),
    ("constant", ("medium", "hard"), 0.30, "max"),
    ("random", ("medium", "hard"), 0.05, "max"),
    ("oracle", ("easy", "medium", "hard"), 0.90, "min"),
)


def part_name(env_id: str, level: str) -> str:
    """The part file's name of an (id, level): ``KukaWritingPoseDense-v0__medium.json``."""
    return f"{env_id.split('/')[-1]}__{level}.json"


def run_episode(env: Any, reference: str, seed: int) -> tuple[bool, float]:
    """One episode of ``reference`` from ``reset(seed=seed)``: (success, return)."""
    from spil.envs.families import reference_action

    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        action = reference_action(env, reference, obs, rng)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        done = terminated or truncated
    return bool(info["is_success"]), total


def evaluate_entry(entry: Any, episodes: int, references: Sequence[str] | None = None) -> dict:
    """The part record of one :class:`~spil.envs.families.FamilyEntry`."""
    from spil.envs.families import REFERENCES
    from spil.policy_search.rl_seeds import REFERENCE_SEEDS

    if not 1 <= episodes <= len(REFERENCE_SEEDS):
        raise ValueError(f"episodes must lie in [1, {len(REFERENCE_SEEDS)}], got {episodes}")
    seeds = REFERENCE_SEEDS[:episodes]
    record: dict[str, Any] = {
        "env_id": entry.env_id,
        "family": entry.family,
        "level": entry.level,
        "episodes": episodes,
        "seeds": [seeds[0], seeds[-1]],
    }
    env = entry.make()
    try:
        for name in references or REFERENCES:
            runs = [run_episode(env, name, s) for s in seeds]
            success = [s for s, _ in runs]
            record[name] = {
                "success_rate": float(np.mean(success)),
                "return": float(np.mean([r for _, r in runs])),
                "successes": int(np.sum(success)),
            }
    finally:
        env.close()
    return record


def entries(ids: Iterable[str] = ()) -> list:
    """The registered entries (of ``ids`` if given; ``ValueError`` naming unknown ids)."""
    from spil.envs.families import family_entries

    table = family_entries()
    wanted = [i for i in ids if i]
    if not wanted:
        return table
    known = {e.env_id for e in table}
    unknown = sorted(set(wanted) - known)
    if unknown:
        raise ValueError(f"{unknown} are not family ids; the families have {sorted(known)}")
    return [e for e in table if e.env_id in wanted]


def write_parts(selected: list, parts_dir: Path, episodes: int, log=print) -> list[Path]:
    """Evaluate every entry and write its part file (atomic); returns the paths."""
    from spil.io import save_json

    paths = []
    for entry in selected:
        record = evaluate_entry(entry, episodes)
        path = save_json(parts_dir / part_name(entry.env_id, entry.level), record)
        paths.append(path)
        rates = ", ".join(
            f"{name} {record[name]['success_rate']:.0%}"
            for name in ("prior", "random", "constant", "oracle")
        )
        log(f"{entry.env_id} {entry.level}: {rates} ({episodes} episodes)")
    return paths


def assemble(parts_dir: Path) -> dict:
    """The format-1 references from every part file in ``parts_dir`` (sorted by name)."""
    from spil.io import load_json

    envs: dict[str, Any] = {}
    for path in sorted(parts_dir.glob("*.json")):
        record = load_json(path)
        if not isinstance(record, dict) or "env_id" not in record or "level" not in record:
            raise ValueError(f"{path} is not a references part file")
        envs[f"{record['env_id']}:{record['level']}"] = record
    return {"format": FORMAT, "envs": envs}


def misses(references: dict) -> list[str]:
    """Every target a level misses, as text (empty: all met)."""
    out = []
    for key, record in references["envs"].items():
        for name, levels, bound, kind in TARGETS:
            if record["level"] not in levels or name not in record:
                continue
            rate = record[name]["success_rate"]
            if (kind == "max" and rate > bound) or (kind == "min" and rate < bound):
                sign = "<=" if kind == "max" else ">="
                out.append(f"{key}: {name} {rate:.0%}, target {sign} {bound:.0%}")
    return out


def plot(references: dict, path: Path) -> None:
    """Success of the four references per family (panel) and level (group of bars)."""
    import _bench

    from spil.io import save_figure

    plt = _bench.pyplot()
    records = list(references["envs"].values())
    families = sorted({r["family"] for r in records})
    names = ("prior", "random", "constant", "oracle")
    colours = ("black", "tab:grey", "tab:blue", "tab:red")
    cols = min(3, max(1, len(families)))
    rows = int(np.ceil(len(families) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    order = {"easy": 0, "medium": 1, "hard": 2}
    for ax, family in zip(axes.flat, families):
        rs = sorted((r for r in records if r["family"] == family), key=lambda r: order[r["level"]])
        x = np.array([order[r["level"]] for r in rs], dtype=float)  # a level keeps its place
        for i, (name, colour) in enumerate(zip(names, colours)):
            rates = [r[name]["success_rate"] for r in rs]
            xs = x + (i - 1.5) * 0.2
            ax.bar(xs, rates, 0.2, color=colour, label=name)
            for xi, rate in zip(xs, rates):  # a 0% bar is visible as its label
                ax.text(xi, rate + 0.01, f"{rate:.0%}", ha="center", va="bottom", fontsize=6)
        ax.axhline(0.9, color="tab:red", lw=0.8, ls="--")
        ax.axhline(0.3, color="tab:blue", lw=0.8, ls=":")
        ax.set_xticks(x, [f"{r['level']}\n(n={r['episodes']})" for r in rs])
        ax.set_ylim(0, 1.12)
        ax.set_xlim(-0.6, 2.6)
        ax.set_title(family, fontsize=10)
        ax.set_ylabel("success rate")
    for ax in list(axes.flat)[len(families) :]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    fig.suptitle(
        "No-learning references per family and level (dashed: oracle target 90%, "
        "dotted: constant target 30% on medium/hard)",
        fontsize=9,
    )
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 1.0))
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def constant_grid(
    entry: Any, values: Sequence[float] = (-0.08, 0.0, 0.08), episodes: int = 4
) -> dict:
    """The best constant residual on ``entry`` (the easy level of a hidden family) over the
    grid ``values^3``: the highest success rate, ties broken by the mean return, on the
    first ``episodes`` seeds of :data:`~spil.policy_search.rl_seeds.TUNING_EVAL_SEEDS`
    (disjoint from the reference seeds the stored constant is then scored on)."""
    import itertools

    from spil.policy_search.rl_seeds import TUNING_EVAL_SEEDS

    env = entry.make()
    results = []
    try:
        for a in itertools.product(values, repeat=3):
            action = np.array(a, dtype=np.float32)
            runs = []
            for seed in TUNING_EVAL_SEEDS[:episodes]:
                env.reset(seed=seed)
                total, done, info = 0.0, False, {}
                while not done:
                    _, reward, terminated, truncated, info = env.step(action)
                    total += float(reward)
                    done = terminated or truncated
                runs.append((bool(info["is_success"]), total))
            rate = float(np.mean([s for s, _ in runs]))
            results.append((rate, float(np.mean([r for _, r in runs])), list(a)))
    finally:
        env.close()
    best = max(results)
    return {"best": best[2], "success_rate": best[0], "return": best[1], "grid": results}
