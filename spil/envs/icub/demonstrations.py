"""Seeded demonstrations of the two iCub tasks of thesis Sec. 10.3, and their shipped copy.

No recording of the thesis's demonstrations is public, so they are generated the way a
teacher would give them: the hand follows a task path (minimum-jerk segments through
keypoints, each demonstration with its own keypoint jitter) while the body keeps the
task's characteristic posture (a null-space pull towards a per-demonstration posture
target), computed with the real iCub kinematics (:func:`spil.envs.icub.robot.hand_kinematics`)
inside the URDF joint limits.

* ``pick_and_place`` (15 s): take a sponge handed over in front of the chest, carry it to
  the right and place it on the table; upright torso, **elbow low** (small shoulder roll,
  elbow close to the body).
* ``cleaning`` (5 s): two back-and-forth wiping strokes on the table in front; torso leaning
  forward, **elbow out** (large shoulder roll).

All ten chain joints (torso, shoulder, elbow, wrist) are stored; the wrist holds the natural
pose, so the demonstrations serve the default 7-joint chain and the wrist-included one.
Plain IK of the blended path does not reproduce these postures (the minimum-norm IK has no
reason to lean forward or raise the elbow when the cleaning task takes over; tested).

The shipped file ``data/icub_demonstrations.npz`` is :func:`generate_demonstrations` with
the default arguments; regenerate it with ``python -m spil.envs.icub.demonstrations`` (the test
suite checks that this is bit-identical).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spil._util.checks import as_float_array
from spil.envs.icub.ik import NullSpaceIK
from spil.envs.icub.robot import (
    ALL_CHAIN_JOINTS,
    DEFAULT_ACTIVE_JOINTS,
    NATURAL_POSE,
    hand_kinematics,
)
from spil.io import FileFormatError, load_npz, save_npz

DATA_FILE = Path(__file__).parent / "data" / "icub_demonstrations.npz"
TASKS = ("pick_and_place", "cleaning")
TASK_DURATIONS = {"pick_and_place": 15.0, "cleaning": 5.0}
SAMPLE_RATE = 10.0  # Hz, stored samples
_SUBSTEPS = 10  # IK integration steps per stored sample

# Keypoints (time s, world position m); the base (pelvis) is at (0, 0, 0.6) and the table
# top at z = 0.51, so the hand holding the sponge on the table is at z ~ 0.54.
_KEYPOINTS = {
    "pick_and_place": [
        (0.0, (0.20, -0.17, 0.62)),  # start, hand in front of the belly
        (3.5, (0.30, -0.06, 0.72)),  # sponge handed over in front of the chest
        (4.5, (0.30, -0.06, 0.72)),  # grasp
        (7.5, (0.27, -0.17, 0.66)),  # carrying
        (11.0, (0.22, -0.28, 0.60)),  # above the destination, to the right
        (13.0, (0.22, -0.28, 0.545)),  # placed on the table
        (13.8, (0.22, -0.28, 0.545)),  # release
        (15.0, (0.19, -0.22, 0.60)),  # withdraw
    ],
    "cleaning": [
        (0.0, (0.28, -0.12, 0.57)),
        (0.5, (0.28, -0.12, 0.54)),  # sponge on the table
        (1.5, (0.30, -0.24, 0.54)),  # stroke to the right
        (2.5, (0.30, -0.10, 0.54)),  # and back
        (3.5, (0.32, -0.24, 0.54)),
        (4.5, (0.32, -0.12, 0.54)),
        (5.0, (0.30, -0.12, 0.57)),  # lift
    ],
}
# Characteristic postures (rad) for the default active joints: torso pitch, roll, yaw,
# shoulder pitch, roll, yaw, elbow.
_POSTURES = {
    "pick_and_place": (-0.05, 0.0, 0.10, -0.80, 0.10, 0.50, 1.20),
    "cleaning": (0.50, 0.10, 0.10, -0.40, 1.30, -0.10, 0.90),
}
_KEYPOINT_JITTER = 0.012  # m
_TIME_JITTER = 0.15  # s, interior keypoints
_POSTURE_JITTER = 0.04  # rad
_POSTURE_GAIN = 4.0  # 1/s, null-space pull towards the posture target
_LIMIT_MARGIN = 0.02  # rad kept free at every limit
_ON_TABLE = 0.55  # m, keypoints below this height are on the table


@dataclass(frozen=True)
class TaskDemonstrations:
    """Demonstrations of one task.

    Attributes
    ----------
    name : str
    times : ndarray, shape (N,)
        Sample times (s), shared by all demonstrations.
    positions : ndarray, shape (M, N, 3)
        Hand positions in the world frame (m).
    joints : ndarray, shape (M, N, 10)
        Joint positions of :data:`spil.envs.icub.robot.ALL_CHAIN_JOINTS` (rad).
    joint_names : tuple of str
    """

    name: str
    times: np.ndarray
    positions: np.ndarray
    joints: np.ndarray
    joint_names: tuple[str, ...]

    def __post_init__(self) -> None:
        # validated once here, so a loaded file with NaN joints or mismatched arrays is
        # refused naming the array instead of reaching the learner
        times = as_float_array(self.times, f"{self.name} times", ndim=1)
        if times.size < 2 or not np.all(np.diff(times) > 0):
            raise ValueError(f"{self.name} times must be >= 2 strictly increasing values")
        pos = as_float_array(self.positions, f"{self.name} positions", shape=(None, times.size, 3))
        if pos.shape[0] < 1:
            raise ValueError(f"{self.name} positions must hold at least one demonstration")
        names = tuple(self.joint_names)
        if not all(isinstance(n, str) for n in names) or len(set(names)) != len(names):
            raise ValueError(f"joint_names must be distinct strings, got {names!r}")
        shape = (pos.shape[0], times.size, len(names))
        joints = as_float_array(self.joints, f"{self.name} joints", shape=shape)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "joint_names", names)

    @property
    def n_demos(self) -> int:
        return self.positions.shape[0]

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def joint_columns(self, names: Sequence[str]) -> np.ndarray:
        """Joint positions of the joints ``names`` only, shape (M, N, len(names))."""
        idx = [self.joint_names.index(n) for n in names]
        return self.joints[:, :, idx]


def _minimum_jerk(times: np.ndarray, key_t: np.ndarray, key_x: np.ndarray) -> np.ndarray:
    """Piecewise quintic through keypoints with zero velocity and acceleration at each."""
    seg = np.clip(np.searchsorted(key_t, times, side="right") - 1, 0, len(key_t) - 2)
    tau = (times - key_t[seg]) / (key_t[seg + 1] - key_t[seg])
    tau = np.clip(tau, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return key_x[seg] + s[:, None] * (key_x[seg + 1] - key_x[seg])


def _demo(task: str, rng: np.random.Generator, ik: NullSpaceIK):
    duration = TASK_DURATIONS[task]
    key_t = np.array([k[0] for k in _KEYPOINTS[task]])
    key_x = np.array([k[1] for k in _KEYPOINTS[task]])
    key_t[1:-1] += rng.uniform(-_TIME_JITTER, _TIME_JITTER, size=len(key_t) - 2)
    jitter = rng.normal(scale=_KEYPOINT_JITTER, size=key_x.shape)
    # The table fixes the height of the keypoints on it (wiping, placing).
    jitter[key_x[:, 2] < _ON_TABLE, 2] = 0.0
    key_x = key_x + jitter
    # Holds stay holds: a repeated keypoint gets the same jitter as its predecessor.
    for i in range(1, len(key_x)):
        if np.array_equal(_KEYPOINTS[task][i][1], _KEYPOINTS[task][i - 1][1]):
            key_x[i] = key_x[i - 1]
    posture = np.array(_POSTURES[task]) + rng.normal(scale=_POSTURE_JITTER, size=7)
    n = int(round(duration * SAMPLE_RATE)) + 1
    dt = 1.0 / (SAMPLE_RATE * _SUBSTEPS)
    fine_t = np.linspace(0.0, duration, (n - 1) * _SUBSTEPS + 1)
    path = _minimum_jerk(fine_t, key_t, key_x)
    q, x = ik.solve(posture, path[0], posture, iterations=300)
    z = ik.to_internal(q)
    x, jac = ik.kinematics.forward(q)
    qs = [q]
    for i in range(1, len(fine_t)):
        pull = _POSTURE_GAIN * (posture - q)
        z, q, x, jac, _ = ik.step(z, x, jac, path[i], pull, dt)
        qs.append(q)
    qs = np.array(qs)[::_SUBSTEPS]
    xs = path[::_SUBSTEPS]
    err = np.linalg.norm(ik.kinematics.positions(qs) - xs, axis=1).max()
    if err > 1e-4:
        raise RuntimeError(f"{task}: demonstration not reachable (hand error {err:.2e} m)")
    margin = np.minimum(qs - ik.lower, ik.upper - qs).min()
    if margin < _LIMIT_MARGIN:
        raise RuntimeError(f"{task}: demonstration within {margin:.3f} rad of a joint limit")
    return xs, qs


def generate_demonstrations(seed: int = 0, n_demos: int = 5) -> dict[str, TaskDemonstrations]:
    """Generate ``n_demos`` demonstrations of each task with the iCub kinematics.

    Deterministic for a given ``seed`` (one ``numpy.random.Generator`` per task).
    """
    kin = hand_kinematics(DEFAULT_ACTIVE_JOINTS)
    ik = NullSpaceIK(kin, "plain", tol=1e-9, max_corrections=5)
    wrist = np.array([NATURAL_POSE[n] for n in ALL_CHAIN_JOINTS[7:]])
    out = {}
    for i, task in enumerate(TASKS):
        rng = np.random.default_rng([seed, i])
        xs, qs = zip(*(_demo(task, rng, ik) for _ in range(n_demos)))
        qs = np.array(qs)
        qs = np.concatenate([qs, np.broadcast_to(wrist, qs.shape[:2] + (3,))], axis=2)
        n = qs.shape[1]
        out[task] = TaskDemonstrations(
            task, np.linspace(0.0, TASK_DURATIONS[task], n), np.array(xs), qs, ALL_CHAIN_JOINTS
        )
    return out


def save_demonstrations(
    demos: dict[str, TaskDemonstrations], path: str | os.PathLike = DATA_FILE
) -> Path:
    """Write demonstrations as ``.npz`` (no pickle)."""
    arrays = {"joint_names": np.array(ALL_CHAIN_JOINTS)}
    for task, d in demos.items():
        arrays[f"{task}_times"] = d.times
        arrays[f"{task}_positions"] = d.positions
        arrays[f"{task}_joints"] = d.joints
    return save_npz(path, **arrays)


def load_demonstrations(path: str | os.PathLike = DATA_FILE) -> dict[str, TaskDemonstrations]:
    """Read the shipped (or a regenerated) demonstration file.

    Raises
    ------
    FileFormatError
        Naming the file and the array: a missing array, joint names that are not
        :data:`~spil.envs.icub.robot.ALL_CHAIN_JOINTS`, mismatched shapes, NaN or inf values.
    """
    keys = ("joint_names",) + tuple(f"{t}_{a}" for t in TASKS for a in _ARRAYS)
    data = load_npz(path, required=keys)
    if data["joint_names"].dtype.kind != "U":
        raise FileFormatError(path, "joint_names must be an array of strings")
    names = tuple(str(n) for n in data["joint_names"])
    if names != ALL_CHAIN_JOINTS:
        raise FileFormatError(path, f"joint_names must be {ALL_CHAIN_JOINTS}, got {names}")
    try:
        return {
            task: TaskDemonstrations(
                task,
                data[f"{task}_times"],
                data[f"{task}_positions"],
                data[f"{task}_joints"],
                names,
            )
            for task in TASKS
        }
    except (TypeError, ValueError) as exc:
        raise FileFormatError(path, f"is not a valid demonstration file ({exc})") from None


_ARRAYS = ("times", "positions", "joints")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description="Regenerate the iCub sequencing demonstrations.")
    parser.add_argument("--out", type=Path, default=DATA_FILE, help="output .npz path")
    parser.add_argument("--seed", type=int, default=0, help="random seed (shipped file: 0)")
    args = parser.parse_args(argv)
    path = save_demonstrations(generate_demonstrations(args.seed), args.out)
    print(f"wrote {path}")
    return {"path": str(path)}


if __name__ == "__main__":
    main()
