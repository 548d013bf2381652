"""What a rendered frame shows: the whole trace so far (one line at any control rate), the
target path and the via-points, each in its own colour, inside the picture of the task's
own camera, for the writing, polishing and iCub envs. Budget: a few seconds (short
episodes, small frames)."""

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.markers import INK_RGBA, PARKED, PRIOR_RGBA, VIA_RGBA

SIZE = {"render_width": 240, "render_height": 180}


def _placed(sim, bodies):
    c = sim.bullet
    pos = np.array([c.getBasePositionAndOrientation(b)[0] for b in bodies])
    return pos[pos[:, 2] > PARKED[2] + 1.0]


def _marker_pixels(u, frame):
    """The frame's pixels the markers make (those that change when they are parked),
    classified by the nearest marker colour."""
    c, m = u.sim.bullet, u.markers if hasattr(u, "markers") else u._markers
    saved = {b: c.getBasePositionAndOrientation(b)[0] for b in m._prior + m._via + m._ink}
    for b in saved:
        c.resetBasePositionAndOrientation(b, list(PARKED), [0, 0, 0, 1])
    bare = u.sim.render()
    for b, p in saved.items():
        c.resetBasePositionAndOrientation(b, p, [0, 0, 0, 1])
    changed = np.any(frame != bare, axis=-1)
    colours = np.array([PRIOR_RGBA[:3], VIA_RGBA[:3], INK_RGBA[:3]])
    pix = frame[changed].astype(float) / 255.0
    # shading scales a colour: compare directions (normalised) and brightness ordering
    hue = pix / np.maximum(np.linalg.norm(pix, axis=1, keepdims=True), 1e-6)
    ref = colours / np.linalg.norm(colours, axis=1, keepdims=True)
    nearest = np.argmax(hue @ ref.T, axis=1)
    return changed, {
        name: int(np.sum(nearest == i)) for i, name in enumerate(("target", "via", "trace"))
    }


@pytest.mark.parametrize("env_id", ["spil/KukaWriting-v0", "spil/KukaPolishing-v0"])
def test_a_kuka_frame_shows_trace_target_and_via_points_in_view(env_id):
    env = gym.make(env_id, render_mode="rgb_array", control_hz=20.0, **SIZE)
    try:
        u = env.unwrapped
        env.reset(seed=0)
        k = u.n_steps // 2
        mean, tangent = u.track.means[k], u.track.means[k + 1] - u.track.means[k - 1]
        across = np.cross(u.task.normal(mean), tangent)
        via = mean + 0.02 * across / np.linalg.norm(across)
        env.reset(seed=0, options={"via_points": [(k / u.control_hz, via)]})
        start = u._x.copy()
        for _ in range(int(0.7 * u.n_steps)):
            _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
        frame = env.render()
        ink = _placed(u.sim, u.markers._ink)
        # the whole trace so far: one chain of dots from the start to the tool, 3 mm apart
        assert np.linalg.norm(ink[0] - start) < 3e-3
        assert np.linalg.norm(ink[-1] - info["tool_position"]) < 3e-3
        assert np.max(np.linalg.norm(np.diff(ink, axis=0), axis=1)) <= 3e-3 + 1e-9
        changed, counts = _marker_pixels(u, frame)
        assert min(counts.values()) >= 15, counts  # each of the three is in the picture
        rows, cols = np.nonzero(changed)  # and the picture frames the task
        assert rows.min() > 0 and cols.min() > 0
        assert rows.max() < frame.shape[0] - 1 and cols.max() < frame.shape[1] - 1
    finally:
        env.close()


def test_the_icub_frame_shows_the_hands_trace_and_its_target_path():
    env = gym.make("spil/ICubSequencing-v0", render_mode="rgb_array", **SIZE)
    try:
        u = env.unwrapped
        env.reset(seed=0)
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        for _ in range(u.n_steps // 2):
            env.step(zero)
        frame = env.render()
        ink = _placed(u.sim, u._markers._ink)
        assert np.linalg.norm(ink[-1] - u._x) < 5e-3  # the trace reaches the hand
        assert np.max(np.linalg.norm(np.diff(ink, axis=0), axis=1)) <= 5e-3 + 1e-9
        changed, counts = _marker_pixels(u, frame)
        assert counts["target"] >= 15 and counts["trace"] >= 15, counts
        env.reset(seed=0)  # a new episode starts a new trace
        assert len(_placed(u.sim, u._markers._ink)) == 1
    finally:
        env.close()
