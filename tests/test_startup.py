"""Start-up: heavy modules load on first use only; scene references come from the disk cache."""

import importlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
HEAVY = ("scipy.signal", "scipy.interpolate", "numba")


def _loaded_after(code: str, env: dict | None = None) -> list[str]:
    probe = f"{code}; import sys; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    return out.stdout.split()


def test_importing_the_packages_loads_no_heavy_module():
    code = (
        "import spil.imitation, spil.imitation.data, spil.imitation.dmp, spil.envs.icub.ik,"
        " spil.imitation.manifolds, spil.envs"
    )
    assert _loaded_after(code) == []
    # the lazy re-exports still resolve (and then load what they need)
    assert _loaded_after("from spil.imitation import load_lasa, fit_reference") == []


def test_warm_process_resets_kuka_envs_without_fitting_or_numba(tmp_path, monkeypatch):
    env = {**os.environ, "SPIL_CACHE_DIR": str(tmp_path)}
    make = (
        "import gymnasium as gym, spil.envs;"
        "[gym.make(i).reset(seed=0) for i in ('spil/KukaPolishing-v0', 'spil/KukaWriting-v0')]"
    )
    _loaded_after(make, env)  # fills the cache
    names = sorted(p.name.rsplit("-", 1)[0] for p in tmp_path.glob("*.npz"))
    assert names == ["kuka-polishing-reference", "kuka-writing-reference"]
    assert _loaded_after(make, env) == []  # no spline resampling, no GMM fit, no numba

    # in this process: a miss fits and stores, a hit does not refit, and both give
    # bit-identical references (resumed runs stay bit-identical)
    from spil.envs.kuka import polishing

    monkeypatch.setenv("SPIL_CACHE_DIR", str(tmp_path / "in-process"))
    polishing._default_reference.cache_clear()
    try:
        miss = polishing._default_reference()
        polishing._default_reference.cache_clear()
        monkeypatch.setattr(polishing, "sphere_reference", lambda *a: pytest.fail("refit"))
        hit = polishing._default_reference()
    finally:
        polishing._default_reference.cache_clear()
    for field in ("inputs", "means", "covariances"):
        np.testing.assert_array_equal(getattr(hit, field), getattr(miss, field))
    assert hit.manifold == miss.manifold and hit.duration == miss.duration == 6.0


def test_benchmark_startup_helpers():
    sys.path.insert(0, str(SCRIPTS))
    try:
        bench = importlib.import_module("benchmark_startup")
    finally:
        sys.path.remove(str(SCRIPTS))
    wall, cpu = bench.run_case("sum(range(10**6))", dict(os.environ))
    assert wall > 0 and cpu > 0
    rows = bench.slowest_imports("import json", dict(os.environ), top=50)
    assert "json" in [r["module"] for r in rows]
    assert all(r["cumulative_s"] >= 0 for r in rows)
    assert [r["cumulative_s"] for r in rows] == sorted(
        (r["cumulative_s"] for r in rows), reverse=True
    )
