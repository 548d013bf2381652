"""Thesis Figures 10.1, 10.2, 10.4, 10.5 and 10.7 analogues for the iCub sequencing task.

* ``icub_fig10_1_cartesian_gmm.png``: demonstrated hand paths of both tasks with the 5-state
  GMM components (2-sigma ellipses on every (t, x_i) plane) and the GMR reference.
* ``icub_fig10_2_joint_gmm.png``: the same for the shoulder roll, shoulder yaw and elbow.
* ``icub_fig10_4_sequencing.png``: task references on their own clocks, the blended path
  (Gaussian product 10.2) and the activations ``pi_k(t)``.
* ``icub_fig10_5_joints.png``: joint trajectories of plain IK (``Theta = 0``) and of a
  posture-feedback null-space policy against the two task references (mean +- 2 sd); with
  ``--theta PATH`` the open-loop policy of that ``Theta`` (shape (O, d) or (O * d,)) is drawn
  as well: the ``theta.npz`` that ``scripts/train_pi2.py`` writes (key ``"theta"``), or a
  ``.npy`` holding the array alone (both loaded without pickle).
* ``icub_fig10_7_frames.png``: rendered iCub frames along the sequence (plain IK row, and the
  posture-feedback / ``--theta`` row).

The posture-feedback policy is not learned: at each step it points the null-space velocity
at the activation-weighted joint mean read from the observation, ``a = k (xi(m_t) - xi)``.
It shows what the null space can reach, as a reference for policy search.

The experiment is :func:`run` (a :class:`Config` -> a dict) and :func:`plot`; the command
line is ``scripts/figure_icub.py``::

    python scripts/figure_icub.py [--json PATH] [--out DIR] [--theta PATH]
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

from spil.envs.icub.demonstrations import TASKS, load_demonstrations  # noqa: E402
from spil.envs.icub.env import ICubSequencingEnv  # noqa: E402
from spil.envs.icub.robot import DEFAULT_ACTIVE_JOINTS  # noqa: E402
from spil.envs.icub.task import fit_task_models  # noqa: E402
from spil.imitation.metrics import mahalanobis_to_mixture  # noqa: E402
from spil.io import load_npz  # noqa: E402

TASK_COLOURS = {"pick_and_place": "tab:blue", "cleaning": "tab:red"}
FEEDBACK_GAIN = 2.0  # 1/s
FRAME_TIMES = (0.0, 4.5, 8.0, 10.0, 12.0, 16.0, 20.0)


def _ellipse(ax, mean, cov, colour):
    w, v = np.linalg.eigh(cov)
    angle = np.degrees(np.arctan2(v[1, 1], v[0, 1]))
    width, height = 2 * 2 * np.sqrt(np.maximum(w[::-1], 0))
    ax.add_patch(Ellipse(mean, width, height, angle=angle, fc=colour, ec=colour, alpha=0.25, lw=1))


def load_theta(path: Path) -> np.ndarray:
    """``Theta`` from a ``.npz`` with key ``"theta"`` (``train_pi2.py``'s) or a ``.npy``.

    Raises
    ------
    ValueError
        If the suffix is neither or the ``.npz`` has no ``"theta"`` array.
    """
    path = Path(path)
    if path.suffix == ".npz":
        arrays = load_npz(path)
        if "theta" not in arrays:
            raise ValueError(f"--theta {path} must hold an array 'theta', found {sorted(arrays)}")
        return arrays["theta"]
    if path.suffix == ".npy":
        return np.load(path, allow_pickle=False)
    raise ValueError(
        f"--theta must be a .npz (key 'theta', as train_pi2.py writes) or .npy, got {path}"
    )


def figure_gmm(demos, models, which: str, out: Path) -> Path:
    """Figure 10.1 (``which="x"``) or 10.2 (``which="q"``) analogue."""
    if which == "x":
        dims, labels, model_index = [0, 1, 2], ["x (m)", "y (m)", "z (m)"], 0
    else:
        names = ("r_shoulder_roll", "r_shoulder_yaw", "r_elbow")
        dims = [DEFAULT_ACTIVE_JOINTS.index(n) for n in names]
        labels = [n.replace("r_", "") + " (rad)" for n in names]
        model_index = 1
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), constrained_layout=True)
    for row, task in enumerate(TASKS):
        d = demos[task]
        y = d.positions if which == "x" else d.joint_columns(DEFAULT_ACTIVE_JOINTS)
        gmr = models[task][model_index]
        mean, cov = gmr.predict(d.times[:, None])
        gmm = gmr.gmm
        for col, (dim, label) in enumerate(zip(dims, labels)):
            ax = axes[row, col]
            for demo in y:
                ax.plot(d.times, demo[:, dim], color="0.6", lw=0.8)
            for h in range(len(gmm.weights_)):
                idx = [0, dim + 1]
                _ellipse(ax, gmm.means_[h, idx], gmm.covariances_[h][np.ix_(idx, idx)], "red")
            sd = np.sqrt(cov[:, dim, dim])
            ax.plot(d.times, mean[:, dim], color="k", lw=1.5)
            lo, hi = mean[:, dim] - 2 * sd, mean[:, dim] + 2 * sd
            ax.fill_between(d.times, lo, hi, color="k", alpha=0.1)
            ax.set_xlabel("t (s)")
            ax.set_ylabel(label)
            ax.set_title(f"{task.replace('_', ' ')}")
    name = "icub_fig10_1_cartesian_gmm.png" if which == "x" else "icub_fig10_2_joint_gmm.png"
    path = out / name
    _bench.save_plot(fig, path, dpi=120)
    return path


def figure_sequencing(task, out: Path) -> Path:
    ref = task.reference
    t = task.times
    fig, axes = plt.subplots(
        2, 3, figsize=(12, 5.5), constrained_layout=True, gridspec_kw={"height_ratios": [2, 1]}
    )
    for col, label in enumerate(["x (m)", "y (m)", "z (m)"]):
        ax = axes[0, col]
        for k, name in enumerate(TASKS):
            ax.plot(
                t,
                ref.task_cartesian_means[:, k, col],
                color=TASK_COLOURS[name],
                lw=1.2,
                label=name.replace("_", " "),
            )
        mean = ref.cartesian_mean[:, col]
        sd = np.sqrt(ref.cartesian_covariance[:, col, col])
        ax.plot(t, mean, color="tab:green", lw=2, label="sequenced (Gaussian product)")
        ax.fill_between(t, mean - 2 * sd, mean + 2 * sd, color="tab:green", alpha=0.15)
        ax.set_ylabel(label)
        ax.set_xlabel("t (s)")
        if col == 0:
            ax.legend(fontsize=8)
        ax2 = axes[1, col]
        for k, name in enumerate(TASKS):
            ax2.plot(t, ref.weights[:, k], color=TASK_COLOURS[name])
        ax2.set_ylim(-0.05, 1.05)
        ax2.set_ylabel("activation")
        ax2.set_xlabel("t (s)")
    path = out / "icub_fig10_4_sequencing.png"
    _bench.save_plot(fig, path, dpi=120)
    return path


def posture_feedback(env, obs) -> np.ndarray:
    """Null-space action towards the activation-weighted joint mean read from ``obs``."""
    d, k = env.task.n_joints, len(TASKS)
    q = obs[1 : 1 + d].astype(float)
    weights = obs[7 + d : 7 + d + k].astype(float)
    means = obs[7 + d + k :].astype(float).reshape(k, d)
    goal = weights @ means
    ik = env.task.ik
    return FEEDBACK_GAIN * (ik.to_internal(goal) - ik.to_internal(q)) / env.task.max_null_speed


def run_episode(env, policy, frame_times=()):
    """Roll out ``policy(obs) -> action``; returns q (T+1, d), J_KL, max error, frames."""
    obs, _ = env.reset(seed=0)
    qs, kl, err, frames = [obs[1 : 1 + env.task.n_joints].astype(float)], 0.0, 0.0, []
    frame_steps = {int(round(t * env.task.control_rate)) for t in frame_times}
    if 0 in frame_steps and env.render_mode == "rgb_array":
        frames.append(env.render())
    for i in range(env.n_steps):
        obs, r, _, _, info = env.step(policy(obs, i))
        qs.append(obs[1 : 1 + env.task.n_joints].astype(float))
        kl -= r
        err = max(err, info["cartesian_error"])
        if i + 1 in frame_steps and env.render_mode == "rgb_array":
            frames.append(env.render())
    return np.array(qs), kl, err, frames


def figure_joints(task, runs: dict, out: Path) -> Path:
    t = task.times
    mix = task.reference.joint
    d = task.n_joints
    fig, axes = plt.subplots(2, 4, figsize=(15, 6), constrained_layout=True)
    for j in range(d):
        ax = axes.flat[j]
        for k, name in enumerate(TASKS):
            mean = mix.means[:, k, j]
            sd = np.sqrt(mix.covariances[:, k, j, j])
            ax.plot(t, mean, color=TASK_COLOURS[name], lw=1, label=f"{name.replace('_', ' ')} ref.")
            ax.fill_between(t, mean - 2 * sd, mean + 2 * sd, color=TASK_COLOURS[name], alpha=0.12)
        for (label, (q, cost, _)), style in zip(runs.items(), ["k-", "g--", "m-."]):
            ax.plot(t, q[:, j], style, lw=1.6, label=f"{label} (J_KL={cost:.0f})")
        ax.set_title(DEFAULT_ACTIVE_JOINTS[j] if d == 7 else f"joint {j}")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("rad")
    axes.flat[d - 1].legend(fontsize=7)
    ax = axes.flat[d]
    for k, name in enumerate(TASKS):
        ax.plot(t, mix.weights[:, k], color=TASK_COLOURS[name])
    ax.set_title("activations")
    ax.set_xlabel("t (s)")
    path = out / "icub_fig10_5_joints.png"
    _bench.save_plot(fig, path, dpi=120)
    return path


def figure_frames(rows: dict, out: Path) -> Path:
    n = max(len(f) for f in rows.values())
    fig, axes = plt.subplots(len(rows), n, figsize=(2.2 * n, 2.0 * len(rows)), squeeze=False)
    for r, (label, frames) in enumerate(rows.items()):
        for c in range(n):
            ax = axes[r, c]
            ax.axis("off")
            if c < len(frames):
                ax.imshow(frames[c])
                if r == 0:
                    ax.set_title(f"t = {FRAME_TIMES[c]:.1f} s", fontsize=8)
        axes[r, 0].text(
            -0.05,
            0.5,
            label,
            transform=axes[r, 0].transAxes,
            rotation=90,
            va="center",
            ha="right",
            fontsize=8,
        )
    fig.tight_layout()
    path = out / "icub_fig10_7_frames.png"
    _bench.save_plot(fig, path, dpi=110)
    return path


@dataclass(frozen=True)
class Config:
    """``theta``: an optional policy parameter ``Theta`` to roll out beside plain IK and
    posture feedback (see :func:`load_theta`)."""

    theta: np.ndarray | None = None


def run(config: Config) -> dict:
    """The summary (costs, Cartesian errors, mean Mahalanobis distances to the dominant
    task's joint reference); ``_plots`` (demonstrations, models, task, joint paths, frames)
    stays in memory for :func:`plot`."""
    demos = load_demonstrations()
    models = fit_task_models()
    env = ICubSequencingEnv(render_mode="rgb_array")
    task = env.task
    zero = np.zeros(task.n_joints)
    q_ik, cost_ik, err_ik, frames_ik = run_episode(env, lambda o, i: zero, FRAME_TIMES)
    q_fb, cost_fb, err_fb, frames_fb = run_episode(
        env, lambda o, i: posture_feedback(env, o), FRAME_TIMES
    )
    runs = {"plain IK": (q_ik, cost_ik, err_ik), "posture feedback": (q_fb, cost_fb, err_fb)}
    rows = {"plain IK": frames_ik, "posture feedback": frames_fb}
    if config.theta is not None:
        actions = env.parameter_actions(config.theta)
        q_th, cost_th, err_th, frames_th = run_episode(env, lambda o, i: actions[i], FRAME_TIMES)
        runs["Theta (--theta)"] = (q_th, cost_th, err_th)
        rows["Theta (--theta)"] = frames_th
    env.close()

    mix = task.reference.joint
    cleaning = (task.times >= 8.5) & (task.times <= 11.5)

    def mean_distance_to_dominant_task(q):
        # the mixture distance (10.5) with all weight on the dominant task, averaged over time
        n = len(q)
        dominant = np.zeros_like(mix.weights[:n])
        dominant[np.arange(n), np.argmax(mix.weights[:n], axis=1)] = 1.0
        dist = mahalanobis_to_mixture(q, dominant, mix.means[:n], mix.covariances[:n])
        return float(np.mean(dist))

    summary = {
        "T": int(task.n_steps),
        "plain_ik_cost": cost_ik,
        "posture_feedback_cost": cost_fb,
        "plain_ik_max_cartesian_error_m": err_ik,
        "posture_feedback_max_cartesian_error_m": err_fb,
        "plain_ik_mean_mahalanobis": mean_distance_to_dominant_task(q_ik),
        "posture_feedback_mean_mahalanobis": mean_distance_to_dominant_task(q_fb),
        "plain_ik_cleaning_shoulder_roll_rad": float(q_ik[cleaning, 4].mean()),
        "cleaning_reference_shoulder_roll_rad": float(mix.means[cleaning, 1, 4].mean()),
    }
    if config.theta is not None:
        summary["theta_cost"] = cost_th
        summary["theta_max_cartesian_error_m"] = err_th
        summary["theta_mean_mahalanobis"] = mean_distance_to_dominant_task(q_th)
    summary["_plots"] = {"demos": demos, "models": models, "task": task, "runs": runs, "rows": rows}
    return summary


def plot(result: dict, out: str | Path) -> list[Path]:
    """The five figures of the module docstring under ``out``."""
    out, p = Path(out), result["_plots"]
    out.mkdir(parents=True, exist_ok=True)
    return [
        figure_gmm(p["demos"], p["models"], "x", out),
        figure_gmm(p["demos"], p["models"], "q", out),
        figure_sequencing(p["task"], out),
        figure_joints(p["task"], p["runs"], out),
        figure_frames(p["rows"], out),
    ]
