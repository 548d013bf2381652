"""Thesis Figures 9.6-9.10 analogue: writing and polishing with the KUKA iiwa in pybullet.

The command line of :mod:`experiments.kuka` (cases, figures and metrics are documented
there)::

    python scripts/figure_kuka.py [--json PATH] [--out DIR]

``--json PATH`` writes only the summary JSON; the figures and frames only with ``--out``.
"""

from __future__ import annotations

import argparse
import sys

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import kuka


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=None, help="directory for the figures (none if omitted)")
    parser.add_argument("--json", default=None, help="write the summary JSON here")
    parser.add_argument(
        "--no-figures", action="store_true", help="no figures even with --out (kept for old calls)"
    )
    args = parser.parse_args(argv)
    result = kuka.run(kuka.Config())
    if args.out is not None and not args.no_figures:
        kuka.plot(result, args.out)
    if args.json is not None:
        _bench.write_json(args.json, result)
    return _bench.json_part(result)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
