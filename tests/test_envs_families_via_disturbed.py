"""The via-point and disturbance families (spil.envs.kuka.families): both env checkers at
every new id's defaults, seeded draws from np_random, copies, the target path and the
references' defining properties, joint limits on the hard levels, and clear errors."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.disturbances import MAX_VELOCITY_CHANGE
from spil.envs.families import family_entries, reference_action
from spil.envs.kuka.families.disturbed import DISTURBED_IDS
from spil.envs.kuka.families.disturbed import LEVELS as DISTURBED_LEVELS
from spil.envs.kuka.families.via import VIA_IDS, VIA_LEVELS

NEW_IDS = VIA_IDS + DISTURBED_IDS


def _positions(env) -> np.ndarray:
    c, r = env.sim.client, env.robot
    return np.array([s[0] for s in c.getJointStates(r.body, r.joint_indices)])


def test_the_ids_and_their_family_entries():
    assert NEW_IDS == [
        "spil/KukaWritingViaPointDense-v0",
        "spil/KukaWritingViaPointSparse-v0",
        "spil/KukaPolishingViaPointDense-v0",
        "spil/KukaPolishingViaPointSparse-v0",
        "spil/KukaWritingDisturbedDense-v0",
        "spil/KukaWritingDisturbedSparse-v0",
        "spil/KukaPolishingDisturbedDense-v0",
        "spil/KukaPolishingDisturbedSparse-v0",
    ]
    for family in ("via/writing", "via/polishing", "disturbed/writing", "disturbed/polishing"):
        entries = family_entries(family)
        assert [e.level for e in entries] == ["easy", "medium", "hard"]
        assert all(e.env_id.endswith("Dense-v0") for e in entries)
        assert all(e.kwargs == {"difficulty": e.level} for e in entries)
    for env_id in NEW_IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == (100 if "Writing" in env_id else 120)
        assert spec.kwargs["difficulty"] == "medium"


@pytest.mark.parametrize("env_id", NEW_IDS)
def test_both_env_checkers_pass_with_warnings_as_errors(env_id, env_checkers):
    env_checkers(env_id)


@pytest.mark.parametrize("env_id", [VIA_IDS[0], DISTURBED_IDS[2]])
def test_a_seed_fixes_the_draw_and_the_rollout(env_id):
    env = gym.make(env_id, difficulty="hard")
    u = env.unwrapped
    actions = np.random.default_rng(0).uniform(-1, 1, (12, 3))
    try:
        runs = []
        for seed in (5, 5, 6):
            obs, _ = env.reset(seed=seed)
            draw = (
                (u.task.via_phase, *u.task.via_offset)
                if "ViaPoint" in env_id
                else tuple(u.task.motion) + tuple(u.task.pushes.ravel())
            )
            out = [obs] + [env.step(a)[0] for a in actions]
            runs.append((np.array(draw), np.array(out)))
        np.testing.assert_array_equal(runs[0][0], runs[1][0])
        np.testing.assert_array_equal(runs[0][1], runs[1][1])
        assert not np.array_equal(runs[0][0], runs[2][0])
    finally:
        env.close()


@pytest.mark.parametrize("env_id", [VIA_IDS[2], DISTURBED_IDS[0]])
def test_copies_and_pickles_continue_the_episode_exactly(env_id):
    """Through a push (the disturbance family's first at hard is by step 30) and moves of the
    surface, a deepcopy and a pickle evolve as the original."""
    env = gym.make(env_id, difficulty="hard").unwrapped
    rng = np.random.default_rng(1)
    try:
        env.reset(seed=2)
        for _ in range(30):
            env.step(rng.uniform(-1, 1, 3))
        clones = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
        try:
            for _ in range(6):
                a = rng.uniform(-1, 1, 3)
                want = env.step(a)
                for clone in clones:
                    got = clone.step(a)
                    np.testing.assert_array_equal(got[0], want[0])
                    assert got[1] == want[1] and got[4]["is_success"] == want[4]["is_success"]
        finally:
            for clone in clones:
                clone.close()
    finally:
        env.close()


def test_the_via_target_is_the_thesis_adaptation_through_the_via_point():
    env = gym.make(VIA_IDS[0], difficulty="medium")
    u = env.unwrapped
    try:
        obs, info = env.reset(seed=0, options={"via_phase": 0.5, "via_offset": [0.0, 0.025]})
        t = u.task
        k_v = t.via_step
        assert k_v == 50
        # the adapted mean passes through v at its step; v is 2.5 cm off the prior there
        np.testing.assert_allclose(t.target[k_v], t.via_point, atol=1e-6)
        assert np.linalg.norm(t.via_point - u.track.means[k_v]) == pytest.approx(0.025)
        adapted = u.prior.with_via_points([(float(u.track.times[k_v]), t.via_point)])
        np.testing.assert_allclose(t.target, adapted.track(u.n_steps).means, atol=1e-12)
        # the env's prior is not adapted; far from the via time the target is the prior's
        assert u.via_points == ()
        assert np.linalg.norm(t.target[0] - u.track.means[0]) < 1e-3
        # the observation shows v, its time to go and the offset block
        np.testing.assert_allclose(obs[-8:-5], t.via_point, atol=1e-6)
        assert obs[-5] == pytest.approx(0.5, abs=1e-6) and obs[-4] == 1.0
        np.testing.assert_allclose(obs[-3:], (t.via_point - u.track.means[k_v]) / 0.02, atol=1e-5)
        np.testing.assert_allclose(info["target_position"], t.target[0])
    finally:
        env.close()


def test_the_via_draw_follows_the_level_and_is_not_given_to_the_prior():
    for level, ((r_lo, r_hi), (s_lo, s_hi)) in VIA_LEVELS.items():
        env = gym.make(VIA_IDS[2], difficulty=level)
        u = env.unwrapped
        try:
            for seed in range(4):
                env.reset(seed=seed)
                assert r_lo <= np.linalg.norm(u.task.via_offset) <= r_hi
                assert s_lo <= u.task.via_phase <= s_hi
                assert u.prior.via_points == ()
        finally:
            env.close()


def test_the_disturbed_surface_moves_and_its_target_follows():
    env = gym.make(DISTURBED_IDS[0], difficulty="medium")
    u = env.unwrapped
    motion = [0.0, 1.0, 0.02, -0.01, 0.0]  # a step of (2, -1, 0) cm at 1 s
    try:
        env.reset(seed=0, options={"surface_motion": motion, "pushes": np.zeros((0, 4))})
        board = u.sim.base_position("board")
        for _ in range(40):  # 2 s at 20 Hz: past the step and its 0.2-s ramp
            obs, *_, info = env.step(np.zeros(3))
        np.testing.assert_allclose(u.sim.base_position("board") - board, motion[2:], atol=1e-12)
        np.testing.assert_allclose(info["target_position"] - u.track.means[40], motion[2:])
        assert info["target_error"] > 1.0 and not info["is_success"]  # the prior alone
        # the observed offset, tool point and joints, noisy at medium (1 mm, 1e-3 rad)
        assert np.all(np.abs(obs[-3:] * 0.02 - motion[2:]) < 0.006)
        x_error = obs[14:17] - info["tool_position"]
        assert 0.0 < np.abs(x_error).max() < 0.006
        q_error = obs[:7] - _positions(u)
        assert 0.0 < np.abs(q_error).max() < 0.006
        assert not np.array_equal(obs[:7], env.step(np.zeros(3))[0][:7])  # drawn per step
    finally:
        env.close()


def test_the_disturbance_draw_follows_the_level():
    for level, lv in DISTURBED_LEVELS.items():
        env = gym.make(DISTURBED_IDS[2], difficulty=level)
        u = env.unwrapped
        try:
            for seed in range(3):
                env.reset(seed=seed)
                assert lv.offset[0] - 1e-12 <= np.linalg.norm(u.task.motion[2:]) <= lv.offset[1]
                assert u.task.pushes.shape == (lv.n_push, 4)
                np.testing.assert_allclose(np.linalg.norm(u.task.pushes[:, 1:], axis=1), lv.push)
                assert lv.push <= MAX_VELOCITY_CHANGE
        finally:
            env.close()


@pytest.mark.parametrize("family", ["via/writing", "disturbed/polishing"])
def test_the_references_on_one_hard_episode(family):
    """The oracle succeeds and the prior does not, on one hard episode; the constant
    reference does not depend on the time step."""
    entry = family_entries(family)[-1]
    env = entry.make()
    rng = np.random.default_rng(0)
    try:
        outcome = {}
        for name in ("prior", "constant", "oracle"):
            obs, _ = env.reset(seed=123)
            done, first = False, None
            while not done:
                a = reference_action(env, name, obs, rng)
                if name == "constant":
                    first = a if first is None else first
                    np.testing.assert_array_equal(a, first)
                obs, _, term, trunc, info = env.step(a)
                done = term or trunc
            outcome[name] = info["is_success"]
        assert outcome == {"prior": False, "constant": False, "oracle": True}
    finally:
        env.close()


@pytest.mark.parametrize("env_id", [VIA_IDS[0], DISTURBED_IDS[0], DISTURBED_IDS[2]])
def test_hard_levels_keep_the_joint_limits_under_held_box_edge_actions(env_id):
    """Held box-edge residuals (and the hard level's pushes at their 0.2 m/s); the longer
    version is scripts/benchmark_disturbances.py (results/benchmark_disturbances*.json)."""
    env = gym.make(env_id, difficulty="hard").unwrapped
    lim = env.robot.limits
    try:
        worst = np.inf
        for episode, held in enumerate(np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).T.reshape(-1, 3)):
            if episode >= 3:
                break
            env.reset(seed=episode)
            done = False
            while not done:
                *_, done, _ = env.step(held)
                q = _positions(env)
                worst = min(worst, float(np.min(np.minimum(q - lim.lower, lim.upper - q))))
        assert worst >= 0.0
    finally:
        env.close()


@pytest.mark.parametrize("env_id", [VIA_IDS[0], DISTURBED_IDS[2]])
def test_bad_levels_and_options_are_refused(env_id):
    with pytest.raises(ValueError, match=r"difficulty must be one of \['easy', 'medium', 'hard'\]"):
        gym.make(env_id, difficulty="extreme")
    with pytest.raises(ValueError, match="reward_type must be one of"):
        gym.make(env_id, reward_type="shaped")
    env = gym.make(env_id)
    try:
        if "ViaPoint" in env_id:
            with pytest.raises(ValueError, match=r"via_phase must lie in \[0, 1\]"):
                env.reset(options={"via_phase": 1.5})
            with pytest.raises(ValueError, match="via_offset contains NaN"):
                env.reset(options={"via_offset": [np.nan, 0.0]})
            with pytest.raises(ValueError, match="via_offset must be at most"):
                env.reset(options={"via_offset": [0.5, 0.0]})
        else:
            with pytest.raises(ValueError, match="MAX_VELOCITY_CHANGE"):
                env.reset(options={"pushes": [[0.5, 1.0, 0.0, 0.0]]})
            with pytest.raises(ValueError, match="surface_motion must be"):
                env.reset(options={"surface_motion": [2.0, 1.0, 0.0, 0.0, 0.0]})
        with pytest.raises(ValueError, match="name must be 'constant' or 'oracle'"):
            env.reset(seed=0)
            env.unwrapped.reference_action("best", None)
    finally:
        env.close()
