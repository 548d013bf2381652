"""EM speed of :class:`spil.imitation.gmm.GaussianMixture` against scikit-learn's, interleaved.

The command line of :mod:`experiments.gmm` (what is timed and counted is documented there)::

    python scripts/benchmark_gmm.py [--repeats 7] [--n-iter 50] [--sizes 2800 14000]
        [--no-fresh] [--json PATH]
"""

from __future__ import annotations

import argparse
import sys

import _bench  # (pins BLAS threads before numpy loads)
from experiments import gmm

DESCRIPTION = "EM speed of spil's GaussianMixture against scikit-learn's, interleaved."


def __getattr__(name: str):
    """The experiment's names (``allocating_em``, ``gmm_module``, ...) through this module."""
    return getattr(gmm, name)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=DESCRIPTION)
    parser.add_argument("--repeats", type=int, default=7, help="interleaved rounds (median)")
    parser.add_argument("--n-iter", type=int, default=50, help="EM iterations per fit")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2800, 14000], help="N")
    parser.add_argument(
        "--no-fresh", action="store_true", help="skip the fresh-interpreter page-fault count"
    )
    parser.add_argument("--json", default=None, help="write the results to this JSON file")
    args = parser.parse_args(argv)
    config = {
        "repeats": args.repeats,
        "n_iter": args.n_iter,
        "sizes": tuple(args.sizes),
        "fresh": not args.no_fresh,
    }
    return _bench.run_experiment(parser, gmm, config, args.json, None)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
