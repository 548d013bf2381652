"""What the training CLIs do with an output directory that already holds a run.

One meaning for both ``train_pi2.py`` and ``train_sb3.py``:

* neither flag: refuse, naming the two flags (a second command never silently continues
  or overwrites the first one's results);
* ``--resume``: continue the run in ``--out`` if there is one (from files this run wrote
  and checksummed), otherwise start it;
* ``--fresh``: delete the run's files in ``--out`` (only those) and start over.
"""

from __future__ import annotations

import argparse

RESUME_HELP = (
    "continue the run in --out from its checkpoint (only from files this run wrote: their "
    "sha256 is verified first); starts the run if --out holds none"
)
FRESH_HELP = "delete the run's files in --out (only those) and start over"


def add_existing_flags(parser: argparse.ArgumentParser) -> None:
    """``--resume`` / ``--fresh``, mutually exclusive."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--resume", action="store_true", help=RESUME_HELP)
    group.add_argument("--fresh", action="store_true", help=FRESH_HELP)


def existing_mode(args: argparse.Namespace) -> str:
    """``"resume"``, ``"restart"`` or ``"error"`` (neither flag)."""
    if args.resume:
        return "resume"
    if args.fresh:
        return "restart"
    return "error"


def refusal(out: object) -> str:
    """The message for an ``--out`` that holds a run and neither flag was given."""
    return (
        f"{out} holds a run already: pass --resume to continue it, --fresh to delete it and "
        "start over, or choose another --out"
    )
