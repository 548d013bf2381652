"""A battery of bad inputs across spil.imitation's public API, with totals by outcome.

The command line of :mod:`experiments.battery` (the outcomes are documented there)::

    python scripts/bad_input_battery.py --json results/bad_input_battery.json
    python scripts/bad_input_battery.py --sample 100 --seed 0      # a random subset

Nothing is written except the ``--json`` report (files the probes need live in a temporary
directory that is removed).
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
from pathlib import Path

import _bench  # noqa: F401  (the scripts' bootstrap: BLAS threads, sys.path)
from experiments import battery

DESCRIPTION = "A battery of bad inputs across spil's public API, with totals by outcome."

# the keyword form ``run(sample=..., seed=..., timeout=..., exclude=...)`` of older callers
run = battery.run_battery


def __getattr__(name: str):
    """The experiment's names (``Case``, ``classify``, ...) read through this module."""
    return getattr(battery, name)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=DESCRIPTION)
    parser.add_argument("--json", type=Path, help="write the report here")
    parser.add_argument("--sample", type=int, help="run a seeded random subset of this size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds per case")
    parser.add_argument("--memory-gib", type=float, default=6.0, help="address-space limit")
    parser.add_argument("--verbose", action="store_true")
    args = parser.parse_args(argv)
    try:
        config = battery.Config(
            sample=args.sample, seed=args.seed, timeout=args.timeout, verbose=args.verbose
        )
    except ValueError as exc:
        parser.error(str(exc))
    if not (math.isfinite(args.memory_gib) and args.memory_gib > 0):
        parser.error(f"--memory-gib must be a positive, finite number, got {args.memory_gib!r}")
    limit = int(args.memory_gib * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    report = battery.run(config)
    print(battery.report(report), file=sys.stderr)
    if args.json:
        _bench.write_json(args.json, report)
    return report


if __name__ == "__main__":
    main()
