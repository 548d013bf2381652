"""BulletSim: client isolation, snapshots, silenced C output, headless rendering, close.

Budget: about 3 s.
"""

import ctypes
import os

import numpy as np
import pybullet
import pytest

from spil.envs.core.sim import BulletSim, Camera, flush_c_streams, silenced_c_output

KUKA = "kuka_iiwa/model.urdf"


def _free_fall(sim: BulletSim, body: int, n: int) -> np.ndarray:
    c = sim.client
    joints = list(range(c.getNumJoints(body)))
    c.setJointMotorControlArray(body, joints, c.VELOCITY_CONTROL, forces=[0.0] * len(joints))
    sim.step(n)
    return np.array([s[0] for s in c.getJointStates(body, joints)])


def test_each_sim_has_its_own_client_and_bodies():
    a, b = BulletSim(), BulletSim()
    try:
        assert a.client._client != b.client._client
        a.load_urdf("robot", KUKA)
        assert a.client.getNumBodies() == 1
        assert b.client.getNumBodies() == 0
        b.create_box("box", (0.1, 0.1, 0.1), position=(1.0, 0.0, 0.0))
        assert a.client.getNumBodies() == 1
    finally:
        a.close()
        b.close()


def test_stepping_one_sim_leaves_the_other_untouched():
    a, b = BulletSim(), BulletSim()
    try:
        ra, rb = a.load_urdf("robot", KUKA), b.load_urdf("robot", KUKA)
        qa = _free_fall(a, ra, 50)
        qb = np.array([s[0] for s in b.client.getJointStates(rb, list(range(7)))])
        assert np.abs(qa).max() > 1e-3  # a moved
        np.testing.assert_array_equal(qb, np.zeros(7))  # b did not
    finally:
        a.close()
        b.close()


def test_restore_state_replays_bit_identically():
    sim = BulletSim()
    try:
        body = sim.load_urdf("robot", KUKA)
        sim.create_box("board", (0.2, 0.2, 0.01), position=(0.5, 0.0, 0.3))
        sim.save_state()
        first = _free_fall(sim, body, 120)
        sim.restore_state()
        second = _free_fall(sim, body, 120)
        np.testing.assert_array_equal(first, second)
        assert sim.client.getNumBodies() == 2  # nothing reloaded
    finally:
        sim.close()


def test_unknown_state_and_body_raise():
    sim = BulletSim()
    try:
        with pytest.raises(KeyError, match="save_state"):
            sim.restore_state("nope")
        with pytest.raises(KeyError, match="no body named"):
            sim.body("nope")
        sim.create_box("box", (0.1, 0.1, 0.1), position=(0, 0, 0))
        with pytest.raises(ValueError, match="already exists"):
            sim.create_box("box", (0.1, 0.1, 0.1), position=(0, 0, 0))
        with pytest.raises(FileNotFoundError):
            sim.load_urdf("missing", "/no/such/file.urdf")
    finally:
        sim.close()


_NO_INERTIA_URDF = (
    '<robot name="x"><link name="a"/><link name="b"><visual><geometry><box size="1 1 1"/>'
    '</geometry></visual></link><joint name="j" type="revolute"><parent link="a"/>'
    '<child link="b"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>'
)


def test_loading_prints_nothing_at_fd_level(tmp_path, capfd):
    urdf = tmp_path / "no_inertia.urdf"
    urdf.write_text(_NO_INERTIA_URDF)
    sim = BulletSim()
    try:
        # Control: the raw client does print pybullet's C-level warnings for this file.
        sim.client.loadURDF(str(urdf))
        flush_c_streams()
        out_raw, err_raw = capfd.readouterr()
        assert "b3Warning" in out_raw + err_raw
        sim.load_urdf("robot", str(urdf))
        sim.load_urdf("kuka", KUKA)
    finally:
        sim.close()
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_silenced_c_output_restores_the_descriptors(capfd):
    with silenced_c_output():
        os.write(1, b"hidden\n")
        os.write(2, b"hidden\n")
        ctypes.CDLL(None).printf(b"hidden from C\n")
    flush_c_streams()  # anything still buffered from the block would surface here
    os.write(1, b"shown\n")
    out, err = capfd.readouterr()
    assert out == "shown\n" and err == ""


def test_render_is_headless_rgb_with_the_camera_size():
    sim = BulletSim(camera=Camera(width=64, height=48))
    try:
        sim.load_urdf("robot", KUKA)
        frame = sim.render()
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
        assert frame.std() > 1.0  # the robot is visible, not a blank frame
    finally:
        sim.close()


def test_close_is_idempotent_and_final():
    sim = BulletSim()
    cid = sim.client._client
    sim.close()
    sim.close()
    assert sim.closed
    assert not pybullet.isConnected(physicsClientId=cid)
    with pytest.raises(RuntimeError, match="closed"):
        sim.step()


@pytest.mark.parametrize("bad", ["gui", "rgb", 3])
def test_bad_render_mode(bad):
    with pytest.raises(ValueError, match="render_mode"):
        BulletSim(bad)


def test_bad_timestep():
    with pytest.raises(ValueError, match="timestep"):
        BulletSim(timestep=0.0)
