"""Every Python snippet of the README runs on its own, in a fresh namespace."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_quickstart_blocks():
    assert len(python_blocks()) >= 6


@pytest.mark.parametrize("index", range(len(python_blocks())))
def test_readme_snippet_runs_on_its_own(index):
    block = python_blocks()[index]
    namespace: dict = {"__name__": f"readme_block_{index}"}
    exec(compile(block, f"README.md block {index}", "exec"), namespace)
    if "means, covs = est.predict(t)" in block:
        assert namespace["means"].shape == (200, 2)
    if "cdmp.rollout" in block:
        assert namespace["out"].position.max() < namespace["q_max"][0]


def test_readme_results_carry_every_line_of_the_summary_in_order():
    """``results/summary.md`` (``scripts/summarize_results.py``) and the README's results agree.

    Every non-empty line of the summary stands in the README, in the same order (its
    ``###`` headings as ``####``); the README may add prose between them.
    """
    summary = README.parent / "results" / "summary.md"
    readme = README.read_text().splitlines()
    position = 0
    for line in summary.read_text().splitlines():
        if not line.strip():
            continue
        if line.startswith("### "):
            line = "#" + line
        try:
            position = readme.index(line, position) + 1
        except ValueError:
            pytest.fail(f"README.md lacks (after line {position}) the summary line:\n{line}")


def test_summarize_keeps_the_readme_in_step(tmp_path):
    """A re-run replaces the old summary lines in the README, line for line, prose kept."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "summarize_results", README.parent / "scripts" / "summarize_results.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\n#### A\n\nprose\n\n| m | 1.0 |\nmore prose\n")
    assert module.sync_readme(readme, "### A\n\n| m | 1.0 |\n", "### A\n\n| m | 2.0 |\n")
    assert readme.read_text() == "# x\n\n#### A\n\nprose\n\n| m | 2.0 |\nmore prose\n"
    before = readme.read_text()
    assert not module.sync_readme(readme, "### A\n\n| m | 2.0 |\n", "### A\n| m | 3 |\n| n |\n")
    assert not module.sync_readme(readme, "### B\n\n| m | 2.0 |\n", "### B\n\n| m | 3.0 |\n")
    assert readme.read_text() == before
