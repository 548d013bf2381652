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
    try:
        config = cdmp.Config(repeats=args.repeats)
    except ValueError as exc:
        parser.error(str(exc))
    result = cdmp.run(config)
    if args.out is not None:
        cdmp.plot(result, args.out)
    if args.json is not None:
        _bench.write_json(args.json, result)
    print(cdmp.report(result, args.repeats))
    if args.json is not None:
        print(f"wrote {args.json}")
    return _bench.json_part(result)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
