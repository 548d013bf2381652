"""Thesis Figure 11.3 analogue: DMPs versus constrained DMPs (CDMPs) at joint limits.

Three experiments, each comparing a plain DMP with a CDMP fitted to the same demonstration
with the same hyperparameters (Ijspeert et al. 2013 gains: alpha = 25, beta = alpha / 4,
alpha_s = alpha / 3, 15 kernels):

* ``goal_adaptation`` (Fig. 11.3a): a one-joint movement from 0 deg to 18 deg with a bump
  peaking at 29.4 deg, inside joint limits of +-35 deg.  The goal is then moved to 30 deg:
  the DMP rescales its whole forcing term and overshoots the limit, the CDMP does the same in
  tanh space and stays inside.
* ``steep_change`` (Fig. 11.3b): a steep logistic step from 0 deg to 53 deg (time constant
  5 ms) inside limits of +-55 deg.  15 kernels cannot follow the step, so the transformation
  system overshoots ("improper acceleration"); the CDMP's overshoot is squashed by tanh.
* ``exploration``: a 7-joint movement passing within 8.6-11.8 deg of three KUKA iiwa
  joint limits; 1000 Gaussian perturbations of the weights (sigma = 500, about 5% of the
  largest DMP weight; the *same* perturbation vectors for both primitives), rolled out as
  one batch; a rollout violates if any joint leaves its limits at any time.
* ``speed``: median time of one 7-joint CDMP rollout of 1000 steps (one BLAS thread).
  movement_primitives' DMP is timed on the same task as a reference (printed, not saved).

The experiment is :func:`run` (a :class:`Config` -> a dict) and :func:`plot`; the command
line is ``scripts/figure_cdmp.py``::

    python scripts/figure_cdmp.py [--json PATH] [--out DIR] [--repeats N]
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import _bench  # (pins BLAS threads before numpy loads)
import numpy as np

from spil.imitation.dmp import CDMP, DMP, GaussianObstacleCoupling

N_BASIS = 15
N_ROLLOUTS = 1000
SIGMA = 500.0
SEED = 0
IIWA_LIMITS_DEG = np.array([170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0])


def minimum_jerk(t: np.ndarray) -> np.ndarray:
    x = (t - t[0]) / (t[-1] - t[0])
    return 10 * x**3 - 15 * x**4 + 6 * x**5


def goal_adaptation_demo():
    t = np.linspace(0.0, 1.0, 501)
    x = minimum_jerk(t)
    q = np.radians(18.0) * x + np.radians(20.0) * np.sin(np.pi * x) ** 2
    return t, q[:, None], np.radians(35.0), np.radians(30.0)


def steep_change_demo():
    t = np.linspace(0.0, 1.0, 501)
    q = np.radians(53.0) / (1.0 + np.exp(-(t - 0.4) / 0.005))
    return t, q[:, None], np.radians(55.0)


def seven_joint_demo():
    t = np.linspace(0.0, 2.0, 1000)
    x = minimum_jerk(t)[:, None]
    start = np.radians([0.0, 30.0, 0.0, -60.0, 0.0, 40.0, 0.0])
    goal = np.radians([60.0, 100.0, -40.0, -100.0, 50.0, 95.0, 30.0])
    bump = np.radians([20.0, 40.0, -25.0, -30.0, 30.0, 40.0, -20.0])
    q = start + (goal - start) * x + bump * np.sin(np.pi * x) ** 2
    return t, q, np.radians(IIWA_LIMITS_DEG)


def pair(t, q, limit):
    lo, hi = -np.full(q.shape[1], limit), np.full(q.shape[1], limit)
    return DMP(N_BASIS).fit(t, q), CDMP(lo, hi, n_basis=N_BASIS).fit(t, q)


def run_goal_adaptation() -> tuple[dict, dict]:
    """The curves of the figure and the metrics."""
    t, q, limit, new_goal = goal_adaptation_demo()
    dmp, cdmp = pair(t, q, limit)
    imitated = dmp.rollout().position, cdmp.rollout().position
    adapted = dmp.rollout(goal=[new_goal]).position, cdmp.rollout(goal=[new_goal]).position
    curves = {
        "title": "(a) Goal adaptation",
        "t": t,
        "demo": q,
        "limit": limit,
        "curves": [
            ("DMP imitation", imitated[0], "C0", ":"),
            ("CDMP imitation", imitated[1], "C1", ":"),
            ("DMP, new goal", adapted[0], "C0", "-"),
            ("CDMP, new goal", adapted[1], "C1", "-"),
        ],
    }
    return curves, {
        "limit_deg": float(np.degrees(limit)),
        "dmp_max_deg": float(np.degrees(adapted[0].max())),
        "cdmp_max_deg": float(np.degrees(adapted[1].max())),
    }


def run_steep_change() -> tuple[dict, dict]:
    """The curves of the figure and the metrics."""
    t, q, limit = steep_change_demo()
    dmp, cdmp = pair(t, q, limit)
    rolled = dmp.rollout().position, cdmp.rollout().position
    curves = {
        "title": "(b) Improper acceleration",
        "t": t,
        "demo": q,
        "limit": limit,
        "curves": [("DMP", rolled[0], "C0", "-"), ("CDMP", rolled[1], "C1", "-")],
    }
    return curves, {
        "limit_deg": float(np.degrees(limit)),
        "dmp_max_deg": float(np.degrees(rolled[0].max())),
        "cdmp_max_deg": float(np.degrees(rolled[1].max())),
    }


def count_violations(positions: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> int:
    """Rollouts ``(B, T, D)`` with any sample outside the open box ``(q_min, q_max)``."""
    inside = (positions > q_min) & (positions < q_max)
    return int(np.count_nonzero(~inside.all(axis=(1, 2))))


def run_exploration() -> tuple[dict, dict]:
    """The rollouts of the figure and the metrics."""
    t, q, limits = seven_joint_demo()
    dmp, cdmp = DMP(N_BASIS).fit(t, q), CDMP(-limits, limits, n_basis=N_BASIS).fit(t, q)
    noise = np.random.default_rng(SEED).standard_normal((N_ROLLOUTS, dmp.n_weights)) * SIGMA
    plain = dmp.rollout(weights=dmp.get_weights() + noise).position
    safe = cdmp.rollout(weights=cdmp.get_weights() + noise).position
    rollouts = {"t": t, "plain": plain, "safe": safe, "limits": limits, "joint": 3}
    return rollouts, {
        "n_rollouts": N_ROLLOUTS,
        "dmp_violations": count_violations(plain, -limits, limits),
        "cdmp_violations": count_violations(safe, -limits, limits),
    }


def run_speed(repeats: int) -> tuple[dict, dict]:
    t, q, limits = seven_joint_demo()
    cdmp = CDMP(-limits, limits, n_basis=N_BASIS).fit(t, q)
    ours = _bench.median_time(lambda: cdmp.rollout(n_steps=1000), repeats=repeats, warmup=3)
    # A coupling term is state feedback, so that rollout steps in a Python loop: reported
    # beside the target (which is about the open-loop rollout an env step uses).
    obstacle = GaussianObstacleCoupling(np.zeros(7), strength=1.0, width=0.2)
    coupled = _bench.median_time(
        lambda: cdmp.rollout(n_steps=1000, coupling=obstacle),
        repeats=max(3, repeats // 20),
        warmup=1,
    )
    peer = None
    try:
        from movement_primitives.dmp import DMP as PeerDMP

        dt = float(t[1] - t[0])
        peer_dmp = PeerDMP(n_dims=7, execution_time=float(t[-1]), dt=dt, n_weights_per_dim=N_BASIS)
        peer_dmp.imitate(t, q)
        peer = _bench.median_time(peer_dmp.open_loop, repeats=max(3, repeats // 50), warmup=1)
    except ImportError:
        pass
    notes = {
        "peer_movement_primitives_open_loop_s": peer,
        "rollout_7dof_1000_with_coupling_s": coupled,
        **_bench.machine_notes(),
    }
    return {"rollout_7dof_1000_s": ours}, notes


def _plot_1d(path, title, t, demo, limit, curves):
    plt = _bench.pyplot()

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(t, np.degrees(demo[:, 0]), "k-", lw=3, alpha=0.3, label="demonstration")
    for label, pos, color, style in curves:
        ax.plot(t, np.degrees(pos[:, 0]), color=color, ls=style, label=label)
    ax.axhline(np.degrees(limit), color="r", ls="--", lw=1, label="joint limit")
    ax.set(xlabel="t [s]", ylabel="q [deg]", title=title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=120)


def _plot_exploration(path, t, plain, safe, limits, joint, n_show=60):
    plt = _bench.pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for ax, pos, name in ((axes[0], plain, "DMP"), (axes[1], safe, "CDMP")):
        ax.plot(t, np.degrees(pos[:n_show, :, joint].T), lw=0.6, alpha=0.6)
        for sign in (-1, 1):
            ax.axhline(sign * np.degrees(limits[joint]), color="r", ls="--", lw=1)
        ax.set(xlabel="t [s]", title=f"{name}: {n_show} perturbed rollouts, joint {joint + 1}")
    axes[0].set_ylabel("q [deg]")
    fig.tight_layout()
    _bench.save_plot(fig, path, dpi=120)


@dataclass(frozen=True)
class Config:
    """``repeats``: timing repeats of the 7-joint rollout (median)."""

    repeats: int = 300

    def __post_init__(self) -> None:
        _bench.check_counts(self, "repeats")


def run(config: Config) -> dict:
    """The four sections of the module docstring; ``_plots`` and ``_notes`` (the peer's
    timing, the coupled rollout, the machine) stay in memory."""
    speed, notes = run_speed(config.repeats)
    goal_curves, goal = run_goal_adaptation()
    steep_curves, steep = run_steep_change()
    rollouts, exploration = run_exploration()
    return {
        "goal_adaptation": goal,
        "steep_change": steep,
        "exploration": exploration,
        "speed": speed,
        "_plots": {"goal_adaptation": goal_curves, "steep_change": steep_curves},
        "_rollouts": rollouts,
        "_notes": notes,
    }


def plot(result: dict, out: str | Path) -> list[Path]:
    """``figure_cdmp_{goal_adaptation,steep_change,exploration}.png`` under ``out``."""
    out = Path(out)
    paths = []
    for key, panel in result["_plots"].items():
        paths.append(out / f"figure_cdmp_{key}.png")
        _plot_1d(
            paths[-1], panel["title"], panel["t"], panel["demo"], panel["limit"], panel["curves"]
        )
    r = result["_rollouts"]
    paths.append(out / "figure_cdmp_exploration.png")
    _plot_exploration(paths[-1], r["t"], r["plain"], r["safe"], r["limits"], joint=r["joint"])
    return paths


def report(result: dict, repeats: int) -> str:
    """The console summary of a run."""
    lines = []
    for key in ("goal_adaptation", "steep_change"):
        r = result[key]
        lines.append(
            f"{key}: limit {r['limit_deg']:.1f} deg, DMP max {r['dmp_max_deg']:.1f} deg, "
            f"CDMP max {r['cdmp_max_deg']:.1f} deg"
        )
    e = result["exploration"]
    lines.append(
        f"exploration: {e['n_rollouts']} perturbed rollouts, violations DMP {e['dmp_violations']}"
        f", CDMP {e['cdmp_violations']}"
    )
    speed, notes = result["speed"], result["_notes"]
    ours, peer = speed["rollout_7dof_1000_s"], notes["peer_movement_primitives_open_loop_s"]
    line = f"speed: 7-DoF CDMP rollout of 1000 steps {ours * 1e3:.3f} ms (median of {repeats})"
    if peer is not None:
        line += f"; movement_primitives DMP open_loop {peer * 1e3:.1f} ms ({peer / ours:.0f}x ours)"
    coupled = notes["rollout_7dof_1000_with_coupling_s"]
    line += f"; with an obstacle coupling term {coupled * 1e3:.1f} ms"
    lines.append(line + f"; OPENBLAS_NUM_THREADS={notes['blas_threads']}")
    return "\n".join(lines)
