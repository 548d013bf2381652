"""Sweep workers run one BLAS thread each, whatever the parent process has loaded."""

from __future__ import annotations

from spil.policy_search.sweep import worker_pool


def _blas_threads() -> list[int]:
    import numpy as np
    from threadpoolctl import threadpool_info

    np.ones((4, 4)) @ np.ones((4, 4))  # make sure the BLAS library is loaded
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_process_workers_report_one_blas_thread(monkeypatch):
    # The parent asks for two: the worker's limit must not depend on inherited variables.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "2")
    with worker_pool(1) as pool:
        threads = pool.submit(_blas_threads).result(timeout=120)
    assert threads, "no BLAS library reported by threadpoolctl"
    assert threads == [1] * len(threads)
