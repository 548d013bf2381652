"""The main job's steps (``scripts/reproduce.py``), in the order of the data flow:
imitation -> adaptation -> manifolds -> DMP/CDMP -> environments -> policy search.

One place for the list: ``reproduce.py`` runs it, ``--list`` prints it. Each step is a
script of ``scripts/`` exposing ``main(argv) -> dict`` and the command line it is given; its
JSON goes to ``--json`` and its figures to ``--out``, both under ``results/`` (a script
writes no JSON without ``--json``, so every step that has the option passes it).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Step:
    """One step: its ``name`` (for ``--only`` / ``--skip``), the ``script`` in ``scripts/``
    (without ``.py``) and the ``argv`` it runs with."""

    name: str
    script: str
    argv: tuple[str, ...] = ()

    @property
    def command(self) -> str:
        return " ".join([f"scripts/{self.script}.py", *self.argv])


STEPS: tuple[Step, ...] = (
    Step(
        "imitation",
        "benchmark_imitation",
        ("--json", "results/benchmark_imitation.json", "--out", "results"),
    ),
    # reduced to the four letters of Table 9.1 (about 2 minutes); all 30 shapes (about 10
    # minutes, the committed results/benchmark_lasa.json):
    # python scripts/benchmark_lasa.py --json results/benchmark_lasa.json --out results
    Step(
        "lasa",
        "benchmark_lasa",
        (
            "--shapes",
            "NShape,Sshape,WShape,PShape",
            "--json",
            "results/benchmark_lasa_letters.json",
            "--out",
            "results/lasa_letters",
        ),
    ),
    Step(
        "adaptation",
        "benchmark_adaptation",
        ("--json", "results/benchmark_adaptation.json", "--out", "results"),
    ),
    Step(
        "manifolds",
        "benchmark_manifolds",
        ("--json", "results/benchmark_manifolds.json", "--out", "results"),
    ),
    Step("cdmp", "figure_cdmp", ("--json", "results/figure_cdmp.json", "--out", "results")),
    Step("kuka", "figure_kuka", ("--json", "results/figure_kuka.json", "--out", "results")),
    Step("icub", "figure_icub", ("--json", "results/figure_icub.json", "--out", "results/icub")),
    Step("envs", "benchmark_envs", ("--json", "results/benchmark_envs.json")),
    # reduced budget in the main job; the full sweep (the committed results):
    # python scripts/compare_policy_search.py --json results/compare_policy_search.json \
    #     --out results
    Step(
        "policy_search",
        "compare_policy_search",
        ("--quick", "--json", "results/compare_policy_search_quick.json", "--out", "results"),
    ),
    # a smoke run in the main job (a few CPU minutes); the committed full run
    # (results/benchmark_rl.json): python scripts/benchmark_rl.py --json ... --out results
    Step(
        "rl",
        "benchmark_rl",
        (
            "--quick",
            "--json",
            "results/benchmark_rl_quick.json",
            "--out",
            "results/benchmark_rl_quick",
        ),
    ),
    Step("summary", "build_docs_tables", ("--summary", "results/summary.md")),
)
