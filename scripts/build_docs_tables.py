"""Every number of the documentation, read from the committed ``results/*.json``.

The docs pages (``docs/``) and the README hold placeholders instead of measured numbers:

* ``{{ FILE > key > key | FORMAT }}``: one value of ``results/FILE.json`` (keys of nested
  objects, list indices as integers), formatted by a Python format spec, optionally scaled
  first (``1e3*.2f``: milliseconds from seconds; ``.0%``: a percentage); no spec prints
  integers and strings as they are and floats with ``.3g``;
* ``{{ table:NAME }}``: a generated table or list, one of :data:`FRAGMENTS`.

``mkdocs build`` fills them in (``docs/hooks/results.py`` calls :func:`expand` on every
page); an unknown file, key or fragment fails the build. The README cannot be filled at
build time, so its generated blocks stand between ``<!-- generated: NAME -->`` and
``<!-- /generated -->`` and are rewritten by ``--readme``; ``tests/test_docs.py`` checks that
they match the committed results.

Usage::

    python scripts/build_docs_tables.py --readme        # rewrite the README's generated blocks
    python scripts/build_docs_tables.py --check         # exit 1 if they are out of date
    python scripts/build_docs_tables.py --page docs/benchmarks/lasa.md   # print a filled page
    python scripts/build_docs_tables.py --results DIR --summary OUT.md   # a run's tables
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import _bench  # noqa: F401  (the scripts' bootstrap: BLAS threads, sys.path)
from experiments import lasa, lasa_figures, lasa_methods

from spil.io import save_text

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
README = ROOT / "README.md"
PLACEHOLDER = re.compile(r"(?<!`)\{\{\s*(.+?)\s*\}\}")  # not in `{{ code }}`
BLOCK = re.compile(r"(<!-- generated: ([\w-]+) -->\n)(.*?)(<!-- /generated -->)", flags=re.S)


class ResultsError(ValueError):
    """A placeholder names a results file, key or fragment that does not exist."""


class Results:
    """The JSON files of one results folder, loaded on first use."""

    def __init__(self, folder: str | Path = RESULTS) -> None:
        self.folder = Path(folder)
        self._cache: dict[str, Any] = {}

    def has(self, name: str) -> bool:
        return (self.folder / f"{name}.json").is_file()

    def load(self, name: str) -> Any:
        if name not in self._cache:
            path = self.folder / f"{name}.json"
            if not path.is_file():
                raise ResultsError(f"{path} does not exist")
            self._cache[name] = json.loads(path.read_text())
        return self._cache[name]

    def get(self, spec: str) -> Any:
        """The value ``FILE > key > key`` names (without a format)."""
        name, *keys = [part.strip() for part in spec.split(">")]
        node = self.load(name)
        for depth, key in enumerate(keys):
            try:
                node = node[int(key)] if isinstance(node, list) else node[key]
            except (KeyError, IndexError, ValueError, TypeError):
                path = " > ".join([name, *keys[: depth + 1]])
                raise ResultsError(f"{self.folder / name}.json has no {path}") from None
        return node


def format_value(value, spec: str = "") -> str:
    """``value`` by the format ``spec`` (``[scale*]python-format-spec``)."""
    if value is None:
        return "n/a"
    spec = spec.strip()
    scale = 1.0
    if "*" in spec:
        factor, spec = spec.split("*", 1)
        scale = float(factor)
    if isinstance(value, bool) or isinstance(value, str):
        return str(value)
    if not spec:
        if isinstance(value, int) and scale == 1.0:
            return str(value)
        spec = ".3g"
    return format(value * scale if scale != 1.0 else value, spec)


OPERATORS: dict[str, Callable[[float, float], float]] = {
    " / ": lambda a, b: a / b,
    " - ": lambda a, b: a - b,
}


def value(results: Results, text: str) -> str:
    """One ``FILE > key > key | FORMAT`` placeholder's text; ``A / B`` and ``A - B`` of two
    such values (each a ``FILE > key ...`` spec) give their ratio and difference."""
    spec, _, fmt = text.partition("|")
    for symbol, op in OPERATORS.items():
        if symbol in spec:
            left, right = spec.split(symbol, 1)
            return format_value(op(results.get(left), results.get(right)), fmt)
    return format_value(results.get(spec), fmt)


def expand(markdown: str, results: Results | None = None) -> str:
    """``markdown`` with every ``{{ ... }}`` placeholder filled from ``results``."""
    results = results or Results()

    def fill(match: re.Match) -> str:
        body = match[1]
        if not body.startswith("table:"):
            return value(results, body)
        name = body[len("table:") :].strip()
        if name not in FRAGMENTS:
            raise ResultsError(f"no generated table {name!r}; choose from {sorted(FRAGMENTS)}")
        # a table placed inside an indented block (an admonition) keeps the indentation
        line_start = markdown.rfind("\n", 0, match.start()) + 1
        indent = markdown[line_start : match.start()]
        lines = FRAGMENTS[name](results).rstrip("\n").split("\n")
        if indent.strip():
            indent = ""
        return ("\n" + indent).join(lines)

    return PLACEHOLDER.sub(fill, markdown)


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


# --- imitation ---------------------------------------------------------------------------


def imitation_thesis(results: Results) -> str:
    """Table 9.1 analogue in the thesis's setting: C_m / C_cov per method and letter."""
    shapes = results.load("benchmark_imitation")["shapes"]
    methods = list(next(iter(shapes.values())))
    rows = [
        [m] + [f"{_fmt(shapes[s][m]['C_m'])} / {_fmt(shapes[s][m]['C_cov'])}" for s in shapes]
        for m in methods
    ]
    return _table(["method"] + [f"{s} C_m / C_cov" for s in shapes], rows)


def imitation_speed(results: Results) -> str:
    """The fit + predict timings of ``benchmark_imitation.json``, one line each."""
    d = results.load("benchmark_imitation")
    sp, sc = d["speed"], d.get("scale") or {}
    lines = [
        f"- Fit + predict at N = {sp['n_ref']} reference points, {sp['n_query']} queries: "
        f"SP-KL {1e3 * sp['sp_kl_s']:.2f} ms (target 10), SP-RKL {1e3 * sp['sp_rkl_s']:.2f} ms "
        f"(target 20), SP-KL exact solve {1e3 * sp['sp_kl_exact_s']:.1f} ms, "
        f"ProMP {1e3 * sp['promp_s']:.1f} ms, movement_primitives ProMP "
        f"{1e3 * sp['promp_peer_s']:.0f} ms ({sp['promp_peer_s'] / sp['sp_kl_s']:.0f}x SP-KL)."
    ]
    if sc:
        lines.append(
            f"- N = {sc['n_ref']:,}: SP-KL fit + 1000-query predict {sc['sp_kl_s']:.2f} s "
            f"(target 1 s), peak traced memory {sc['peak_mb']:.0f} MB."
        )
    g = d.get("generic_decoding")
    if g:
        ratio = f" ({g['ratio_vs_kl']:.0f}x the KL closed form)" if "ratio_vs_kl" in g else ""
        lines.append(
            f"- Generic decoding ({g['mode']}, N = {g['n_ref']}): "
            + " / ".join(str(q) for q in g["n_query"])
            + " queries in "
            + " / ".join(f"{1e3 * t:.1f}" for t in g["seconds"])
            + f" ms{ratio}."
        )
    return "\n".join(lines) + "\n"


def imitation_protocol(results: Results) -> str:
    """Table 9.1's four letters in-sample, each method at the LASA benchmark's fold-median
    selection (``benchmark_lasa.json > in_sample``)."""
    return lasa_figures.table_9_1_markdown(results.load("benchmark_lasa")["in_sample"]["shapes"])


def lasa_scores(results: Results) -> str:
    """Median over the LASA shapes of every held-out score, edge hits, tie-decided choices."""
    return lasa_figures.scores_table(results.load("benchmark_lasa"))


def lasa_heldout(results: Results) -> str:
    """The held-out scores against SP-KL (median ratio, interval, Wilcoxon, outcomes)."""
    return lasa_figures.comparison_table(
        results.load("benchmark_lasa"), ("nll", "rmse", "dtw", "frechet")
    )


def lasa_conditional(results: Results) -> str:
    """The conditional scores (the rest after two observed points) against SP-KL."""
    return lasa_figures.comparison_table(results.load("benchmark_lasa"), ("cond_nll", "cond_rmse"))


def _fold_nll_differences(d: dict, method: str, score: str = "nll") -> list[float]:
    """``score(method) - score(SP-KL)`` on every (shape, fold) of ``benchmark_lasa.json``."""
    out = []
    for rows in d["shapes"].values():
        mine, ref = (
            rows[method]["ci95"]["folds"][score],
            rows[lasa.REFERENCE]["ci95"]["folds"][score],
        )
        out += [a - b for a, b in zip(mine, ref)]
    return out


def lasa_folds(results: Results) -> str:
    """The NLL fold by fold against SP-KL: how often the method is lower, the median
    difference, and the largest excess of SP-KL (the folds that decide the mean)."""
    d = results.load("benchmark_lasa")
    rows = []
    for m in next(iter(d["shapes"].values())):
        if m == lasa.REFERENCE or d["shapes"][next(iter(d["shapes"]))][m]["nll"] is None:
            continue
        diff = _fold_nll_differences(d, m)
        rows.append(
            [
                lasa_methods.METHODS[m].label,
                f"{sum(x < 0 for x in diff)} of {len(diff)}",
                f"{_median(diff):+.3f}",
                f"{-min(diff):.2f}",
                f"{max(diff):.2f}",
            ]
        )
    head = ["method", "folds with a lower NLL than SP-KL", "median NLL - NLL(SP-KL)"]
    return _table(head + ["largest SP-KL excess", "largest method excess"], rows)


def lasa_selection(results: Results) -> str:
    """Per method: its inner score, the edge hits, the choices the tie rule decided and
    the most frequent value of every searched axis over shapes x folds."""
    d = results.load("benchmark_lasa")
    shapes = d["shapes"]
    rows = []
    for m in next(iter(shapes.values())):
        method = d["protocol"]["methods"][m]
        folds = [f for rows_ in shapes.values() for f in rows_[m]["selected"]["folds"]]
        picks = []
        for axis in method["axes"]:
            values = [f[axis["name"]] for f in folds]
            top = max(set(values), key=values.count)
            ladder = axis["ladder"]
            span = f"{_fmt(min(values, key=ladder.index))}-{_fmt(max(values, key=ladder.index))}"
            picks.append(f"{axis['name']} {_fmt(top)} ({values.count(top)}; {span})")
        rows.append(
            [
                method["label"],
                method["inner_score"],
                str(sum(r[m]["edge_hit"] for r in shapes.values())),
                f"{sum(sum(r[m]['selected']['tie_decided']) for r in shapes.values())} of "
                f"{len(folds)}",
                "; ".join(picks) or "-",
            ]
        )
    head = ["method", "inner score", "edge hits", "tie-decided"]
    return _table(head + ["most frequent choice (count; range chosen)"], rows)


def lasa_lpvds(results: Results) -> str:
    """LPV-DS's Lyapunov check over every fit of ``benchmark_lasa.json``, one sentence."""
    d = results.load("benchmark_lasa")
    checks = [
        c for rows in d["shapes"].values() for c in rows["lpvds"]["selected"]["lpvds_stability"]
    ]
    ks = [
        f["n_components"]
        for rows in d["shapes"].values()
        for f in rows["lpvds"]["selected"]["folds"]
    ]
    ladder = next(a for a in d["protocol"]["methods"]["lpvds"]["axes"])["ladder"]
    return (
        f"V decreases on the whole grid in {sum(c['stable_on_grid'] for c in checks)} of "
        f"{len(checks)} LPV-DS fits (largest dV/dt / V "
        f"{max(c['lyapunov_rate_max'] for c in checks):.3g} per s); K chosen between "
        f"{min(ks)} and {max(ks)} on a ladder of {ladder[0]}-{ladder[-1]}."
    )


def lasa_runtime(results: Results) -> str:
    """The run's wall clock, CPU time and machine load, one sentence."""
    d = results.load("benchmark_lasa")
    rt = d["protocol"]["runtime"]
    load = rt.get("load_average_1min")
    text = (
        f"{len(d['shapes'])} shapes x {d['protocol']['folds']} folds in {rt['wall_s'] / 60:.1f} "
        f"min wall clock with {rt['jobs']} worker processes, {rt['cpu_s'] / 60:.1f} CPU minutes "
        f"(summed over the workers) on a {d['protocol']['cpu_count']}-core machine"
    )
    if load:
        text += (
            f" shared with other work (1-minute load average {load[0]:.1f} at the start, "
            f"{load[1]:.1f} at the end)"
        )
    return text + "."


def lasa_headline(results: Results) -> str:
    """The README's paragraph on the held-out LASA benchmark: where SP-KL stands and why."""
    d = results.load("benchmark_lasa")
    agg = d["aggregate"]

    def ratio(m: str, s: str) -> str:
        a = agg[m]["scores"][s]
        return f"{a['median_ratio']:.2f} [{a['ci95'][0]:.2f}, {a['ci95'][1]:.2f}]"

    n = len(d["shapes"])
    return (
        textwrap.fill(
            f"Held out ({n} LASA shapes, leave-one-demonstration-out, nested selection, "
            "[protocol](docs/benchmarks/lasa.md)), median over shapes of each method's score "
            "relative to SP-KL's (below 1: better than SP-KL; NLL: the per-step likelihood ratio "
            f"exp(NLL - NLL_SP-KL)): held-out NLL ProMP {ratio('promp', 'nll')}, KMP "
            f"{ratio('kmp', 'nll')}, SP-KL with a covariance scale chosen on the inner folds "
            f"{ratio('sp_kl_cal', 'nll')}; RMSE ProMP {ratio('promp', 'rmse')}; after two "
            f"observed points, the rest's RMSE ProMP {ratio('promp', 'cond_rmse')}, KMP "
            f"{ratio('kmp', 'cond_rmse')}. SP-KL's mean is as good as the others' (RMSE within "
            "a few %); it loses the NLL because its covariance, the GMR's spread of the training "
            "demonstrations, is too narrow for a new one (a few folds with a very large NLL "
            "decide it), and it loses the conditional prediction because its via-points correct "
            "the mean only within a kernel width, where ProMP's weight covariance carries the "
            "observed offset along the whole movement.",
            width=92,
            break_on_hyphens=False,
        )
        + "\n"
    )


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    n = len(ordered)
    return ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])


# --- adaptation, manifolds, CDMP -----------------------------------------------------------


def _adaptation_rows(cases: dict, velocity: bool) -> list[list[str]]:
    rows = []
    for case, r in cases.items():
        sp = r["sp_kl"]
        err = _fmt(sp["via_pos_err_rel"], 2)
        if velocity and "via_vel_err_rel" in sp:
            err += f" / vel {_fmt(sp['via_vel_err_rel'], 2)}"
        rows.append(
            [
                case,
                _fmt(r["promp"]["fidelity_outside"]),
                _fmt(r["kmp"]["fidelity_outside"]),
                _fmt(sp["fidelity_outside"]),
                err,
            ]
        )
    return rows


ADAPTATION_HEAD = ["ProMP fidelity", "KMP fidelity", "SP-KL fidelity", "SP via error (rel.)"]


def adaptation_thesis(results: Results) -> str:
    """Figures 9.2 / 9.3 cases in the thesis's setting, and 9.3's with equal weights (7.16)."""
    d = results.load("benchmark_adaptation")
    jshape = d["variants"]["jshape_pos_vel"]["sp_kl_equal_weights"]
    equal = {**d["cases"]["jshape_pos_vel"], "sp_kl": jshape}
    rows = _adaptation_rows(d["cases"], velocity=True)
    rows += _adaptation_rows({"jshape_pos_vel, equal weights (7.16)": equal}, velocity=True)
    return _table(["case", *ADAPTATION_HEAD], rows)


def adaptation_protocol(results: Results) -> str:
    """Figure 9.2's cases under the LASA protocol's selected parameters."""
    protocol = results.load("benchmark_adaptation")["protocol"]["cshape"]
    return _table(["case (protocol)", *ADAPTATION_HEAD], _adaptation_rows(protocol["cases"], False))


def adaptation_protocol_params(results: Results) -> str:
    """The parameters the protocol chose on the CShape, as one sentence."""
    p = results.load("benchmark_adaptation")["protocol"]["cshape"]["params"]
    return (
        f"ProMP {p['promp']['n_basis']} basis functions, cov_reg {p['promp']['cov_reg']:g}; "
        f"KMP kernel_h {p['kmp']['kernel_h']:g}, lambda1 {p['kmp']['lambda1']:g}, lambda2 "
        f"{p['kmp']['lambda2']:g}; SP-KL kappa {p['sp_kl']['kappa']:g}, lambda "
        f"{p['sp_kl']['reg']:g}"
    )


MANIFOLDS = ("sphere", "cylinder", "quaternion")


def manifolds_table(results: Results) -> str:
    """Figure 9.4 analogue: accuracy and speed per manifold (kappa = 200)."""
    d = results.load("benchmark_manifolds")
    rows = []
    for name in MANIFOLDS:
        r = d[name]
        numpy_s = r.get("predict_1000_numpy_s")
        rows.append(
            [
                name,
                _fmt(r["max_on_manifold_err"], 2),
                _fmt(r["via_geodesic_err_rel"], 2),
                _fmt(r["C_m"]),
                f"{1e3 * r['predict_1000_s']:.0f}",
                "-" if numpy_s is None else f"{1e3 * numpy_s:.0f}",
                f"{r['predict_loop_s']:.0f}",
            ]
        )
    head = ["manifold", "on-manifold err", "via err (rel.)", "C_m", "predict 1000 (ms)"]
    return _table(head + ["numpy path (ms)", "eta=0.01 loop (s)"], rows)


def manifolds_protocol(results: Results) -> str:
    """The protocol's kappa, C_m and far-field deviation per manifold."""
    d = results.load("benchmark_manifolds")
    rows = []
    for name in MANIFOLDS:
        p = d[name]["protocol"]
        scores = p["kappa_selection"]["cv_rmse_rel"]
        rows.append(
            [
                name,
                f"{p['kappa']:g}",
                f"{100 * (max(scores) / min(scores) - 1):.1f}%",
                _fmt(p["C_m"], 2),
                _fmt(d[name]["C_m"], 2),
                _fmt(p["via_far_field_dev_rel"], 2),
                _fmt(d[name]["via_far_field_dev_rel"], 2),
            ]
        )
    head = ["manifold", "chosen kappa", "held-out spread over the grid", "C_m (protocol)"]
    return _table(head + ["C_m (kappa 200)", "far field (protocol)", "far field (kappa 200)"], rows)


def cdmp_table(results: Results) -> str:
    """Figure 11.3 analogue: DMP against CDMP on the three experiments."""
    d = results.load("figure_cdmp")
    ga, sc, ex = d["goal_adaptation"], d["steep_change"], d["exploration"]
    rows = [
        [
            f"goal adaptation, max angle (limit {ga['limit_deg']:.0f} deg)",
            f"{ga['dmp_max_deg']:.1f}",
            f"{ga['cdmp_max_deg']:.1f}",
        ],
        [
            f"steep change, max angle (limit {sc['limit_deg']:.0f} deg)",
            f"{sc['dmp_max_deg']:.1f}",
            f"{sc['cdmp_max_deg']:.1f}",
        ],
        [
            f"perturbed rollouts leaving the limits (of {ex['n_rollouts']})",
            str(ex["dmp_violations"]),
            str(ex["cdmp_violations"]),
        ],
    ]
    return _table(["experiment", "DMP", "CDMP"], rows)


# --- environments, RL, policy search -------------------------------------------------------


def env_rates(results: Results) -> str:
    """Steps per second of every id against PandaReach-v3 in the same run."""
    envs = results.load("benchmark_envs")
    panda = envs["PandaReach-v3"]
    rows = [
        [
            "`PandaReach-v3`",
            f"{panda['steps_per_s']:.0f}",
            "1",
            _fmt(panda.get("sim_s_per_wall_s")),
            f"{1e3 * panda['reset_s']:.2f}",
        ]
    ]
    for env_id, r in envs["envs"].items():
        rows.append(
            [
                f"`{env_id}`",
                f"{r['steps_per_s']:.0f}",
                _fmt(envs["ratio_vs_panda_reach"][env_id]),
                _fmt(r.get("sim_s_per_wall_s")),
                f"{1e3 * r['reset_s']:.2f}",
            ]
        )
    head = ["id", "steps/s", "x PandaReach-v3", "simulated s per wall s", "reset (ms)"]
    return _table(head, rows)


def env_ceiling(results: Results) -> str:
    """Each KUKA id and action type against the bare replay of its pybullet calls."""
    rows = []
    for env_id, per_type in results.load("benchmark_envs")["ceiling"].items():
        for action_type, c in per_type.items():
            rows.append(
                [
                    f"`{env_id}`",
                    f"`{action_type}`",
                    f"{c['steps_per_s']:.0f}",
                    f"{c['replay_steps_per_s']:.0f} ({c['pybullet_calls_per_step']:.0f} calls)",
                    f"{100 * c['ceiling_fraction']:.0f}%",
                    f"{100 * c['ceiling_fraction_cpu']:.0f}%",
                    _fmt(c.get("ratio_vs_panda_reach")),
                ]
            )
    head = ["id", "action type", "steps/s", "replay steps/s", "of the ceiling", "in CPU time"]
    return _table(head + ["x PandaReach-v3"], rows)


RL_LEARNERS = (("ppo", "PPO"), ("sac", "SAC"), ("sac_her", "SAC + HER"))


_NOT_YET = "*Not measured yet: `results/benchmark_rl.json` (the grid's aggregate) is not there.*\n"


def _ci(value: float, ci: list, fmt: str = ".0%") -> str:
    lo, hi = ci
    return f"{value:{fmt}} [{lo:{fmt}}, {hi:{fmt}}]"


def rl_table(results: Results) -> str:
    """The RL benchmark's table: per task, mode and learner the IQM of final success with
    its 95% CI (format 2); for the earlier format-1 run, its table (:func:`rl_table_v1`)."""
    if not results.has("benchmark_rl"):
        return _NOT_YET
    d = results.load("benchmark_rl")
    columns = sorted(
        {(m, a) for modes in d["cells"].values() for m, al in modes.items() for a in al}
    )
    rows = []
    for label, modes in d["cells"].items():
        task = d["tasks"][label]
        cells = [task["family"], task["level"], f"`{label}`"]
        for mode, algo in columns:
            c = modes.get(mode, {}).get(algo)
            n = len(c["per_seed"]) if c else 0
            cells.append(f"{_ci(c['iqm_success'], c['ci95'])} ({n})" if c else "-")
        rows.append(cells)
    head = ["family", "level", "task"] + [f"{a.upper()} {m}" for m, a in columns]
    return _table(head, rows)


def rl_levels(results: Results) -> str:
    """IQM of final success over the tasks of each level (format 2), or a note."""
    if not results.has("benchmark_rl"):
        return _NOT_YET
    d = results.load("benchmark_rl")
    rows = [
        [
            level,
            mode,
            algo.upper(),
            _ci(e["iqm_success"], e["ci95"]),
            str(len(e["tasks"])),
            str(len(e["seeds"])),
        ]
        for level, modes in d["aggregate"].items()
        for mode, algos in modes.items()
        for algo, e in algos.items()
    ]
    return _table(["level", "mode", "learner", "IQM success [95% CI]", "tasks", "seeds"], rows)


def rl_steps80(results: Results) -> str:
    """Steps to 80% success, residual vs scratch, per task (format 2), or a note."""
    if not results.has("benchmark_rl"):
        return _NOT_YET
    d = results.load("benchmark_rl")
    if not d["steps_to_80"]:
        return "*No task has run in both modes.*\n"

    def steps(m: dict, budget: float) -> str:
        return f"> {budget:,.0f} (censored)" if m["censored"] else f"{m['steps']:,.0f}"

    rows = []
    for label, e in d["steps_to_80"].items():
        if e["ratio"] is not None:
            lo, hi = e["ci95"]
            ratio = (
                f"{e['ratio']:.2g} [{_fmt(lo, 2)}, {'unbounded' if hi is None else _fmt(hi, 2)}]"
            )
        elif e["ratio_lower_bound"] is not None:
            ratio = f">= {e['ratio_lower_bound']:.2g} (scratch censored)"
        else:
            ratio = "undefined"
        rows.append(
            [
                f"`{label}`",
                e["algo"].upper(),
                steps(e["residual"], e["budget"]),
                steps(e["scratch"], e["budget"]),
                ratio,
            ]
        )
    return _table(
        ["task", "learner", "residual", "scratch", "ratio scratch / residual [95% CI]"], rows
    )


def rl_sbx(results: Results) -> str:
    """sbx (JAX) against SB3 on one cell (``benchmark_sbx.json``)."""
    d = results.load("benchmark_sbx")
    rows = []
    for algo, e in d["summary"].items():
        lo, hi = e["success_difference_ci95"]
        rows.append(
            [
                algo.upper(),
                f"{e['sb3']['update_steps_per_s']:.1f}",
                f"{e['sbx']['update_steps_per_s']:.1f}",
                f"{e['speedup']:.2f}x ({', '.join(f'{r:.2f}' for r in e['speedup_per_seed'])})",
                f"{e['cpu_speedup']:.2f}x",
                f"{e['sb3']['mean_success']:.0%} / {e['sbx']['mean_success']:.0%}",
                f"{e['success_difference']:+.0%} [{lo:+.0%}, {hi:+.0%}]; "
                f"p = {e['mannwhitney_p']:.2f}",
                str(len(e["seeds"])),
            ]
        )
    head = [
        "learner",
        "SB3 steps/s",
        "sbx steps/s",
        "sbx / SB3 (per seed)",
        "CPU time SB3 / sbx",
        "final success SB3 / sbx",
        "sbx - SB3 [95% CI]",
        "seeds",
    ]
    return _table(head, rows)


def rl_table_v1(results: Results) -> str:
    """Success rate and return of the references and learners on every varied id (the
    earlier run, ``benchmark_rl_v1.json``: PPO, SAC and SAC + HER in the residual mode)."""
    d = results.load("benchmark_rl_v1")
    rows = []
    for env_id, entry in d["envs"].items():
        cells = [f"`{env_id}`"]
        for ref in ("prior", "random"):
            r = entry[ref]
            cells.append(f"{r['success_rate']:.0%}; return {r['return']:.1f}")
        for key, _ in RL_LEARNERS:
            r = entry.get(key)
            if r is None:
                cells.append("-")
                continue
            seeds = ", ".join(f"{s['success_rate']:.0%}" for s in r["per_seed"])
            cells.append(
                f"{r['success_rate']:.0%} ({seeds}); return {r['return']:.1f}; "
                f"{r['steps']:,} steps; {r['wall_s'] / 60:.0f} min/seed"
            )
        rows.append(cells)
    head = ["id", "prior alone", "random residual"] + [label for _, label in RL_LEARNERS]
    return _table(head, rows)


POLICY_ORDER = ("pi2_thesis", "pi2_best", "cma", "ppo", "sac")


def policy_search_table(results: Results) -> str:
    """Median J_KL per method and budget (``compare_policy_search.json``)."""
    d = results.load("compare_policy_search")
    methods = sorted(d["methods"], key=lambda m: (POLICY_ORDER + (m,)).index(m))
    rows = []
    for budget, by_method in d["budgets"].items():
        cells = [budget]
        for m in methods:
            r = by_method.get(m) or {}
            n = len(r.get("per_seed_final") or [])
            cells.append("-" if not n else f"{r['median']:.0f} ({n} seeds)")
        rows.append(cells)
    return _table(["budget (rollouts)", *methods], rows)


def tuning_variants(results: Results) -> str:
    """The tuning study's settings, best first: median J_KL at its budget on the tuning
    seeds (``compare_policy_search_tuning.json``)."""
    d = results.load("compare_policy_search_tuning")
    variants = sorted(d["variants"].items(), key=lambda kv: kv[1]["median"])
    rows = [
        [f"`{name}`", f"{v['median']:.0f}", str(len(v["per_seed_final"]))] for name, v in variants
    ]
    return _table(["setting", f"median J_KL at {d['budget']:,} rollouts", "seeds"], rows)


def _hit_iteration_limit(r: dict, max_iter) -> bool | None:
    """Whether an L-BFGS-B run stopped at its iteration limit (None: not recorded)."""
    if "reached_iteration_limit" in r:
        return bool(r["reached_iteration_limit"])
    if max_iter is not None and "n_iterations" in r:
        return int(r["n_iterations"]) >= int(max_iter)
    return None


def lbfgs_line(results: Results) -> str:
    """Best J_KL of the open-loop basis policy found by L-BFGS-B (``policy_class_floor.json``).

    Reported as what it is: an upper bound on the best cost of the policy class, reached by
    gradient descent within the iteration limit (not a floor of the class).
    """
    d = results.load("policy_class_floor")
    max_iter = d.get("max_iter")
    cells = []
    for o, r in d["n_basis"].items():
        note = ", stopped at the iteration limit" if _hit_iteration_limit(r, max_iter) else ""
        cells.append(f"O = {o}: {r['best_cost']:.0f} ({r['n_rollouts']} rollouts{note})")
    ppo = d.get("ppo_10000_median")
    tail = "" if ppo is None else f"; PPO at 10,000 rollouts: {ppo:.0f}"
    within = "" if max_iter is None else f" within {max_iter} iterations"
    return (
        "Open-loop basis policy, best cost found by finite-difference L-BFGS-B from "
        f"Theta = 0{within} (`policy_class_floor.py`; an upper bound on the best cost of the "
        "policy class, not a floor): " + ", ".join(cells) + tail + ".\n"
    )


def bad_input_table(results: Results) -> str:
    """The bad-input battery's outcomes by group of cases."""
    d = results.load("bad_input_battery")
    kinds = ("clear", "valid", "unclear", "wrong", "hang")
    rows = [[g] + [str(t[k]) for k in kinds] for g, t in d["by_group"].items()]
    rows.append(["**all**"] + [f"**{d['totals'][k]}**" for k in kinds])
    return _table(
        ["group", "clear error", "valid result", "unclear crash", "silently wrong", "hang"], rows
    )


# --- headline figures (README, reproduce.py --compare) -----------------------------------


@dataclass(frozen=True)
class Headline:
    """One headline figure: ``label``, the committed value ``spec`` (``FILE > key > ...``),
    its ``fmt``, and ``run_file``: the file of a main-job run that holds the same keys
    (the reduced steps write under another name)."""

    label: str
    spec: str
    fmt: str = ".3g"
    run_file: str | None = None

    def in_run(self) -> str:
        name, _, keys = self.spec.partition(">")
        return f"{self.run_file or name.strip()} >{keys}"


HEADLINES: tuple[Headline, ...] = (
    Headline(
        "SP-KL C_m on NShape, thesis setting (mm)",
        "benchmark_imitation > shapes > NShape > sp_kl > C_m",
    ),
    Headline(
        "ProMP C_m on NShape, thesis setting (mm)",
        "benchmark_imitation > shapes > NShape > promp > C_m",
    ),
    Headline(
        "LASA held-out NLL, ProMP vs SP-KL (exp(dNLL), median of shapes)",
        "benchmark_lasa > aggregate > promp > median_ratio_nll",
        ".3f",
        run_file="benchmark_lasa_letters",
    ),
    Headline(
        "LASA conditional RMSE, ProMP / SP-KL (median of shapes)",
        "benchmark_lasa > aggregate > promp > scores > cond_rmse > median_ratio",
        ".3f",
        run_file="benchmark_lasa_letters",
    ),
    Headline(
        "SP-KL fit + 1000-query predict at N = 1000 (ms)",
        "benchmark_imitation > speed > sp_kl_s",
        "1e3*.2f",
    ),
    Headline(
        "online via-point at N = 1000 (ms)",
        "benchmark_adaptation > online > add_via_point_s",
        "1e3*.2f",
    ),
    Headline(
        "sphere: 1000 queries (ms)", "benchmark_manifolds > sphere > predict_1000_s", "1e3*.0f"
    ),
    Headline(
        "perturbed DMP rollouts leaving the limits (of 1000)",
        "figure_cdmp > exploration > dmp_violations",
        "d",
    ),
    Headline(
        "perturbed CDMP rollouts leaving the limits (of 1000)",
        "figure_cdmp > exploration > cdmp_violations",
        "d",
    ),
    Headline(
        "KukaWriting-v0 steps/s, x PandaReach-v3",
        "benchmark_envs > ratio_vs_panda_reach > spil/KukaWriting-v0",
        ".2f",
    ),
    Headline(
        "KUKA envs, smallest fraction of the pybullet ceiling",
        "benchmark_envs > min_ceiling_fraction",
        ".0%",
    ),
    Headline(
        "pi2_best J_KL at 100 rollouts (median of seeds)",
        "compare_policy_search > budgets > 100 > pi2_best > median",
        ".0f",
        run_file="compare_policy_search_quick",
    ),
    Headline(
        "SAC success on KukaWritingVaried-v0",
        "benchmark_rl_v1 > envs > spil/KukaWritingVaried-v0 > sac > success_rate",
        ".0%",
    ),
)


def headline_table(results: Results) -> str:
    """The README's headline table: each figure and the file it comes from."""
    rows = [
        [
            h.label,
            format_value(results.get(h.spec), h.fmt),
            f"`{h.spec.split('>')[0].strip()}.json`",
        ]
        for h in HEADLINES
    ]
    return _table(["headline", "committed", "from results/"], rows)


def compare(run: Results, committed: Results) -> list[dict]:
    """Each headline figure of ``run`` beside the committed one, with their ratio."""
    rows = []
    for h in HEADLINES:
        ours = base = None
        try:
            base = committed.get(h.spec)
            ours = run.get(h.in_run())
        except ResultsError:
            pass
        ratio = None
        if isinstance(ours, int | float) and isinstance(base, int | float) and base != 0:
            ratio = ours / base
        rows.append(
            {
                "label": h.label,
                "run": ours,
                "committed": base,
                "ratio": ratio,
                "fmt": h.fmt,
                "reduced": h.run_file is not None,
            }
        )
    return rows


def compare_text(rows: list[dict]) -> str:
    """The rows of :func:`compare` as a plain-text table."""
    out = [f"{'headline':56s} {'this run':>10s} {'committed':>10s} {'ratio':>7s}"]
    reduced = False
    for r in rows:
        fmt = r["fmt"] if r["fmt"] != "d" else ""
        ours = "missing" if r["run"] is None else format_value(r["run"], fmt)
        base = "missing" if r["committed"] is None else format_value(r["committed"], fmt)
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}"
        mark = " *" if r.get("reduced") else ""
        reduced = reduced or bool(mark)
        out.append(f"{r['label'][:56]:56s} {ours:>10s} {base:>10s} {ratio:>7s}{mark}")
    if reduced:
        out.append("* a step the main job runs at a reduced budget: not the committed setting")
    return "\n".join(out)


FRAGMENTS: dict[str, Callable[[Results], str]] = {
    "imitation_thesis": imitation_thesis,
    "imitation_speed": imitation_speed,
    "imitation_protocol": imitation_protocol,
    "lasa_scores": lasa_scores,
    "lasa_heldout": lasa_heldout,
    "lasa_conditional": lasa_conditional,
    "lasa_folds": lasa_folds,
    "lasa_selection": lasa_selection,
    "lasa_lpvds": lasa_lpvds,
    "lasa_runtime": lasa_runtime,
    "lasa_headline": lasa_headline,
    "adaptation_thesis": adaptation_thesis,
    "adaptation_protocol": adaptation_protocol,
    "adaptation_protocol_params": adaptation_protocol_params,
    "manifolds": manifolds_table,
    "manifolds_protocol": manifolds_protocol,
    "cdmp": cdmp_table,
    "env_rates": env_rates,
    "env_ceiling": env_ceiling,
    "rl": rl_table,
    "rl_v1": rl_table_v1,
    "rl_levels": rl_levels,
    "rl_steps80": rl_steps80,
    "rl_sbx": rl_sbx,
    "policy_search": policy_search_table,
    "lbfgs": lbfgs_line,
    "tuning_variants": tuning_variants,
    "bad_input": bad_input_table,
    "headline": headline_table,
}

# The tables a main-job run can fill (its reduced steps write other files than these).
RUN_SUMMARY = (
    ("Imitation, thesis setting", "benchmark_imitation", ("imitation_thesis", "imitation_speed")),
    ("Adaptation", "benchmark_adaptation", ("adaptation_thesis", "adaptation_protocol")),
    ("Manifolds", "benchmark_manifolds", ("manifolds",)),
    ("DMP vs CDMP", "figure_cdmp", ("cdmp",)),
    ("Environments", "benchmark_envs", ("env_rates", "env_ceiling")),
)


def run_summary(results: Results) -> str:
    """A markdown summary of the tables a results folder holds the files for."""
    parts = []
    for title, name, fragments in RUN_SUMMARY:
        if not results.has(name):
            parts.append(f"## {title}\n\n({name}.json missing)\n")
            continue
        parts.append(f"## {title}\n\n" + "\n".join(FRAGMENTS[f](results) for f in fragments))
    if results.has("benchmark_lasa_letters"):  # the main job's four letters
        parts.append("## LASA, four letters\n\n" + lasa_figures.markdown(
            results.load("benchmark_lasa_letters")))  # fmt: skip
    return "\n".join(parts)


def fill_readme(text: str, results: Results) -> str:
    """``text`` with every ``<!-- generated: NAME -->`` block regenerated."""

    def fill(match: re.Match) -> str:
        if match[2] not in FRAGMENTS:
            raise ResultsError(f"README block {match[2]!r} is not a generated table")
        return match[1] + FRAGMENTS[match[2]](results) + match[4]

    return BLOCK.sub(fill, text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=RESULTS, help="the results folder")
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--readme", action="store_true", help="rewrite README's generated blocks")
    action.add_argument("--check", action="store_true", help="exit 1 if README's blocks are stale")
    action.add_argument("--page", type=Path, help="print a docs page with its placeholders filled")
    action.add_argument("--summary", type=Path, help="write the folder's tables to this file")
    args = parser.parse_args(argv)
    if not args.results.is_dir():
        parser.error(f"--results: {args.results} is not a folder")
    results = Results(args.results)
    try:
        if args.page is not None:
            print(expand(args.page.read_text(), results))
            return 0
        if args.summary is not None:
            save_text(args.summary, run_summary(results))
            return 0
        current = README.read_text()
        fresh = fill_readme(current, results)
    except ResultsError as error:
        parser.error(str(error))
    if args.check:
        print("README.md is up to date" if fresh == current else "README.md is out of date")
        return 0 if fresh == current else 1
    if fresh != current:
        save_text(README, fresh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
