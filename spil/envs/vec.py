"""Vector envs that scale: each worker process steps a batch of envs, observations in
shared memory, an SB3 ``VecEnv``.

:func:`make_vec` (also ``spil.envs.make_vec``) starts ``workers`` processes; each builds
its share of the ``n`` envs with ``gymnasium.make(env_id, **kwargs)`` and, per ``step``,
steps them one after another. The actions, observations, rewards and done flags travel
through one shared-memory block; the pipe to a worker carries one short command per step
and the worker's infos back. A KUKA step is about 150 us, so the per-step traffic of one
process per env (``gymnasium.vector.AsyncVectorEnv``, SB3's ``SubprocVecEnv``) costs about
as much as the step itself; a batch per worker pays it once per batch.

The semantics are SB3's (those of ``DummyVecEnv``, the sequential reference): ``done =
terminated or truncated``, ``info["TimeLimit.truncated"] = truncated and not terminated``;
a finished env is reset at once, its last observation in ``info["terminal_observation"]``
and the reset's info in :attr:`~BatchVecEnv.reset_infos`; ``seed(s)`` seeds the next
:meth:`~BatchVecEnv.reset` with ``s + i`` for env ``i`` and ``set_options`` passes reset
options once. Env ``i`` of the vector is therefore, step for step, the env ``i`` of ``n``
sequential ones given the same seeds and actions (tested). Rewards are float64.

:meth:`~BatchVecEnv.close` (also run when the object is collected and at interpreter exit)
stops and joins every worker and frees the shared memory; a worker whose parent died
exits when its pipe closes.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import weakref
from collections.abc import Sequence
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from spil.envs.vec_worker import Block, worker

#: seconds a worker gets to finish on ``close`` before it is terminated
CLOSE_TIMEOUT_S = 10.0


def _shutdown(processes: list, conns: list, shm: SharedMemory) -> None:
    """Stop the workers (``close`` command, join, terminate the stuck), free the block."""
    for conn in conns:
        try:
            conn.send(("close", None))
        except (BrokenPipeError, EOFError, OSError):
            pass
    for process, conn in zip(processes, conns, strict=True):
        try:
            if conn.poll(CLOSE_TIMEOUT_S):
                conn.recv()
        except (EOFError, OSError):
            pass
        process.join(CLOSE_TIMEOUT_S)
        if process.is_alive():
            process.terminate()
            process.join(CLOSE_TIMEOUT_S)
        conn.close()
    shm.close()
    try:
        shm.unlink()
    except FileNotFoundError:
        pass


class BatchVecEnv(VecEnv):
    """``n`` envs of one id, stepped in batches by ``workers`` processes (module notes).

    Parameters
    ----------
    env_id : str
        A registered Gymnasium id.
    n : int
        Number of envs (>= 1).
    workers : int, optional
        Worker processes, in ``[1, n]`` (default ``min(n, os.cpu_count())``); the envs are
        split as evenly as possible, in order (worker 0 steps envs ``0 .. n/workers - 1``).
    start_method : str, optional
        multiprocessing start method (default ``"forkserver"`` where available, else
        ``"spawn"``).
    **kwargs
        Passed to ``gymnasium.make`` in every worker.
    """

    def __init__(
        self,
        env_id: str,
        n: int,
        workers: int | None = None,
        start_method: str | None = None,
        **kwargs: Any,
    ) -> None:
        n, workers = _check_sizes(n, workers)
        gym.spec(env_id)  # an unknown id raises here, naming it
        if start_method is None:
            methods = mp.get_all_start_methods()
            start_method = "forkserver" if "forkserver" in methods else "spawn"
        context = mp.get_context(start_method)
        self.rows = [range(int(c[0]), int(c[-1]) + 1) for c in np.array_split(range(n), workers)]
        self._conns: list[Connection] = []
        self._processes: list = []
        for rows in self.rows:
            parent, child = context.Pipe()
            process = context.Process(  # type: ignore[attr-defined]
                target=worker, args=(child, env_id, kwargs, rows), daemon=True
            )
            process.start()
            child.close()
            self._conns.append(parent)
            self._processes.append(process)
        try:
            observation_space, action_space, _ = self._gather("spaces")[0]
            self._block = Block(n, observation_space, action_space)
            self._shm = SharedMemory(create=True, size=self._block.size)
        except BaseException:
            for process in self._processes:
                process.terminate()
                process.join(CLOSE_TIMEOUT_S)
            raise
        self._finalizer = weakref.finalize(self, _shutdown, self._processes, self._conns, self._shm)
        for conn in self._conns:
            conn.send((self._shm.name, self._block))
        self._gather("ready")
        self._views = self._block.views(self._shm.buf)
        self.env_id = env_id
        self.closed = False
        self._waiting = False
        super().__init__(n, observation_space, action_space)

    # --- the pipe -------------------------------------------------------------------
    def _gather(self, expected: str = "ok", conns: Sequence[Connection] | None = None) -> list:
        """One answer of each worker (of ``conns``), all read before a worker's error is
        raised here (so that the pipes stay in step)."""
        out, errors = [], []
        for w, conn in enumerate(self._conns if conns is None else conns):
            try:
                kind, payload = conn.recv()
            except EOFError:
                errors.append(f"worker {w} of {self!r} died")
                continue
            if kind == "error":
                errors.append(f"a worker of make_vec failed:\n{payload}")
            elif kind != expected:
                errors.append(f"worker {w} answered {kind!r}, expected {expected!r}")
            out.append(payload)
        if errors:
            raise RuntimeError(errors[0])
        return out

    def _by_worker(self, indices: VecEnvIndices) -> list[tuple[int, list[int], list[int]]]:
        """``(worker, local indices, global indices)`` of each worker holding ``indices``."""
        wanted = list(self._get_indices(indices))
        out = []
        for w, rows in enumerate(self.rows):
            mine = [i for i in wanted if i in rows]
            if mine:
                out.append((w, [i - rows.start for i in mine], mine))
        return out

    def _ask(self, command: str, indices: VecEnvIndices, *head: Any) -> list:
        """``command`` with ``(*head, local indices)`` to each worker concerned; the
        answers in the order of ``indices``."""
        parts = self._by_worker(indices)
        for w, local, _ in parts:
            self._conns[w].send((command, (*head, local)))
        answers = self._gather("ok", [self._conns[w] for w, _, _ in parts])
        by_index: dict[int, Any] = {}
        for (_, _, glob), values in zip(parts, answers, strict=True):
            by_index.update(zip(glob, values or [None] * len(glob), strict=True))
        return [by_index[i] for i in self._get_indices(indices)]

    def _observations(self) -> VecEnvObs:
        keys = self._block.keys
        if keys == [None]:
            return self._views["obs"].copy()
        return {str(key): self._views[f"obs:{key}"].copy() for key in keys}

    # --- VecEnv ---------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        self._check_open()
        for conn, rows in zip(self._conns, self.rows, strict=True):
            seeds = [self._seeds[i] for i in rows]
            options = [self._options[i] for i in rows]
            conn.send(("reset", (seeds, options)))
        infos = [info for part in self._gather() for info in part]
        self.reset_infos = infos
        self._reset_seeds()
        self._reset_options()
        return self._observations()

    def step_async(self, actions: np.ndarray) -> None:
        self._check_open()
        actions = np.asarray(actions)
        expected = (self.num_envs, *self._block.action_shape)
        if actions.shape != expected and actions.size == math.prod(expected):
            actions = actions.reshape(expected)
        if actions.shape != expected or actions.dtype.itemsize > 8:
            raise ValueError(
                f"actions must be an array of shape {expected} (of at most 8-byte "
                f"entries), got shape {actions.shape} dtype {actions.dtype}"
            )
        buffer = self._views["actions"].view(actions.dtype)[: actions.size]
        buffer.reshape(expected)[...] = actions
        for conn in self._conns:
            conn.send(("step", actions.dtype.str))
        self._waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        results = self._gather()
        self._waiting = False
        infos = []
        for (part, reset_infos), rows in zip(results, self.rows, strict=True):
            infos += part
            for i, reset_info in zip(rows, reset_infos, strict=True):
                if reset_info is not None:
                    self.reset_infos[i] = reset_info
        v = self._views
        dones = v["terminated"] | v["truncated"]
        return self._observations(), v["rewards"].copy(), dones, infos

    def close(self) -> None:
        if not getattr(self, "closed", True):
            self.closed = True
            self._views = {}
            self._finalizer()

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return self.env_method("render")

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        self._check_open()
        return self._ask("get_attr", indices, attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._check_open()
        self._ask("set_attr", indices, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        self._check_open()
        return self._ask("env_method", indices, method_name, method_args, method_kwargs)

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        self._check_open()
        return self._ask("is_wrapped", indices, wrapper_class)

    @property
    def pids(self) -> list[int]:
        """The worker processes' ids."""
        return [int(p.pid) for p in self._processes]

    def _check_open(self) -> None:
        if getattr(self, "closed", False):
            raise RuntimeError("this vector env is closed")

    def __repr__(self) -> str:
        n = sum(len(rows) for rows in self.rows)
        return f"BatchVecEnv({getattr(self, 'env_id', '?')!r}, n={n}, workers={len(self.rows)})"


def _check_sizes(n: object, workers: object) -> tuple[int, int]:
    """``(n, workers)`` checked (ints, ``1 <= workers <= n``), ``workers`` defaulted."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an int >= 1, got {n!r}")
    n = int(n)
    if workers is None:
        workers = min(n, os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)):
        raise ValueError(f"workers must be an int in [1, n = {n}], got {workers!r}")
    if not 1 <= workers <= n:
        raise ValueError(f"workers must be an int in [1, n = {n}], got {workers!r}")
    return n, int(workers)


def make_vec(
    env_id: str,
    n: int,
    workers: int | None = None,
    *,
    seed: int | None = None,
    start_method: str | None = None,
    **kwargs: Any,
) -> BatchVecEnv:
    """``n`` envs of ``env_id`` stepped by ``workers`` processes, an SB3 ``VecEnv``.

    Parameters
    ----------
    env_id : str
        A registered id (``spil/KukaWriting-v0``, ...).
    n : int
        Number of envs.
    workers : int, optional
        Worker processes in ``[1, n]`` (default ``min(n, os.cpu_count())``).
    seed : int, optional
        Seeds the first ``reset`` (env ``i`` with ``seed + i``, SB3's convention).
    start_method : str, optional
        multiprocessing start method (default ``"forkserver"``, else ``"spawn"``).
    **kwargs
        Passed to ``gymnasium.make`` (e.g. ``action_type="joint_tanh"``).

    Returns
    -------
    BatchVecEnv
        ``close()`` stops its workers (also run when it is collected and at exit).
    """
    vec = BatchVecEnv(env_id, n, workers, start_method=start_method, **kwargs)
    if seed is not None:
        vec.seed(seed)
    return vec
