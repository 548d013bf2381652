"""Start-up cost: a fresh Python process to a reset environment, against panda-gym's PandaReach.

The command line of :mod:`experiments.startup` (the cases are documented there)::

    python scripts/benchmark_startup.py [--repeats 5] [--cold-repeats 2] [--json PATH]
"""

from __future__ import annotations

import argparse
import sys

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import startup


def __getattr__(name: str):
    """The experiment's names (``run_case``, ``slowest_imports``, ...) through this module."""
    return getattr(startup, name)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="interleaved rounds (median)")
    parser.add_argument(
        "--cold-repeats", type=int, default=2, help="rounds with the cold numba cache case"
    )
    parser.add_argument("--json", default=None, help="write the results to this JSON file")
    args = parser.parse_args(argv)
    try:
        config = startup.Config(repeats=args.repeats, cold_repeats=args.cold_repeats)
    except ValueError as exc:
        parser.error(str(exc))
    result = startup.run(config)
    if args.json:
        _bench.write_json(args.json, result)
    print(startup.report(result))
    return result


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
