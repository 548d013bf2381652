"""The main job writes only into its own run folder: a reduced run leaves every tracked
file (and ``results/``, ignored files included) as it was; ``--compare`` sets a run beside
the committed results; refreshing them is a separate, explicit command."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import refresh_results
import reproduce

ROOT = Path(__file__).resolve().parents[1]


def _git_status() -> str | None:
    """``git status`` of the checkout, with the ignored files under ``results/`` (None
    outside a git checkout)."""
    try:
        tracked = subprocess.run(
            ["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
        results = subprocess.run(
            ["git", "status", "--porcelain", "--ignored", "--", "results", "README.md"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return tracked + results


def test_a_reduced_main_job_writes_only_into_its_folder(tmp_path, capsys):
    before = _git_status()
    if before is None:
        pytest.skip("not a git checkout")
    out = tmp_path / "run"
    summary = reproduce.main(["--only", "cdmp,summary", "--out", str(out)])
    assert _git_status() == before
    assert set(summary["steps"]) == {"cdmp", "summary"}
    written = {p.name for p in out.iterdir()}
    assert {"figure_cdmp.json", "figure_cdmp_exploration.png", "summary.md"} <= written
    assert "reproduce_summary.json" in written
    assert "## DMP vs CDMP" in (out / "summary.md").read_text()
    printed = capsys.readouterr().out
    assert "perturbed DMP rollouts leaving the limits" in printed and "1.00" in printed


def test_the_default_folder_is_a_new_dated_one_under_runs():
    out = reproduce.default_out()
    assert out.parent == ROOT / "runs" and not out.exists()
    assert out.name[:4].isdigit() and out.name.count("-") >= 4


@pytest.mark.parametrize("where", ["results", "results/x", "spil/run", "docs", "."])
def test_a_folder_inside_a_tracked_tree_is_refused(where, capsys):
    with pytest.raises(SystemExit):
        reproduce.main(["--only", "cdmp", "--out", str(ROOT / where)])
    err = capsys.readouterr().err
    assert "--out:" in err and ("git tracks" in err or "the checkout itself" in err)


def test_compare_prints_each_headline_beside_the_committed_one(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    committed = json.loads((ROOT / "results" / "figure_cdmp.json").read_text())
    committed["exploration"]["dmp_violations"] *= 2
    (run / "figure_cdmp.json").write_text(json.dumps(committed))
    reproduce.main(["--compare", str(run)])
    lines = capsys.readouterr().out.splitlines()
    dmp = next(line for line in lines if line.startswith("perturbed DMP rollouts"))
    assert dmp.split()[-1] == "2.00"
    assert next(line for line in lines if line.startswith("SP-KL C_m")).split()[-3] == "missing"
    with pytest.raises(SystemExit):
        reproduce.main(["--compare", str(tmp_path / "nope")])


def test_refresh_copies_only_what_results_tracks_and_regenerates_the_readme(tmp_path):
    results, run = tmp_path / "results", tmp_path / "run"
    results.mkdir()
    run.mkdir()
    cdmp = json.loads((ROOT / "results" / "figure_cdmp.json").read_text())
    (results / "figure_cdmp.json").write_text(json.dumps(cdmp))
    cdmp["exploration"]["dmp_violations"] = 99
    (run / "figure_cdmp.json").write_text(json.dumps(cdmp))
    (run / "benchmark_rl_quick.json").write_text("{}")  # a smoke result: never copied
    readme = tmp_path / "README.md"
    readme.write_text("x\n<!-- generated: cdmp -->\n<!-- /generated -->\n")
    assert refresh_results.main([str(run), "--results", str(results), "--readme", str(readme)]) == 0
    assert json.loads((results / "figure_cdmp.json").read_text()) == cdmp
    assert sorted(p.name for p in results.iterdir()) == ["figure_cdmp.json"]
    assert "| 99 | 0 |" in readme.read_text()
    shutil.rmtree(run)
    run.mkdir()
    with pytest.raises(SystemExit):  # a folder holding none of the committed files
        refresh_results.main([str(run), "--results", str(results), "--readme", str(readme)])
