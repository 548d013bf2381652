"""Thesis Table 9.1 / Figure 9.1 analogue: imitation fidelity and speed on LASA letters.

The command line of :mod:`experiments.imitation` (what is measured, and how, is documented
there)::

    python scripts/benchmark_imitation.py [--shapes NShape,Sshape,WShape,PShape] [--json PATH]
        [--out DIR] [--repeats 5] [--no-scale]

The report is printed; ``--json PATH`` writes only the JSON (none without it),
``DIR/table_9_1.md`` and ``DIR/figure_9_1.png`` only with ``--out``.
"""

from __future__ import annotations

import argparse
import sys

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import imitation


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--shapes", default=",".join(imitation.DEFAULT_SHAPES), help="LASA shape names"
    )
    parser.add_argument(
        "--json", default=None, help="write the results JSON here (none if omitted)"
    )
    parser.add_argument(
        "--out",
        default=None,
        help="directory for table_9_1.md and figure_9_1.png (none if omitted)",
    )
    parser.add_argument("--repeats", type=int, default=5, help="timing repeats (median)")
    parser.add_argument("--no-scale", action="store_true", help="skip the N = 100,000 run")
    args = parser.parse_args(argv)
    shapes = tuple(s for s in args.shapes.split(",") if s)
    config = {"shapes": shapes, "repeats": args.repeats, "scale": not args.no_scale}
    return _bench.run_experiment(parser, imitation, config, args.json, args.out)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
