"""Mean update (Eq. 10.16) and the exploration updates."""

import numpy as np
import pytest

from spil._util.linalg import is_spd
from spil.policy_search.updates import (
    BlockDiagonalAdaptation,
    DecayingExploration,
    DiagonalAdaptation,
    FixedExploration,
    FullAdaptation,
    joint_block_labels,
    make_exploration,
    weighted_mean_update,
)


def _samples(n=6, L=5, seed=0):
    rng = np.random.default_rng(seed)
    mean = rng.standard_normal(n)
    samples = mean + 0.1 * rng.standard_normal((L, n))
    w = rng.uniform(size=L)
    return mean, samples, w / w.sum()


def test_mean_update_is_eq_10_16():
    mean, samples, w = _samples()
    expected = mean + sum(w[l] * (samples[l] - mean) for l in range(len(w)))
    np.testing.assert_allclose(weighted_mean_update(mean, samples, w), expected, rtol=1e-13)
    one_hot = np.eye(len(w))[2]
    np.testing.assert_allclose(weighted_mean_update(mean, samples, one_hot), samples[2])


def test_fixed_and_decay():
    mean, samples, w = _samples()
    cov = 1e-2 * np.eye(6)
    np.testing.assert_array_equal(FixedExploration().update(cov, mean, samples, w, 0), cov)
    dec = DecayingExploration(decay=0.5, floor=3e-3)
    out = cov
    for it in range(5):
        out = dec.update(out, mean, samples, w, it)
    np.testing.assert_allclose(np.diag(out), 3e-3)  # floored


def test_diagonal_adaptation_matches_weighted_second_moment():
    mean, samples, w = _samples()
    out = DiagonalAdaptation(learning_rate=1.0, floor=1e-12).update(np.eye(6), mean, samples, w, 0)
    np.testing.assert_allclose(np.diag(out), w @ (samples - mean) ** 2, rtol=1e-12)
    assert np.count_nonzero(out - np.diag(np.diag(out))) == 0


def test_block_adaptation_is_block_diagonal_spd_and_floored():
    n_basis, n_joints = 3, 4
    labels = joint_block_labels(n_basis, n_joints)
    np.testing.assert_array_equal(labels[:4], [0, 1, 2, 3])
    mean, samples, w = _samples(n=n_basis * n_joints, L=2)
    upd = BlockDiagonalAdaptation(labels, learning_rate=1.0, floor=1e-3)
    out = upd.update(np.eye(12), mean, samples, w, 0)
    assert is_spd(out)
    assert np.all(out[labels[:, None] != labels[None, :]] == 0)
    for j in range(n_joints):
        idx = np.flatnonzero(labels == j)
        # Two samples give a rank-1 block: its small eigenvalues sit on the floor.
        assert np.linalg.eigvalsh(out[np.ix_(idx, idx)]).min() == pytest.approx(1e-3)


def test_full_adaptation_collapse_is_prevented_by_the_floor():
    mean, samples, w = _samples(n=35, L=5)
    cov = 1e-2 * np.eye(35)
    upd = FullAdaptation(learning_rate=1.0, floor=1e-5)
    for it in range(10):
        cov = upd.update(cov, mean, samples, w, it)
    eig = np.linalg.eigvalsh(cov)
    assert is_spd(cov) and eig.min() >= 1e-5 * (1 - 1e-9)
    # rank <= 5 scatter: at least 30 eigenvalues are at the floor (the collapse).
    assert np.sum(np.isclose(eig, 1e-5)) >= 30


def test_bad_options():
    with pytest.raises(ValueError, match="decay"):
        DecayingExploration(decay=1.5)
    with pytest.raises(ValueError, match="learning_rate"):
        DiagonalAdaptation(learning_rate=2.0)
    with pytest.raises(ValueError, match="floor"):
        DiagonalAdaptation(floor=0.0)
    with pytest.raises(ValueError, match="labels"):
        BlockDiagonalAdaptation([0.5, 1.5])
    with pytest.raises(ValueError, match="labels has"):
        BlockDiagonalAdaptation([0, 1]).update(
            np.eye(3), np.zeros(3), np.zeros((2, 3)), np.array([0.5, 0.5]), 0
        )
    with pytest.raises(TypeError, match="bad options"):
        make_exploration({"kind": "diagonal", "decay": 0.3})
    with pytest.raises(ValueError, match="kind"):
        make_exploration("cma")
    with pytest.raises(ValueError, match="samples"):
        weighted_mean_update(np.zeros(3), np.zeros((5, 4)), np.full(5, 0.2))
