"""The README: at most 150 lines, the two commands first, every Python snippet runs on its
own, and its generated tables match the committed results."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_LINES = 150


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def _tables():
    import build_docs_tables  # scripts/ is on the path (pyproject: pythonpath)

    return build_docs_tables


def test_readme_is_short_and_starts_with_the_two_commands():
    lines = README.read_text().splitlines()
    assert len(lines) <= MAX_LINES, f"README.md has {len(lines)} lines (at most {MAX_LINES})"
    first_block = next(i for i, line in enumerate(lines) if line.startswith("```"))
    assert lines[first_block] == "```bash" and first_block <= 2
    assert all(line.startswith("pip install -c constraints.txt") for line in lines[3:5])


def test_readme_and_getting_started_give_the_same_two_commands():
    def commands(path: Path) -> str:
        return re.search(r"```bash\n(.*?)```", path.read_text(), flags=re.S)[1]

    assert commands(README) == commands(ROOT / "docs" / "getting-started.md")


def test_readme_has_an_example():
    assert python_blocks(README.read_text())


@pytest.mark.parametrize("index", range(len(python_blocks(README.read_text()))))
def test_readme_snippet_runs_on_its_own(index):
    block = python_blocks(README.read_text())[index]
    namespace: dict = {"__name__": f"readme_block_{index}"}
    exec(compile(block, f"README.md block {index}", "exec"), namespace)
    if "means, covs = est.predict(t)" in block:
        assert namespace["means"].shape == (200, 2)
        assert namespace["via_mean"][0] == pytest.approx([-30.0, 20.0], abs=1e-6)


def test_readme_tables_are_generated_from_the_committed_results():
    """``python scripts/build_docs_tables.py --readme`` would change nothing."""
    tables = _tables()
    text = README.read_text()
    assert "<!-- generated: headline -->" in text
    assert tables.fill_readme(text, tables.Results(ROOT / "results")) == text, (
        "README.md's generated tables are out of date: python scripts/build_docs_tables.py --readme"
    )


def test_regenerating_replaces_only_the_generated_blocks(tmp_path):
    tables = _tables()
    (tmp_path / "figure_cdmp.json").write_text(
        '{"exploration": {"n_rollouts": 1000, "dmp_violations": 7, "cdmp_violations": 0},'
        ' "goal_adaptation": {"limit_deg": 35, "dmp_max_deg": 40.0, "cdmp_max_deg": 34.0},'
        ' "steep_change": {"limit_deg": 55, "dmp_max_deg": 60.0, "cdmp_max_deg": 54.0}}'
    )
    text = "# x\n\nprose 1.0\n<!-- generated: cdmp -->\nstale\n<!-- /generated -->\nend\n"
    out = tables.fill_readme(text, tables.Results(tmp_path))
    assert out.startswith("# x\n\nprose 1.0\n<!-- generated: cdmp -->\n| experiment | DMP |")
    assert "| 7 | 0 |" in out and "stale" not in out and out.endswith("<!-- /generated -->\nend\n")
    with pytest.raises(tables.ResultsError, match="not a generated table"):
        tables.fill_readme(
            "<!-- generated: nope -->\n<!-- /generated -->", tables.Results(tmp_path)
        )
