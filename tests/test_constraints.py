"""``constraints.txt`` and ``pyproject.toml`` agree: every declared dependency (of the package
and of every extra) is pinned, every pin lies in its declared range, and the README's two
commands and ``.ci/run`` install through the file."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
CONSTRAINTS = ROOT / "constraints.txt"
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9.!+_-]+)$")


def pins(text: str) -> dict[str, Version]:
    out: dict[str, Version] = {}
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        match = PIN.match(line)
        assert match, f"constraints.txt:{number}: not a 'name==version' pin: {line!r}"
        name = canonicalize_name(match[1])
        assert name not in out, f"constraints.txt:{number}: {name} is pinned twice"
        out[name] = Version(match[2])
    return out


def declared() -> list[tuple[str, Requirement]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    groups = {"dependencies": project["dependencies"], **project["optional-dependencies"]}
    return [(group, Requirement(text)) for group, reqs in groups.items() for text in reqs]


def disagreements(pinned: dict[str, Version], requirements) -> list[str]:
    problems = []
    for group, req in requirements:
        if req.marker is not None and not req.marker.evaluate({"extra": group}):
            continue
        name = canonicalize_name(req.name)
        if name not in pinned:
            problems.append(f"{req} ({group}) has no pin in constraints.txt")
        elif not req.specifier.contains(pinned[name], prereleases=True):
            problems.append(f"{name}=={pinned[name]} lies outside {req} ({group})")
    return problems


def test_every_declared_dependency_is_pinned_inside_its_range():
    assert disagreements(pins(CONSTRAINTS.read_text()), declared()) == []


def test_the_check_catches_a_missing_pin_and_a_pin_outside_the_range():
    reqs = [("test", Requirement("ray[tune]>=2.52")), ("dependencies", Requirement("numpy>=2"))]
    assert disagreements({"ray": Version("2.61.0"), "numpy": Version("2.4.6")}, reqs) == []
    assert disagreements({"ray": Version("2.61.0")}, reqs) == [
        "numpy>=2 (dependencies) has no pin in constraints.txt"
    ]
    assert disagreements({"ray": Version("2.9.3"), "numpy": Version("2.4.6")}, reqs) == [
        "ray==2.9.3 lies outside ray[tune]>=2.52 (test)"
    ]
    with pytest.raises(AssertionError, match="pinned twice"):
        pins("numpy==2.4.6\nNumPy==2.4.5\n")
    with pytest.raises(AssertionError, match="not a 'name==version' pin"):
        pins("numpy>=2\n")


def test_torch_is_pinned_to_the_build_ci_installs_first():
    assert pins(CONSTRAINTS.read_text())["torch"] == Version("2.13.0")


def test_both_readme_commands_and_ci_install_through_the_constraints():
    readme = (ROOT / "README.md").read_text()
    commands = re.search(r"```bash\n(.*?)```", readme, flags=re.S)[1].strip().splitlines()
    assert len(commands) == 2
    for command in commands:
        installs = re.findall(r"pip install ([^&]*)", command)
        assert installs and all("-c constraints.txt" in i for i in installs), command
    assert commands[1] in (ROOT / ".ci" / "run").read_text()
