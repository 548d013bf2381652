"""``SurfaceTask.contact_geometry`` (one call per physics tick) equals ``normal`` and
``target_orientation`` exactly, for every task's override, over scales of the tool point;
so does the ball's plain-float ``signed_distance`` its numpy formula."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spil.envs.core.task import SurfaceTask
from spil.envs.core.variation import TranslatedTask
from spil.envs.kuka.polishing import BALL_CENTRE, BALL_RADIUS, PolishingTask
from spil.envs.kuka.writing import BOARD_CENTRE, WritingTask


@pytest.fixture(scope="module")
def tasks():
    polishing, writing = PolishingTask(), WritingTask()
    moved = TranslatedTask(polishing)
    moved.offset = np.array([0.013, -0.02, 0.007])
    return {"polishing": polishing, "writing": writing, "moved": moved}


_unit = st.floats(-1.0, 1.0, allow_nan=False)
_scale = st.sampled_from([1e-9, 1e-4, 1e-2, 0.3, 1.0, 1e3])


@settings(max_examples=80, deadline=None)
@given(
    u=st.tuples(_unit, _unit, _unit),
    s=_scale,
    name=st.sampled_from(["polishing", "writing", "moved"]),
)
def test_contact_geometry_is_the_normal_and_target_orientation(tasks, u, s, name):
    task = tasks[name]
    centre = BOARD_CENTRE if name == "writing" else BALL_CENTRE
    direction = np.array(u)
    if np.linalg.norm(direction) < 1e-3:
        direction = np.array([0.0, 0.0, 1.0])
    x = centre + s * direction
    normal, target = task.contact_geometry(tuple(x.tolist()))
    ref_normal, ref_target = SurfaceTask.contact_geometry(task, tuple(x.tolist()))
    # to the rounding of a 3-vector dot's summation order (equal with this machine's BLAS)
    close = {"rtol": 0.0, "atol": 1e-15}
    np.testing.assert_allclose(normal, ref_normal, **close)
    np.testing.assert_allclose(target, ref_target, **close)
    np.testing.assert_allclose(normal, np.asarray(task.normal(x), dtype=float), **close)
    np.testing.assert_allclose(target, np.asarray(task.target_orientation(x)), **close)
    if name == "polishing":  # its plain-float distance is the numpy formula's
        d = x - BALL_CENTRE
        ref = float(np.sqrt(d @ d)) - BALL_RADIUS
        assert task.signed_distance(x) == pytest.approx(ref, rel=1e-15, abs=1e-16)
        assert task.signed_distance(tuple(x.tolist())) == task.signed_distance(x)
    for a in (normal, target):  # what the compiled ticks take: fresh float64, writable
        assert a.dtype == np.float64 and a.flags.writeable


def test_contact_geometry_returns_fresh_arrays(tasks):
    task = tasks["writing"]
    n1, t1 = task.contact_geometry((0.5, 0.0, 0.2))
    n1[:] = 0.0
    t1[:] = 0.0
    n2, t2 = task.contact_geometry((0.5, 0.0, 0.2))
    np.testing.assert_array_equal(n2, [0.0, 0.0, 1.0])
    assert np.linalg.norm(t2) == pytest.approx(1.0)
