"""The worker side of :mod:`spil.envs.vec`: the shared block's layout and the command
loop of a worker process, which steps its batch of envs.

Kept apart from :mod:`spil.envs.vec` so that a worker imports Gymnasium and the env only
(not stable-baselines3 and torch, seconds of start-up per worker).
"""

from __future__ import annotations

import math
import traceback
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

_ALIGN = 64  # bytes: every array of the block starts on a cache line


class Block:
    """Where each array of the shared block lives: ``name -> (offset, shape, dtype)``.

    The observation arrays are ``obs`` (a Box space) or ``obs:<key>`` (a Dict of Boxes);
    ``actions`` holds up to 8 bytes per action entry (viewed in the dtype of the actions
    of each step); ``rewards`` float64, ``terminated`` and ``truncated`` bool.
    """

    def __init__(self, n: int, observation_space: spaces.Space, action_space: spaces.Space):
        self.keys = observation_keys(observation_space)
        self.layout: dict[str, tuple[int, tuple[int, ...], np.dtype]] = {}
        self.size = 0
        for key in self.keys:
            box: Any = observation_space if key is None else cast(Any, observation_space)[key]
            self._add("obs" if key is None else f"obs:{key}", (n, *box.shape), box.dtype)
        self.action_shape = tuple(action_space.shape or ())
        self._add("actions", (n * max(1, math.prod(self.action_shape)),), np.dtype(np.float64))
        self._add("rewards", (n,), np.dtype(np.float64))
        self._add("terminated", (n,), np.dtype(bool))
        self._add("truncated", (n,), np.dtype(bool))

    def _add(self, name: str, shape: tuple[int, ...], dtype: Any) -> None:
        dtype = np.dtype(dtype)
        self.layout[name] = (self.size, shape, dtype)
        nbytes = math.prod(shape) * dtype.itemsize
        self.size += -(-nbytes // _ALIGN) * _ALIGN

    def views(self, buffer: Any) -> dict[str, np.ndarray]:
        """The arrays of the block in ``buffer`` (a shared memory's ``buf``)."""
        return {
            name: np.ndarray(shape, dtype=dtype, buffer=buffer, offset=offset)
            for name, (offset, shape, dtype) in self.layout.items()
        }


def observation_keys(space: spaces.Space) -> list[str | None]:
    """``[None]`` for a Box observation space, its keys for a Dict of Boxes."""
    if isinstance(space, spaces.Box):
        return [None]
    if isinstance(space, spaces.Dict) and all(
        isinstance(s, spaces.Box) for s in space.spaces.values()
    ):
        return list(space.spaces)
    raise TypeError(f"make_vec needs a Box or a Dict of Boxes observation space, got {space}")


def write_obs(views: dict[str, np.ndarray], keys: list, row: int, obs: Any) -> None:
    for key in keys:
        if key is None:
            views["obs"][row] = obs
        else:
            views[f"obs:{key}"][row] = obs[key]


def worker(conn: Connection, env_id: str, kwargs: dict, rows: range) -> None:
    """Serve commands for the envs ``rows`` of the vector until ``close`` (or EOF)."""
    shm = None
    try:
        envs = [gym.make(env_id, **kwargs) for _ in rows]
        first = envs[0]
        conn.send(("spaces", (first.observation_space, first.action_space, first.render_mode)))
        name, block = conn.recv()
        # the parent's resource tracker is ours too (it keeps a set of names: the block
        # is freed once, when the parent unlinks it)
        shm = SharedMemory(name=name)
        views = block.views(shm.buf)
        conn.send(("ready", None))
        serve(conn, envs, views, block, rows)
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        pass  # the parent is gone (or interrupted): exit quietly
    except Exception:
        try:
            conn.send(("error", traceback.format_exc()))
        except (EOFError, BrokenPipeError):
            pass
    finally:
        if shm is not None:
            shm.close()


def serve(conn: Connection, envs: list, views: dict, block: Block, rows: range) -> None:
    """The command loop of :func:`worker` (each command answers with one message)."""
    keys, lo = block.keys, rows.start
    while True:
        command, data = conn.recv()
        try:
            if command == "step":
                out: Any = step_batch(envs, views, block, rows, np.dtype(data))
            elif command == "reset":
                seeds, options = data
                out = []
                for i, env in enumerate(envs):
                    extra = {"options": options[i]} if options[i] else {}
                    obs, info = env.reset(seed=seeds[i], **extra)
                    write_obs(views, keys, lo + i, obs)
                    out.append(info)
            elif command == "get_attr":
                name, local = data
                out = [envs[i].get_wrapper_attr(name) for i in local]
            elif command == "set_attr":
                name, value, local = data
                for i in local:
                    setattr(envs[i], name, value)
                out = None
            elif command == "env_method":
                name, args, method_kwargs, local = data
                out = [envs[i].get_wrapper_attr(name)(*args, **method_kwargs) for i in local]
            elif command == "is_wrapped":
                from stable_baselines3.common.env_util import is_wrapped

                wrapper, local = data
                out = [is_wrapped(envs[i], wrapper) for i in local]
            elif command == "close":
                for env in envs:
                    env.close()
                conn.send(("ok", None))
                return
            else:
                raise ValueError(f"unknown command {command!r}")
        except Exception:
            conn.send(("error", traceback.format_exc()))
            continue
        conn.send(("ok", out))


def step_batch(
    envs: list, views: dict, block: Block, rows: range, dtype: np.dtype
) -> tuple[list, list]:
    """Step every env of the batch with its row of the actions; ``(infos, reset infos)``
    (a reset info is ``None`` unless the env finished and was reset). The infos go
    through the pipe as they are (packing them into columns of arrays pickles slower)."""
    n = views["rewards"].shape[0]
    actions = views["actions"].view(dtype)[: n * max(1, math.prod(block.action_shape))]
    actions = actions.reshape((n, *block.action_shape))
    rewards, terminated, truncated = views["rewards"], views["terminated"], views["truncated"]
    infos, reset_infos = [], []
    for i, env in enumerate(envs):
        row = rows.start + i
        obs, reward, term, trunc, info = env.step(actions[row].copy())
        rewards[row], terminated[row], truncated[row] = reward, term, trunc
        info["TimeLimit.truncated"] = bool(trunc and not term)
        reset_info = None
        if term or trunc:
            info["terminal_observation"] = obs
            obs, reset_info = env.reset()
        write_obs(views, block.keys, row, obs)
        infos.append(info)
        reset_infos.append(reset_info)
    return infos, reset_infos
