"""The fast step path changes no trajectory: KUKA episodes equal a recorded reference.

``tests/data/kuka_env_reference.npz`` was recorded by :func:`record`
(``OPENBLAS_NUM_THREADS=1 python tests/test_envs_speed_equivalence.py PATH``, one BLAS
thread as in the tests: the polishing prior's track differs in its last bits with the
thread count) from the numpy implementation of commit b21177f, before the controller,
guard, reward and pybullet calls of a step were fused.
Each of the four id/action-type pairs runs one whole default episode, either of seeded
uniform actions or of a held box-edge action with a 120 N elbow push (the writing
``joint_tanh`` one drives the arm onto its joint-limit barrier, so that the guard's
active-set path is compared too); see :data:`EPISODES`. Rewards and log-likelihoods are
compared at every step, joint states, tool positions and observations every tenth step
and at the last one. The compiled ticks are compared with their numpy twins below.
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
# (env, action type, scenario): every pair once, both scenarios for each id and action type
EPISODES = (
    ("writing", "cartesian_residual", "random"),
    ("writing", "joint_tanh", "held"),  # the guard's brake acts
    ("polishing", "cartesian_residual", "held"),
    ("polishing", "joint_tanh", "random"),
)
EVERY = 10


def rollout(
    env_id: str, action_type: str, scenario: str, backend: str = "auto"
) -> dict[str, np.ndarray]:
    """One default episode from ``reset(seed=0)``; per-step figures as arrays."""
    env = gym.make(env_id, action_type=action_type, backend=backend)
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
    for name, action_type, scenario in EPISODES:
        for key, value in rollout(IDS[name], action_type, scenario).items():
            out[f"{name}/{action_type}/{scenario}/{key}"] = value
    np.savez_compressed(path, **out)


@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE, allow_pickle=False) as f:
        assert int(f["format_version"]) == 1 and int(f["every"]) == EVERY
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize(("name", "action_type", "scenario"), EPISODES)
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


# ---------------------------------------------------------------- compiled ticks
kernels = pytest.importorskip("spil.envs.core._tick_kernels")


def _tick_case(rng: np.random.Generator, n: int = 7, scale: float = 1.0, near_limit=False):
    """A random tick: SPD mass matrix, full-rank Jacobian, state, segment, orientations."""
    from spil.envs.core.control import PassiveDSController, PassiveDSGains
    from spil.envs.core.limits import JointLimitGuard

    lower, upper = -np.full(n, 2.0), np.full(n, 2.0)
    effort = np.full(n, 300.0)
    a = rng.normal(size=(n, n))
    m = a @ a.T / n + 0.05 * np.eye(n)
    q = rng.uniform(-1.8, 1.8, n)
    if near_limit:
        q[rng.integers(n)] = upper[0] - 0.03 - rng.uniform(-0.01, 0.01)
    dq = scale * rng.normal(size=n)
    ctrl = PassiveDSController(PassiveDSGains(), rng.uniform(-1, 1, n), 1.0 / 240.0)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    target = quat + 0.3 * rng.normal(size=4)
    target /= np.linalg.norm(target)
    ctrl.reset(quat + 0.05 * rng.normal(size=4))
    guard = JointLimitGuard(lower, upper, effort, 1.0 / 240.0)
    if rng.uniform() < 0.7:  # a previous prediction: the observer acts
        guard.state[0] = 1.0
        guard._predicted[:] = dq + 0.01 * scale * rng.normal(size=n)
    return {
        "q": q,
        "dq": dq,
        "x": rng.uniform(-0.5, 0.5, 3),
        "quat": quat,
        "jac": rng.normal(size=(6, n)),
        "m": m,
        "bias": scale * rng.normal(size=n),
        "seg": rng.normal(scale=0.1, size=(4, 3)),
        "w": float(rng.uniform()),
        "extra": rng.uniform(-0.05, 0.05, 3),
        "normal": np.array([0.0, 0.0, 1.0]),
        "target": target,
        "ctrl": ctrl,
        "guard": guard,
    }


def _numpy_ds_tick(c: dict) -> np.ndarray:
    """The numpy path of CartesianResidualAction.run for one tick (control + guard)."""
    seg, w = c["seg"], c["w"]
    mu = seg[0] + w * (seg[1] - seg[0])
    v = seg[2] + w * (seg[3] - seg[2])
    ctrl = c["ctrl"]
    desired = ctrl.desired_velocity(c["x"], mu, v, c["extra"] - 0.01 * c["normal"])
    tau = ctrl.torques(
        c["q"], c["dq"], c["jac"], c["m"], c["bias"], desired, c["quat"], c["target"]
    )
    return c["guard"].torques(tau, c["q"], c["dq"], c["m"], c["bias"])


def _compiled_ds_tick(c: dict) -> np.ndarray:
    ctrl, guard, seg = c["ctrl"], c["guard"], c["seg"]
    code = kernels.passive_ds_tick(
        c["q"], c["dq"], c["x"], c["quat"], c["jac"], c["m"], c["bias"],
        seg[0], seg[1], seg[2], seg[3], c["w"], c["extra"], 0.01, c["normal"], c["target"],
        ctrl.params, ctrl.state, guard.params, guard.state,
    )  # fmt: skip
    return _finish(code, c)


def _finish(code: int, c: dict) -> np.ndarray:
    assert code == 0
    return c["guard"].torque.copy()


def _copy_case(c: dict) -> dict:
    import copy

    return copy.deepcopy(c)


def _assert_same_tick(a: dict, b: dict, tau_a: np.ndarray, tau_b: np.ndarray) -> None:
    scale = max(1.0, float(np.abs(tau_a).max()))
    np.testing.assert_allclose(tau_b, tau_a, rtol=0, atol=1e-11 * scale)
    ga, gb = a["guard"], b["guard"]
    assert (ga.active, ga.saturated) == (gb.active, gb.saturated)
    for key in ("_predicted", "_disturbance"):
        va, vb = getattr(ga, key), getattr(gb, key)
        np.testing.assert_allclose(vb, va, rtol=0, atol=1e-11 * max(1.0, np.abs(va).max()))


@pytest.mark.parametrize("scale", [1e-3, 1.0, 30.0])
@pytest.mark.parametrize("near_limit", [False, True])
def test_compiled_passive_ds_tick_equals_the_numpy_classes(scale, near_limit):
    rng = np.random.default_rng(int(scale * 1000) + near_limit)
    braked = 0
    for _ in range(20):
        case = _tick_case(rng, scale=scale, near_limit=near_limit)
        twin = _copy_case(case)
        tau_numpy = _numpy_ds_tick(case)
        tau_compiled = _compiled_ds_tick(twin)
        _assert_same_tick(case, twin, tau_numpy, tau_compiled)
        np.testing.assert_allclose(twin["ctrl"].state, case["ctrl"].state, rtol=0, atol=1e-15)
        braked += case["guard"].active
    if near_limit:
        assert braked > 0  # the active-set brake was compared too


@pytest.mark.parametrize("scale", [1e-3, 1.0, 30.0])
@pytest.mark.parametrize("near_limit", [False, True])
def test_compiled_servo_tick_equals_the_numpy_classes(scale, near_limit):
    from spil.envs.core.control import JointServoController

    rng = np.random.default_rng(7 + int(scale * 1000) + near_limit)
    for _ in range(20):
        case = _tick_case(rng, scale=scale, near_limit=near_limit)
        servo = JointServoController(np.full(7, -1.9), np.full(7, 1.9))
        q_target, dq_ff = rng.uniform(-1.9, 1.9, 7), scale * rng.normal(size=7)
        twin = _copy_case(case)
        tau = servo.torques(case["q"], case["dq"], q_target, dq_ff, case["m"], case["bias"])
        tau_numpy = case["guard"].torques(tau, case["q"], case["dq"], case["m"], case["bias"])
        code = kernels.servo_tick(
            twin["q"], twin["dq"], q_target, dq_ff, twin["m"], twin["bias"],
            servo.params, twin["guard"].params, twin["guard"].state,
        )  # fmt: skip
        _assert_same_tick(case, twin, tau_numpy, _finish(code, twin))


def test_compiled_ticks_report_a_singular_system():
    rng = np.random.default_rng(0)
    case = _tick_case(rng)
    case["m"] = np.full((7, 7), np.nan)
    ctrl, guard, seg = case["ctrl"], case["guard"], case["seg"]
    before = ctrl.state.copy(), guard.state.copy()
    code = kernels.passive_ds_tick(
        case["q"], case["dq"], case["x"], case["quat"], case["jac"], case["m"], case["bias"],
        seg[0], seg[1], seg[2], seg[3], 0.5, case["extra"], 0.01, case["normal"],
        case["target"], ctrl.params, ctrl.state, guard.params, guard.state,
    )  # fmt: skip
    assert code == -1  # and nothing changed: the numpy tick runs instead
    np.testing.assert_array_equal(ctrl.state, before[0])
    np.testing.assert_array_equal(guard.state, before[1])


def test_the_numpy_path_gives_the_same_episode(reference):
    """The numpy backend (``SPIL_DISABLE_NUMBA``'s) reproduces the reference too."""
    got = rollout(IDS["writing"], "joint_tanh", "held", backend="python")
    np.testing.assert_allclose(
        got["q"], reference["writing/joint_tanh/held/q"], rtol=1e-9, atol=1e-9
    )


@pytest.mark.parametrize("name", list(IDS))
def test_compiled_servo_reference_equals_the_numpy_step(name):
    """``JointTanhAction.reference`` then ``targets``, at random states, targets and actions
    (box edge and beyond the band included), against the compiled step."""
    env = gym.make(IDS[name], action_type="joint_tanh")
    try:
        am = env.unwrapped.action_map
        task = env.unwrapped.task
        rng = np.random.default_rng(3)
        lim = env.unwrapped.robot.limits
        for _ in range(30):
            q = rng.uniform(lim.lower - 0.05, lim.upper + 0.05)
            x = rng.uniform(-0.5, 0.8, 3)
            quat = rng.normal(size=4)
            quat /= np.linalg.norm(quat)
            jac = rng.normal(size=(6, 7))
            mu, v = x + rng.normal(scale=0.05, size=3), rng.normal(scale=0.1, size=3)
            a = rng.choice([-1.0, 1.0], 7) if rng.uniform() < 0.3 else rng.uniform(-1, 1, 7)
            q_ref, dq_ff = am.reference(q, x, quat, jac, mu, v)
            q_target = am.targets(q_ref, a)
            got_t, got_ff = np.zeros(7), np.zeros(7)
            ok = kernels.servo_reference(
                q, x, quat, jac, mu, v,
                np.array(task.normal(x)), task.target_orientation(x), am.push_speed, a, am.scale,
                am._map_params, got_t, got_ff,
            )  # fmt: skip
            assert ok
            np.testing.assert_allclose(got_ff, dq_ff, rtol=0, atol=1e-11 * np.abs(dq_ff).max())
            np.testing.assert_allclose(got_t, q_target, rtol=0, atol=1e-11)
    finally:
        env.close()
