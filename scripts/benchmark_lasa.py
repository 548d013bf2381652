"""Every LASA shape under one protocol: ProMP, KMP, LPV-DS, SP-KL and SP-RKL.

The command line of :mod:`experiments.lasa` (the protocol is documented there)::

    python scripts/benchmark_lasa.py [--shapes NShape,Sshape] [--folds 7] [--json PATH]
        [--out DIR] [--repeats 3]

The report is printed; ``--json PATH`` writes only the JSON (none without it),
``DIR/benchmark_lasa.png`` (and ``DIR/figure_9_1_protocol.png`` when the run holds the four
letters of Table 9.1) only with ``--out``.
"""

from __future__ import annotations

import argparse
import sys

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import lasa


def __getattr__(name: str):
    """The experiment's names (grids, ``select``, ``N_REF``, ...) read through this module."""
    return getattr(lasa, name)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shapes", default="", help="comma-separated LASA shapes (default all)")
    parser.add_argument("--folds", type=int, default=7, help="held-out demonstrations (1-7)")
    parser.add_argument(
        "--json", default=None, help="write the results JSON here (none if omitted)"
    )
    parser.add_argument(
        "--out",
        default=None,
        help="directory of benchmark_lasa.png (and figure_9_1_protocol.png when the run has "
        "the letters of Table 9.1); no figure if omitted",
    )
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats (median)")
    args = parser.parse_args(argv)
    shapes = tuple(s for s in args.shapes.split(",") if s)
    config = {"shapes": shapes, "folds": args.folds, "repeats": args.repeats}
    return _bench.run_experiment(parser, lasa, config, args.json, args.out)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
