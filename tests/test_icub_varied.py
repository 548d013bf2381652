"""``spil/ICubSequencingVaried{Dense,Sparse}-v0``: the checkers, the per-episode draws, the
references, the rewards and success test, copies, joint limits under held box-edge actions,
and the thesis id left bit for bit as it was.

One env per level through module fixtures (an iCub env builds in about 0.5 s); an episode
is about 0.2 s.
"""

import copy
import hashlib
import itertools
import pickle

import gymnasium
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.families import family_entries, reference_action
from spil.envs.icub.env import SUCCESS_MEAN_KL
from spil.envs.icub.family import DENSE_ID, SPARSE_ID
from spil.envs.icub.varied import HALF_WIDTHS, REACH_TOLERANCE, via_point_offsets


@pytest.fixture(scope="module")
def envs():
    made = {level: gymnasium.make(DENSE_ID, difficulty=level) for level in HALF_WIDTHS}
    yield made
    for env in made.values():
        env.close()


def _run(env, name, seed, rng=None):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed) if rng is None else rng
    ret, done, infos = 0.0, False, []
    while not done:
        obs, r, terminated, truncated, info = env.step(reference_action(env, name, obs, rng))
        ret += r
        infos.append(info)
        done = terminated or truncated
    return ret, infos


def test_thesis_id_is_unchanged_bit_for_bit():
    # digest of one seeded episode of random actions, recorded before the family existed
    env = gymnasium.make("spil/ICubSequencing-v0")
    try:
        rng = np.random.default_rng(7)
        digest = hashlib.sha256()
        obs, info = env.reset(seed=3)
        digest.update(obs.tobytes())
        for _ in range(200):
            obs, r, _, _, info = env.step(rng.uniform(-1, 1, 7))
            digest.update(obs.tobytes())
            for value in (r, info["j_kl"], info["cartesian_error"]):
                digest.update(np.float64(value).tobytes())
    finally:
        env.close()
    expected = "341f0c3c057860c721255b8815049962b4cb2003b324aadb8a5bb684c7fcca5b"
    assert digest.hexdigest() == expected


@pytest.mark.parametrize("env_id", [DENSE_ID, SPARSE_ID])
def test_checkers_pass_at_the_defaults_with_warnings_as_errors(env_id, env_checkers):
    env = env_checkers(env_id)
    assert env.spec is not None and env.spec.max_episode_steps == env.unwrapped.n_steps


def test_family_entries_and_bad_arguments():
    entries = family_entries("icub/sequencing")
    assert [(e.env_id, e.level, dict(e.kwargs)) for e in entries] == [
        (DENSE_ID, level, {"difficulty": level}) for level in ("easy", "medium", "hard")
    ]
    with pytest.raises(ValueError, match="difficulty"):
        gymnasium.make(DENSE_ID, difficulty="extreme")
    with pytest.raises(ValueError, match="reward_type"):
        gymnasium.make(DENSE_ID, reward_type="shaped")
    with pytest.raises(ValueError, match="max_residual_speed"):
        gymnasium.make(DENSE_ID, max_residual_speed=0.0)


@pytest.mark.parametrize("level", list(HALF_WIDTHS))
def test_draws_are_seeded_observed_and_inside_the_level_box(envs, level):
    env = envs[level]
    u = env.unwrapped
    w = HALF_WIDTHS[level]
    scenes = []
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        scene = u.scene()
        np.testing.assert_allclose(obs[-6:-3], scene["handover"], atol=1e-6)
        np.testing.assert_allclose(obs[-3:], scene["destination"], atol=1e-6)
        assert env.observation_space.contains(obs)
        scenes.append(np.concatenate([scene["handover"], scene["destination"]]))
    scenes = np.array(scenes)
    dh, dd = scenes[:, :3] - u.nominal_handover, scenes[:, 3:] - u.nominal_destination
    assert np.abs(dh).max() <= w and np.abs(dd).max() <= w
    assert np.abs(dh).max() > 0.7 * w  # the box is used, not a corner of it
    np.testing.assert_array_equal(dd[:, 2], 0.0)  # on the table
    assert len(np.unique(scenes[:, 0])) == 20
    env.reset(seed=3)
    again = u.scene()
    np.testing.assert_array_equal(again["handover"], scenes[3, :3])
    np.testing.assert_array_equal(again["destination"], scenes[3, 3:])


def test_oracle_reaches_both_and_meets_the_cost_on_hard(envs):
    env = envs["hard"]
    u = env.unwrapped
    _, infos = _run(env, "oracle", seed=5)
    last = infos[-1]
    assert last["handover_error"] < 1e-3 and last["destination_error"] < 1e-3
    assert last["j_kl"] <= SUCCESS_MEAN_KL * u.n_steps and last["is_success"]
    assert max(i["cartesian_error"] for i in infos) < 1e-3
    # the prior, on the same draw, follows the demonstrations' path and misses
    _, prior = _run(env, "prior", seed=5)
    dh = np.linalg.norm(u.scene()["handover"] - u.nominal_handover)
    np.testing.assert_allclose(prior[-1]["handover_error"], dh, atol=2e-4)
    assert not prior[-1]["is_success"] or dh <= REACH_TOLERANCE


def test_constant_depends_only_on_the_observed_positions(envs):
    env = envs["medium"]
    obs, _ = env.reset(seed=1)
    first = reference_action(env, "constant", obs, None)
    for _ in range(30):
        obs, *_ = env.step(env.action_space.sample())
    later = obs.copy()
    np.testing.assert_array_equal(reference_action(env, "constant", later, None), first)
    later[:-6] = 0.0  # nothing but the last six entries is read
    np.testing.assert_array_equal(reference_action(env, "constant", later, None), first)
    assert np.all(first[3:] == 0) and np.any(first[:3] != 0)
    with pytest.raises(ValueError, match="name"):
        env.unwrapped.reference_action("best", obs)


def test_via_point_offsets_hold_at_the_via_points_and_vanish_elsewhere():
    clock = np.linspace(0.0, 15.0, 1501)
    dh, dd = np.array([0.05, -0.02, 0.03]), np.array([-0.04, 0.06, 0.0])
    off = via_point_offsets(clock, dh, dd, 15.0)
    hold_h = (clock >= 3.5) & (clock <= 4.5)
    hold_d = (clock >= 13.0) & (clock <= 13.8)
    np.testing.assert_allclose(off[hold_h], np.broadcast_to(dh, off[hold_h].shape), atol=1e-12)
    np.testing.assert_allclose(off[hold_d], np.broadcast_to(dd, off[hold_d].shape), atol=1e-12)
    away = (clock <= 2.0) | ((clock >= 6.0) & (clock <= 11.5)) | (clock >= 15.0)
    np.testing.assert_array_equal(off[away], 0.0)
    # minimum-jerk rises: the speed of a unit offset never exceeds 1.875 / ramp
    speed = np.abs(np.diff(off, axis=0)).max(axis=0) / (clock[1] - clock[0])
    assert np.all(speed <= 1.875 / 1.2 * np.abs(np.maximum(dh, dd)) + 1e-9)


def test_rewards_and_success(envs):
    env = envs["medium"]
    u = env.unwrapped
    d = u.task.n_joints
    obs, _ = env.reset(seed=2)
    scene = u.scene()
    clock = u.task.reference.task_times[:, 0]
    for i in range(1, u.n_steps + 1):
        obs, r, _, _, info = env.step(reference_action(env, "oracle", obs, None))
        reach = -(r + info["kl"] / SUCCESS_MEAN_KL)
        hand = obs[1 + d : 4 + d].astype(float)
        if 3.5 - 1e-9 <= clock[i] <= 4.5 + 1e-9:
            expected = np.linalg.norm(hand - scene["handover"]) / REACH_TOLERANCE
        elif 13.0 - 1e-9 <= clock[i] <= 13.8 + 1e-9:
            expected = np.linalg.norm(hand - scene["destination"]) / REACH_TOLERANCE
        else:
            expected = 0.0
        np.testing.assert_allclose(reach, min(expected, 10.0), atol=1e-4)  # float32 hand
    assert info["is_success"]
    sparse = gymnasium.make(SPARSE_ID)
    try:
        for name, success in (("oracle", True), ("prior", False)):
            ret, infos = _run(sparse, name, seed=2)
            assert infos[-1]["is_success"] is success
            assert ret == (0.0 if success else -1.0)
    finally:
        sparse.close()


def test_deepcopy_and_pickle_replay_the_episode(envs):
    env = envs["hard"].unwrapped
    obs, _ = env.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(25):
        env.step(rng.uniform(-1, 1, env.action_space.shape))
    for make in (copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))):
        clone = make(env)
        try:
            np.testing.assert_array_equal(clone.scene()["handover"], env.scene()["handover"])
            a = rng.uniform(-1, 1, env.action_space.shape)
            mine, theirs = env.step(a), clone.step(a)
            np.testing.assert_array_equal(mine[0], theirs[0])
            assert mine[1] == theirs[1]
        finally:
            clone.close()


def test_joint_limits_hold_under_held_box_edge_actions_on_hard(envs):
    # every Cartesian corner, with the null space held at either edge (16 episodes); the
    # 10^5-step run over random corners is scripts/check_icub_varied.py
    env = envs["hard"].unwrapped
    d = env.task.n_joints
    for signs in itertools.product((-1.0, 1.0), repeat=3):
        for null in (-1.0, 1.0):
            action = np.concatenate([signs, np.full(d, null)]).astype(np.float32)
            env.reset(seed=0)
            for _ in range(env.n_steps):
                _, _, _, _, info = env.step(action)
                assert info["joint_limit_margin"] > 0
            assert np.all(np.abs(info["target_offset"]) <= HALF_WIDTHS["hard"])


def test_policy_search_steps_the_env_with_the_null_space_basis_policy():
    from spil.policy_search.problems import EnvProblem

    problem = EnvProblem(DENSE_ID, (("difficulty", "easy"),))
    assert problem.theta_shape == (5, 7) and problem.T == 200
    rollout = problem.make_rollout()
    try:
        cost = rollout(np.zeros(35), 0)
    finally:
        rollout.close()
    # zero parameters: the prior's path with no null-space motion, -return of the dense id
    env = gymnasium.make(DENSE_ID, difficulty="easy")
    try:
        ret, _ = _run(env, "prior", seed=0)
    finally:
        env.close()
    np.testing.assert_allclose(cost, -ret, rtol=1e-9)
