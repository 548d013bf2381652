"""Thesis Figures 10.1, 10.2, 10.4, 10.5 and 10.7 analogues for the iCub sequencing task.

The command line of :mod:`experiments.icub` (the figures are documented there)::

    python scripts/figure_icub.py [--json PATH] [--out DIR] [--theta PATH]

``--json PATH`` writes only the summary JSON; the figures only with ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from experiments import icub


def __getattr__(name: str):
    """The experiment's names (``load_theta``, ...) read through this module."""
    return getattr(icub, name)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", type=Path, default=None, help="figure directory (no figures if omitted)"
    )
    parser.add_argument("--json", type=Path, default=None, help="write the summary JSON here")
    parser.add_argument(
        "--theta", type=Path, default=None, help="optional Theta (train_pi2's theta.npz, or .npy)"
    )
    args = parser.parse_args(argv)
    theta = None if args.theta is None else icub.load_theta(args.theta)  # fail before the work
    result = icub.run(icub.Config(theta=theta))
    figures = [] if args.out is None else icub.plot(result, args.out)
    summary = {**_bench.json_part(result), "figures": [str(p) for p in figures]}
    for key, value in summary.items():
        if key != "figures":
            print(f"{key}: {value}")
    if args.json is not None:
        _bench.write_json(args.json, summary)
    return summary


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
