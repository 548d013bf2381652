"""scripts/_bench.py, the one bootstrap every script imports (pytest puts scripts/ on the
path, as running a script does)."""

import ast
import os
from pathlib import Path

import _bench
import numpy as np
import pytest

from spil.io import load_json

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def test_every_script_imports_the_bootstrap_before_numpy_and_copies_none_of_it():
    for path in sorted(SCRIPTS.rglob("*.py")):
        if path.name == "_bench.py":
            continue
        tree = ast.parse(path.read_text())
        src = path.read_text()
        assert "sys.path.insert" not in src, path
        assert "os.environ.setdefault" not in src, path
        assert "def _parse_kwargs" not in src, path
        if path.parent != SCRIPTS or path.name.startswith("_"):
            continue  # packages and helpers are imported by scripts that bootstrapped
        imports = [
            (node.lineno, alias.name)
            for node in tree.body
            if isinstance(node, ast.Import)
            for alias in node.names
        ]
        names = [n for _, n in imports]
        assert "_bench" in names, path
        if "numpy" in names:
            line = dict((n, ln) for ln, n in imports)
            assert line["_bench"] < line["numpy"], path


def _json_options(path: Path) -> list[ast.Call]:
    """The ``add_argument("--json", ...)`` calls of a script."""
    return [
        node
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "add_argument"
        and node.args
        and isinstance(node.args[0], ast.Constant)
        and node.args[0].value == "--json"
    ]


WITH_JSON = sorted(p for p in SCRIPTS.rglob("*.py") if _json_options(p))


@pytest.mark.parametrize("path", WITH_JSON, ids=lambda p: p.name)
def test_json_is_written_only_when_asked(path):
    """``--json`` defaults to ``None`` and is never filled in later (``args.json = ...``): a
    bare run prints its report and writes no JSON, so it cannot overwrite a committed
    result."""
    for call in _json_options(path):
        default = [k.value for k in call.keywords if k.arg == "default"]
        assert all(isinstance(d, ast.Constant) and d.value is None for d in default), path
    for node in ast.walk(ast.parse(path.read_text())):
        targets = node.targets if isinstance(node, ast.Assign) else []
        for target in targets:
            assert not (isinstance(target, ast.Attribute) and target.attr == "json"), path


def test_the_json_option_check_sees_the_scripts():
    names = {p.name for p in WITH_JSON}
    assert {"benchmark_adaptation.py", "compare_policy_search.py", "sac_budget.py"} <= names


def test_bootstrap_pins_blas_and_puts_scripts_on_the_path():
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    env["PYTHONPATH"] = ""
    code = (
        f"import runpy, sys; sys.path.remove({str(SCRIPTS)!r}) if {str(SCRIPTS)!r} in sys.path "
        f"else None; ns = runpy.run_path({str(SCRIPTS / '_bench.py')!r}); import os; "
        "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'], "
        f"{str(SCRIPTS)!r} in sys.path)"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1", "1", "True"]
    assert _bench.machine_notes()["blas_threads"] == os.environ["OPENBLAS_NUM_THREADS"]


def test_parse_kwargs_types_and_errors():
    got = _bench.parse_kwargs(" a=1, b=0.5 ,c=x,d=True,e=False,f=1e-3,,g=-2 ")
    assert got == {"a": 1, "b": 0.5, "c": "x", "d": True, "e": False, "f": 1e-3, "g": -2}
    assert type(got["a"]) is int and type(got["d"]) is bool
    assert _bench.parse_kwargs("") == {}
    with pytest.raises(ValueError, match="'oops' is not of the form key=value"):
        _bench.parse_kwargs("a=1,oops")
    with pytest.raises(ValueError, match="key=value"):
        _bench.parse_kwargs("=3")


def test_write_json_writes_only_the_json_part(tmp_path):
    result = {"a": 1, "_curves": np.zeros(3), "nested": {"_kept": 2}}
    assert _bench.write_json(None, result) is None
    path = _bench.write_json(tmp_path / "sub" / "r.json", result)
    assert load_json(path) == {"a": 1, "nested": {"_kept": 2}}
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["r.json"]


def test_median_time_is_the_median_of_the_runs():
    calls = []
    assert _bench.median_time(lambda: calls.append(1), repeats=4, warmup=2) >= 0.0
    assert len(calls) == 6
    assert _bench.median_cpu_time(lambda: None, repeats=3, warmup=0) >= 0.0


def test_save_plot_writes_and_closes(tmp_path):
    plt = _bench.pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    path = _bench.save_plot(fig, tmp_path / "f" / "x.png", dpi=50)
    assert path.stat().st_size > 1000
    assert not plt.fignum_exists(fig.number)


def test_reproduce_reads_its_steps_from_one_place_and_every_step_names_a_real_option():
    import re

    from experiments.steps import STEPS

    reproduce = (SCRIPTS / "reproduce.py").read_text()
    assert "Step(" not in reproduce and "from experiments.steps import STEPS" in reproduce
    names = [s.name for s in STEPS]
    assert len(set(names)) == len(names)
    for step in STEPS:
        script = SCRIPTS / f"{step.script}.py"
        assert script.is_file(), step
        source = script.read_text()
        for flag in (a for a in step.argv if a.startswith("--")):
            assert re.search(rf"[\"']{flag}[\"']", source), (step.name, flag)
        # every step writes its JSON and figures only into the run's folder, and a script
        # with a --json option writes none without it
        for flag, value in zip(step.argv, step.argv[1:]):
            if flag in ("--json", "--out", "--runs-dir", "--summary"):
                assert value.startswith("{out}"), (step.name, flag, value)
        assert not any(a == "results" or a.startswith("results/") for a in step.argv), step.name
        if _json_options(script):
            assert "--json" in step.argv, step.name


def test_run_experiment_writes_json_and_figures_only_where_told(tmp_path, capsys):
    import argparse
    import types
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Config:
        n: int = 1

        def __post_init__(self):
            if self.n < 1:
                raise ValueError(f"n must be >= 1, got {self.n}")

    plotted = []
    experiment = types.SimpleNamespace(
        Config=Config,
        run=lambda c: {"n": c.n, "_arrays": np.zeros(3)},
        plot=lambda result, out: plotted.append(out),
        report=lambda result: f"n = {result['n']}",
    )
    parser = argparse.ArgumentParser(prog="x")
    out = _bench.run_experiment(parser, experiment, {"n": 2}, None, None)
    assert out == {"n": 2} and plotted == [] and list(tmp_path.iterdir()) == []
    assert capsys.readouterr().out.strip() == "n = 2"
    path = tmp_path / "r.json"
    _bench.run_experiment(parser, experiment, {"n": 3}, path, tmp_path / "figs")
    assert load_json(path)["n"] == 3 and "_arrays" not in load_json(path)
    assert plotted == [tmp_path / "figs"]
    with pytest.raises(SystemExit):
        _bench.run_experiment(parser, experiment, {"n": 0}, path, None)
    assert "n must be >= 1, got 0" in capsys.readouterr().err
