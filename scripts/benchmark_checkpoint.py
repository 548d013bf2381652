"""Share of the policy-search runner's wall time spent checkpointing, on the iCub task.

For each optimiser of the comparison (``pi2_best`` and ``cma``, registered settings) the
same run of ``--updates`` updates on ``J_KL`` of ``spil/ICubSequencing-v0`` is timed

with the runner's default schedule (``checkpoint_seconds=10``: the append-only log every
update, the state every 10 s and at the end) and with the state saved after every update
(``checkpoint_every=1``, the worst case). The runs resume from a checkpoint at ``--start``
updates, so the states saved are those of a long run (a CMA-ES state holds its whole told
history); the time spent in the log appends and state saves is metered inside the runner,
and ``io_share_* = checkpoint I/O seconds / wall seconds of the session`` (the one-off
restore at the start included in the wall time). As a cross-check against the peer without
checkpoints, ``end_to_end_overhead_default = t(default) / t(no checkpoint dir) - 1`` for
``--updates`` updates from scratch. Configurations alternate within each of ``--repeats``
rounds; figures are medians over the rounds. The target is ``io_share_default <= 0.02``.

Usage::

    python scripts/benchmark_checkpoint.py [--json PATH] [--updates N] [--start K]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
from _runs import int_at_least  # noqa: E402

import spil.policy_search.runner as runner  # noqa: E402
from spil.io import save_json  # noqa: E402
from spil.policy_search.problems import make_problem  # noqa: E402
from spil.policy_search.runner import run_policy_search  # noqa: E402
from spil.policy_search.sweep import make_optimizer  # noqa: E402

#: The black-box methods of the comparison (spil.policy_search.configs) it can time.
BLACK_BOX_METHODS = ("pi2_thesis", "pi2_best", "pi2_zero", "cma", "cma_zero", "cma_diag")
CONFIGS = {
    "default": {},
    "every_update": {"checkpoint_every": 1, "checkpoint_seconds": None},
}


class _Meter:
    """Time spent in the runner's checkpoint I/O: the log appends and the state saves."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._save, self._append = runner._save_checkpoint, runner._Log.append

    def __enter__(self) -> _Meter:
        meter = self

        def save(*a, **k):
            t0 = time.perf_counter()
            try:
                return meter._save(*a, **k)
            finally:
                meter.seconds += time.perf_counter() - t0

        def append(log, *a, **k):
            t0 = time.perf_counter()
            try:
                return meter._append(log, *a, **k)
            finally:
                meter.seconds += time.perf_counter() - t0

        runner._save_checkpoint = save
        setattr(runner._Log, "append", append)  # noqa: B010 (a method patched)
        return self

    def __exit__(self, *exc) -> None:
        runner._save_checkpoint = self._save
        setattr(runner._Log, "append", self._append)  # noqa: B010


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--json", type=Path, default=None, help="write the measured numbers (JSON) here")
    p.add_argument("--updates", type=int_at_least(1), default=40, help="timed updates per run")
    p.add_argument(
        "--start",
        type=int_at_least(0),
        default=400,
        help="updates already done when the timing starts (the state's size grows with it)",
    )
    p.add_argument("--repeats", type=int_at_least(1), default=5, help="rounds (median over them)")
    p.add_argument(
        "--methods", default="pi2_best,cma", help="comma-separated methods of the comparison"
    )
    return p


def _share(method, problem, rollout, start_dir: Path, work: Path, config, n_total) -> dict:
    """Resume the state in ``start_dir`` to ``n_total`` updates; the checkpoint I/O share."""
    opt = make_optimizer(method, problem, 0)
    shutil.copytree(start_dir, work)
    with _Meter() as meter:
        t0 = time.perf_counter()
        result = run_policy_search(
            opt, rollout, n_total, checkpoint_dir=work, progress=False, **config
        )
        wall = time.perf_counter() - t0
    # The session's own wall time, from the first update after the resume to the end.
    loop = float(result.wall_s[-1] - result.wall_s[result.resumed_from])
    return {"io_s": meter.seconds, "wall_s": wall, "loop_s": loop}


def _end_to_end(method, problem, rollout, work: Path | None, n_updates) -> float:
    opt = make_optimizer(method, problem, 0)
    t0 = time.perf_counter()
    run_policy_search(opt, rollout, n_updates, checkpoint_dir=work, progress=False)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(BLACK_BOX_METHODS))
    if unknown or not methods:
        parser.error(f"--methods: {unknown or 'none'} not among {BLACK_BOX_METHODS}")
    problem = make_problem("spil/ICubSequencing-v0")
    rollout = problem.make_rollout()
    out = {"task": problem.name, "updates": args.updates, "start": args.start, "methods": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for method in methods:
            start_dir = tmp / f"{method}_start"
            run_policy_search(
                make_optimizer(method, problem, 0),
                rollout,
                args.start,
                checkpoint_dir=start_dir,
                progress=False,
            )
            shares = {name: [] for name in CONFIGS}
            scratch = {"none": [], "default": []}
            for r in range(args.repeats):
                for name, config in CONFIGS.items():
                    work = tmp / f"{method}_{name}_{r}"
                    got = _share(
                        method, problem, rollout, start_dir, work, config, args.start + args.updates
                    )
                    shares[name].append(got["io_s"] / got["wall_s"])
                    shutil.rmtree(work, ignore_errors=True)
                work = tmp / f"{method}_scratch_{r}"
                scratch["none"].append(_end_to_end(method, problem, rollout, None, args.updates))
                scratch["default"].append(_end_to_end(method, problem, rollout, work, args.updates))
                shutil.rmtree(work, ignore_errors=True)
            med = {name: statistics.median(v) for name, v in scratch.items()}
            out["methods"][method] = {
                "io_share_default": statistics.median(shares["default"]),
                "io_share_every_update": statistics.median(shares["every_update"]),
                "end_to_end_overhead_default": med["default"] / med["none"] - 1.0,
                "seconds_per_update": med["none"] / args.updates,
            }
    out["machine"] = _bench.machine_notes()
    if args.json is not None:
        save_json(args.json, out)
    return out


if __name__ == "__main__":
    res = main()
    for m, v in res["methods"].items():
        print(
            f"{m}: {v['seconds_per_update'] * 1e3:.1f} ms per update; checkpoint I/O "
            f"{v['io_share_default']:.2%} of the wall time (default schedule), "
            f"{v['io_share_every_update']:.2%} (every update); end to end from scratch "
            f"{v['end_to_end_overhead_default']:+.2%}"
        )
