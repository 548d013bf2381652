"""pycma behind the ask/tell interface: same rollout protocol, replay-based resume."""

import numpy as np
import pytest

from spil.policy_search.cma_es import CMAES
from spil.policy_search.runner import run_policy_search
from spil.policy_search.toy import Quadratic, ToySequencingCost


@pytest.mark.parametrize("diagonal", [False, True])
def test_cma_improves_toy_and_is_seeded(diagonal):
    cost = ToySequencingCost(T=50)
    a = run_policy_search(
        CMAES(np.zeros(35), 0.1, diagonal=diagonal, seed=2), cost, 40, progress=False
    )
    b = run_policy_search(
        CMAES(np.zeros(35), 0.1, diagonal=diagonal, seed=2), cost, 40, progress=False
    )
    np.testing.assert_array_equal(a.mean_cost, b.mean_cost)
    assert a.rollouts[-1] == 200
    assert a.mean_cost[-1] < 0.5 * a.mean_cost[0]


def test_cma_resume_by_replay_is_bit_identical(tmp_path):
    cost = ToySequencingCost(T=50)
    reference = run_policy_search(CMAES(np.zeros(35), seed=4), cost, 12, progress=False)

    calls = {"n": 0}

    def crashing(theta, seed):
        calls["n"] += 1
        if calls["n"] == 33:
            raise KeyboardInterrupt
        return cost(theta, seed)

    with pytest.raises(KeyboardInterrupt):
        run_policy_search(
            CMAES(np.zeros(35), seed=4),
            crashing,
            12,
            checkpoint_dir=tmp_path,
            checkpoint_every=1,
            progress=False,
        )
    resumed = run_policy_search(
        CMAES(np.zeros(35), seed=4), cost, 12, checkpoint_dir=tmp_path, progress=False
    )
    assert resumed.resumed_from > 0
    np.testing.assert_array_equal(resumed.mean, reference.mean)
    np.testing.assert_array_equal(resumed.mean_cost, reference.mean_cost)


def test_cma_failed_rollouts_and_validation():
    opt = CMAES(np.zeros(3), seed=0, popsize=4)
    x = opt.ask()
    opt.tell(x, [np.nan, 1.0, 2.0, np.inf])
    assert np.all(np.isfinite(opt.mean_))
    with pytest.raises(ValueError, match="no rollout"):
        opt.tell(opt.ask(), [np.nan] * 4)
    with pytest.raises(ValueError, match="popsize"):
        CMAES(np.zeros(3), popsize=1)
    with pytest.raises(ValueError, match="constructor"):
        CMAES(np.zeros(3), options={"seed": 3})
    with pytest.raises(TypeError):
        CMAES(np.zeros(3), sigma=0.1)
    with pytest.raises(ValueError):  # pycma validates its own option names
        CMAES(np.zeros(3), options={"not_an_option": 1})
    q = Quadratic(np.ones(3))
    assert q(np.ones(3)) == 0.0


def test_missing_pycma_says_which_extra_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "cma", None)  # makes `import cma` raise ImportError
    with pytest.raises(ImportError, match=r"'bench' or 'test' extra.*\.\[bench\]"):
        CMAES(np.zeros(3))
    # Everything else in policy_search works without pycma.
    from spil.policy_search import PI2

    opt = PI2(np.zeros(3), seed=0)
    opt.tell(opt.ask(), np.arange(5.0))
