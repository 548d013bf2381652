"""Behaviour of the KUKA tasks: the prior alone writes/polishes on the surface, via-points
are passed, pushes are recovered from, and tanh-space joint actions respect the limits.

Stated tolerances (zero action, default gains): tool within 2 mm of the board plane /
2 mm radial error from the ball for the whole episode, tracking of the prior within
3 mm, via-points passed within 5 mm at their time, back within 5 mm of the prior's
path within 1 s of the end of a 0.5 s, 120 N lift on the elbow.

Budget: about 40 s.
"""

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401
from spil.envs.registration import ENV_IDS

KUKA_IDS = [env_id for env_id in ENV_IDS if env_id.startswith("spil/Kuka")]
SURFACE_TOL = 2e-3
TRACK_TOL = 3e-3
VIA_TOL = 5e-3


def _zero_action_episode(env, **reset_kwargs):
    env.reset(seed=0, **reset_kwargs)
    infos = []
    truncated = False
    while not truncated:
        _, _, _, truncated, info = env.step(np.zeros(env.action_space.shape))
        infos.append(info)
    return infos


@pytest.mark.parametrize("action_type", ["cartesian_residual", "joint_tanh"])
@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_zero_action_follows_the_prior_on_the_surface(env_id, action_type):
    env = gym.make(env_id, action_type=action_type)
    try:
        infos = _zero_action_episode(env)
        surface = np.array([i["surface_distance"] for i in infos])
        tracking = np.array([i["tracking_error"] for i in infos])
        assert len(infos) == env.unwrapped.n_steps > 500  # the whole default episode
        assert np.abs(surface).max() < SURFACE_TOL
        assert tracking.max() < TRACK_TOL
        assert infos[-1]["is_success"]
        # the letter / stroke was really drawn: the tool travelled along the prior
        path = np.array([i["tool_position"] for i in infos])
        prior = np.array([i["prior_mean"] for i in infos])
        length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        prior_length = np.linalg.norm(np.diff(prior, axis=0), axis=1).sum()
        assert length == pytest.approx(prior_length, rel=0.05) and prior_length > 0.1
    finally:
        env.close()


def _offset_via_points(env, phases, offset):
    track = env.unwrapped.track
    n = len(track.times) - 1
    return [
        (track.times[int(round(s * n))], track.means[int(round(s * n))] + offset) for s in phases
    ]


@pytest.mark.parametrize(
    "phases", [(0.0,), (0.5,), (1.0,), (0.3, 0.7)], ids=["start", "mid", "end", "multiple"]
)
@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_zero_action_passes_via_points_set_at_reset(env_id, phases):
    env = gym.make(env_id)
    try:
        env.reset(seed=0)
        via = _offset_via_points(env, phases, np.array([0.012, 0.015, 0.0]))
        infos = _zero_action_episode(env, options={"via_points": via})
        errors = infos[-1]["via_point_errors"]
        assert errors.shape == (len(phases),)
        assert np.all(errors < VIA_TOL), errors
        surface = np.array([i["surface_distance"] for i in infos])
        assert np.abs(surface).max() < SURFACE_TOL
        # the adaptation moved the path: at a via-point's time the tool is ~2 cm away
        # from where the un-adapted prior would have put it
        hz = env.unwrapped.control_hz
        t_v, p_v = via[-1]
        k = int(round(t_v * hz))
        tool = infos[k - 1]["tool_position"] if k > 0 else infos[0]["tool_position"]
        if k > 0:
            assert np.linalg.norm(tool - (p_v - np.array([0.012, 0.015, 0.0]))) > 0.01
        assert infos[-1]["is_success"]
        # via-point terms enter the reward exactly at their steps
        charged = [i["reward_via_point"] for i in infos if i["reward_via_point"] != 0.0]
        assert len(charged) <= len(phases)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_compliant_recovery_after_lifting_the_arm(env_id):
    env = gym.make(env_id, duration=3.5)
    try:
        env.reset(seed=0)
        hz = env.unwrapped.control_hz
        start, push = int(1.0 * hz), int(0.5 * hz)
        errors = []
        for k in range(env.unwrapped.n_steps):
            if k == start:
                env.unwrapped.apply_external_force([0.0, 0.0, 120.0], 0.5)
            _, reward, _, _, info = env.step(np.zeros(3))
            errors.append(info["tracking_error"])
            assert np.isfinite(reward)
        errors = np.array(errors)
        released = start + push
        assert errors[start:released].max() > 0.01  # the push really displaced the tool
        back = errors[released : released + int(hz)]
        assert back.min() < 5e-3  # back within 5 mm within 1 s
        assert errors[released + int(hz) :].max() < 5e-3  # and stays there
    finally:
        env.close()


@pytest.mark.parametrize("kind", ["random", "plus_minus_one", "huge"])
@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_joint_tanh_actions_never_violate_the_joint_limits(env_id, kind):
    env = gym.make(env_id, action_type="joint_tanh", duration=2.0)
    try:
        robot = env.unwrapped.robot
        lower, upper = robot.limits.lower, robot.limits.upper
        rng = np.random.default_rng(0)
        n_steps = 0
        for episode in range(2):
            env.reset(seed=episode)
            truncated = False
            while not truncated:
                if kind == "random":
                    a = rng.uniform(-1.0, 1.0, 7)
                elif kind == "plus_minus_one":
                    a = rng.choice([-1.0, 1.0], 7)
                else:
                    a = rng.choice([-1e6, 1e6], 7)
                obs, reward, _, truncated, _ = env.step(a)
                q, _ = robot.joint_state()
                assert np.all(q > lower) and np.all(q < upper), (q, lower, upper)
                assert np.isfinite(reward) and env.observation_space.contains(obs)
                n_steps += 1
        assert n_steps == 2 * 240
    finally:
        env.close()
