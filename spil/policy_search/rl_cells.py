"""Cells of the RL benchmark: one (task, mode, algorithm, seed) training run each, its own
small result file, run serially, in a process pool or as Ray tasks.

A **task** is an env id with kwargs (a family's level: ``{"difficulty": "medium"}``); a
**mode** is a name for more env kwargs (:data:`MODES`: ``residual`` adds none, ``scratch``
switches the prior off with ``prior=None``). A cell trains one learner
(:func:`~spil.policy_search.sb3_baselines.train_sb3`, the hyperparameters of the shipped
rl-zoo3 file :func:`~spil.policy_search.zoo_hyperparams.hyperparams_file`) for the
:class:`Budget`, evaluating the deterministic policy every tenth of it on the held-out
evaluation tasks (:data:`~spil.policy_search.rl_seeds.EVAL_SEEDS`).

Files
-----
Its result is ``<cells_dir>/<key>.json`` (:func:`cell_key`: the id, *all* env kwargs, the
algorithm and the seed, so a mode is nothing but kwargs in the key), written atomically as
soon as the cell finishes, format :data:`CELL_FORMAT`. It records the cell's protocol
(budget, evaluation seeds, hyperparameter values) and its fingerprint: a cell counts as done
only if its file holds the fingerprint of the protocol asked for, so a grid can be finished
over several sessions, a killed run redoes only the cells without a file, and a changed
budget or hyperparameter file reruns the cells it changes. The training run itself (model,
checkpoints) lives under ``<work_dir>/<key>-<fingerprint>/`` and is resumed from its last
checkpoint if the cell was killed mid-way.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spil._util.checks import check_int
from spil.io import FileFormatError, load_json, save_json
from spil.policy_search.rl_seeds import EVAL_SEEDS

#: Format of a cell's result file.
CELL_FORMAT = 1
#: The env kwargs of each mode (a mode is nothing more).
MODES: dict[str, dict] = {"residual": {}, "scratch": {"prior": None}}
_SAFE = re.compile(r"^[A-Za-z0-9._+-]+$")
_KEY = re.compile(r"^[A-Za-z0-9._+=,-]+$")


def _frozen(kwargs: Mapping | None, name: str) -> tuple:
    if kwargs is None:
        return ()
    if not isinstance(kwargs, Mapping) or not all(isinstance(k, str) for k in kwargs):
        raise TypeError(f"{name} must be a dict with string keys, got {kwargs!r}")
    for key, value in kwargs.items():
        if not (value is None or isinstance(value, (bool, int, float, str))):
            raise TypeError(f"{name}[{key!r}] must be a JSON scalar, got {value!r}")
    return tuple(sorted(kwargs.items()))


@dataclass(frozen=True)
class Task:
    """An env id with kwargs, and the family and level it stands for."""

    env_id: str
    kwargs: tuple = ()
    family: str = ""
    level: str = ""

    @classmethod
    def of(cls, env_id: str, kwargs: Mapping | None = None, family: str = "", level: str = ""):
        """A task from a kwargs dict (stored sorted, so equal kwargs give equal tasks)."""
        return cls(env_id, _frozen(kwargs, "kwargs"), family, level)

    @property
    def label(self) -> str:
        """The id, followed by its kwargs in brackets if it has any."""
        if not self.kwargs:
            return self.env_id
        inner = ",".join(f"{k}={json.dumps(v)}" for k, v in self.kwargs)
        return f"{self.env_id}[{inner}]"


@dataclass(frozen=True)
class Budget:
    """Steps per cell, evaluations and episodes per evaluation.

    A cell of an id with episodes of ``T`` steps trains ``episodes(T) = evaluations *
    ceil(steps / (evaluations * T))`` episodes (the budget rounded up to whole episodes
    between evaluations) and is evaluated at 0 and after every ``episodes(T) /
    evaluations`` of them.
    """

    steps: int
    evaluations: int = 10
    eval_episodes: int = 20

    def __post_init__(self) -> None:
        check_int(self.steps, "steps", 1)
        check_int(self.evaluations, "evaluations", 1)
        check_int(self.eval_episodes, "eval_episodes", 1)
        if self.eval_episodes > len(EVAL_SEEDS):
            raise ValueError(f"eval_episodes must be <= {len(EVAL_SEEDS)} (the held-out seeds)")

    def episodes(self, T: int) -> int:
        return self.evaluations * math.ceil(self.steps / (self.evaluations * T))

    def as_dict(self) -> dict:
        return {
            "steps": self.steps,
            "evaluations": self.evaluations,
            "eval_episodes": self.eval_episodes,
            "eval_seeds": list(EVAL_SEEDS[: self.eval_episodes]),
        }


@dataclass(frozen=True)
class Cell:
    """One training run of the benchmark."""

    task: Task
    mode: str
    algo: str
    seed: int
    budget: Budget
    mode_kwargs: tuple = ()
    hyperparams_file: str = ""  # "" : the shipped file of the algorithm

    @classmethod
    def of(cls, task: Task, mode: str, algo: str, seed: int, budget: Budget, **kw: Any):
        """A cell whose mode's kwargs come from :data:`MODES` (unless ``mode_kwargs`` is given)."""
        mode_kwargs = kw.pop("mode_kwargs", None)
        if mode_kwargs is None:
            if mode not in MODES:
                raise ValueError(f"mode must be one of {sorted(MODES)} or given mode_kwargs")
            mode_kwargs = MODES[mode]
        return cls(
            task,
            mode,
            algo,
            check_int(seed, "seed", 0),
            budget,
            _frozen(mode_kwargs, "mode_kwargs"),
            **kw,
        )

    @property
    def env_kwargs(self) -> dict:
        """The kwargs the env is made with: the task's, then the mode's."""
        return {**dict(self.task.kwargs), **dict(self.mode_kwargs)}

    @property
    def key(self) -> str:
        return cell_key(self.task.env_id, self.env_kwargs, self.algo, self.seed)

    def hyperparams_path(self) -> Path:
        from spil.policy_search.zoo_hyperparams import hyperparams_file

        return Path(self.hyperparams_file) if self.hyperparams_file else hyperparams_file(self.algo)


def _slug(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    if _SAFE.match(text) and len(text) <= 40:
        return text
    return "h" + hashlib.sha256(json.dumps(value).encode()).hexdigest()[:10]


def cell_key(env_id: str, env_kwargs: Mapping, algo: str, seed: int) -> str:
    """The file name (without ``.json``) of a cell: ``<id>__<k=v,...>__<algo>__seed<s>``.

    The id's ``/`` becomes ``.``; kwargs are sorted, each value written as JSON (``null``
    for ``None``; strings bare) or, if that is not file-name safe, as a short hash of it.
    A cell without kwargs has no kwargs part. So the ``residual`` and ``scratch`` cells of
    a task differ exactly by ``prior=null``.
    """
    stem = env_id.replace("/", ".")
    if not _SAFE.match(stem) or not _SAFE.match(algo):
        raise ValueError(f"env id {env_id!r} and algo {algo!r} must be file-name safe")
    parts = [stem]
    if env_kwargs:
        parts.append(",".join(f"{k}={_slug(v)}" for k, v in sorted(env_kwargs.items())))
    parts += [algo, f"seed{int(seed)}"]
    return "__".join(parts)


# --- running one cell ---------------------------------------------------------------------


def protocol(cell: Cell) -> dict:
    """What a cell's result depends on besides its code: budget, evaluation, hyperparameters."""
    from spil.policy_search.zoo_hyperparams import load_hyperparams

    path = cell.hyperparams_path()
    return {
        "env_id": cell.task.env_id,
        "env_kwargs": cell.env_kwargs,
        "algo": cell.algo,
        "seed": cell.seed,
        "budget": cell.budget.as_dict(),
        "hyperparameters": {
            "file": path.name,
            "values": load_hyperparams(cell.algo, cell.task.env_id, path),
        },
    }


def fingerprint(proto: Mapping) -> str:
    """A short sha256 of a protocol (sorted JSON)."""
    text = json.dumps(proto, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_cell(cell: Cell, work_dir: str | Path) -> dict:
    """Train one cell and return its record (what :func:`write_cell` stores).

    The run lives in ``<work_dir>/<key>-<fingerprint>`` and resumes from its checkpoint if
    a previous attempt was killed (wall and CPU time then count this attempt only).
    """
    import platform

    import stable_baselines3

    from spil.policy_search.sb3_baselines import episode_length, train_sb3

    proto = protocol(cell)
    fp = fingerprint(proto)
    T = episode_length(cell.task.env_id, cell.env_kwargs)
    n_episodes = cell.budget.episodes(T)
    t0, c0 = time.perf_counter(), time.process_time()
    res = train_sb3(
        cell.algo,
        cell.task.env_id,
        n_episodes=n_episodes,
        seed=cell.seed,
        out_dir=Path(work_dir) / f"{cell.key}-{fp}",
        env_kwargs=cell.env_kwargs,
        eval_every_episodes=n_episodes // cell.budget.evaluations,
        eval_seeds=proto["budget"]["eval_seeds"],
        hyperparams=proto["hyperparameters"]["values"],
        tensorboard=False,
        progress=False,
        existing="resume",
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "format": CELL_FORMAT,
        "key": cell.key,
        "fingerprint": fp,
        "protocol": proto,
        "task": {
            "label": cell.task.label,
            "env_id": cell.task.env_id,
            "kwargs": dict(cell.task.kwargs),
            "family": cell.task.family,
            "level": cell.task.level,
        },
        "mode": cell.mode,
        "algo": cell.algo,
        "seed": cell.seed,
        "T": T,
        "steps": n_episodes * T,
        "curve": {
            "steps": [int(e) * T for e in res["episodes"]],
            "success_rate": res["success_rate"],
            "return": res["return"],
        },
        "final": {"success_rate": res["final_success_rate"], "return": res["final_return"]},
        "trained_steps": int(round(res["trained_episodes"] * T)),
        "notes": res["notes"],
        "wall_s": wall,
        "cpu_s": cpu,
        "versions": {"stable_baselines3": stable_baselines3.__version__},
        "host": platform.node(),
    }


def _run_cell_task(item: tuple[Cell, str]) -> dict:
    """One cell in a worker (one BLAS and torch thread); errors are returned, not raised."""
    from spil.policy_search.sweep import limit_blas_threads

    cell, work_dir = item
    limit_blas_threads()
    try:
        return run_cell(cell, work_dir)
    except Exception as exc:  # one failing cell must not stop the grid
        return _failure(item, exc, 0.0)


def _failure(item: tuple[Cell, str], exc: BaseException, elapsed: float) -> dict:
    return {
        "key": item[0].key,
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_exception(exc)),
        "elapsed_s": elapsed,
    }


# --- files ------------------------------------------------------------------------------


def cell_path(cells_dir: str | Path, cell: Cell) -> Path:
    return Path(cells_dir) / f"{cell.key}.json"


def write_cell(cells_dir: str | Path, record: Mapping) -> Path:
    """Store a cell's record as ``<cells_dir>/<key>.json`` (atomic)."""
    key = record["key"]
    if not isinstance(key, str) or not _KEY.match(key):
        raise ValueError(f"not a cell key: {key!r}")
    return save_json(Path(cells_dir) / f"{key}.json", dict(record))


def read_cell(path: str | Path) -> dict:
    """A cell's record, checked to be one (format and keys)."""
    record = load_json(path)
    if not isinstance(record, dict) or record.get("format") != CELL_FORMAT:
        raise FileFormatError(path, f"not a benchmark cell of format {CELL_FORMAT}")
    missing = {"key", "fingerprint", "task", "mode", "algo", "seed", "curve", "steps"} - set(record)
    if missing:
        raise FileFormatError(path, f"a cell record without {sorted(missing)}")
    return record


def is_done(cells_dir: str | Path, cell: Cell) -> bool:
    """Whether the cell's file exists and holds the fingerprint of its protocol."""
    path = cell_path(cells_dir, cell)
    if not path.is_file():
        return False
    try:
        return read_cell(path)["fingerprint"] == fingerprint(protocol(cell))
    except (FileFormatError, ValueError):
        return False


# --- the grid -------------------------------------------------------------------------


def run_cells(
    cells: Sequence[Cell],
    cells_dir: str | Path,
    work_dir: str | Path,
    *,
    backend: str = "serial",
    n_workers: int | None = None,
    ray_address: str | None = None,
    runtime_env: dict | None = None,
    deadline: float | None = None,
    on_record: Callable[[dict], None] | None = None,
) -> dict:
    """Run the cells that are not done; write each one's file as soon as it finishes.

    Parameters
    ----------
    backend : {"serial", "process", "ray"}
        In this process, in a pool of ``n_workers`` spawned processes, or one Ray task (one
        CPU) per cell: on a local Ray runtime, or on the cluster at ``ray_address``.
    deadline : float, optional
        ``time.time()`` after which no further cell starts.

    Returns
    -------
    dict
        ``{"done_before": [keys], "ran": [keys], "failed": {key: error}, "skipped": [keys]}``.
    """
    from tqdm.auto import tqdm

    from spil.policy_search import sweep

    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        raise ValueError("two cells share a key: give each (task, mode, algo, seed) once")
    out: dict = {"done_before": [], "ran": [], "failed": {}, "skipped": []}
    todo = []
    for cell in cells:
        (out["done_before"] if is_done(cells_dir, cell) else todo).append(cell)
    out["done_before"] = [c.key for c in out["done_before"]]
    items = [(c, str(work_dir)) for c in todo]
    results: list[dict | None] = [None] * len(items)

    def done(i: int, record: dict) -> None:
        if "error" in record:
            out["failed"][record["key"]] = record["error"]
            return
        write_cell(cells_dir, record)
        out["ran"].append(record["key"])
        if on_record is not None:
            on_record(record)

    def too_late() -> bool:
        return deadline is not None and time.time() > deadline

    bar = tqdm(total=len(items), disable=True)
    if backend == "serial":
        for i, item in enumerate(items):
            if too_late():
                break
            done(i, _run_cell_task(item))
    elif backend in ("process", "ray"):
        dispatch = sweep.Dispatch(items, too_late, bar, results, _run_cell_task, _failure, done)
        if backend == "process":
            sweep._run_process(dispatch, n_workers or 2)
        else:
            one_cpu = sweep.RayOptions(
                ray_address, runtime_env, resources_of=lambda item: {"num_cpus": 1}
            )
            sweep._run_ray(dispatch, n_workers, one_cpu)
    else:
        raise ValueError(f"backend must be 'serial', 'process' or 'ray', got {backend!r}")
    finished = set(out["ran"]) | set(out["failed"])
    out["skipped"] = [c.key for c in todo if c.key not in finished]
    return out
