"""The main job's steps (``scripts/reproduce.py``), in the order of the data flow:
imitation -> adaptation -> manifolds -> DMP/CDMP -> environments -> policy search.

One place for the list: ``reproduce.py`` runs it, ``--list`` prints it. Each step is a
script of ``scripts/`` exposing ``main(argv) -> dict`` and the command line it is given; its
JSON goes to ``--json`` and its figures to ``--out``, both under the run's folder ``{out}``
(``runs/<date-time>/`` by default), never under ``results/`` (a script writes no JSON without
``--json``, so every step that has the option passes it). The steps reduced for the main job
write under other names than the committed full runs (``*_quick``, ``*_letters``), so a run
folder's smoke results are never mistaken for them (``scripts/refresh_results.py`` copies
only the names ``results/`` tracks).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

OUT = "{out}"  # the run's folder, filled in by reproduce.py


@dataclass(frozen=True)
class Step:
    """One step: its ``name`` (for ``--only`` / ``--skip``), the ``script`` in ``scripts/``
    (without ``.py``) and the ``argv`` it runs with (``{out}``: the run's folder)."""

    name: str
    script: str
    argv: tuple[str, ...] = ()

    @property
    def command(self) -> str:
        return " ".join([f"scripts/{self.script}.py", *self.argv])

    def argv_in(self, out: str | Path) -> list[str]:
        """The command line with ``{out}`` replaced by the run's folder."""
        return [arg.replace(OUT, str(out)) for arg in self.argv]


STEPS: tuple[Step, ...] = (
    Step(
        "imitation",
        "benchmark_imitation",
        ("--json", "{out}/benchmark_imitation.json", "--out", "{out}"),
    ),
    # reduced to the four letters of Table 9.1 (about 1.5 CPU minutes); all 30 shapes (about
    # 11 CPU minutes, the committed results/benchmark_lasa.json):
    # python scripts/benchmark_lasa.py --jobs 2 --json results/benchmark_lasa.json --out results
    Step(
        "lasa",
        "benchmark_lasa",
        (
            "--shapes",
            "NShape,Sshape,WShape,PShape",
            "--json",
            "{out}/benchmark_lasa_letters.json",
            "--out",
            "{out}/lasa_letters",
        ),
    ),
    Step(
        "adaptation",
        "benchmark_adaptation",
        ("--json", "{out}/benchmark_adaptation.json", "--out", "{out}"),
    ),
    Step(
        "manifolds",
        "benchmark_manifolds",
        ("--json", "{out}/benchmark_manifolds.json", "--out", "{out}"),
    ),
    Step("cdmp", "figure_cdmp", ("--json", "{out}/figure_cdmp.json", "--out", "{out}")),
    Step("kuka", "figure_kuka", ("--json", "{out}/figure_kuka.json", "--out", "{out}")),
    Step("icub", "figure_icub", ("--json", "{out}/figure_icub.json", "--out", "{out}/icub")),
    # the committed run: python scripts/benchmark_envs.py --json results/benchmark_envs.json
    #     --repeats 7
    Step("envs", "benchmark_envs", ("--json", "{out}/benchmark_envs.json")),
    # reduced budget in the main job; the full sweep (the committed results):
    # python scripts/compare_policy_search.py --json results/compare_policy_search.json \
    #     --out results
    Step(
        "policy_search",
        "compare_policy_search",
        (
            "--quick",
            "--json",
            "{out}/compare_policy_search_quick.json",
            "--out",
            "{out}",
            "--runs-dir",
            "{out}/policy_search_runs_quick",
        ),
    ),
    # a smoke run in the main job (one small cell per family, a few CPU minutes, its cell
    # files under {out}); the grid (results/benchmark_rl.json, results/rl_cells/):
    # python scripts/benchmark_rl.py --grid families --json results/benchmark_rl.json \
    #     --out results
    Step(
        "rl",
        "benchmark_rl",
        (
            "--quick",
            "--backend",
            "serial",
            "--json",
            "{out}/benchmark_rl_quick.json",
            "--out",
            "{out}/benchmark_rl_quick",
        ),
    ),
    # the run's tables, as the docs' benchmark pages show the committed ones
    Step("summary", "build_docs_tables", ("--results", "{out}", "--summary", "{out}/summary.md")),
)
