"""The lifecycle every spil environment shares: render mode, camera, close, copies.

:class:`LifecycleEnv` is the base of the KUKA envs (:class:`spil.envs.core.env.RobotTaskEnv`)
and the iCub env (:class:`spil.envs.icub.env.ICubSequencingEnv`). It owns

* the render-mode check (the camera arguments, named as panda-gym names them, are
  :class:`spil.envs.core.config.CameraOptions`);
* ``close`` (idempotent) and the ``RuntimeError`` of any use after it;
* independent copies. A pybullet client cannot be shared or serialised, so
  ``copy.deepcopy(env)`` and ``pickle`` rebuild the world from the constructor's
  arguments (recorded by ``__new__``, as Gymnasium's ``EzPickle`` records them) and then
  replay the current episode: the ``reset`` call and every ``step`` action and external
  push since. Episodes are deterministic, so the copy is in the original's state bit for
  bit (joint positions and velocities, contacts, controller state) and the two evolve
  independently; a copy of a closed env is closed. Restoring costs one construction plus
  the replayed steps (about a second for a full KUKA episode). The constructor's
  arguments must themselves be picklable (a custom ``robot_factory`` lambda is not).

Subclasses call :meth:`_record` for every event that changes the episode and implement
:meth:`_replay` for their own events.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np

from spil.envs.core.sim import BulletSim


class LifecycleEnv(gym.Env):
    """Shared lifecycle of the spil envs (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 30.0}

    _world: BulletSim  # the env's pybullet world

    def __new__(cls, *args: Any, **kwargs: Any):
        env = super().__new__(cls)
        # Recorded before __init__ runs: the outermost constructor's own arguments.
        env._constructor = (copy.deepcopy(args), copy.deepcopy(kwargs))
        env._closed = True
        env._events = []  # the episode's events since its reset (list of tuples)
        return env

    # ---------------------------------------------------------------- checks
    def _check_render_mode(self, render_mode: str | None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the environment is closed")

    def close(self) -> None:
        """Disconnect the pybullet world (``self._world``, set by the subclass when it
        builds it); calling it again does nothing."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._world.close()

    # ---------------------------------------------------------------- events
    def _record_reset(self, seed: int | None, options: dict | None) -> None:
        self._events = [("reset", seed, copy.deepcopy(options))]

    def _record(self, *event: Any) -> None:
        if self._events:
            self._events.append(event)

    def _replay(self, event: tuple) -> None:
        kind = event[0]
        if kind == "reset":
            self.reset(seed=event[1], options=event[2])
        elif kind == "step":
            self.step(event[1])
        else:
            raise ValueError(f"unknown episode event {kind!r}")

    # ---------------------------------------------------------------- copies
    def __getstate__(self) -> dict:
        rng = self._np_random.bit_generator.state if self._np_random is not None else None
        return {
            "constructor": self._constructor,
            "closed": self._closed,
            "events": list(self._events),
            "np_random": rng,
            "np_random_seed": self._np_random_seed,
        }

    def __setstate__(self, state: dict) -> None:
        args, kwargs = state["constructor"]
        self._constructor = (args, kwargs)
        self._events = []
        self._closed = True
        if state["closed"]:
            return
        self.__init__(*copy.deepcopy(args), **copy.deepcopy(kwargs))
        for event in state["events"]:
            self._replay(event)
        if state["np_random"] is not None:
            self._np_random = np.random.Generator(np.random.PCG64())
            self._np_random.bit_generator.state = state["np_random"]
            self._np_random_seed = state["np_random_seed"]

    def __deepcopy__(self, memo: dict) -> LifecycleEnv:
        clone = type(self).__new__(type(self), *self._constructor[0], **self._constructor[1])
        memo[id(self)] = clone
        clone.__setstate__(self.__getstate__())
        return clone

    def __copy__(self):
        raise TypeError(
            f"{type(self).__name__} cannot be shallow-copied (a copy would share one pybullet "
            "world); use copy.deepcopy(env), which rebuilds an independent one"
        )
