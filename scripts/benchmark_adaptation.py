"""Trajectory adaptation: thesis Figures 9.2, 9.3 and 12.1 analogues and online via-point timing.

The command line of :mod:`experiments.adaptation` (the cases and metrics are documented
there)::

    python scripts/benchmark_adaptation.py [--json PATH] [--out DIR] [--quick]

The report is printed; ``--json PATH`` writes only the JSON (none without it), the
figures only with ``--out``.
"""

from __future__ import annotations

import argparse
import sys

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import adaptation


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--json", default=None, help="write the results JSON here (none if omitted)"
    )
    parser.add_argument("--out", default=None, help="directory for the figures (none if omitted)")
    parser.add_argument("--quick", action="store_true", help="small references (for tests)")
    parser.add_argument(
        "--no-figures", action="store_true", help="no figures even with --out (kept for old calls)"
    )
    args = parser.parse_args(argv)
    result = adaptation.run(adaptation.Config(quick=args.quick))
    if args.out is not None and not args.no_figures:
        adaptation.plot(result, args.out)
    if args.json:
        _bench.write_json(args.json, result)
    print(adaptation.report(result))
    return _bench.json_part(result)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
