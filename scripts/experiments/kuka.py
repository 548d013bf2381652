"""Thesis Figures 9.6-9.10 analogue: writing and polishing with the KUKA iiwa in pybullet.

For ``spil/KukaWriting-v0`` (LASA "N" on the board, 15 cm) and ``spil/KukaPolishing-v0``
(stroke on the 0.3 m ball) the prior alone (zero action) is run for:

* ``reproduction``: no via-point (Figures 9.6, 9.8);
* ``start``, ``mid``, ``end``: one via-point 1.5 cm (polishing: 2 cm up the cap, projected onto the
  ball) off the prior at
  t = 0, T/2, T (Figures 9.7, 9.9 a-i);
* ``multiple``: via-points at 0.3 T and 0.7 T (Figure 9.9 j-l);
* ``push``: reproduction with a 120 N upward force on the elbow for 0.5 s from t = 1.5 s
  (the thesis lifts the arm by hand).

Written to ``--out`` (only with it):

* ``figure_kuka_writing.png``: tool paths on the board against the un-adapted and adapted
  priors, start squares, end triangles, via-points as circles;
* ``figure_kuka_polishing.png``: the same on the ball (3-D), and all adaptations in one
  plot (Figure 9.10: yellow start, red mid-way, black end, blue multiple);
* ``figure_kuka_tracking.png``: surface distance and tracking error over time, and the
  push recovery;
* ``kuka_writing_frames.png``, ``kuka_polishing_frames.png``: TinyRenderer frames at four
  phases of the reproduction with the tool's trace drawn as small markers;
* ``--json PATH``: per task and case ``max_surface_distance_mm``
  (absolute), ``max_tracking_error_mm``, ``via_point_errors_mm``; for ``push``
  ``max_deviation_mm`` and ``recovery_s`` (from the end of the push until the tool is
  back within 5 mm of the prior); targets: surface <= 2 mm, via-points <= 5 mm.

The experiment is :func:`run` (a :class:`Config` -> a dict) and :func:`plot`; the command
line is ``scripts/figure_kuka.py``::

    python scripts/figure_kuka.py [--json PATH] [--out DIR]
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import gymnasium as gym
import numpy as np

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.sim import Camera

# (id, via-point offset from the prior, alternate the offset's sign between via-points).
# On the ball the offsets point up the cap: pulled towards the base instead, the path runs
# the iiwa near its wrist singularity with the elbow almost folded, and tracking degrades
# to ~5 mm there (via-points are still met).
TASKS = {
    "writing": ("spil/KukaWriting-v0", np.array([0.0, 0.015, 0.0]), True),
    "polishing": ("spil/KukaPolishing-v0", np.array([0.02, 0.0, 0.0]), False),
}
CASES = {
    "reproduction": (),
    "start": (0.0,),
    "mid": (0.5,),
    "end": (1.0,),
    "multiple": (0.3, 0.7),
}
CASE_COLOURS = {"start": "gold", "mid": "red", "end": "black", "multiple": "tab:blue"}


def _via_points(track, phases, offset, alternate):
    n = len(track.times) - 1
    out = []
    for i, s in enumerate(phases):
        k = int(round(s * n))
        sign = -1.0 if alternate and i % 2 else 1.0
        out.append((float(track.times[k]), track.means[k] + sign * offset))
    return out


def run_case(env, via_points=None, push=None) -> dict:
    """A zero-action episode; returns arrays of the tool path, prior, errors."""
    options = {"via_points": via_points} if via_points else None
    env.reset(seed=0, options=options)
    u = env.unwrapped
    hz = u.control_hz
    tool, surface, tracking = [u._x.copy()], [], []
    truncated = False
    k = 0
    while not truncated:
        if push is not None and k == int(push[0] * hz):
            u.apply_external_force(push[2], push[1])
        _, _, _, truncated, info = env.step(np.zeros(env.action_space.shape))
        tool.append(info["tool_position"])
        surface.append(info["surface_distance"])
        tracking.append(info["tracking_error"])
        k += 1
    return {
        "times": u.track.times.copy(),
        "prior": u.track.means.copy(),
        "tool": np.array(tool),
        "surface": np.array(surface),
        "tracking": np.array(tracking),
        "via": [(t, np.asarray(p)) for t, p in (via_points or [])],
        "via_projected": [v.position for v in u.via_points],
        "via_errors": np.array(u.via_errors, dtype=float),
    }


def _summary(run: dict) -> dict:
    return {
        "max_surface_distance_mm": float(1e3 * np.abs(run["surface"]).max()),
        "max_tracking_error_mm": float(1e3 * run["tracking"].max()),
        "mean_tracking_error_mm": float(1e3 * run["tracking"].mean()),
        "via_point_errors_mm": [float(1e3 * e) for e in run["via_errors"]],
    }


def _push_summary(run: dict, start: float, duration: float, hz: float) -> dict:
    k0, k1 = int(start * hz), int((start + duration) * hz)
    err = run["tracking"]
    after = np.nonzero(err[k1:] < 5e-3)[0]
    return {
        "max_deviation_mm": float(1e3 * err[k0:k1].max()),
        "recovery_s": float(after[0] / hz) if after.size else None,
        "max_error_1s_after_release_mm": float(1e3 * err[k1 + int(hz) :].max()),
        "force_N": 120.0,
        "duration_s": duration,
    }


# ------------------------------------------------------------------------ plots
def _board_xy(p):
    # view from the robot: world -y to the right, +x up (the letter is upright)
    return -100 * p[..., 1], 100 * p[..., 0]


def plot_writing(runs: dict, base: np.ndarray, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(3.2 * len(runs), 3.4), sharey=True)
    for ax, (name, run) in zip(axes, runs.items()):
        ax.plot(*_board_xy(base), color="0.6", ls="--", lw=1, label="prior")
        if name != "reproduction":
            ax.plot(*_board_xy(run["prior"]), color="tab:blue", lw=1, label="adapted prior")
        ax.plot(*_board_xy(run["tool"]), color="tab:red", lw=1.2, label="marker tip")
        ax.plot(*_board_xy(run["tool"][0]), "s", color="gold", ms=7)
        ax.plot(*_board_xy(run["tool"][-1]), "^", color="tab:green", ms=7)
        for p in run["via_projected"]:
            ax.plot(*_board_xy(p), "o", mfc="none", mec="red", ms=12, mew=1.5)
        ax.set_title(name)
        ax.set_aspect("equal")
        ax.set_xlabel("-y (cm)")
    axes[0].set_ylabel("x (cm)")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle("KukaWriting-v0: marker tip on the board (zero action)")
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=130)


def plot_polishing(runs: dict, base: np.ndarray, path: Path) -> None:
    """3 x 2 top views of the stroke on the ball (cm from the ball's centre; the tool stays
    on the surface, see ``max_surface_distance_mm``), one shared legend for the markers.
    The stroke is 30 cm long and about 2 cm wide, so the x axis is stretched (not equal
    aspect) to make the via-point deviations visible."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from spil.envs.kuka.polishing import BALL_CENTRE

    def top(p):  # top view: world y to the right, x up, cm from the ball's centre
        q = 100 * (np.asarray(p) - BALL_CENTRE)
        return q[..., 1], q[..., 0]

    panels = list(runs) + ["all adaptations"]
    n_cols = 2
    n_rows = int(np.ceil(len(panels) / n_cols))
    fig, axes = plt.subplots(
        n_rows,
        n_cols,
        figsize=(5.5 * n_cols, 2.1 * n_rows + 0.9),
        sharex=True,
        sharey=True,
        layout="constrained",
        squeeze=False,
    )
    axes = axes.ravel()
    for ax, name in zip(axes, panels):
        ax.plot(*top(base), color="0.55", ls="--", lw=1.0)
        if name == "all adaptations":
            for case, colour in CASE_COLOURS.items():
                ax.plot(*top(runs[case]["tool"]), color=colour, lw=1.3, label=case)
            ax.legend(fontsize=7, loc="upper center", ncol=4, title="via-point at")
            ax.set_title("all adaptations (Fig. 9.10)", fontsize=9)
        else:
            run = runs[name]
            if name != "reproduction":
                ax.plot(*top(run["prior"]), color="tab:blue", lw=1.0)
            ax.plot(*top(run["tool"]), color="tab:red", lw=1.3)
            ax.plot(*top(run["tool"][0]), "s", color="gold", mec="k", mew=0.5, ms=7)
            ax.plot(*top(run["tool"][-1]), "^", color="tab:green", mec="k", mew=0.5, ms=7)
            for p in run["via_projected"]:
                ax.plot(*top(p), "o", mfc="none", mec="red", ms=12, mew=1.5)
            ax.set_title(name, fontsize=9)
        ax.grid(True, lw=0.3, color="0.85")
        ax.tick_params(labelsize=7)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    everything = np.vstack([base] + [r["tool"] for r in runs.values()])
    x_lo, x_hi = top(everything)[1].min(), top(everything)[1].max()
    span = x_hi - x_lo
    axes[0].set_ylim(x_lo - 0.15 * span, x_hi + 0.9 * span)  # room for the legend
    for ax in axes[(n_rows - 1) * n_cols :]:
        ax.set_xlabel("y (cm)", fontsize=8)
    for ax in axes[::n_cols]:
        ax.set_ylabel("x (cm)", fontsize=8)
    handles = [
        Line2D([], [], color="0.55", ls="--", lw=1.0, label="prior"),
        Line2D([], [], color="tab:blue", lw=1.0, label="adapted prior"),
        Line2D([], [], color="tab:red", lw=1.3, label="finger tip"),
        Line2D([], [], marker="s", ls="", color="gold", mec="k", ms=7, label="start"),
        Line2D([], [], marker="^", ls="", color="tab:green", mec="k", ms=7, label="end"),
        Line2D([], [], marker="o", ls="", mfc="none", mec="red", ms=10, label="via-point"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=6, fontsize=8, frameon=False)
    fig.suptitle(
        "KukaPolishing-v0 (zero action): finger tip on the 0.3-m ball, top view "
        "(cm from the ball's centre; x stretched)",
        fontsize=10,
    )
    _bench.save_plot(fig, path, dpi=120)


def plot_tracking(all_runs: dict, pushes: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 6), sharex="col")
    for row, (task, runs) in enumerate(all_runs.items()):
        for name, run in runs.items():
            t = run["times"][1:]
            axes[row, 0].plot(t, 1e3 * run["surface"], lw=0.8, label=name)
            axes[row, 1].plot(t, 1e3 * run["tracking"], lw=0.8, label=name)
        push = pushes[task]
        axes[row, 2].plot(push["times"][1:], 1e3 * push["tracking"], color="tab:purple")
        axes[row, 2].axvspan(1.5, 2.0, color="0.9")
        axes[row, 2].axhline(5.0, color="k", ls=":", lw=0.8)
        axes[row, 0].set_ylabel(f"{task}\nsurface distance (mm)")
        axes[row, 1].set_ylabel("tracking error (mm)")
        axes[row, 2].set_ylabel("tracking error (mm)")
        for c in range(3):
            axes[row, c].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[0, 2].set_title("120 N lift on the elbow, 0.5 s (grey)")
    for c in range(3):
        axes[1, c].set_xlabel("t (s)")
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=130)


def render_frames(env_id: str, camera: Camera, path: Path, phases=(0.0, 0.33, 0.66, 1.0)):
    """Frames of the reproduction with the tool's trace drawn as visual-only markers."""

    env = gym.make(env_id, render_mode="rgb_array")
    try:
        u = env.unwrapped
        env.reset(seed=0)
        want = {int(round(s * u.n_steps)) for s in phases}
        frames = []
        if 0 in want:
            frames.append(u.sim.render(camera))
        for k in range(1, u.n_steps + 1):
            _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
            if k % 4 == 0:
                p = info["tool_position"] + 1.5e-3 * u.task.normal(info["tool_position"])
                u.sim.create_sphere(
                    f"trace_{k}", 0.004, position=p, rgba=(0.9, 0.1, 0.1, 1), collision=False
                )
            if k in want:
                frames.append(u.sim.render(camera))
    finally:
        env.close()
    plot_frames(frames, phases, path)


def plot_frames(frames: list, phases, path: Path) -> None:
    """Rendered ``frames`` side by side, titled by their ``phases``, saved to ``path``."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(frames), figsize=(3.2 * len(frames), 2.6))
    for ax, frame, s in zip(axes, frames, phases):
        ax.imshow(frame)
        ax.set_title(f"phase {s:.2f}", fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=120)


@dataclass(frozen=True)
class Config:
    """The experiment has no settings: both tasks, every case of the module docstring."""


def run(config: Config) -> dict:
    """The summary of the module docstring; ``_runs`` (paths per task and case, the pushes
    and the priors' tracks) stays in memory for :func:`plot`."""
    summary: dict = {}
    all_runs, pushes, tracks = {}, {}, {}
    for task, (env_id, offset, alternate) in TASKS.items():
        env = gym.make(env_id)
        try:
            env.reset(seed=0)
            base_track = env.unwrapped.track
            runs = {}
            for name, phases in CASES.items():
                via = _via_points(base_track, phases, offset, alternate) if phases else None
                runs[name] = run_case(env, via)
            push = run_case(env, push=(1.5, 0.5, [0.0, 0.0, 120.0]))
            hz = env.unwrapped.control_hz
        finally:
            env.close()
        all_runs[task], pushes[task], tracks[task] = runs, push, base_track.means
        summary[task] = {name: _summary(run) for name, run in runs.items()}
        summary[task]["push"] = _push_summary(push, 1.5, 0.5, hz)
        summary[task]["max_surface_distance_mm"] = max(
            v["max_surface_distance_mm"] for k, v in summary[task].items() if k in CASES
        )
        summary[task]["max_via_point_error_mm"] = max(
            e for k, v in summary[task].items() if k in CASES for e in v["via_point_errors_mm"]
        )
        print(
            f"{task}: surface <= {summary[task]['max_surface_distance_mm']:.3f} mm, "
            f"via <= {summary[task]['max_via_point_error_mm']:.3f} mm, push recovery "
            f"{summary[task]['push']['recovery_s']} s",
            flush=True,
        )
    summary["targets"] = {"surface_mm": 2.0, "via_point_mm": 5.0, "push_recovery_s": 1.0}
    summary["targets_met"] = bool(
        all(summary[t]["max_surface_distance_mm"] <= 2.0 for t in TASKS)
        and all(summary[t]["max_via_point_error_mm"] <= 5.0 for t in TASKS)
        and all((summary[t]["push"]["recovery_s"] or np.inf) <= 1.0 for t in TASKS)
    )
    summary["_runs"] = {"runs": all_runs, "pushes": pushes, "tracks": tracks}
    return summary


def plot(result: dict, out: str | Path) -> list[Path]:
    """The figures and frames of the module docstring under ``out``."""
    out, data = Path(out), result["_runs"]
    runs, tracks = data["runs"], data["tracks"]
    paths = [
        out / "figure_kuka_writing.png",
        out / "figure_kuka_polishing.png",
        out / "figure_kuka_tracking.png",
        out / "kuka_writing_frames.png",
        out / "kuka_polishing_frames.png",
    ]
    plot_writing(runs["writing"], tracks["writing"], paths[0])
    plot_polishing(runs["polishing"], tracks["polishing"], paths[1])
    plot_tracking(runs, data["pushes"], paths[2])
    cam_w = Camera(target=(0.55, 0.0, 0.2), distance=0.7, yaw=120.0, pitch=-60.0,
                   width=400, height=300)  # fmt: skip
    cam_p = Camera(target=(0.55, 0.0, 0.3), distance=0.9, yaw=40.0, pitch=-35.0,
                   width=400, height=300)  # fmt: skip
    render_frames(TASKS["writing"][0], cam_w, paths[3])
    render_frames(TASKS["polishing"][0], cam_p, paths[4])
    return paths
