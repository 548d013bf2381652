"""Packaging of the comparison peers: pycma comes with the extras of the README's commands."""

import re
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")

ROOT = Path(__file__).resolve().parents[1]


def _name(requirement: str) -> str:
    return re.split(r"[<>=!~\[;\s]", requirement, maxsplit=1)[0].lower()


def _readme_commands() -> list[str]:
    block = re.search(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_readme_opens_with_the_main_job_and_the_test_command():
    commands = _readme_commands()
    assert len(commands) == 2
    assert commands[0].endswith("python scripts/reproduce.py")
    assert commands[1].endswith("python -m pytest -q")


def test_ci_runs_the_readme_test_command_verbatim():
    ci_lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert _readme_commands()[1] in ci_lines


def test_cma_is_in_the_extras_of_both_commands_not_a_runtime_dependency():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "cma" not in {_name(r) for r in project["dependencies"]}
    extras = project["optional-dependencies"]
    for command in _readme_commands():
        extra = re.search(r'pip install (?:-c \S+ )?-e "\.\[(\w+)\]"', command).group(1)
        assert "cma" in {_name(r) for r in extras[extra]}, extra
