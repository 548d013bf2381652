"""The shared preamble of the training CLIs (``train_pi2.py``, ``train_sb3.py``) and the
value checks every spil CLI uses.

* :func:`run_parser` — the parser with the flags both training CLIs have: ``--env``,
  ``--env-kwargs``, ``--seed``, ``--out``, ``--resume`` / ``--fresh``, ``--json``,
  ``--no-progress``.
* :func:`int_at_least`, :func:`positive_float` — argparse types: a bad value is an argparse
  error naming the flag, never a traceback later.
* :func:`parse_kwargs_flag` — ``key=value,...`` of a flag, or an argparse error naming it;
  :func:`problem_from_flags` — the policy-search problem of ``--env`` / ``--env-kwargs``,
  checked by the env's own constructor.
* :func:`run_in` — the body of a run, with ``--out`` locked: a held, planted or corrupt
  directory and a refused resume end in a one-line message, not a traceback.

What the CLIs do with an output directory that already holds a run (one meaning for both):

* neither flag: refuse, naming the two flags (a second command never silently continues
  or overwrites the first one's results);
* ``--resume``: continue the run in ``--out`` if there is one (from files this run wrote
  and checksummed), otherwise start it;
* ``--fresh``: delete the run's files in ``--out`` (only those) and start over.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

RESUME_HELP = (
    "continue the run in --out from its checkpoint (only from files this run wrote: their "
    "sha256 is verified first); starts the run if --out holds none"
)
FRESH_HELP = "delete the run's files in --out (only those) and start over"


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer ``>= minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return value

    parse.__name__ = f"int >= {minimum}"
    return parse


def add_counts(
    parser: argparse.ArgumentParser,
    specs: tuple[tuple[str, int, str], ...],
    minimum: int = 1,
    show_default: bool = False,
) -> None:
    """Integer flags ``>= minimum``, one ``(flag, default, help)`` each; ``show_default``:
    end each help with its default (for a parser whose formatter does not add it)."""
    suffix = " (default: %(default)s)" if show_default else ""
    for flag, default, text in specs:
        parser.add_argument(flag, type=int_at_least(minimum), default=default, help=text + suffix)


def positive_float(text: str) -> float:
    """An argparse type: a finite number ``> 0``."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def run_parser(doc: str | None, default_env: str, env_help: str) -> argparse.ArgumentParser:
    """The parser of a training CLI with its shared flags (the script adds its own)."""
    doc = doc or "\n\n"
    p = argparse.ArgumentParser(
        description=doc.split("\n\n")[0],
        epilog=doc.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--env", default=default_env, help=f"{env_help} (default: %(default)s)")
    p.add_argument(
        "--env-kwargs", default="", help="env options as key=value,key=value (default: none)"
    )
    p.add_argument(
        "--seed", type=int_at_least(0), default=0, help="seed of the run (an integer >= 0)"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default: results/<script>/<env>_<algo>_seed<seed>)",
    )
    add_existing_flags(p)
    p.add_argument("--json", type=Path, default=None, help="also write the result JSON here")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def study_parser(doc: str | None, env_help: str) -> argparse.ArgumentParser:
    """The parser of a study CLI (defaults shown in ``--help``) with its ``--env`` flag,
    default the iCub sequencing task (the script adds its own flags)."""
    p = argparse.ArgumentParser(
        description=(doc or "").split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--env", default="spil/ICubSequencing-v0", help=env_help)
    return p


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


def parse_kwargs_flag(parser: argparse.ArgumentParser, flag: str, text: str) -> dict[str, Any]:
    """``key=value,...`` of ``flag`` (:func:`_bench.parse_kwargs`), or an argparse error."""
    import _bench

    try:
        return _bench.parse_kwargs(text)
    except ValueError as exc:
        parser.error(f"{flag}: {exc}")


def problem_from_flags(parser: argparse.ArgumentParser, env: str, env_kwargs: str):
    """The policy-search problem of ``--env`` / ``--env-kwargs``, checked by the env's own
    constructor (:func:`spil.policy_search.problems.make_problem`), or an argparse error."""
    from spil.policy_search._env_checks import EnvIdError
    from spil.policy_search.problems import make_problem

    kwargs = parse_kwargs_flag(parser, "--env-kwargs", env_kwargs)
    try:
        return make_problem(env, kwargs)
    except EnvIdError as exc:
        parser.error(f"--env: {exc}")
    except (TypeError, ValueError) as exc:
        parser.error(f"--env-kwargs {env_kwargs!r}: {exc}")


def run_in(out: Path, body: Callable[[], T]) -> T:
    """``body()`` with ``out`` locked; refusals become a one-line exit message.

    A directory another run (or thread) holds, a planted lock, a modified checkpoint, an
    ``--out`` holding a run and neither flag, or a checkpoint of another run end the CLI
    with the reason (exit status 1), never a traceback.
    """
    from spil.policy_search._files import CorruptStateError, DirectoryLock, RunDirectoryBusy

    try:
        with DirectoryLock(out):
            return body()
    except FileExistsError:
        raise SystemExit(refusal(out)) from None
    except (RunDirectoryBusy, CorruptStateError) as exc:
        raise SystemExit(f"error: {exc}") from None
