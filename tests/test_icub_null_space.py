"""The iCub promise: no action disturbs the hand's task, at every allowed ``max_null_speed``,
and joints stay inside their limits (read back from pybullet).

Budget: about 15 s (64 held sign patterns and a random/huge episode per speed).
"""

import itertools

import numpy as np
import pytest

from spil.envs.icub.env import MAX_NULL_SPEED, ICubSequencingEnv

TOL = 1e-4  # m, the IK tolerance of the default task
PATTERNS = np.array(list(itertools.product([-1.0, 1.0], repeat=7)))


@pytest.mark.parametrize("speed", [0.25, MAX_NULL_SPEED])
def test_held_box_edge_and_huge_actions_never_break_tracking_or_limits(speed):
    env = ICubSequencingEnv(max_null_speed=speed)
    rng = np.random.default_rng(int(speed * 100))
    # The 3 patterns that broke tracking at 0.25 before the null-space band, 29 others.
    chosen = [62, 83, 93, *rng.choice(len(PATTERNS), 29, replace=False)]
    worst_error, worst_margin = 0.0, np.inf
    body = env.robot
    try:
        for i, p in enumerate(chosen + [None, None]):
            env.reset()
            done, k = False, 0
            while not done:
                if p is not None:
                    a = PATTERNS[p]
                elif i % 2:
                    a = rng.uniform(-1, 1, 7)
                else:
                    a = rng.choice([-1e6, 1e6], 7)  # the task clips it to +-1
                *_, done, info = env.step(a)
                worst_error = max(worst_error, info["cartesian_error"])
                if k % 10 == 0:
                    _ = env.sim  # syncs the pybullet body to the IK configuration
                    q = body.positions()
                    worst_margin = min(
                        worst_margin, float(np.min(np.minimum(q - body.lower, body.upper - q)))
                    )
                k += 1
    finally:
        env.close()
    assert worst_error <= TOL * (1 + 1e-6), worst_error
    assert worst_margin > 0.0


def test_without_the_band_held_patterns_lose_the_path(monkeypatch):
    """The full null-space command, clipped at the tanh caps (the rule before the band):
    pattern 83 of the 128 loses the path by 0.67 m at the default speed."""
    from spil.envs.icub.ik import NullSpaceIK

    monkeypatch.setattr(NullSpaceIK, "null_scale", lambda self, p, n: 1.0)
    env = ICubSequencingEnv()
    try:
        env.reset()
        done, worst = False, 0.0
        while not done:
            *_, done, info = env.step(PATTERNS[83])
            worst = max(worst, info["cartesian_error"])
        assert worst > 0.1  # metres: the promise needs the band
    finally:
        env.close()
