"""Seeded iCub demonstrations, their GMM/GMR task models and the sequenced reference.
Budget: < 15 s (regenerating the shipped file is most of it)."""

import numpy as np
import pytest

from spil._util.linalg import is_spd
from spil.envs.icub.demonstrations import (
    DATA_FILE,
    TASK_DURATIONS,
    TASKS,
    generate_demonstrations,
    load_demonstrations,
)
from spil.envs.icub.robot import DEFAULT_ACTIVE_JOINTS, hand_kinematics
from spil.envs.icub.task import SequencingTask, fit_task_models


@pytest.fixture(scope="module")
def demos():
    return load_demonstrations()


@pytest.fixture(scope="module")
def task():
    return SequencingTask()


def test_shipped_file_is_the_seeded_generator_output(demos):
    # Bit-identical on the machine that wrote it; 1e-12 leaves room for another BLAS's
    # last-digit rounding while catching any change of the generator or the IK.
    fresh = generate_demonstrations(seed=0)
    for name in TASKS:
        np.testing.assert_allclose(fresh[name].positions, demos[name].positions, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fresh[name].joints, demos[name].joints, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(fresh[name].times, demos[name].times)
    assert DATA_FILE.stat().st_size < 200_000
    other = generate_demonstrations(seed=1, n_demos=1)
    assert not np.allclose(other["cleaning"].positions[0], demos["cleaning"].positions[0])


def test_demonstrations_are_real_kinematics_inside_limits(demos):
    kin = hand_kinematics(DEFAULT_ACTIVE_JOINTS)
    for name in TASKS:
        d = demos[name]
        assert d.n_demos == 5 and d.duration == TASK_DURATIONS[name]
        q = d.joint_columns(DEFAULT_ACTIVE_JOINTS)
        assert np.all((q > kin.lower) & (q < kin.upper))
        x = kin.positions(q.reshape(-1, 7)).reshape(d.positions.shape)
        np.testing.assert_allclose(x, d.positions, atol=1e-4)
        # The demonstrations differ from each other.
        assert np.std(d.positions, axis=0).mean() > 2e-3


def test_characteristic_postures(demos):
    roll = DEFAULT_ACTIVE_JOINTS.index("r_shoulder_roll")
    pitch = DEFAULT_ACTIVE_JOINTS.index("torso_pitch")
    pp = demos["pick_and_place"].joint_columns(DEFAULT_ACTIVE_JOINTS)
    clean = demos["cleaning"].joint_columns(DEFAULT_ACTIVE_JOINTS)
    # Elbow out (shoulder abducted) and leaning forward while wiping; elbow low when carrying.
    assert clean[..., roll].mean() > pp[..., roll].mean() + 0.3
    assert clean[..., pitch].mean() > pp[..., pitch].mean() + 0.2
    # Wiping happens on the table, the hand-over above it.
    assert np.ptp(demos["cleaning"].positions[:, 10:-10, 2]) < 0.03
    assert demos["pick_and_place"].positions[:, 35, 2].mean() > 0.68


def test_task_models_reproduce_demonstration_means(demos):
    models = fit_task_models()
    for name in TASKS:
        d = demos[name]
        cart, joint = models[name]
        assert cart.n_components == 5 and joint.n_components == 5
        # Five states smooth the wiping strokes and the fast final withdrawal, so the check is
        # on the RMS deviation from the demonstrations' mean (1.5 cm, 0.05 rad).
        joints = d.joint_columns(DEFAULT_ACTIVE_JOINTS)
        for gmr, y, tol in ((cart, d.positions, 0.015), (joint, joints, 0.05)):
            mean, cov = gmr.predict(d.times[:, None])
            assert is_spd(cov)
            assert np.sqrt(np.mean((mean - y.mean(axis=0)) ** 2)) < tol


def test_sequenced_reference_and_plain_ik_misses_the_postures(task):
    ref = task.reference
    assert ref.cartesian_mean.shape == (201, 3) and is_spd(ref.cartesian_covariance)
    np.testing.assert_allclose(ref.weights.sum(axis=1), 1.0)
    mid = np.argmin(np.abs(task.times - 10.0))
    np.testing.assert_allclose(ref.cartesian_mean[mid], ref.task_cartesian_means[mid, 1], atol=2e-3)
    out = task.rollout(np.zeros((task.n_steps, task.n_joints)))
    assert out["cartesian_error"].max() < 1e-3
    # J^+ = J^T (J J^T)^{-1} is well defined all along: the arm stays far from singular.
    jac = np.array([task.kinematics.forward(q)[1] for q in out["q"]])
    assert np.linalg.cond(jac @ np.swapaxes(jac, 1, 2)).max() < 100
    mix = ref.joint
    window = (task.times >= 8.5) & (task.times <= 11.5)
    diff = out["q"][window] - mix.means[window, 1]
    maha = np.sqrt(np.einsum("ti,tij,tj->t", diff, np.linalg.inv(mix.covariances[window, 1]), diff))
    # The demonstrations sit ~2.3 standard units from their own reference; plain IK is far off.
    assert maha.mean() > 10.0
    assert out["J_KL"] > 1000.0


def test_rollout_cost_interface(task):
    from spil.envs.icub.task import cached_task, n_parameters, rollout_cost

    assert n_parameters() == task.n_parameters == 35
    theta = np.random.default_rng(0).normal(scale=0.1, size=35)
    cost = rollout_cost(theta, seed=3)
    assert cost == rollout_cost(theta, seed=4) == task.rollout_cost(theta.reshape(5, 7))
    assert cached_task() is cached_task()
    with pytest.raises(ValueError, match="O \\* d"):
        task.rollout_cost(np.zeros(34))
    with pytest.raises(ValueError, match="actions must have shape"):
        task.rollout(np.zeros((10, 7)))
    with pytest.raises(ValueError, match="integer"):
        SequencingTask(control_rate=3.33)
    with pytest.raises(ValueError, match="null_std"):
        SequencingTask(null_std=-1.0)


def test_per_step_kl_matches_generic_variational_kl(task):
    from spil.envs.icub.ik import null_space_covariance
    from spil.imitation.gmm_kl import kl_gmm_gaussian

    actions = np.random.default_rng(1).uniform(-0.5, 0.5, size=(task.n_steps, 7))
    out = task.rollout(actions)
    steps = np.arange(1, task.n_steps + 1)
    q = out["q"][1:]
    jac = np.array([task.kinematics.forward(qi)[1] for qi in q])
    cov = null_space_covariance(jac, task.reference.cartesian_covariance[steps], task.null_std)
    mix = task.reference.joint
    generic = kl_gmm_gaussian(mix.weights[steps], mix.means[steps], mix.covariances[steps], q, cov)
    np.testing.assert_allclose(out["kl"], generic, rtol=1e-9)
    singles = [task.kl_step(s, qi, ji) for s, qi, ji in zip(steps[:20], q, jac)]
    np.testing.assert_allclose(singles, generic[:20], rtol=1e-9)
    assert np.all(out["kl"] > 0)


def test_kl_at_a_singular_jacobian_raises_instead_of_returning_nan(task):
    q = task.q0
    jac = task.jac0.copy()
    assert np.isfinite(task.kl_step(1, q, jac))
    singular = jac.copy()
    singular[2] = singular[0]  # two equal rows: rank 2, |J J^T| = 0 up to round-off
    flat = jac.copy()
    flat[2] = 0.0  # exactly rank 2
    for bad in (singular, flat):
        with pytest.raises(FloatingPointError, match="rank deficient at step 1"):
            task.kl_step(1, q, bad)
    with pytest.raises(FloatingPointError, match="rank deficient at step 4"):
        task.kl_terms(np.array([3, 4]), np.stack([q, q]), np.stack([jac, flat]))


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda a: a["cleaning_joints"].__setitem__((0, 3, 2), np.nan), "cleaning joints"),
        (lambda a: a.__setitem__("cleaning_joints", a["cleaning_joints"][:, :-1]), "joints"),
        (lambda a: a.__setitem__("pick_and_place_times", a["pick_and_place_times"][::-1]), "inc"),
        (lambda a: a.pop("cleaning_positions"), "cleaning_positions"),
        (lambda a: a.__setitem__("joint_names", a["joint_names"][::-1]), "joint_names"),
        (lambda a: a["pick_and_place_positions"].__setitem__((1, 0, 0), np.inf), "positions"),
    ],
)
def test_a_bad_demonstration_file_is_refused_naming_the_array(tmp_path, edit, match):
    from spil.io import FileFormatError, load_npz, save_npz

    arrays = {k: np.array(v) for k, v in load_npz(DATA_FILE).items()}
    edit(arrays)
    save_npz(tmp_path / "demos.npz", **arrays)
    with pytest.raises(FileFormatError, match=match):
        load_demonstrations(tmp_path / "demos.npz")
