"""The loop that drives an ask/tell optimiser with a pure rollout function, resumably.

The rollout protocol is ``rollout(theta (n,), seed: int) -> float`` (a cost, lower is
better; NaN for a failed rollout). It must be pure — the same ``(theta, seed)`` always gives
the same cost and nothing is shared between calls — which is what lets rollouts run in
parallel (``map_fn=executor.map``) and makes resumed runs bit-identical.

Per update the loop

1. asks the optimiser for ``L`` samples and evaluates them (the rollout budget),
2. tells it the costs,
3. evaluates the noise-free mean once more (logged apart: it does **not** count towards
   the budget),
4. appends costs, mean cost, ESS of the weights, ``trace(Sigma)`` and the mean to the log,
5. checkpoints atomically every ``checkpoint_every`` updates or ``checkpoint_seconds``
   seconds, and after the last update.

Checkpoint layout in ``checkpoint_dir`` (format ``spil.policy_search/2``):

* ``log.jsonl`` — append-only learning curve, one JSON line per point (strict JSON;
  non-finite floats as text). Appending costs microseconds, so the curve of a running
  job is always current (:func:`read_log`), while the checkpoint itself is written
  only on the schedule above: its cost stays a negligible share of the wall time.
* ``state_<iteration>.npz`` — the optimiser's arrays (no pickle).
* ``checkpoint.json`` — written *after* both, atomically: the RNG state and config, the
  name of the state file, the length of the log at that update, the sha256 of the state
  file and of that log prefix, and a sha256 of the pointer itself. A resume verifies all
  three (a modified mean or CMA-ES history is refused, not resumed), truncates the log to
  the recorded length and replays from there, so a run killed at any instant resumes to
  exactly the result of an uninterrupted run.
* ``.lock`` — held (``flock``) while a run uses the directory; a second run fails at once.

Leftovers of a killed run (temporary files of atomic writes, state files the pointer does
not name) are removed by the next run, under the lock. File names read from the pointer
must name plain files inside the directory.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import check_int, check_positive
from spil.io import load_json, load_npz, save_json, save_npz
from spil.policy_search._files import (
    CorruptStateError,
    DirectoryLock,
    confined_file,
    remove_orphans,
    sha256_file,
    sha256_json,
)
from spil.policy_search.protocol import AskTellOptimizer, check_optimizer

__all__ = [
    "SearchResult",
    "run_policy_search",
    "read_log",
    "checkpoint_format",
    "migrate_checkpoint",
    "rollout_seed",
    "probe_theta",
    "CHECKPOINT_FORMAT",
    "LOG_FORMAT",
]

CHECKPOINT_FORMAT = "spil.policy_search/2"
LOG_FORMAT = "spil.policy_search.log/1"
_JSON_NAME = "checkpoint.json"
_LOG_NAME = "log.jsonl"


def probe_theta(theta0: ArrayLike) -> np.ndarray:
    """A fixed perturbation of ``theta0`` whose cost fingerprints the problem.

    The cost at ``theta0`` alone cannot tell e.g. a changed action scale (``Theta = 0``
    gives zero actions at any scale); the cost at this probe can.
    """
    theta0 = np.asarray(theta0, dtype=np.float64)
    return theta0 + 0.05 * np.random.default_rng(20_26).standard_normal(theta0.shape)


def rollout_seed(run_seed: int, update: int, index: int) -> int:
    """Seed of rollout ``index`` of update ``update`` (``index = -1``: the noise-free mean).

    Derived with ``numpy.random.SeedSequence`` so seeds of different runs and rollouts are
    independent streams. The mean is always evaluated with the same seed (common random
    numbers), so its learning curve is not blurred by environment noise.
    """
    if index < 0:
        key = (2**31 - 1,)
    else:
        key = (int(update), int(index))
    seq = np.random.SeedSequence(entropy=int(run_seed), spawn_key=key)
    return int(seq.generate_state(1, dtype=np.uint32)[0])


@dataclass
class SearchResult:
    """Outcome of :func:`run_policy_search`.

    Attributes
    ----------
    mean : ndarray (n,)
        Final noise-free parameters.
    rollouts : ndarray (K+1,)
        Rollouts used before each logged point (0, L, 2L, ...).
    mean_cost : ndarray (K+1,)
        Cost of the noise-free mean at each point (the learning curve).
    costs : ndarray (K, L)
        Rollout costs of each update.
    sample_mean_cost : ndarray (K,)
        Mean of the finite rollout costs of each update.
    ess : ndarray (K,)
        Effective sample size of each update's weights.
    trace : ndarray (K+1,)
        ``trace(Sigma)`` at each point.
    wall_s : ndarray (K+1,)
        Cumulative wall-clock seconds at each point (summed over resumed sessions).
    means : ndarray (K+1, n)
        The noise-free parameters at each point.
    optimizer : object
        The optimiser in its final state.
    """

    mean: np.ndarray
    rollouts: np.ndarray
    mean_cost: np.ndarray
    costs: np.ndarray
    sample_mean_cost: np.ndarray
    ess: np.ndarray
    trace: np.ndarray
    wall_s: np.ndarray
    means: np.ndarray
    optimizer: object = field(repr=False, default=None)
    resumed_from: int = 0
    probe_cost: float | None = None

    def as_dict(self) -> dict:
        """JSON-safe summary (lists), e.g. for a result file."""
        return {
            "rollouts": self.rollouts.tolist(),
            "mean_cost": self.mean_cost.tolist(),
            "sample_mean_cost": self.sample_mean_cost.tolist(),
            "ess": self.ess.tolist(),
            "trace": self.trace.tolist(),
            "wall_s": self.wall_s.tolist(),
            "final_cost": float(self.mean_cost[-1]),
            "resumed_from": self.resumed_from,
            "probe_cost": self.probe_cost,
        }


def _encode(value: float) -> float | str:
    """A float for strict JSON: finite values as numbers (repr: exact round trip), else text."""
    value = float(value)
    return value if math.isfinite(value) else str(value)


def _decode(value: float | str | None) -> float:
    return float("nan") if value is None else float(value)


class _Log:
    """The learning curve, mirrored to an append-only ``log.jsonl`` (one line per point).

    Line 0 is a header (format, ``L``, ``n``); line ``k + 1`` is point ``k``: rollouts used,
    cost of the mean, the ``L`` rollout costs (none at point 0), ESS, ``trace(Sigma)``, wall
    time and the mean itself. Appending a line is cheap (no fsync); the checkpoint fsyncs the
    log and records its length and sha256, so a resume truncates whatever a killed run wrote
    after its last checkpoint (those updates are redone bit-identically).
    """

    def __init__(self, n_samples: int, n_params: int) -> None:
        self.rollouts: list[int] = []
        self.mean_cost: list[float] = []
        self.costs: list[np.ndarray] = []
        self.ess: list[float] = []
        self.trace: list[float] = []
        self.wall: list[float] = []
        self.means: list[np.ndarray] = []
        self.probe_cost: float | None = None
        self.n_samples = n_samples
        self.n_params = n_params
        self._fh = None

    # --- the file ---------------------------------------------------------------------------
    def open(self, path: Path, size: int | None) -> None:
        """Append to ``path``, first truncated to ``size`` bytes (``None``: a new log)."""
        if size is None:
            self._fh = open(path, "wb")
            header = {"format": LOG_FORMAT, "n_samples": self.n_samples, "n_params": self.n_params}
            self._fh.write((json.dumps(header) + "\n").encode())
        else:
            self._fh = open(path, "r+b")
            self._fh.truncate(size)
            self._fh.seek(size)
        self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def sync(self) -> int:
        """Flush and fsync the file; its size in bytes."""
        assert self._fh is not None, "the log has no open file"
        self._fh.flush()
        os.fsync(self._fh.fileno())
        return self._fh.tell()

    def append(
        self,
        rollouts: int,
        mean_cost: float,
        costs: np.ndarray | None,
        ess: float,
        trace: float,
        wall: float,
        mean: np.ndarray,
    ) -> None:
        self.rollouts.append(int(rollouts))
        self.mean_cost.append(float(mean_cost))
        if costs is not None:
            self.costs.append(np.asarray(costs, dtype=np.float64).copy())
            self.ess.append(float(ess))
        self.trace.append(float(trace))
        self.wall.append(float(wall))
        self.means.append(np.asarray(mean, dtype=np.float64).copy())
        if self._fh is not None:
            record = {
                "rollouts": int(rollouts),
                "mean_cost": _encode(mean_cost),
                "costs": [] if costs is None else [_encode(c) for c in costs],
                "ess": _encode(ess),
                "trace": _encode(trace),
                "wall_s": float(wall),
                "mean": [_encode(m) for m in mean],
            }
            if len(self.rollouts) == 1:
                record["probe_cost"] = None if self.probe_cost is None else _encode(self.probe_cost)
            self._fh.write((json.dumps(record, allow_nan=False) + "\n").encode())
            self._fh.flush()

    @classmethod
    def read(cls, path: Path, n_bytes: int | None = None) -> _Log:
        """Parse a log (its first ``n_bytes`` bytes; a torn last line is ignored)."""
        with open(path, "rb") as fh:
            data = fh.read() if n_bytes is None else fh.read(n_bytes)
        lines = data.split(b"\n")
        if data and not data.endswith(b"\n"):
            lines = lines[:-1]  # torn by a kill in mid-write
        lines = [line for line in lines if line]
        if not lines:
            raise CorruptStateError(f"{path} has no header")
        header = json.loads(lines[0])
        if header.get("format") != LOG_FORMAT:
            raise CorruptStateError(f"{path} is not a {LOG_FORMAT} log")
        log = cls(int(header["n_samples"]), int(header["n_params"]))
        for i, line in enumerate(lines[1:]):
            rec = json.loads(line)
            if i == 0:
                probe = rec.get("probe_cost")
                log.probe_cost = None if probe is None else _decode(probe)
            log.append(
                rec["rollouts"],
                _decode(rec["mean_cost"]),
                None if i == 0 else np.array([_decode(c) for c in rec["costs"]]),
                _decode(rec["ess"]),
                _decode(rec["trace"]),
                rec["wall_s"],
                np.array([_decode(m) for m in rec["mean"]]),
            )
        return log

    def arrays(self) -> dict[str, np.ndarray]:
        costs = np.stack(self.costs) if self.costs else np.zeros((0, self.n_samples))
        means = np.stack(self.means) if self.means else np.zeros((0, self.n_params))
        return {
            "rollouts": np.asarray(self.rollouts, dtype=np.int64),
            "mean_cost": np.asarray(self.mean_cost, dtype=np.float64),
            "costs": costs,
            "ess": np.asarray(self.ess, dtype=np.float64),
            "trace": np.asarray(self.trace, dtype=np.float64),
            "wall": np.asarray(self.wall, dtype=np.float64),
            "means": means,
        }


def _sample_mean(costs: np.ndarray) -> float:
    finite = costs[np.isfinite(costs)]
    return float(finite.mean()) if finite.size else float("nan")


def read_log(checkpoint_dir: str | Path) -> dict[str, np.ndarray] | None:
    """The learning curve logged in ``checkpoint_dir`` so far (``None`` if there is none).

    For progress reports of a running or interrupted run: every complete line of
    ``log.jsonl`` is read (without the lock, and including updates after the last
    checkpoint, which a resume would redo identically). Keys: ``rollouts``, ``mean_cost``,
    ``costs``, ``ess``, ``trace``, ``wall``, ``means`` and ``probe_cost``.
    """
    path = Path(checkpoint_dir) / _LOG_NAME
    if not path.exists():
        return None
    log = _Log.read(path)
    out: dict = log.arrays()
    out["probe_cost"] = log.probe_cost
    return out


def _pointer_body(pointer: dict) -> dict:
    return {k: v for k, v in pointer.items() if k != "checksum"}


def _save_checkpoint(directory: Path, optimizer: AskTellOptimizer, seed: int, log: _Log) -> None:
    opt_arrays, opt_meta = optimizer.get_state()
    _commit(directory, opt_arrays, opt_meta, optimizer.config(), seed, log.sync(), log.probe_cost)


def _commit(
    directory: Path,
    opt_arrays: dict,
    opt_meta: dict,
    config: dict,
    seed: int,
    log_bytes: int,
    probe_cost: float | None,
) -> None:
    """Write the state file, then the pointer naming it (with checksums), then drop the old."""
    iteration = int(opt_meta["iteration"])
    npz_name = f"state_{iteration:06d}.npz"
    save_npz(directory / npz_name, **opt_arrays)
    previous = _read_pointer(directory)
    pointer = {
        "format": CHECKPOINT_FORMAT,
        "config": config,
        "seed": int(seed),
        "iteration": iteration,
        "arrays_file": npz_name,
        "arrays_sha256": sha256_file(directory / npz_name),
        "log_file": _LOG_NAME,
        "log_bytes": int(log_bytes),
        "log_sha256": sha256_file(directory / _LOG_NAME, log_bytes),
        "optimizer_meta": opt_meta,
        "probe_cost": probe_cost,
    }
    pointer["checksum"] = sha256_json(pointer)
    save_json(directory / _JSON_NAME, pointer)
    # Only once the new pointer is in place is the old state file garbage.
    if previous is not None and previous.get("arrays_file") != npz_name:
        try:
            old = confined_file(directory, previous.get("arrays_file"), "arrays_file")
        except ValueError:
            return
        if old.exists():
            old.unlink()


#: The checkpoint format before the append-only log (the log lived in the state ``.npz``).
_FORMAT_1 = "spil.policy_search/1"


def checkpoint_format(checkpoint_dir: str | Path) -> str | None:
    """The ``format`` of ``checkpoint_dir``'s ``checkpoint.json`` (``None`` if it has none)."""
    pointer = _read_pointer(Path(checkpoint_dir))
    return None if pointer is None else pointer.get("format")


def migrate_checkpoint(checkpoint_dir: str | Path) -> bool:
    """Rewrite a ``spil.policy_search/1`` checkpoint in the current format, in place.

    Format 1 kept the whole log inside the state ``.npz`` and recorded no checksum; the
    migration moves the log to ``log.jsonl`` (exact float round trip), keeps the optimiser's
    arrays and RNG state untouched, and writes a checksummed pointer, so the run resumes
    bit-identically with the current runner. Format 1 has no checksum to verify: migrate
    only checkpoints you trust (e.g. your own runs).

    Returns
    -------
    bool
        ``True`` if a format-1 checkpoint was migrated, ``False`` if there was nothing to do
        (no checkpoint, or already the current format).
    """
    directory = Path(checkpoint_dir)
    with DirectoryLock(directory):
        pointer = _read_pointer(directory)
        if pointer is None or pointer.get("format") == CHECKPOINT_FORMAT:
            return False
        if pointer.get("format") != _FORMAT_1:
            raise ValueError(f"{directory}: unknown checkpoint format {pointer.get('format')!r}")
        arrays = load_npz(confined_file(directory, pointer["arrays_file"], "arrays_file"))
        opt_arrays = {k[5:]: v for k, v in arrays.items() if k.startswith("opt__")}
        costs = arrays["log__costs"]
        log = _Log(int(costs.shape[1]), int(arrays["log__means"].shape[1]))
        log.probe_cost = pointer.get("probe_cost")
        log.open(directory / _LOG_NAME, None)
        try:
            for k in range(len(arrays["log__rollouts"])):
                log.append(
                    arrays["log__rollouts"][k],
                    arrays["log__mean_cost"][k],
                    None if k == 0 else costs[k - 1],
                    float("nan") if k == 0 else arrays["log__ess"][k - 1],
                    arrays["log__trace"][k],
                    arrays["log__wall"][k],
                    arrays["log__means"][k],
                )
            log_bytes = log.sync()
        finally:
            log.close()
        _commit(
            directory,
            opt_arrays,
            pointer["optimizer_meta"],
            pointer["config"],
            pointer["seed"],
            log_bytes,
            pointer.get("probe_cost"),
        )
        return True


def _read_pointer(directory: Path) -> dict | None:
    path = directory / _JSON_NAME
    return load_json(path) if path.exists() else None


def _restore(directory: Path, optimizer: AskTellOptimizer, seed: int) -> _Log | None:
    """The verified log of ``directory``'s checkpoint (optimizer restored), or ``None``."""
    pointer = _read_pointer(directory)
    if pointer is None:
        # Nothing committed: leftovers of a run killed before its first checkpoint.
        for leftover in (directory / _LOG_NAME,):
            if leftover.exists():
                leftover.unlink()
        remove_orphans(directory, state_glob="state_*.npz")
        return None
    if pointer.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"{directory}: not a {CHECKPOINT_FORMAT} checkpoint (format "
            f"{pointer.get('format')!r}); spil.policy_search.runner.migrate_checkpoint "
            "converts a format-1 checkpoint, or move the directory aside to start over"
        )
    if pointer.get("checksum") != sha256_json(_pointer_body(pointer)):
        raise CorruptStateError(
            f"{directory / _JSON_NAME} does not match its checksum: the checkpoint was "
            "modified or corrupted; refusing to resume from it"
        )
    expected = json.loads(json.dumps(optimizer.config()))
    if pointer["config"] != expected or int(pointer["seed"]) != int(seed):
        raise ValueError(
            f"{directory} holds a checkpoint of a different run "
            f"(config/seed {pointer['config']}, {pointer['seed']} vs {expected}, {seed}); "
            "use another checkpoint_dir"
        )
    arrays_path = confined_file(directory, pointer["arrays_file"], "arrays_file")
    log_path = confined_file(directory, pointer["log_file"], "log_file")
    for path, recorded, n_bytes in (
        (arrays_path, pointer["arrays_sha256"], None),
        (log_path, pointer["log_sha256"], int(pointer["log_bytes"])),
    ):
        if not path.exists() or sha256_file(path, n_bytes) != recorded:
            raise CorruptStateError(
                f"{path} does not match the sha256 recorded in {directory / _JSON_NAME}: the "
                "state was modified or corrupted; refusing to resume from it"
            )
    remove_orphans(directory, keep={arrays_path.name}, state_glob="state_*.npz")
    optimizer.set_state(load_npz(arrays_path), pointer["optimizer_meta"])
    log = _Log.read(log_path, int(pointer["log_bytes"]))
    if len(log.rollouts) != optimizer.iteration_ + 1:
        raise CorruptStateError(f"{log_path} does not hold the checkpoint's updates")
    log.open(log_path, int(pointer["log_bytes"]))
    return log


def _evaluate(rollout, thetas: np.ndarray, seeds: list[int], map_fn) -> np.ndarray:
    out = list(map_fn(rollout, list(thetas), seeds))
    costs = np.asarray(out, dtype=np.float64)
    if costs.shape != (len(seeds),):
        raise ValueError(f"rollout must return one scalar cost per call, got shape {costs.shape}")
    return costs


def _check_schedule(checkpoint_every: int | None, checkpoint_seconds: float | None) -> None:
    if checkpoint_every is not None:
        check_int(checkpoint_every, "checkpoint_every", 1)
    if checkpoint_seconds is not None:
        check_positive(checkpoint_seconds, "checkpoint_seconds", allow_zero=True)


@dataclass
class _RunContext:
    """Everything one call of :func:`run_policy_search` works with, set up once.

    The settings (validated by :func:`run_policy_search`) and the state of the session: the
    log, the fixed seed of the mean's evaluations, the session's clock and the iteration of
    the last committed checkpoint.
    """

    optimizer: AskTellOptimizer
    rollout: Callable[[np.ndarray, int], float]
    n_updates: int
    seed: int
    directory: Path | None = None
    checkpoint_every: int | None = None
    checkpoint_seconds: float | None = None
    map_fn: Callable[..., Iterable] = map
    progress: bool = True
    desc: str | None = None
    on_update: Callable[[int, int, float], None] | None = None
    on_checkpoint: Callable[[Path], None] | None = None
    log: _Log | None = None
    eval_seed: int = 0
    t0: float = 0.0
    wall_offset: float = 0.0
    saved_at: int | None = None
    resumed_from: int = 0

    def evaluate(self, thetas: np.ndarray, seeds: list[int]) -> np.ndarray:
        """Costs ``(len(seeds),)`` of the rows of ``thetas``."""
        return _evaluate(self.rollout, thetas, seeds, self.map_fn)

    def evaluate_one(self, theta: np.ndarray) -> float:
        """Cost of one parameter vector at the mean's seed."""
        return float(self.evaluate(np.asarray(theta)[None], [self.eval_seed])[0])

    def elapsed(self) -> float:
        """Wall seconds of the run so far, summed over resumed sessions."""
        return self.wall_offset + time.perf_counter() - self.t0

    def save(self) -> None:
        """Commit a checkpoint (the directory must be set) and call the hook."""
        assert self.directory is not None and self.log is not None
        _save_checkpoint(self.directory, self.optimizer, self.seed, self.log)
        self.saved_at = self.optimizer.iteration_
        if self.on_checkpoint is not None:
            self.on_checkpoint(self.directory)


def run_policy_search(
    optimizer: AskTellOptimizer,
    rollout: Callable[[np.ndarray, int], float],
    n_updates: int,
    *,
    seed: int = 0,
    checkpoint_dir: str | Path | None = None,
    checkpoint_every: int | None = None,
    checkpoint_seconds: float | None = 10.0,
    map_fn: Callable[..., Iterable] | None = None,
    progress: bool = True,
    desc: str | None = None,
    on_update: Callable[[int, int, float], None] | None = None,
    on_checkpoint: Callable[[Path], None] | None = None,
) -> SearchResult:
    """Run ``n_updates`` ask/tell updates of ``optimizer`` on ``rollout``; resume if possible.

    Parameters
    ----------
    optimizer : AskTellOptimizer
        :class:`PI2`, :class:`CMAES` or anything implementing
        :class:`spil.policy_search.protocol.AskTellOptimizer` (TypeError otherwise).
    rollout : callable ``(theta (n,), seed) -> cost``
        Pure cost of one episode.
    n_updates : int
        Total number of updates of the run (a resumed run continues up to it). The rollout
        budget is ``n_updates * L``.
    seed : int
        Seeds the rollouts (:func:`rollout_seed`), an int >= 0; the optimiser has its own.
    checkpoint_dir : path, optional
        Where to log and checkpoint (module notes). A checkpoint of the same run (same
        optimiser config and seed) is resumed after its sha256 checksums are verified
        (:class:`~spil.policy_search._files.CorruptStateError` otherwise) and the rollout
        is checked to give the logged costs at the initial parameters and at their probe
        (ValueError otherwise: the problem changed). The directory is locked for the run
        (:class:`~spil.policy_search._files.RunDirectoryBusy` while another process or
        thread holds it) and a killed run's leftovers are removed.
    checkpoint_every, checkpoint_seconds : int, float or None
        Checkpoint after every ``checkpoint_every`` updates, or once ``checkpoint_seconds``
        have passed since the last checkpoint, whichever comes first (``None`` disables a
        criterion). The last update is always checkpointed (a fresh run of 0 updates writes
        its initial state); a kill loses at most the updates since the last checkpoint and
        the resumed result is bit-identical either way. The default (10 s) keeps the I/O at
        about 1 % of the wall time on the iCub task (``scripts/benchmark_checkpoint.py``).
    map_fn : callable, optional
        ``map``-like ``map_fn(rollout, thetas, seeds)``, e.g. ``executor.map`` to run the
        ``L`` rollouts of an update in parallel. Default: built-in ``map``.
    progress : bool
        Show a tqdm bar (``desc`` its label).
    on_update : callable, optional
        ``on_update(iteration, rollouts, mean_cost)`` after every update (e.g. to report to
        Ray Tune); it may raise to stop the run, resumable from its last checkpoint.
    on_checkpoint : callable, optional
        ``on_checkpoint(checkpoint_dir)`` after every committed checkpoint.

    Returns
    -------
    SearchResult
    """
    ctx = _RunContext(
        optimizer=check_optimizer(optimizer),
        rollout=rollout,
        n_updates=check_int(n_updates, "n_updates", 0),
        seed=check_int(seed, "seed", 0),
        directory=None if checkpoint_dir is None else Path(checkpoint_dir),
        checkpoint_every=checkpoint_every,
        checkpoint_seconds=checkpoint_seconds,
        map_fn=map if map_fn is None else map_fn,
        progress=bool(progress),
        desc=desc,
        on_update=on_update,
        on_checkpoint=on_checkpoint,
    )
    if not callable(rollout):
        raise TypeError("rollout must be callable as rollout(theta, seed) -> cost")
    _check_schedule(checkpoint_every, checkpoint_seconds)
    if ctx.directory is None:
        return _run(ctx)
    with DirectoryLock(ctx.directory):
        return _run(ctx)


def _run(ctx: _RunContext) -> SearchResult:
    """Start or resume the log, run the updates, and collect the result."""
    optimizer = ctx.optimizer
    if ctx.directory is not None:
        ctx.log = _restore(ctx.directory, optimizer, ctx.seed)
    ctx.eval_seed = rollout_seed(ctx.seed, 0, -1)
    ctx.t0 = time.perf_counter()
    try:
        if ctx.log is None:
            _start_log(ctx)
        else:
            _check_resume(ctx)
        _loop(ctx)
    finally:
        if ctx.log is not None:
            ctx.log.close()
    assert ctx.log is not None
    arrays = ctx.log.arrays()
    costs = arrays["costs"]
    return SearchResult(
        mean=optimizer.mean_.copy(),
        rollouts=arrays["rollouts"],
        mean_cost=arrays["mean_cost"],
        costs=costs,
        sample_mean_cost=np.array([_sample_mean(c) for c in costs]),
        ess=arrays["ess"],
        trace=arrays["trace"],
        wall_s=arrays["wall"],
        means=arrays["means"],
        optimizer=optimizer,
        resumed_from=ctx.resumed_from,
        probe_cost=ctx.log.probe_cost,
    )


def _start_log(ctx: _RunContext) -> None:
    """A fresh run: point 0 of the curve (the mean's cost) and the probe's cost."""
    optimizer = ctx.optimizer
    log = ctx.log = _Log(int(optimizer.n_samples), optimizer.n_params)
    mean_cost = ctx.evaluate_one(optimizer.mean_)
    log.probe_cost = ctx.evaluate_one(probe_theta(optimizer.mean_))
    if ctx.directory is not None:
        log.open(ctx.directory / _LOG_NAME, None)
    log.append(
        0,
        mean_cost,
        None,
        float("nan"),
        optimizer.exploration_trace_,
        time.perf_counter() - ctx.t0,
        optimizer.mean_,
    )
    ctx.saved_at = None  # nothing committed yet


def _check_resume(ctx: _RunContext) -> None:
    """A resumed run must optimise the same cost: re-evaluate the logged initial point and
    probe. (Relative 1e-9, not bit equality: a refactoring of the cost that changes it in
    the last digits must not block a resume; a changed problem changes it far more.)"""
    log = ctx.log
    assert log is not None
    ctx.saved_at = ctx.resumed_from = ctx.optimizer.iteration_
    points = [(log.means[0], log.mean_cost[0])]
    if log.probe_cost is not None:
        points.append((probe_theta(log.means[0]), log.probe_cost))
    for theta, logged in points:
        again = ctx.evaluate_one(theta)
        same = np.isclose(again, logged, rtol=1e-9, atol=0.0) or (
            np.isnan(again) & np.isnan(logged)
        )
        if not same:
            raise ValueError(
                f"{ctx.directory}: the rollout cost changed since the checkpoint was "
                f"written (cost {again!r} != logged {logged!r}); resuming would mix "
                "two problems"
            )
    if ctx.resumed_from > ctx.n_updates:
        raise ValueError(
            f"checkpoint is at update {ctx.resumed_from}, beyond the requested {ctx.n_updates}"
        )
    ctx.wall_offset = log.wall[-1]


def _checkpoint_due(ctx: _RunContext, since: int, last_save: float) -> bool:
    """Whether the update just done is to be checkpointed (see :func:`run_policy_search`)."""
    it = ctx.optimizer.iteration_
    return (
        it == ctx.n_updates
        or (ctx.checkpoint_every is not None and it - since >= ctx.checkpoint_every)
        or (
            ctx.checkpoint_seconds is not None
            and time.perf_counter() - last_save >= ctx.checkpoint_seconds
        )
    )


def _update(ctx: _RunContext) -> float:
    """One ask / evaluate / tell / evaluate-the-mean step, logged; the mean's cost."""
    optimizer, log = ctx.optimizer, ctx.log
    assert log is not None
    it = optimizer.iteration_
    samples = optimizer.ask()
    costs = ctx.evaluate(samples, [rollout_seed(ctx.seed, it, j) for j in range(len(samples))])
    optimizer.tell(samples, costs)
    mean_cost = ctx.evaluate_one(optimizer.mean_)
    log.append(
        log.rollouts[-1] + samples.shape[0],
        mean_cost,
        costs,
        float(optimizer.ess_),
        optimizer.exploration_trace_,
        ctx.elapsed(),
        optimizer.mean_,
    )
    return mean_cost


def _loop(ctx: _RunContext) -> None:
    """The updates up to ``ctx.n_updates``, checkpointed on schedule and at the end."""
    from tqdm.auto import tqdm

    optimizer, log = ctx.optimizer, ctx.log
    assert log is not None
    bar = tqdm(
        total=ctx.n_updates,
        initial=optimizer.iteration_,
        disable=not ctx.progress,
        desc=ctx.desc,
        unit="update",
        leave=False,
    )
    last_save = time.perf_counter()
    since = optimizer.iteration_  # updates are counted from here for checkpoint_every
    try:
        while optimizer.iteration_ < ctx.n_updates:
            mean_cost = _update(ctx)
            if ctx.directory is not None and _checkpoint_due(ctx, since, last_save):
                ctx.save()
                last_save, since = time.perf_counter(), optimizer.iteration_
            bar.update(1)
            bar.set_postfix(cost=f"{mean_cost:.4g}")
            if ctx.on_update is not None:
                ctx.on_update(optimizer.iteration_, log.rollouts[-1], mean_cost)
        if ctx.directory is not None and ctx.saved_at != optimizer.iteration_:
            ctx.save()  # e.g. a fresh 0-update run
    finally:
        bar.close()
