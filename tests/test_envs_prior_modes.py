"""The two modes of every env: ``prior="task"`` (residual) and ``prior=None`` (from
scratch) differ only in the prior. Same spaces, start, reward function and success test;
with the prior off a zero action holds the tool (it does not follow the letter), the
Cartesian action is the tool's velocity, joint limits hold under held box-edge actions,
and both env checkers pass.

Budget: about 40 s (the checkers on five configurations, a few hundred held-action steps).
"""

import copy
import itertools

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)

WRITING = "spil/KukaWriting-v0"
POLISHING = "spil/KukaPolishing-v0"
ICUB = "spil/ICubSequencing-v0"


def _varied(task: str, variant: str) -> str:
    """The registered varied id of ``task`` with ``variant`` ("Dense", "GoalSparse", ...),
    under its current name or its former one."""
    old = {"Dense": "", "Sparse": "Sparse", "GoalSparse": "Goal", "GoalDense": "GoalDense"}
    for name in (f"spil/Kuka{task}Varied{variant}-v0", f"spil/Kuka{task}Varied{old[variant]}-v0"):
        if name in gym.registry:
            return name
    raise LookupError(f"no varied {task} {variant} id")


WRITING_DENSE = _varied("Writing", "Dense")
POLISHING_GOAL = _varied("Polishing", "GoalSparse")


def _pair(env_id: str, **kwargs):
    return (
        gym.make(env_id, **kwargs).unwrapped,
        gym.make(env_id, prior=None, **kwargs).unwrapped,
    )


def _close(*envs) -> None:
    for env in envs:
        env.close()


def _assert_same(a, b) -> None:
    if isinstance(a, tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            _assert_same(a[key], b[key])
    else:
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        (WRITING, {}),
        (WRITING, {"action_type": "joint_tanh"}),
        (WRITING_DENSE, {}),
        (POLISHING_GOAL, {}),
        (ICUB, {}),
    ],
)
def test_the_modes_share_spaces_start_and_task(env_id, kwargs):
    on, off = _pair(env_id, **kwargs)
    try:
        assert on.prior_on and not off.prior_on
        assert on.observation_space == off.observation_space
        assert on.action_space == off.action_space
        assert type(on.task) is type(off.task)
        _assert_same(on.reset(seed=7), off.reset(seed=7))
    finally:
        _close(on, off)


def _episode(env, actions) -> list:
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, info))
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("prior", ["task", None])
def test_the_goal_ids_reward_and_success_are_the_goals_in_both_modes(prior):
    """The reward is ``compute_reward`` of the step's goals and success is ``m <= 1`` at
    every step so far, whether the prior drives the tool or not."""
    env = gym.make(POLISHING_GOAL, prior=prior, reward_type="dense").unwrapped
    rng = np.random.default_rng(1)
    try:
        env.reset(seed=3)
        actions = rng.uniform(-0.2, 0.2, (40, 3)).astype(np.float32)
        held = True
        for obs, reward, info in _episode(env, actions):
            want = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
            assert reward == pytest.approx(float(want), abs=1e-6)
            assert reward == pytest.approx(-min(info["goal_error"], 10.0) / 10.0, abs=1e-6)
            held &= info["goal_error"] <= 1.0
            assert info["is_success"] == held
    finally:
        env.close()


@pytest.mark.parametrize("prior", ["task", None])
def test_the_thesis_reward_and_success_are_the_tasks_in_both_modes(prior):
    """The step reward is the sum of the task's terms in ``info``; success is the tracking
    and surface thresholds held at every step so far."""
    env = gym.make(WRITING, prior=prior).unwrapped
    rng = np.random.default_rng(2)
    try:
        env.reset(seed=0)
        held = True
        for _, reward, info in _episode(env, rng.uniform(-0.3, 0.3, (60, 3))):
            terms = [v for k, v in info.items() if k.startswith("reward_")]
            assert reward == pytest.approx(sum(terms)) == pytest.approx(info["reward"])
            held &= info["tracking_error"] <= 0.01 and abs(info["surface_distance"]) <= 5e-3
            assert info["is_success"] == held
    finally:
        env.close()


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [(WRITING, {}), (WRITING, {"action_type": "joint_tanh"}), (WRITING_DENSE, {})],
)
def test_with_the_prior_off_a_zero_action_holds_the_tool(env_id, kwargs):
    """Residual mode: the zero action writes the letter (the tool travels over 10 cm);
    from scratch it stays within 1 mm of the start."""
    travel = {}
    for prior in ("task", None):
        env = gym.make(env_id, prior=prior, **kwargs).unwrapped
        try:
            _, info = env.reset(seed=4)
            start = info["tool_position"]
            zero = np.zeros(env.action_space.shape, dtype=np.float32)
            steps = _episode(env, [zero] * env.n_steps)
            moved = [i["tool_position"] - start for *_, i in steps]
            travel[prior] = float(np.linalg.norm(moved, axis=1).max())
        finally:
            env.close()
    assert travel["task"] > 0.1, travel
    assert travel[None] < 1e-3, travel


@pytest.mark.parametrize(("env_id", "steps"), [(WRITING, 60), (_varied("Polishing", "Dense"), 6)])
def test_with_the_prior_off_the_cartesian_action_is_the_tool_velocity(env_id, steps):
    """A constant tangential action moves the tool by about ``max_speed a t`` (the passive
    DS law tracks the commanded line; the lag of the start from rest and the contact cost
    some of it)."""
    env = gym.make(env_id, prior=None).unwrapped
    try:
        _, info = env.reset(seed=3)
        start = info["tool_position"]
        tangent = np.cross(env.task.normal(start), [0.0, 1.0, 0.0])
        a = 0.3 * tangent / np.linalg.norm(tangent)
        *_, (_, _, info) = _episode(env, [a.astype(np.float32)] * steps)
        moved = info["tool_position"] - start
        want = env.action_map.max_speed * a * steps / env.control_hz
        cosine = moved @ want / (np.linalg.norm(moved) * np.linalg.norm(want))
        assert cosine > 0.95
        assert 0.6 < np.linalg.norm(moved) / np.linalg.norm(want) < 1.1
    finally:
        env.close()


def _pybullet_margin(env) -> float:
    c, r, lim = env.sim.client, env.robot, env.robot.limits
    q = np.array([s[0] for s in c.getJointStates(r.body, r.joint_indices)])
    return float(np.min(np.minimum(q - lim.lower, lim.upper - q)))


@pytest.mark.parametrize(
    ("env_id", "kwargs", "patterns"),
    [
        (WRITING_DENSE, {}, 8),
        (_varied("Polishing", "Dense"), {}, 8),
        (WRITING_DENSE, {"action_type": "joint_tanh"}, 6),
    ],
)
def test_with_the_prior_off_joint_limits_hold_under_held_box_edge_actions(env_id, kwargs, patterns):
    """Every sign pattern of a Cartesian action (a few of the joint action's 128) held for a
    whole episode at the RL ids' 20 Hz and 1 m/s per unit action; positions read from
    pybullet."""
    env = gym.make(env_id, prior=None, **kwargs).unwrapped
    shape = env.action_space.shape
    signs = list(itertools.product([-1.0, 1.0], repeat=shape[0]))
    rng = np.random.default_rng(0)
    picked = [signs[i] for i in rng.choice(len(signs), size=patterns, replace=False)]
    worst = np.inf
    try:
        for pattern in picked:
            env.reset(seed=0)
            for *_, info in _episode(env, [np.array(pattern, dtype=np.float32)] * env.n_steps):
                worst = min(worst, _pybullet_margin(env), info["joint_limit_margin"])
    finally:
        env.close()
    assert worst >= 0.0


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        (WRITING, {}),
        (POLISHING, {"action_type": "joint_tanh"}),
        (WRITING_DENSE, {}),
        (POLISHING_GOAL, {}),
        (ICUB, {}),
    ],
)
def test_checkers_pass_with_the_prior_off(env_id, kwargs, env_checkers):
    env_checkers(env_id, prior=None, **kwargs)


def test_a_copy_keeps_the_mode():
    env = gym.make(WRITING_DENSE, prior=None).unwrapped
    try:
        env.reset(seed=1)
        env.step(np.full(3, 0.5, dtype=np.float32))
        clone = copy.deepcopy(env)
        try:
            assert not clone.prior_on
            a = np.array([0.2, -0.4, 0.1], dtype=np.float32)
            _assert_same(env.step(a)[0], clone.step(a)[0])
        finally:
            clone.close()
    finally:
        env.close()


@pytest.mark.parametrize("env_id", [WRITING, ICUB])
def test_a_bad_prior_is_refused_naming_it(env_id):
    with pytest.raises(ValueError, match="prior must be 'task' or None"):
        gym.make(env_id, prior="off")


def test_icub_with_the_prior_off_the_hand_leaves_its_path_and_joints_stay_inside():
    """Residual: zero actions track the path within the IK tolerance. From scratch: zero
    actions leave the hand where it started (centimetres off the path), held +-1 joint
    velocities keep every joint inside its limits, and the prior's policy-search cost is
    refused."""
    on, off = _pair(ICUB)
    rng = np.random.default_rng(5)
    try:
        errors = {}
        for name, env in (("task", on), (None, off)):
            env.reset(seed=0)
            zero = np.zeros(env.action_space.shape, dtype=np.float32)
            errors[name] = max(i["cartesian_error"] for *_, i in _episode(env, [zero] * 200))
        assert errors["task"] < 1e-3 and errors[None] > 0.01, errors
        for _ in range(4):
            off.reset()
            held = rng.choice([-1.0, 1.0], size=off.action_space.shape).astype(np.float32)
            for *_, info in _episode(off, [held] * off.n_steps):
                assert info["joint_limit_margin"] > 0.0
        with pytest.raises(RuntimeError, match="prior=None"):
            off.rollout_cost(np.zeros(off.n_parameters))
    finally:
        _close(on, off)
