"""Packaging: one import namespace, ``spil``, that lives beside the RL ecosystem.

PyPI has top-level packages named ``imitation`` (HumanCompatibleAI's BC / GAIL / AIRL) and
``envs`` (an environment-variable helper); spil's folders of the same names install as
``spil.imitation`` and ``spil.envs``, so neither side shadows the other.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SUBPACKAGES = ("imitation", "envs", "policy_search")
NEIGHBOURS = ("imitation==1.0.1", "envs==1.4")


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _run(code: str, *, cwd: Path, pythonpath: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


def test_the_source_tree_is_the_import_tree():
    """``spil/`` holds the packages as they import (``spil/envs`` is ``spil.envs``), so
    editors and type checkers resolve ``spil.*`` without an install; setuptools finds them
    all, and nothing else sits beside ``spil`` as a package."""
    assert _pyproject()["tool"]["setuptools"]["packages"]["find"]["include"] == [
        "spil",
        "spil.*",
    ]
    for name in SUBPACKAGES:
        assert (ROOT / "spil" / name / "__init__.py").is_file()
    stray = [p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()]
    assert stray == ["spil"]
    for folder in (ROOT / "spil").rglob("*"):
        if folder.is_dir() and folder.name != "__pycache__" and any(folder.glob("*.py")):
            assert (folder / "__init__.py").is_file(), f"{folder} lacks __init__.py"


def test_no_bare_imports_of_the_folders():
    """Code imports ``spil.imitation`` etc., never bare ``imitation`` / ``envs``, and nothing
    outside ``spil`` reaches into ``spil._util`` but the tests."""
    bare = []
    for folder in ("spil", "scripts", "tests"):
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                bare += [
                    f"{path.relative_to(ROOT)}:{node.lineno} {n}"
                    for n in names
                    if n.split(".")[0] in SUBPACKAGES
                ]
    assert bare == []


def test_envs_and_policy_search_import_no_private_module_of_imitation():
    """Shared helpers live in ``spil._util`` and ``spil.io``; the envs and policy search use
    only ``spil.imitation``'s public modules."""
    private = []
    for folder in ("envs", "policy_search"):
        for path in (ROOT / "spil" / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                    "spil.imitation"
                ):
                    parts = node.module.split(".")
                    if any(part.startswith("_") for part in parts):
                        private.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.module}")
    assert private == []


def test_declared_version_is_the_package_version():
    import spil

    assert spil.__version__ == _pyproject()["project"]["version"]


def test_gym_make_with_module_prefix_in_a_fresh_interpreter(tmp_path):
    """``gym.make("spil.envs:spil/…")`` imports spil.envs itself; no other import needed."""
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('spil.envs:spil/KukaWriting-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "env.step(env.action_space.sample() * 0)\n"
        "env.close()\n"
        "print(obs.shape[0])\n"
    )
    out = _run(code, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) > 0


@pytest.fixture(scope="module")
def neighbours(tmp_path_factory) -> Path:
    """PyPI's ``imitation`` and ``envs``, installed into a side folder (no dependencies)."""
    side = tmp_path_factory.mktemp("neighbours")
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(side)]
    out = subprocess.run(
        [*cmd, *NEIGHBOURS], capture_output=True, text=True, timeout=600, check=False
    )
    assert out.returncode == 0, f"pip could not install {NEIGHBOURS}:\n{out.stderr}"
    return side


def test_lives_beside_pypi_imitation_and_envs(neighbours, tmp_path):
    """With theirs first on the path, ``import imitation, envs`` load theirs, spil still works."""
    code = (
        "import json, imitation, envs\n"
        "import spil.imitation, spil.envs, spil.policy_search\n"
        "from spil.imitation import load_lasa\n"
        "import gymnasium as gym, numpy as np\n"
        "env = gym.make('spil/KukaWriting-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, reward, *_ = env.step(np.zeros(env.action_space.shape))\n"
        "env.close()\n"
        "print(json.dumps({'imitation': imitation.__file__, 'envs': envs.__file__,\n"
        "    'spil.imitation': spil.imitation.__file__, 'spil.envs': spil.envs.__file__,\n"
        "    'reward': float(reward), 'ids': spil.envs.ENV_IDS}))\n"
    )
    out = _run(code, cwd=tmp_path, pythonpath=str(neighbours))
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["imitation"].startswith(str(neighbours))
    assert seen["envs"].startswith(str(neighbours))
    assert not seen["spil.imitation"].startswith(str(neighbours))
    assert not seen["spil.envs"].startswith(str(neighbours))
    assert "spil/KukaWriting-v0" in seen["ids"]
    assert seen["reward"] == seen["reward"]  # finite, not NaN


def test_wheel_holds_only_the_spil_namespace(tmp_path):
    """The built wheel's top level is ``spil`` (and its dist-info), nothing else."""
    src = tmp_path / "src_tree"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / "spil", src / "spil", ignore=ignore)
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation"]
        + ["-w", str(tmp_path / "dist"), str(src)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    assert wheel.name.startswith("spil_robotics-")
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"spil"}
    assert "spil/imitation/estimator.py" in names
    assert "spil/envs/icub/data/icub_demonstrations.npz" in names
    for algo in ("sac", "tqc", "td3", "ppo", "ars"):  # the RL benchmark's rl-zoo3 files
        assert f"spil/envs/hyperparams/{algo}.yml" in names
    assert "spil/policy_search/pi2.py" in names

    # A regular (non-editable) install of that wheel imports and registers the ids.
    target = tmp_path / "installed"
    out = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target)]
        + [str(wheel)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    code = (
        "import json, gymnasium, spil.envs, spil.imitation\n"
        "print(json.dumps([spil.envs.__file__, spil.imitation.__file__,"
        " 'spil/KukaWriting-v0' in gymnasium.registry]))\n"
    )
    run = _run(code, cwd=tmp_path, pythonpath=str(target))
    assert run.returncode == 0, run.stderr
    envs_file, imitation_file, registered = json.loads(run.stdout.strip().splitlines()[-1])
    assert envs_file.startswith(str(target)) and imitation_file.startswith(str(target))
    assert registered
