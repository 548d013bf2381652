"""Collect the headline figures of every ``results/*.json`` into ``results/summary.md``.

Run by ``reproduce.py`` after the experiments; missing result files are listed as such.
The README's results section carries every line of the summary, in order, with prose
between them (``tests/test_readme.py`` checks it). Each run replaces, in the README, the
lines of the previous summary by the new ones, line for line; where the two summaries do
not have the same lines (a section appeared or went missing), it says so and leaves the
README to be edited by hand.

Usage::

    python scripts/summarize_results.py [--results DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import _bench  # noqa: E402, F401  (the scripts' bootstrap: BLAS threads, sys.path)

from spil.io import save_text  # noqa: E402

README = Path(__file__).resolve().parents[1] / "README.md"


def _load(results: Path, name: str):
    path = results / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _fmt(x, digits=3):
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def imitation_lines(d) -> list[str]:
    shapes = d["shapes"]
    lines = [
        "### Imitation fidelity, Table 9.1 analogue, the thesis's setting "
        "(`benchmark_imitation.py`)",
        "",
        "| method | " + " | ".join(f"{s} C_m / C_cov" for s in shapes) + " |",
        "|---|" + "---|" * len(shapes),
    ]
    for m in next(iter(shapes.values())):
        cells = [f"{_fmt(shapes[s][m]['C_m'])} / {_fmt(shapes[s][m]['C_cov'])}" for s in shapes]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    sp, sc = d["speed"], d.get("scale") or {}
    lines += [
        "",
        f"Fit + predict at N = {sp['n_ref']} reference points, {sp['n_query']} queries: "
        f"SP-KL {1e3 * sp['sp_kl_s']:.2f} ms (target 10), SP-RKL {1e3 * sp['sp_rkl_s']:.2f} ms "
        f"(target 20), SP-KL exact solve {1e3 * sp['sp_kl_exact_s']:.1f} ms, "
        f"ProMP {1e3 * sp['promp_s']:.1f} ms, movement_primitives ProMP "
        f"{1e3 * sp['promp_peer_s']:.0f} ms "
        f"({sp['promp_peer_s'] / sp['sp_kl_s']:.0f}x SP-KL).",
    ]
    if sc:
        lines.append(
            f"N = {sc['n_ref']:,}: SP-KL fit + 1000-query predict {sc['sp_kl_s']:.2f} s "
            f"(target 1 s), peak traced memory {sc['peak_mb']:.0f} MB."
        )
    g = d.get("generic_decoding")
    if g:
        lines.append(
            f"Generic decoding ({g['mode']}, N = {g['n_ref']}): "
            + " / ".join(str(q) for q in g["n_query"])
            + " queries in "
            + " / ".join(f"{1e3 * t:.1f}" for t in g["seconds"])
            + " ms"
            + (f" ({g['ratio_vs_kl']:.0f}x the KL closed form)." if "ratio_vs_kl" in g else ".")
        )
    return lines


def lasa_lines(d) -> list[str]:
    """The held-out LASA benchmark: its tables (``experiments.lasa_figures.markdown``), the
    edge hits and the run time."""
    from experiments.lasa_figures import markdown

    if d.get("format") != 2:
        return ["(benchmark_lasa.json is not of format 2: re-run scripts/benchmark_lasa.py)"]
    rt = d["protocol"]["runtime"]
    lines = [
        "### All LASA shapes, scored on the held-out demonstration (`benchmark_lasa.py`)",
        "",
        *markdown(d).splitlines(),
        "",
        f"{len(d['shapes'])} shapes x {d['protocol']['folds']} held-out demonstrations: "
        f"wall clock {rt['wall_s']:.0f} s with {rt['jobs']} processes, CPU {rt['cpu_s']:.0f} s "
        "(summed over the processes).",
    ]
    return lines


def adaptation_lines(d) -> list[str]:
    lines = [
        "### Adaptation, Figures 9.2 / 9.3 analogues (`benchmark_adaptation.py`)",
        "",
        "| case | ProMP fidelity | KMP fidelity | SP-KL fidelity | SP via error (rel.) |",
        "|---|---|---|---|---|",
    ]
    for case, r in d["cases"].items():
        sp = r["sp_kl"]
        err = _fmt(sp["via_pos_err_rel"], 2)
        if "via_vel_err_rel" in sp:
            err += f" / vel {_fmt(sp['via_vel_err_rel'], 2)}"
        lines.append(
            f"| {case} | {_fmt(r['promp']['fidelity_outside'])} | "
            f"{_fmt(r['kmp']['fidelity_outside'])} | {_fmt(sp['fidelity_outside'])} | {err} |"
        )
    protocol = d.get("protocol", {}).get("cshape")
    if protocol is not None:
        p = protocol["params"]
        lines += [
            "",
            "Figure 9.2's cases under the LASA protocol (the CShape's leave-one-demonstration-out "
            f"selection: ProMP {p['promp']['n_basis']} basis functions, cov_reg "
            f"{p['promp']['cov_reg']:g}; KMP kernel_h {p['kmp']['kernel_h']:g}, lambda1 "
            f"{p['kmp']['lambda1']:g}, lambda2 {p['kmp']['lambda2']:g}; SP-KL kappa "
            f"{p['sp_kl']['kappa']:g}, lambda {p['sp_kl']['reg']:g}, covariance "
            f"{p['sp_kl'].get('covariance', 'full')}; every method on the "
            f"reference's {protocol['duration_s']:.1f}-s clock):",
            "",
            "| case (protocol) | ProMP fidelity | KMP fidelity | SP-KL fidelity "
            "| SP via error (rel.) |",
            "|---|---|---|---|---|",
        ]
        for case, r in protocol["cases"].items():
            lines.append(
                f"| {case} | {_fmt(r['promp']['fidelity_outside'])} | "
                f"{_fmt(r['kmp']['fidelity_outside'])} | {_fmt(r['sp_kl']['fidelity_outside'])} | "
                f"{_fmt(r['sp_kl']['via_pos_err_rel'], 2)} |"
            )
    o = d["online"]
    lines += [
        "",
        f"Online via-point at N = {o['n_ref']}: {1e3 * o['add_via_point_s']:.2f} ms per point "
        f"with a given covariance, {1e3 * o['add_via_point_default_covariance_s']:.2f} ms with "
        f"the default one (target 1 ms), vs {1e3 * o['refit_s']:.1f} ms for a full refit.",
    ]
    return lines


def manifold_lines(d) -> list[str]:
    lines = [
        "### Manifolds, Figure 9.4 analogue (`benchmark_manifolds.py`)",
        "",
        "| manifold | on-manifold err | via err (rel.) | C_m | predict 1000 (ms) "
        "| numpy path (ms) | eta=0.01 loop (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in ("sphere", "cylinder", "quaternion"):
        r = d[name]
        numpy_ms = r.get("predict_1000_numpy_s")
        lines.append(
            f"| {name} | {_fmt(r['max_on_manifold_err'], 2)} | {_fmt(r['via_geodesic_err_rel'], 2)}"
            f" | {_fmt(r['C_m'])} | {1e3 * r['predict_1000_s']:.0f}"
            f" | {'-' if numpy_ms is None else f'{1e3 * numpy_ms:.0f}'}"
            f" | {r['predict_loop_s']:.0f} |"
        )
    if "compiled_loops" in d["sphere"]:
        backend = "numba's compiled loops" if d["sphere"]["compiled_loops"] else "numpy"
        lines += [
            "",
            f"predict 1000: 1000 queries from N = 1000 reference points, one BLAS thread, with "
            f"{backend} (the `fast` extra; target 50 ms on the sphere); the numpy path column is "
            "the same prediction "
            "without them, in the same run.",
        ]
    if all("via_far_field_dev_rel" in d[name] for name in ("sphere", "cylinder", "quaternion")):
        far = " / ".join(
            _fmt(d[name]["via_far_field_dev_rel"], 2)
            for name in ("sphere", "cylinder", "quaternion")
        )
        lines += [
            "",
            f"More than 0.15 s from the via input the adapted trajectory moves by up to {far} of "
            "the length scale (sphere / cylinder / quaternion), and next to the via-point the "
            "narrow kernel makes it oscillate.",
        ]
    return lines


def cdmp_lines(d) -> list[str]:
    ga, sc, ex = d["goal_adaptation"], d["steep_change"], d["exploration"]
    return [
        "### DMP vs CDMP, Figure 11.3 analogue (`figure_cdmp.py`)",
        "",
        f"Goal adaptation (limit {ga['limit_deg']:.0f} deg): DMP max {ga['dmp_max_deg']:.1f}, "
        f"CDMP max {ga['cdmp_max_deg']:.1f}. Steep change (limit {sc['limit_deg']:.0f} deg): "
        f"DMP {sc['dmp_max_deg']:.1f}, CDMP {sc['cdmp_max_deg']:.1f}. "
        f"{ex['n_rollouts']} perturbed rollouts: DMP {ex['dmp_violations']} violating, CDMP "
        f"{ex['cdmp_violations']}. 7-DoF CDMP rollout of 1000 steps: "
        f"{1e3 * d['speed']['rollout_7dof_1000_s']:.2f} ms (target 2).",
    ]


def env_lines(envs, kuka, icub) -> list[str]:
    lines = ["### Environments (`benchmark_envs.py`, `figure_kuka.py`, `figure_icub.py`)", ""]
    if envs:
        panda = envs.get("PandaReach-v3", {}).get("steps_per_s")
        sim = envs.get("PandaReach-v3", {}).get("sim_s_per_wall_s")
        if sim is not None:
            lines.append(
                f"- `PandaReach-v3`: {_fmt(panda)} steps/s, {_fmt(sim)} simulated s per wall s"
            )
        for env_id, r in envs["envs"].items():
            ratio = envs.get("ratio_vs_panda_reach", {}).get(env_id)
            sim = r.get("sim_s_per_wall_s")
            sim = f", {_fmt(sim)} simulated s per wall s" if sim is not None else ""
            lines.append(
                f"- `{env_id}`: {r['steps_per_s']:.0f} steps/s ({_fmt(ratio)}x PandaReach-v3 "
                f"at {_fmt(panda)} steps/s in the same run{sim}), reset "
                f"{1e3 * r['reset_s']:.2f} ms"
            )
        for env_id, per_type in envs.get("ceiling", {}).items():
            for action_type, c in per_type.items():
                lines.append(
                    f"- `{env_id}` `{action_type}`: {c['steps_per_s']:.0f} steps/s "
                    f"({_fmt(c.get('ratio_vs_panda_reach'))}x PandaReach-v3, "
                    f"{_fmt(c['sim_s_per_wall_s'])} simulated s per wall s), "
                    f"{100 * c['ceiling_fraction']:.0f}% of its pybullet ceiling (the replay "
                    f"of its {c['pybullet_calls_per_step']:.0f} calls per step: "
                    f"{c['replay_steps_per_s']:.0f} steps/s; in CPU time "
                    f"{100 * c['ceiling_fraction_cpu']:.0f}% and "
                    f"{_fmt(c.get('cpu_ratio_vs_panda_reach'))}x; targets 50% and 6x)"
                )
        icub_ep = envs["envs"].get("spil/ICubSequencing-v0", {}).get("icub_episode_s")
        if icub_ep:
            lines.append(f"- iCub 20 s episode at 10 Hz: {1e3 * icub_ep:.0f} ms (target 50)")
    if kuka:
        w, p = kuka["writing"], kuka["polishing"]
        lines.append(
            f"- Zero action: writing within {w['max_surface_distance_mm']:.2f} mm of the board, "
            f"polishing within {p['max_surface_distance_mm']:.3f} mm of the ball; via-points "
            f"within {max(w['max_via_point_error_mm'], p['max_via_point_error_mm']):.2f} mm "
            "(targets 2 / 2 / 5 mm)."
        )
    if icub:
        lines.append(
            f"- iCub: J_KL at Theta = 0 (plain IK) {icub['plain_ik_cost']:.0f}; max Cartesian "
            f"error {1e3 * icub['plain_ik_max_cartesian_error_m']:.3f} mm."
        )
    return lines


POLICY_ORDER = ("pi2_thesis", "pi2_best", "cma", "ppo", "sac")


def policy_lines(d) -> list[str]:
    methods = sorted(d["methods"], key=lambda m: (POLICY_ORDER + (m,)).index(m))
    lines = [
        "### Policy search, Figure 10.6 analogue (`compare_policy_search.py`)",
        "",
        f"J_KL at Theta = 0 (plain IK): {d['plain_ik_cost']:.0f}; T = {d['T']} steps per rollout.",
        "",
        "| budget (rollouts) | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for budget, rows in d["budgets"].items():
        cells = []
        for m in methods:
            r = rows.get(m) or {}
            n = len(r.get("per_seed_final") or [])
            cells.append("-" if not n else f"{r['median']:.0f} ({n} seeds)")
        lines.append(f"| {budget} | " + " | ".join(cells) + " |")
    return lines


def _hit_iteration_limit(r: dict, max_iter) -> bool | None:
    """Whether an L-BFGS-B run stopped at its iteration limit (None: not recorded)."""
    if "reached_iteration_limit" in r:
        return bool(r["reached_iteration_limit"])
    if max_iter is not None and "n_iterations" in r:
        return int(r["n_iterations"]) >= int(max_iter)
    return None


def lbfgs_lines(d) -> list[str]:
    """Best J_KL of the open-loop basis policy found by L-BFGS-B (policy_class_floor.py).

    Reported as what it is: an upper bound on the best cost of the policy class, reached
    by gradient descent within the iteration limit (not a floor of the class).
    """
    max_iter = d.get("max_iter")
    cells = []
    for o, r in d["n_basis"].items():
        limit = _hit_iteration_limit(r, max_iter)
        note = ", stopped at the iteration limit" if limit else ""
        cells.append(f"O = {o}: {r['best_cost']:.0f} ({r['n_rollouts']} rollouts{note})")
    ppo = d.get("ppo_10000_median")
    tail = "" if ppo is None else f"; PPO at 10,000 rollouts: {ppo:.0f}"
    within = "" if max_iter is None else f" within {max_iter} iterations"
    return [
        "Open-loop basis policy, best cost found by finite-difference L-BFGS-B from "
        f"Theta = 0{within} (`policy_class_floor.py`; an upper bound on the best cost of the "
        "policy class, not a floor): " + ", ".join(cells) + tail + "."
    ]


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", default="results", help="results directory")
    parser.add_argument(
        "--readme", default=str(README), help="README to keep in step ('' to leave it alone)"
    )
    args = parser.parse_args(argv)
    results = Path(args.results)
    sections = []
    for name, fn in (
        ("benchmark_imitation", imitation_lines),
        ("benchmark_lasa", lasa_lines),
        ("benchmark_adaptation", adaptation_lines),
        ("benchmark_manifolds", manifold_lines),
        ("figure_cdmp", cdmp_lines),
    ):
        data = _load(results, name)
        sections.append(fn(data) if data else [f"({name}.json missing)"])
    sections.append(
        env_lines(
            _load(results, "benchmark_envs"),
            _load(results, "figure_kuka"),
            _load(results, "figure_icub"),
        )
    )
    data = _load(results, "compare_policy_search")
    sections.append(policy_lines(data) if data else ["(compare_policy_search.json missing)"])
    data = _load(results, "policy_class_floor")
    if data:
        sections.append(lbfgs_lines(data))
    text = "\n\n".join("\n".join(s) for s in sections) + "\n"
    path = results / "summary.md"
    previous = path.read_text() if path.exists() else None
    save_text(path, text)
    print(text)
    out = {"summary": str(path)}
    if args.readme and previous is not None and Path(args.readme).exists():
        out["readme_updated"] = sync_readme(Path(args.readme), previous, text)
    return out


def _as_readme_lines(summary: str) -> list[str]:
    """The summary's non-empty lines as the README writes them (``###`` -> ``####``)."""
    return ["#" + ln if ln.startswith("### ") else ln for ln in summary.splitlines() if ln.strip()]


def sync_readme(readme: Path, previous: str, current: str) -> bool:
    """Replace, in ``readme``, the lines of the ``previous`` summary by the ``current`` ones.

    Returns ``False`` (and changes nothing) when the summaries differ in structure or the
    README does not hold the previous summary's lines in order.
    """
    old, new = _as_readme_lines(previous), _as_readme_lines(current)
    if old == new:
        return False
    if len(old) != len(new):
        print(f"{readme}: the summary's sections changed; update its results by hand")
        return False
    lines = readme.read_text().splitlines()
    position = 0
    for old_line, new_line in zip(old, new):
        try:
            position = lines.index(old_line, position)
        except ValueError:
            print(f"{readme}: no line {old_line[:60]!r}...; update its results by hand")
            return False
        lines[position] = new_line
        position += 1
    save_text(readme, "\n".join(lines) + "\n")
    return True


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
