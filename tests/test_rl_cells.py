"""Cells of the RL benchmark (spil.policy_search.rl_cells, scripts/benchmark_rl.py): keys in
which a mode is nothing but env kwargs, one result file per finished cell, and a grid that
is finished over several runs -- a killed run and deleted files are redone, and only they.

Budget: about half a minute of CPU (cells of one episode and one evaluation episode; SAC
does not reach its learning_starts, so a cell is env steps, evaluations and files): three
cells run serially (one in a subprocess then killed), one as a Ray task.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spil.policy_search.rl_cells import (
    MODES,
    Budget,
    Cell,
    Task,
    cell_key,
    cell_path,
    is_done,
    read_cell,
    run_cells,
)

ROOT = Path(__file__).resolve().parents[1]
ENV = "spil/KukaWritingVariedDense-v0"
BUDGET = Budget(100, evaluations=1, eval_episodes=1)
TASK = Task.of(ENV, family="writing", level="varied")


def _script():
    import importlib.util

    sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location(
        "benchmark_rl", ROOT / "scripts" / "benchmark_rl.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cells(seeds):
    return [Cell.of(TASK, "residual", "sac", s, BUDGET) for s in seeds]


def test_a_mode_is_env_kwargs_in_the_key():
    task = Task.of("spil/KukaWritingPose-v0", {"difficulty": "medium"}, "pose", "medium")
    residual = Cell.of(task, "residual", "sac", 3, BUDGET)
    scratch = Cell.of(task, "scratch", "sac", 3, BUDGET)
    assert residual.env_kwargs == {"difficulty": "medium"}
    assert (
        scratch.env_kwargs
        == {"difficulty": "medium", "prior": None}
        == {
            **dict(task.kwargs),
            **MODES["scratch"],
        }
    )
    assert residual.key == "spil.KukaWritingPose-v0__difficulty=medium__sac__seed3"
    assert scratch.key == "spil.KukaWritingPose-v0__difficulty=medium,prior=null__sac__seed3"
    # the key is a function of the id and the kwargs only: the mode's name does not enter
    same = Cell.of(task, "anything", "sac", 3, BUDGET, mode_kwargs={"prior": None})
    assert same.key == scratch.key
    assert cell_key(ENV, {}, "ppo", 0) == "spil.KukaWritingVariedDense-v0__ppo__seed0"
    assert task.label == 'spil/KukaWritingPose-v0[difficulty="medium"]'


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.dictionaries(
        st.text(st.characters(whitelist_categories=("Ll",)), min_size=1, max_size=8),
        st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False), st.text()),
        max_size=3,
    )
)
def test_keys_are_file_names_and_distinct_kwargs_give_distinct_keys(kwargs):
    key = cell_key(ENV, kwargs, "sac", 0)
    assert "/" not in key and len(key) < 255
    assert all(c.isalnum() or c in "._+=,-" for c in key)
    if kwargs:
        changed = {**kwargs, next(iter(kwargs)): ["another value"]}
        assert cell_key(ENV, changed, "sac", 0) != key


def test_budget_rounds_up_to_whole_episodes_between_evaluations():
    assert Budget(10_000).episodes(100) == 100
    assert Budget(10_000).episodes(120) == 90  # 10 x ceil(10000 / 1200) = 10,800 steps
    assert BUDGET.episodes(100) == 1
    assert Budget(200, evaluations=2, eval_episodes=2).episodes(100) == 2
    with pytest.raises(ValueError, match="eval_episodes"):
        Budget(100, eval_episodes=21)


def test_bad_kwargs_are_refused_where_they_enter():
    with pytest.raises(TypeError, match="kwargs"):
        Task.of(ENV, {"x": [1, 2]})
    with pytest.raises(ValueError, match="mode"):
        Cell.of(TASK, "nope", "sac", 0, BUDGET)


def _wait_for(paths, proc, timeout=600.0):
    end = time.time() + timeout
    while time.time() < end:
        if any(p.is_file() for p in paths):
            return
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else "exited"
        time.sleep(0.5)
    raise AssertionError("no cell finished in time")


def test_a_killed_grid_redoes_only_the_missing_cells(tmp_path):
    cells_dir, work = tmp_path / "cells", tmp_path / "work"
    cells = _cells(range(2))
    argv = [sys.executable, str(ROOT / "scripts" / "benchmark_rl.py"), "--grid", "varied"]
    argv += ["--ids", ENV, "--algos", "sac", "--modes", "residual", "--seeds", "2"]
    argv += ["--steps", "100"]
    argv += ["--evaluations", "1", "--eval-episodes", "1", "--backend", "serial"]
    argv += ["--cells-dir", str(cells_dir), "--work-dir", str(work)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(argv, env=env, start_new_session=True, stderr=subprocess.PIPE)
    try:
        _wait_for([cell_path(cells_dir, c) for c in cells], proc)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    finished = [c for c in cells if is_done(cells_dir, c)]
    assert len(finished) == 1 and finished[0].seed == 0  # priority order: seed 0 first
    first = cell_path(cells_dir, finished[0])
    stamp = first.stat().st_mtime_ns

    status = run_cells(cells, cells_dir, work)
    assert status["done_before"] == [cells[0].key]
    assert sorted(status["ran"]) == sorted(c.key for c in cells[1:])
    assert not status["failed"] and not status["skipped"]
    assert first.stat().st_mtime_ns == stamp  # not rerun

    first.unlink()
    again = run_cells(cells, cells_dir, work)
    assert again["ran"] == [cells[0].key] and again["done_before"] == [cells[1].key]

    record = read_cell(cell_path(cells_dir, cells[1]))
    assert record["format"] == 1 and record["key"] == cells[1].key
    assert record["curve"]["steps"] == [0, 100] and record["steps"] == 100
    assert len(record["curve"]["success_rate"]) == len(record["curve"]["return"]) == 2
    assert all(0.0 <= s <= 1.0 for s in record["curve"]["success_rate"])
    assert record["protocol"]["budget"]["eval_seeds"] == [1_000_000]
    assert record["protocol"]["hyperparameters"]["file"] == "sac.yml"
    assert record["cpu_s"] > 0 and record["wall_s"] > 0
    # another budget is another protocol: the file no longer counts as done
    other = Cell.of(TASK, "residual", "sac", 1, Budget(300, 1, 1))
    assert other.key == cells[1].key and not is_done(cells_dir, other)

    # the aggregate, from the cell files only (the CLI's --aggregate-only), and its figures
    bench = _script()
    flags = argv[2:18] + ["--cells-dir", str(cells_dir), "--references", str(tmp_path / "none")]
    agg = bench.main([*flags, "--aggregate-only", "--json", str(tmp_path / "agg.json")])
    assert agg["format"] == 2 and agg["complete"] and agg["references"] is None
    assert [p["seed"] for p in agg["cells"][ENV]["residual"]["sac"]["per_seed"]] == [0, 1]
    assert agg["budget"]["steps"] == 100 and agg["budget"]["seeds"] == {"sac": 2}
    assert (tmp_path / "agg.json").is_file()


def test_cells_run_as_ray_tasks(tmp_path):
    """One cell as a Ray task, in a fresh interpreter: a Ray of its own on this machine
    (``address="local"``, never a cluster another process left running), with no token an
    earlier test's two-node cluster left cached in this process's Ray."""
    pytest.importorskip("ray")
    cells_dir, work_dir = str(tmp_path / "cells"), str(tmp_path / "work")
    code = f"""
import ray
from spil.policy_search.rl_cells import Budget, Cell, Task, is_done, run_cells
task = Task.of({ENV!r}, family="writing", level="varied")
budget = Budget({BUDGET.steps}, evaluations={BUDGET.evaluations},
                eval_episodes={BUDGET.eval_episodes})
cell = Cell.of(task, "residual", "sac", 5, budget)
ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
try:
    status = run_cells([cell], {cells_dir!r}, {work_dir!r}, backend="ray", n_workers=1)
finally:
    ray.shutdown()
assert status["ran"] == [cell.key], status
assert is_done({cells_dir!r}, cell)
"""
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    run = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-3000:]
