"""The two tick backends (:mod:`spil.envs.core.backend`) compute the same control, tick by
tick, along whole episodes at the registered defaults of every KUKA id and action type;
the one switch selects them.

Lockstep: an episode runs on the compiled backend; at every physics tick the numpy tick
function and the compiled one both start from the same reading and the same controller,
guard and servo state (saved before, restored between them), and their torques and state
updates are compared; the compiled ones drive the episode on. At every step both outcome
functions read the same state. The backends differ only in the order of floating-point
operations (the compiled solves and products are written out, the numpy ones are LAPACK's
and BLAS's), so they agree to ~1e-13 relative per tick. Free-running episodes of the two
backends are not compared here: pybullet's contact solver amplifies such rounding
differences over hundreds of ticks (to 1e-8 .. 1e-6 relative in joint velocities on the
ball), which says nothing about the backends; that each backend's free-running episodes
equal recorded ones is ``test_envs_speed_equivalence.py``.
"""

from __future__ import annotations

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core import backend as backends
from spil.envs.core.backend import PYTHON, CompiledBackend

pytest.importorskip("numba")

# every control setting the registered ids have: the thesis ids at 120 Hz (2 ticks a step),
# the varied ones at 20 Hz with a full residual of 1 m/s (12 ticks a step; the four variants
# of a surface differ in reward and observation only)
# (id, action type, scenario): each id and action type once; a held box-edge action drives
# the writing arm onto its joint-limit barrier (the guard's brake is compared too)
EPISODES = (
    ("spil/KukaWriting-v0", "cartesian_residual", "random"),
    ("spil/KukaWriting-v0", "joint_tanh", "held"),
    ("spil/KukaPolishing-v0", "cartesian_residual", "held"),
    ("spil/KukaPolishing-v0", "joint_tanh", "random"),
    ("spil/KukaWritingVaried-v0", "cartesian_residual", "held"),
    ("spil/KukaWritingVaried-v0", "joint_tanh", "random"),
    ("spil/KukaPolishingVaried-v0", "cartesian_residual", "random"),
    ("spil/KukaPolishingVaried-v0", "joint_tanh", "held"),
    # the families: a via-point the prior does not know; a surface that moves during the
    # episode (the ticks and the measurement are bound again after every move) and pushes
    ("spil/KukaWritingViaPointDense-v0", "cartesian_residual", "random"),
    ("spil/KukaPolishingDisturbedDense-v0", "joint_tanh", "random"),
)
RTOL = 1e-12  # relative to the largest entry of the compared vector (or 1)


def _close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    scale = max(1.0, float(np.abs(want).max()))
    np.testing.assert_allclose(got, want, rtol=0, atol=RTOL * scale, err_msg=what)


class _Lockstep:
    """Both backends' tick functions of one env's action type, compared at every tick."""

    def __init__(self, env: gym.Env) -> None:
        u = env.unwrapped
        self.action = am = u.action_map
        self.robot = u.robot
        self.compiled = CompiledBackend()
        self.states = [self.robot.guard.state, am.constants]
        if am.name == "cartesian_residual":
            self.states.append(am.controller.state)
        else:
            self.states += [am.q_target, am.dq_ff]
        self.ticks = 0
        self.braked = 0

    def bind(self):
        """Replace the action's tick functions (call after each reset)."""
        am = self.action
        if am.name == "cartesian_residual":
            py, c = PYTHON.passive_ds(am), self.compiled.passive_ds(am)
            am._ticks = lambda seg, a, w: self._both(py, c, seg, a, w)
        else:
            (py_first, py_tick), (c_first, c_tick) = PYTHON.servo(am), self.compiled.servo(am)
            am._ticks = (
                lambda seg, a: self._both(py_first, c_first, seg, a),
                lambda: self._both(py_tick, c_tick),
            )

    def _both(self, numpy_tick, compiled_tick, *args) -> None:
        before = [s.copy() for s in self.states]
        numpy_tick(*args)
        numpy_after = [s.copy() for s in self.states]
        for s, b in zip(self.states, before, strict=True):
            s[:] = b
        compiled_tick(*args)
        guard = self.robot.guard
        n = guard.n
        # torque, then the guard's flags, prediction and disturbance estimate
        _close(guard.torque, numpy_after[0][3 + 3 * n :], "torque")
        np.testing.assert_array_equal(guard.state[:3], numpy_after[0][:3], "guard flags")
        _close(guard.state[3 : 3 + 2 * n], numpy_after[0][3 : 3 + 2 * n], "guard state")
        for got, want in zip(self.states[2:], numpy_after[2:], strict=True):
            _close(got, want, "controller state")
        self.ticks += 1
        self.braked += bool(guard.state[1])


@pytest.mark.parametrize(("env_id", "action_type", "scenario"), EPISODES)
def test_the_backends_agree_at_every_tick_of_an_episode(env_id, action_type, scenario):
    env = gym.make(env_id, action_type=action_type, backend="compiled")
    u = env.unwrapped
    lock = _Lockstep(env)
    rng = np.random.default_rng(11)
    shape = env.action_space.shape
    held = np.where(np.arange(shape[0]) % 2 == 0, 1.0, -1.0)
    compiled = CompiledBackend()
    moved = []
    surface_moved = u.surface_moved

    def rebind() -> None:  # a task moved its surface: the ticks are bound again
        surface_moved()
        lock.bind()
        moved.append(u.k)

    u.surface_moved = rebind
    try:
        env.reset(seed=3)
        lock.bind()
        truncated = False
        while not truncated:
            a = rng.uniform(-1, 1, shape) if scenario == "random" else held
            _, _, _, truncated, _ = env.step(a)
            py, c = PYTHON.outcome(u)(u.k), compiled.outcome(u)(u.k)
            for i, name in enumerate(py._fields[:-1]):
                _close(np.asarray(c[i], float), np.asarray(py[i], float), name)
            # float32: one float32 rounding step at most
            np.testing.assert_allclose(c.observation, py.observation, rtol=2e-7, atol=1e-9)
        assert lock.ticks == u.n_steps * u.n_substeps
        assert bool(moved) == ("Disturbed" in env_id)
    finally:
        env.close()
    if scenario == "held" and env_id == "spil/KukaWriting-v0":
        assert lock.braked > 0  # the held box edge reaches the guard's brake


# ------------------------------------------------------------------- the switch
def test_auto_follows_the_one_switch(monkeypatch):
    assert backends.resolve("python") == "python"
    assert backends.resolve("compiled") == "compiled"
    assert backends.resolve() == ("compiled" if backends.NUMBA_ALLOWED else "python")
    monkeypatch.setattr(backends, "NUMBA_ALLOWED", False)
    assert backends.resolve() == "python"
    env = gym.make("spil/KukaWriting-v0", duration=0.05)
    try:
        assert env.unwrapped.backend.name == "python"
    finally:
        env.close()
    monkeypatch.setattr(backends, "numba_installed", lambda: False)
    with pytest.raises(ImportError, match="numba"):
        gym.make("spil/KukaWriting-v0", backend="compiled")


@pytest.mark.parametrize("bad", ["numba", "", None, 1])
def test_a_bad_backend_names_the_option(bad):
    with pytest.raises(ValueError, match="backend must be one of"):
        gym.make("spil/KukaPolishing-v0", backend=bad)


def test_spil_disable_numba_turns_every_compiled_path_off():
    code = (
        "import gymnasium as gym, spil.envs\n"
        "from spil.envs.icub.task import _use_compiled\n"
        "env = gym.make('spil/KukaWriting-v0', duration=0.05)\n"
        "print(env.unwrapped.backend.name, _use_compiled(None))\n"
    )
    env = {**os.environ, "SPIL_DISABLE_NUMBA": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["python", "False"]


def test_the_backends_run_the_same_episode_to_rounding():
    """Free-running, a short episode (before contact chaos amplifies rounding)."""
    runs = []
    for name in ("python", "compiled"):
        env = gym.make("spil/KukaWriting-v0", backend=name, duration=0.2)
        try:
            assert env.unwrapped.backend.name == name
            obs, _ = env.reset(seed=0)
            rng = np.random.default_rng(2)
            out = [obs]
            for _ in range(24):
                out.append(env.step(rng.uniform(-1, 1, 3))[0])
            runs.append(np.array(out))
        finally:
            env.close()
    np.testing.assert_allclose(runs[1], runs[0], rtol=1e-6, atol=1e-9)
