"""Every LASA shape, every method, scored on the demonstration it was not fitted on.

The command line of :mod:`experiments.lasa` (the protocol is documented there)::

    python scripts/benchmark_lasa.py [--shapes NShape,Sshape] [--folds 7] [--jobs 2]
        [--methods sp_kl,promp,...] [--json PATH] [--out DIR]

The report is printed; ``--json PATH`` writes only the JSON (none without it), the figures
(``DIR/benchmark_lasa_*.png``, and ``figure_9_1_protocol.png`` with ``table_9_1_protocol.md``
when the run holds the four letters of Table 9.1) only with ``--out``.
"""

from __future__ import annotations

import argparse
import sys

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import lasa


def __getattr__(name: str):
    """The experiment's names (``select_params``, ``SCORES``, ...) read through this module."""
    return getattr(lasa, name)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shapes", default="", help="comma-separated LASA shapes (default all)")
    parser.add_argument("--folds", type=int, default=7, help="held-out demonstrations (1-7)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (over shapes)")
    parser.add_argument(
        "--methods", default="", help=f"comma-separated subset of {','.join(lasa.METHODS)}"
    )
    parser.add_argument(
        "--json", default=None, help="write the results JSON here (none if omitted)"
    )
    parser.add_argument("--out", default=None, help="directory of the figures (none if omitted)")
    args = parser.parse_args(argv)
    config = {
        "shapes": tuple(s for s in args.shapes.split(",") if s),
        "folds": args.folds,
        "jobs": args.jobs,
    }
    methods = tuple(m for m in args.methods.split(",") if m)
    if methods:
        config["methods"] = methods
    return _bench.run_experiment(parser, lasa, config, args.json, args.out)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
