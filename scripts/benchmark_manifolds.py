"""Thesis Figure 9.4 analogue: imitation and via-point adaptation on manifolds.

The command line of :mod:`experiments.manifolds` (the experiments are documented there)::

    python scripts/benchmark_manifolds.py [--json PATH] [--out DIR] [--quick] [--kappa K]

The report is printed; ``--json PATH`` writes only the JSON (none without it), the
figures only with ``--out``.
"""

from __future__ import annotations

import argparse
import sys

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import manifolds


def __getattr__(name: str):
    """The experiment's names (``select_kappa``, ``REG``, ...) read through this module."""
    return getattr(manifolds, name)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--json", default=None, help="write the results JSON here (none if omitted)"
    )
    parser.add_argument("--out", default=None, help="directory for the figures (none if omitted)")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="small run for tests (N = 200, 200 queries, 3 loop queries, kappa = KAPPA "
        "fixed instead of selected)",
    )
    parser.add_argument(
        "--kappa",
        type=float,
        default=None,
        help="kernel parameter (1/s^2) of the timed run (default KAPPA = 200); the figures "
        "use the kappa chosen by leave-one-demonstration-out (not in --quick)",
    )
    args = parser.parse_args(argv)
    config = {"quick": args.quick, "kappa": args.kappa}
    return _bench.run_experiment(parser, manifolds, config, args.json, args.out)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
