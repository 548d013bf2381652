"""The observation's prior block, precomputed per episode, equals the per-step definition
(module docstring of :mod:`spil.envs.core.env`) at every step, with and without via-points;
info's tracking error and joint-limit margin are their numpy definitions; a non-finite
state is an error, a finite one whose float sum overflows is clipped."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)

SHORT = 0.5  # s, 60 steps


def _reference_prior_block(u, k: int) -> np.ndarray:
    """The prior entries at step ``k`` as defined: mean, Cholesky lower triangle, then the
    first via-point (in the given order) whose step is at or after ``k``."""
    tr = u.track
    rows, cols = np.tril_indices(3)
    nxt = next((i for i, s in enumerate(u.episode.via_steps) if s >= k), None)
    if nxt is None:
        via = np.zeros(5)
    else:
        v = u.via_points[nxt]
        togo = (v.time - tr.times[k]) / tr.times[-1]
        via = np.concatenate([v.position, [max(togo, 0.0), 1.0]])
    return np.concatenate([tr.means[k], tr.cholesky[k][rows, cols], via])


@pytest.mark.parametrize(
    "via_points",
    [
        None,
        # out of time order, one at t = 0 and one at the end: "next" is in the given order
        [(0.4, [0.55, 0.02, 0.2]), (0.0, [0.5, 0.0, 0.2]), (0.5, [0.56, 0.0, 0.2])],
        [(0.2, [0.53, -0.01, 0.2])],
    ],
)
def test_prior_block_is_the_per_step_definition(via_points):
    env = gym.make("spil/KukaWriting-v0", duration=SHORT)
    try:
        u = env.unwrapped
        obs, _ = env.reset(seed=0, options={"via_points": via_points} if via_points else None)
        n = u.robot.n_joints
        block = u.task.observation_entries(u.episode)
        np.testing.assert_array_equal(block, u.prior_observations)
        assert block.shape == (u.n_steps + 1, 14)
        for k in range(u.n_steps + 1):
            np.testing.assert_array_equal(block[k], _reference_prior_block(u, k))
        low, high = env.observation_space.low, env.observation_space.high
        rng = np.random.default_rng(0)
        for k in range(1, 6):
            obs, _, _, _, info = env.step(rng.uniform(-1, 1, 3))
            x, q = u._x, u.robot.joint_state()[0]
            ref = np.linalg.norm(x - u.track.means[k])
            assert info["tracking_error"] == pytest.approx(ref, rel=1e-15, abs=1e-18)
            assert info["joint_limit_margin"] == u.robot.limit_margins(q).min()
            want = np.clip(_reference_prior_block(u, k).astype(np.float32), low[-14:], high[-14:])
            np.testing.assert_array_equal(obs[2 * n + 4 :], want)
            assert obs[2 * n + 3] == np.float32(k / u.n_steps)
    finally:
        env.close()


@pytest.mark.parametrize("backend", ["python", "compiled"])
def test_a_non_finite_state_is_an_error_and_a_huge_observation_is_clipped(backend):
    from spil.envs.core.backend import clipped_observation, select_backend

    env = gym.make("spil/KukaPolishing-v0", duration=SHORT, backend=backend)
    try:
        u = env.unwrapped
        env.reset(seed=0)
        env.step(np.zeros(3))
        outcome = select_backend(backend).outcome(u)
        robot = u.robot
        robot.read_pose()
        q = robot.reading.q.copy()
        robot.read_pose = lambda: None  # the outcome reads this state
        robot.reading.q[3] = np.nan
        with pytest.raises(FloatingPointError, match="non-finite joint state"):
            outcome(1)
        robot.reading.q[:] = q
        robot.reading.position[0] = np.inf  # the tool point, hence the observation
        with pytest.raises(FloatingPointError, match="observation is not finite"):
            outcome(1)
    finally:
        env.close()
    low, high = u.observation_low, u.observation_high
    obs = np.zeros(low.shape[0])
    obs[3] = np.nan
    with pytest.raises(FloatingPointError, match="not finite"):
        clipped_observation(obs, low, high)
    obs[:7] = 1e308  # finite: its sum overflows, clipped into bounds
    obs[3] = 1e308
    with pytest.warns(RuntimeWarning, match="overflow"):  # numpy's cast to float32
        out = clipped_observation(obs, low, high)
    np.testing.assert_array_equal(out[:7], high[:7])
    assert out.dtype == np.float32
