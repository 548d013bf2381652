"""The fast step path changes no trajectory: KUKA episodes equal a recorded reference.

``tests/data/kuka_env_reference.npz`` was recorded by :func:`record`
(``OPENBLAS_NUM_THREADS=1 python tests/test_envs_speed_equivalence.py PATH``, one BLAS
thread as in the tests: the polishing prior's track differs in its last bits with the
thread count) from the numpy implementation of commit b21177f, before the controller,
guard, reward and pybullet calls of a step were fused.
Each of the four id/action-type pairs runs one whole default episode of seeded uniform
actions and one of a held box-edge action with a 120 N elbow push (which drives the
writing ``joint_tanh`` arm onto its joint-limit barrier, so that the guard's active-set
path is compared too). Rewards and log-likelihoods are compared at every step, joint
states, tool positions and observations every tenth step and at the last one.
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)

REFERENCE = Path(__file__).parent / "data" / "kuka_env_reference.npz"
IDS = {"writing": "spil/KukaWriting-v0", "polishing": "spil/KukaPolishing-v0"}
ACTION_TYPES = ("cartesian_residual", "joint_tanh")
SCENARIOS = ("random", "held")
EVERY = 10


def rollout(env_id: str, action_type: str, scenario: str) -> dict[str, np.ndarray]:
    """One default episode from ``reset(seed=0)``; per-step figures as arrays."""
    env = gym.make(env_id, action_type=action_type)
    u = env.unwrapped
    rng = np.random.default_rng(7)
    shape = env.action_space.shape
    held = np.where(np.arange(shape[0]) % 2 == 0, 1.0, -1.0)
    rec: dict[str, list] = {k: [] for k in ("obs", "reward", "q", "dq", "x", "log_likelihood")}
    rec["saturated"] = []
    try:
        env.reset(seed=0)
        for k in range(u.n_steps):
            if scenario == "random":
                a = rng.uniform(-1.0, 1.0, shape)
            else:
                a = held
                if k == u.n_steps // 4:
                    u.apply_external_force([0.0, 0.0, 120.0], 0.3)
            obs, reward, _, _, info = env.step(a)
            q, dq = u.robot.joint_state()
            for key, value in (
                ("obs", obs),
                ("reward", reward),
                ("q", q),
                ("dq", dq),
                ("x", info["tool_position"]),
                ("log_likelihood", info["reward_log_likelihood"]),
                ("saturated", info["joint_limit_guard_saturated"]),
            ):
                rec[key].append(value)
    finally:
        env.close()
    out = {k: np.array(v) for k, v in rec.items()}
    idx = np.r_[np.arange(0, len(out["q"]), EVERY), len(out["q"]) - 1]
    for key in ("obs", "q", "dq", "x"):
        out[key] = out[key][idx]
    return out


def record(path: str | Path) -> None:
    """Write the reference fixture from the code as it is now."""
    out: dict[str, np.ndarray] = {"format_version": np.array(1), "every": np.array(EVERY)}
    for name, env_id in IDS.items():
        for action_type in ACTION_TYPES:
            for scenario in SCENARIOS:
                for key, value in rollout(env_id, action_type, scenario).items():
                    out[f"{name}/{action_type}/{scenario}/{key}"] = value
    np.savez_compressed(path, **out)


@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE, allow_pickle=False) as f:
        assert int(f["format_version"]) == 1 and int(f["every"]) == EVERY
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("action_type", ACTION_TYPES)
@pytest.mark.parametrize("name", list(IDS))
def test_episode_equals_the_recorded_reference(reference, name, action_type, scenario):
    got = rollout(IDS[name], action_type, scenario)
    prefix = f"{name}/{action_type}/{scenario}/"
    for key in ("reward", "log_likelihood", "q", "dq", "x"):
        want = reference[prefix + key]
        assert got[key].shape == want.shape, key
        np.testing.assert_allclose(got[key], want, rtol=1e-9, atol=1e-9, err_msg=key)
    # float32 observations: one float32 rounding step at most
    np.testing.assert_allclose(got["obs"], reference[prefix + "obs"], rtol=2e-7, atol=1e-9)
    np.testing.assert_array_equal(got["saturated"], reference[prefix + "saturated"])


if __name__ == "__main__":
    record(sys.argv[1])
