"""The surface pose and hidden surface families: both env checkers at the defaults of every
id, pose draws from np_random, copies, clear errors, the moved and rotated geometry, the
references, and the committed references meeting the issue's targets per level.

Budget: about 60 s (the checkers build each of the 12 ids once).
"""

import copy
import json
import math
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.goal import normalised_error
from spil.envs.families import LEVELS, family_entries, reference_action
from spil.envs.kuka.families.hidden import SENSOR_NOISE
from spil.envs.kuka.families.pose import (
    POLISHING_LEVELS,
    WRITING_LEVELS,
    SurfacePose,
    polishing_spec,
    writing_spec,
)
from spil.envs.kuka.families.rows import IDS

RESULTS = Path(__file__).resolve().parents[1] / "results"
FAMILIES = ("pose/writing", "pose/polishing", "hidden/writing", "hidden/polishing")
POSE = ["spil/KukaWritingPoseDense-v0", "spil/KukaPolishingPoseDense-v0"]
COPIED = ["spil/KukaWritingHiddenDense-v0", "spil/KukaPolishingPoseGoalDense-v0"]
DENSE = [f"spil/Kuka{t}{f}Dense-v0" for f in ("Pose", "Hidden") for t in ("Writing", "Polishing")]


def _levels(env_id):
    return WRITING_LEVELS if "Writing" in env_id else POLISHING_LEVELS


def _spec(env_id):
    return writing_spec() if "Writing" in env_id else polishing_spec()


@pytest.mark.parametrize("env_id", IDS)
def test_checkers_pass_at_the_defaults(env_id, env_checkers):
    env = env_checkers(env_id)
    assert env.spec.max_episode_steps == env.unwrapped.n_steps


def test_every_dense_id_has_an_entry_per_level():
    entries = {(e.env_id, e.level): e for e in family_entries() if e.family in FAMILIES}
    assert set(entries) == {(i, level) for i in DENSE for level in LEVELS}
    for (_, level), entry in entries.items():
        assert entry.kwargs == {"difficulty": level}


@pytest.mark.parametrize("env_id", DENSE)
@pytest.mark.parametrize("level", ["easy", "hard"])
def test_reset_draws_the_pose_from_np_random(env_id, level, envs):
    env = envs(env_id, difficulty=level)
    env.reset(seed=7)
    first = env.task.pose.params.copy()
    rng, _ = seeding.np_random(7)
    np.testing.assert_array_equal(first, _levels(env_id)[level].sample(rng, _spec(env_id).normal))
    env.reset(seed=8)
    assert not np.array_equal(env.task.pose.params, first)
    env.reset(seed=7)
    np.testing.assert_array_equal(env.task.pose.params, first)


@pytest.mark.parametrize("env_id", POSE)
def test_the_draws_lie_in_the_level(env_id):
    """Angles and offsets of 500 draws inside each level's ranges; the yaw and the tilt
    are the documented magnitudes (the rotation's angle between |tilt - yaw| and their sum)."""
    spec = _spec(env_id)
    for level in _levels(env_id).values():
        rng = np.random.default_rng(0)
        for _ in range(500):
            p = level.sample(rng, spec.normal)
            assert np.all(np.abs(p[:3]) <= np.asarray(level.shift))
            angle = math.degrees(np.linalg.norm(p[3:6]))
            assert angle <= level.tilt[1] + level.yaw[1] + 1e-9
            assert angle >= abs(level.yaw[0] - level.tilt[1]) - 1e-9 or level.yaw[0] == 0
            assert p[6] in level.radius


@pytest.mark.parametrize("env_id", POSE)
def test_the_target_path_lies_on_the_moved_surface(env_id, envs):
    """T maps the prior's mean (on the nominal surface) onto the moved one, and the moved
    bodies in pybullet are where the geometry says (the ray to the surface along -n)."""
    env = envs(env_id, difficulty="hard")
    env.reset(seed=3)
    task = env.task
    points, normals = task.targets(env.episode)
    d = np.array([task.signed_distance(p) for p in points])
    assert np.abs(d).max() < 2e-3  # the prior's mean is within its 1 mm normal noise
    c, tool = env.sim.client, env.robot.tool_point()
    surface = [env.sim.body(name) for name in env.task._poses]
    for p, n in zip(points[5::10], normals[5::10]):
        if np.linalg.norm(p - tool) < 0.05:
            continue  # the ray would meet the tool
        hit = c.rayTest((p + 0.05 * n).tolist(), (p - 0.05 * n).tolist())[0]
        assert hit[0] in surface
        np.testing.assert_allclose(hit[3], p - task.signed_distance(p) * n, atol=2e-4)


def test_the_pose_is_observed_and_the_hidden_family_shows_sensors(envs):
    pose = envs("spil/KukaWritingPoseDense-v0")
    obs, _ = pose.reset(seed=1)
    n = pose.observation_low.shape[0]
    p = pose.task.pose.params
    np.testing.assert_allclose(obs[n : n + 3], p[:3] / 0.02, rtol=1e-6)
    np.testing.assert_allclose(obs[n + 3 : n + 6], p[3:6], rtol=1e-6)
    hidden = envs("spil/KukaWritingHiddenDense-v0", difficulty="easy")
    obs, _ = hidden.reset(seed=1)
    assert obs.shape == (n + 7,)
    rng = np.random.default_rng(0)
    for _ in range(10):  # the oracle keeps the tool on the moved board
        obs, *_ = hidden.step(reference_action(hidden, "oracle", obs, rng))
    assert abs(hidden.task.signed_distance(hidden.robot.tool_point())) < 2e-3
    force, normal, proximity = obs[n : n + 3] * 10.0, obs[n + 3 : n + 6], obs[n + 6]
    true_normal = hidden.task.normal(hidden.robot.tool_point())
    assert 0.5 < np.linalg.norm(force) < 20.0  # the tool presses on the board (N)
    assert normal @ true_normal > 0.99
    assert proximity < 0.05  # within 5 mm of the board along the tool axis


def test_the_hidden_sensors_are_noisy_at_medium_and_hard(envs):
    assert SENSOR_NOISE["easy"] == (0.0, 0.0, 0.0)
    spreads = {}
    for level in ("easy", "hard"):
        env = envs("spil/KukaPolishingHiddenDense-v0", difficulty=level)
        env.reset(seed=2)
        n = env.observation_low.shape[0]
        for _ in range(5):
            env.step(np.zeros(3))
        f = env.episode
        draws = np.array(
            [env.task.task_entries(f, env.k, env._outcome(env.k))[6] for _ in range(50)]
        )
        spreads[level] = draws.std()
        assert n > 0
    assert spreads["easy"] == 0.0
    assert spreads["hard"] == pytest.approx(SENSOR_NOISE["hard"][2] / 0.1, rel=0.3)


@pytest.mark.parametrize("env_id", COPIED)
def test_copies_replay_the_drawn_task(env_id, envs):
    env = envs(env_id, difficulty="hard")
    env.reset()  # unseeded: the copy cannot redraw it from a seed
    a = np.array([0.2, -0.1, 0.3], dtype=np.float32)
    for _ in range(3):
        env.step(a)
    for make in (copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))):
        clone = make(env)
        try:
            np.testing.assert_array_equal(clone.task.pose.params, env.task.pose.params)
            got, want = clone.step(a)[0], env.step(a)[0]
            if isinstance(got, dict):
                got, want = got["observation"], want["observation"]
            np.testing.assert_array_equal(got, want)
        finally:
            clone.close()


@pytest.mark.parametrize("bad", ["extreme", 3, None])
def test_a_bad_difficulty_names_itself(bad):
    with pytest.raises(ValueError, match="difficulty must be one of"):
        gym.make("spil/KukaPolishingHiddenDense-v0", difficulty=bad)


def test_a_bad_forced_pose_names_itself(envs):
    env = envs("spil/KukaWritingPoseSparse-v0")
    with pytest.raises(ValueError, match="surface_pose"):
        env.reset(options={"surface_pose": np.ones(7)})
    with pytest.raises(ValueError, match="surface_pose"):
        env.reset(options={"surface_pose": np.zeros(6)})


def test_the_goals_turn_with_the_stroke_and_score_the_true_surface(envs):
    """On a yawed board the desired goal changes along the letter (a constant cannot be
    right), and the goal error is the tool's error to T(mu_k) in the true surface frame."""
    env = envs("spil/KukaWritingPoseGoalSparse-v0", difficulty="hard")
    obs, info = env.reset(seed=4)
    desired = [obs["desired_goal"]]
    for _ in range(env.n_steps):
        obs, reward, _, _, info = env.step(np.zeros(3))
        desired.append(obs["desired_goal"])
        m = normalised_error(obs["achieved_goal"], obs["desired_goal"])
        assert reward == (0.0 if m <= 1.0 else -1.0)
        assert info["goal_error"] == pytest.approx(m, rel=1e-5)
    desired = np.array(desired)
    assert np.ptp(desired[:, :2], axis=0).max() > 2.0  # cm: turns by more than the tolerance
    assert not info["is_success"]  # the prior alone


def test_the_oracle_reads_the_true_pose_and_the_constant_the_observed_one(envs):
    env = envs("spil/KukaPolishingPoseDense-v0", difficulty="hard")
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    constant = reference_action(env, "constant", obs, rng)
    pose, track = env.task.pose, env.track
    want = 25.0 * (pose.apply(track.means) - track.means).mean(axis=0)
    np.testing.assert_allclose(constant, np.clip(want, -1, 1), atol=1e-5)
    for _ in range(3):
        obs, *_ = env.step(constant)
        np.testing.assert_allclose(reference_action(env, "constant", obs, rng), constant)
    oracle = reference_action(env, "oracle", obs, rng)
    seg = track.segments[env.k]
    mu = 0.5 * (seg[:3] + seg[3:6])
    v = 0.5 * (seg[6:9] + seg[9:12])
    np.testing.assert_allclose(oracle, 25.0 * (pose.apply(mu) - mu) + pose.linear(v) - v)


def test_surface_pose_is_a_similarity():
    spec = polishing_spec()
    rng = np.random.default_rng(1)
    params = POLISHING_LEVELS["hard"].sample(rng, spec.normal)
    pose = SurfacePose.of(params, spec.pivot, spec.radius)
    np.testing.assert_allclose(pose.rotation @ pose.rotation.T, np.eye(3), atol=1e-12)
    p, q = rng.normal(size=(2, 3))
    ratio = np.linalg.norm(pose.apply(p) - pose.apply(q)) / np.linalg.norm(p - q)
    assert ratio == pytest.approx((spec.radius + params[6]) / spec.radius)


# ------------------------------------------------------------ the committed references
REFERENCES = json.loads((RESULTS / "benchmark_rl_references.json").read_text())


@pytest.mark.parametrize("env_id", DENSE)
@pytest.mark.parametrize("level", LEVELS)
def test_the_committed_references_meet_the_targets(env_id, level):
    record = REFERENCES["envs"][f"{env_id}:{level}"]
    assert REFERENCES["format"] == 1
    assert record["episodes"] >= 50
    assert record["oracle"]["success_rate"] >= 0.9
    if level != "easy":
        assert record["prior"]["success_rate"] <= 0.2
        assert record["constant"]["success_rate"] <= 0.3
        assert record["random"]["success_rate"] <= 0.05
    part = RESULTS / "rl_references" / f"{env_id.split('/')[-1]}__{level}.json"
    assert json.loads(part.read_text())["oracle"] == record["oracle"]


# ------------------------------------------------------------------------ joint limits
@pytest.mark.parametrize("env_id", DENSE)
def test_held_box_edge_actions_keep_the_urdf_limits_on_the_hard_level(env_id):
    """Eight episodes, each holding one sign pattern of {-1, 1}^3 (the residual's box
    corners, 1 m/s per axis), on the hard level: every URDF limit holds at every step, read
    from pybullet. The 10^5-step runs are ``scripts/family_joint_limits.py``'s JSON."""
    env = gym.make(env_id, difficulty="hard").unwrapped
    c, robot = env.sim.client, env.robot
    lower, upper = robot.limits.lower, robot.limits.upper
    worst = np.inf
    try:
        for i, signs in enumerate(np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T):
            env.reset(seed=100 + i)
            truncated = False
            while not truncated:
                *_, truncated, info = env.step(signs)
                q = np.array([s[0] for s in c.getJointStates(robot.body, robot.joint_indices)])
                margin = float(np.min(np.minimum(q - lower, upper - q)))
                assert info["joint_limit_margin"] == pytest.approx(margin)
                worst = min(worst, margin)
    finally:
        env.close()
    assert worst >= 0.0


def test_the_committed_1e5_step_runs_keep_the_limits():
    """``scripts/family_joint_limits.py``'s committed JSON: 10^5 held box-edge steps on the
    hard level of each pose id, every URDF limit held (read from pybullet)."""
    data = json.loads((RESULTS / "family_joint_limits.json").read_text())
    for env_id in POSE:
        record = data["levels"][f"{env_id}:hard"]
        assert record["steps"] >= 100_000
        assert record["worst_margin"] >= 0.0
