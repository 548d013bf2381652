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
