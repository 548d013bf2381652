import os

# One BLAS thread in tests: the machine has 2 cores and pytest may run beside other work.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# Fitted scene references are cached on disk (spil.imitation.disk_cache): the tests use a
# fresh directory per session, never the user's cache (and never a stale entry).
_SESSION_CACHE = None
if "SPIL_CACHE_DIR" not in os.environ:
    import tempfile

    _SESSION_CACHE = os.environ["SPIL_CACHE_DIR"] = tempfile.mkdtemp(prefix="spil-test-cache-")


def pytest_sessionfinish(session, exitstatus):
    if _SESSION_CACHE is not None:
        import shutil

        shutil.rmtree(_SESSION_CACHE, ignore_errors=True)
