"""Two via-points at one time are refused the same way on every KUKA task: the writing
prior's hard via-points have no solution there, and the polishing prior (soft via-points)
used to average them silently. Budget: a few seconds."""

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.priors import MIN_VIA_POINT_GAP, parse_via_points


@pytest.mark.parametrize("env_id", ["spil/KukaWriting-v0", "spil/KukaPolishing-v0"])
def test_two_via_points_at_one_time_are_refused(env_id):
    env = gym.make(env_id)
    try:
        env.reset()
        unwrapped = env.unwrapped
        p = unwrapped.track.means[unwrapped.n_steps // 2]
        for gap in (0.0, 0.5 * MIN_VIA_POINT_GAP):
            both = [(2.0 + gap, p + 0.01), (1.0, p), (2.0, p)]  # unsorted: indices as given
            with pytest.raises(
                ValueError, match=r"via_points\[[02]\] and via_points\[[02]\] are at the same time"
            ):
                env.reset(options={"via_points": both})
            with pytest.raises(ValueError, match="same time"):
                gym.make(env_id, via_points=both)
        # apart by more than the gap: both kept, in time order, and met at their steps
        env.reset(options={"via_points": [(2.01, p), (2.0, p)]})
        assert [v.time for v in unwrapped.via_points] == [2.0, 2.01]
        # a prior adapted twice checks the merged set too
        with pytest.raises(ValueError, match="same time"):
            unwrapped.prior.with_via_points([(2.0, p + 0.002)])
    finally:
        env.close()


def test_the_gap_is_below_every_control_step():
    p = np.zeros(3)
    assert len(parse_via_points([(1.0, p), (1.0 + 1.0 / 2000.0, p)], 4.0)) == 2  # 2 kHz steps
