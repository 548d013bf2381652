"""Thesis Figure 11.3 analogue: DMPs versus constrained DMPs (CDMPs) at joint limits.

The command line of :mod:`experiments.cdmp` (the experiments are documented there)::

    python scripts/figure_cdmp.py [--json PATH] [--out DIR] [--repeats N]

``--json PATH`` writes only the JSON; the figures only with ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import cdmp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument(
        "--out", type=Path, default=None, help="figure directory (no figures if omitted)"
    )
    parser.add_argument("--repeats", type=int, default=300, help="timing repeats (median)")
    args = parser.parse_args(argv)
    config = {"repeats": args.repeats}
    report = lambda result: cdmp.report(result, args.repeats)  # noqa: E731
    out = _bench.run_experiment(parser, cdmp, config, args.json, args.out, report)
    if args.json is not None:
        print(f"wrote {args.json}")
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
