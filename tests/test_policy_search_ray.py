"""The same sweep on a local Ray runtime (``ray.init(num_cpus=2)``); skipped without ray.

Slow-ish: starting Ray takes ~10-20 s on the 2-core machine."""

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from spil.policy_search.problems import ToyProblem  # noqa: E402
from spil.policy_search.sweep import Job, run_sweep  # noqa: E402


def test_ray_sweep_matches_serial(tmp_path):
    problem = ToyProblem(T=40)
    jobs = [
        Job(m, s, 20, problem, str(tmp_path / "ray")) for m in ("pi2_best", "cma") for s in (0, 1)
    ]
    serial_jobs = [
        Job(j.method, j.seed, j.n_rollouts, problem, str(tmp_path / "serial")) for j in jobs
    ]
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": {"OPENBLAS_NUM_THREADS": "1"}},
    )
    try:
        remote = run_sweep(jobs, backend="ray", progress=False)
    finally:
        ray.shutdown()
    local = run_sweep(serial_jobs, backend="serial", progress=False)
    for a, b in zip(remote, local):
        assert "error" not in a
        np.testing.assert_array_equal(a["cost"], b["cost"])
    assert (tmp_path / "ray" / problem.name / "cma" / "seed_1" / "curve.json").exists()
