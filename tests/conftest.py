import contextlib
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"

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


@pytest.fixture(scope="module")
def envs():
    """``envs(env_id, **kwargs)``: the unwrapped env of ``gym.make(env_id, **kwargs)``, made
    once per test module (and closed after it)."""
    import gymnasium as gym

    import spil.envs  # noqa: F401  (registers the ids)

    made = {}
    yield lambda env_id, **kw: made.setdefault(
        (env_id, tuple(sorted(kw.items()))), gym.make(env_id, **kw).unwrapped
    )
    for env in made.values():
        env.close()


_HOLD_LOCK = (
    "import sys, time; from spil.policy_search._files import DirectoryLock; "
    "DirectoryLock(sys.argv[1]).__enter__(); print('held', flush=True); time.sleep(120)"
)


@pytest.fixture
def held_elsewhere():
    """``held_elsewhere(directory)``: a block during which another process holds its lock."""

    @contextlib.contextmanager
    def hold(directory):
        proc = subprocess.Popen(
            [sys.executable, "-c", _HOLD_LOCK, str(directory)], stdout=subprocess.PIPE, text=True
        )
        try:
            assert proc.stdout.readline().strip() == "held"
            yield proc.pid
        finally:
            proc.kill()
            proc.wait()

    return hold


@pytest.fixture(scope="module")
def import_script():
    """``import_script(name)``: the module ``scripts/NAME.py``, imported with ``scripts/`` on
    ``sys.path`` (as the scripts run) for the test module's duration."""
    sys.path.insert(0, str(SCRIPTS))
    try:
        yield importlib.import_module
    finally:
        sys.path.remove(str(SCRIPTS))


@pytest.fixture
def crash_on_call():
    """``crash_on_call(fn, n, exc)``: ``fn`` wrapped to raise ``exc`` on its ``n``-th call (a
    process killed in the middle of a run), and to pass every other call through."""

    def wrap(fn, n, exc):
        calls = 0

        def crashing(*args, **kwargs):
            nonlocal calls
            calls += 1
            if calls == n:
                raise exc
            return fn(*args, **kwargs)

        return crashing

    return wrap


@pytest.fixture(scope="session")
def env_checkers():
    """``check(env_id, render_mode=None, **kwargs)``: ``gym.make`` the id and run
    Gymnasium's and SB3's env checkers on it with every warning an error (no allow-list);
    the env is closed afterwards and returned (for further checks on its spec)."""
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    def check(env_id, render_mode=None, **kwargs):
        env = gym.make(env_id, render_mode=render_mode, **kwargs)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                check_env(env.unwrapped, skip_render_check=render_mode is None)
                sb3_check_env(env.unwrapped, warn=True)
        finally:
            env.close()
        return env

    return check
