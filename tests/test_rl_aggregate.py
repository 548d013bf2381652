"""The RL benchmark's aggregate (spil.policy_search.rl_aggregate, format 2) built from cell
files, on synthetic cells whose answers are known: the schema of the output, the per-cell IQM
against its closed form, steps to 80% and its censoring per task, missing cells, the
references, and both figures of scripts/benchmark_rl.py.

Budget: a few seconds (no training; small bootstraps).
"""

import numpy as np
import pytest

from spil.policy_search.rl_aggregate import aggregate, load_cells
from spil.policy_search.rl_cells import CELL_FORMAT, cell_key, write_cell

STEPS = list(range(0, 11_000, 1000))


def _record(label, env_id, kwargs, mode, algo, seed, tau, level="medium"):
    """A cell whose success grows as steps / tau (plus a small per-seed offset)."""
    offset = 0.02 * (seed - 2)
    success = np.clip(np.array(STEPS) / tau + offset, 0, 1).tolist()
    env_kwargs = {**kwargs, **({"prior": None} if mode == "scratch" else {})}
    return {
        "format": CELL_FORMAT,
        "key": cell_key(env_id, env_kwargs, algo, seed),
        "fingerprint": "0" * 16,
        "task": {
            "label": label,
            "env_id": env_id,
            "kwargs": kwargs,
            "family": label.split("/")[0],
            "level": level,
        },
        "mode": mode,
        "algo": algo,
        "seed": seed,
        "T": 100,
        "steps": 10_000,
        "curve": {
            "steps": STEPS,
            "success_rate": success,
            "return": [-100 * (1 - s) for s in success],
        },
        "final": {"success_rate": success[-1], "return": -100 * (1 - success[-1])},
        "wall_s": 100.0,
        "cpu_s": 90.0,
    }


def _grid(tmp_path):
    records = []
    tasks = {
        "pose/writing": ("spil/A-v0", {"difficulty": "medium"}, 2500, 10_000),
        "hidden/writing": ("spil/B-v0", {}, 2500, 40_000),  # scratch never reaches 80%
    }
    for label, (env_id, kwargs, tau_res, tau_scr) in tasks.items():
        for seed in range(5):
            records.append(_record(label, env_id, kwargs, "residual", "sac", seed, tau_res))
            records.append(_record(label, env_id, kwargs, "scratch", "sac", seed, tau_scr))
        for seed in range(3):
            records.append(_record(label, env_id, kwargs, "residual", "tqc", seed, 5000))
    for r in records:
        write_cell(tmp_path, r)
    return records


def test_the_aggregate_has_the_format_2_schema_and_known_values(tmp_path):
    records = _grid(tmp_path)
    loaded = load_cells(tmp_path)
    assert len(loaded) == len(records) == 26
    refs = {"format": 1, "envs": {"pose/writing": {"prior": {"success_rate": 0.1, "return": -50}}}}
    agg = aggregate(loaded, references=refs, budget={"steps": 10_000}, reps=300)
    assert agg["format"] == 2
    assert set(agg["budget"]) >= {"steps", "seeds", "core_hours", "cells"}
    assert agg["budget"]["seeds"] == {"sac": 5, "tqc": 3}
    assert agg["budget"]["core_hours"] == pytest.approx(26 * 90 / 3600)
    assert agg["hyperparameters"] == {
        "sac": "spil/envs/hyperparams/sac.yml",
        "tqc": "spil/envs/hyperparams/tqc.yml",
    }
    assert agg["references"] == refs and agg["complete"] and agg["missing"] == []
    cell = agg["cells"]["pose/writing"]["scratch"]["sac"]
    assert [p["seed"] for p in cell["per_seed"]] == list(range(5))
    assert set(cell["per_seed"][0]["curve"]) == {"steps", "success_rate", "return"}
    # finals of the scratch cell: 1 + 0.02 (s - 2) clipped -> [0.96, 0.98, 1, 1, 1]; IQM of 5
    # drops one at each end: (0.98 + 1 + 1) / 3
    assert cell["iqm_success"] == pytest.approx((0.98 + 1 + 1) / 3)
    lo, hi = cell["ci95"]
    assert lo <= cell["iqm_success"] <= hi
    assert len(cell["curve"]["iqm"]) == len(STEPS)
    level = agg["aggregate"]["medium"]["residual"]["sac"]
    assert level["tasks"] == ["hidden/writing", "pose/writing"] and level["seeds"] == list(range(5))
    assert "residual/tqc" in agg["performance_profile"]["medium"]


def test_steps_to_80_per_task_and_its_censoring(tmp_path):
    agg = aggregate(_grid(tmp_path), reps=300)
    pose = agg["steps_to_80"]["pose/writing"]
    assert pose["algo"] == "sac"
    assert pose["residual"]["steps"] == pytest.approx(2000.0)  # IQM offset is 0: 0.8 x 2500
    assert pose["scratch"]["steps"] == pytest.approx(8000.0)
    assert pose["ratio"] == pytest.approx(4.0) and pose["censored"] is None
    hidden = agg["steps_to_80"]["hidden/writing"]
    assert hidden["censored"] == "scratch" and hidden["ratio"] is None
    assert hidden["ratio_lower_bound"] == pytest.approx(10_000 / 2000)
    assert "censored" in hidden["note"]


def test_missing_cells_are_reported(tmp_path):
    records = _grid(tmp_path)
    expected = [r["key"] for r in records] + ["spil.C-v0__sac__seed0"]
    agg = aggregate(records[:-1], expected=expected, reps=200)
    assert not agg["complete"]
    assert agg["missing"] == [records[-1]["key"], "spil.C-v0__sac__seed0"]
    assert agg["references"] is None


def test_the_figures_are_drawn(tmp_path):
    from test_rl_cells import _script

    bench = _script()
    agg = aggregate(_grid(tmp_path / "cells"), reps=200)
    bench.plot_curves(agg, tmp_path / "curves.png")
    bench.plot_profiles(agg, tmp_path / "profiles.png")
    assert (tmp_path / "curves.png").stat().st_size > 20_000
    assert (tmp_path / "profiles.png").stat().st_size > 10_000
