"""Environment cases of the bad-input battery (:mod:`experiments.battery`):

* ``goal_env``: the goal envs' ``compute_reward``, ``compute_terminated``,
  ``compute_truncated`` and the task's ``is_success`` refuse goals holding NaN or inf (at
  any entry of a batch), goals that are not numbers and goals of mismatched shapes, and
  answer finite goals with finite rewards and boolean flags of the batch's shape;
* ``reset_options``: ``reset(options=...)`` refuses unknown keys, options that are not a
  dict, bad ``scene_offset`` / ``duration`` / ``control_hz`` values and two via-points at one
  time (on the writing and the polishing task), and the iCub any option;
* ``env_ids``: the deprecated aliases build the env of their new id (and refuse what it
  refuses), every id's entry point refuses an unknown keyword argument.

Entry points are called as ``gym.make`` calls them (the spec's creator with the spec's
kwargs), since ``gym.make`` re-raises a creator's error from its own frame.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from experiments.battery import NON_FINITE, Case, World

GOAL_ID = "spil/KukaWritingVariedGoalSparse-v0"
NOT_GOALS = {"str": "abc", "none": None, "mixed": [1.0, "x", 2.0], "object": object()}


@functools.cache
def _env(env_id: str) -> Any:
    """One unwrapped env per id, reset once (shared by the cases)."""
    import gymnasium as gym

    import spil.envs  # noqa: F401  (registers the ids)

    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    return env


def _goal_functions(env) -> dict:
    return {
        "compute_reward": lambda a, d: env.compute_reward(a, d, None),
        "compute_terminated": lambda a, d: env.compute_terminated(a, d, None),
        "compute_truncated": lambda a, d: env.compute_truncated(a, d, None),
        "is_success": env.task.is_success,
    }


def _good_answer(shape):
    def check(res) -> bool:
        arr = np.asarray(res)
        ok_shape = arr.shape == shape[:-1]
        return bool(ok_shape and (arr.dtype == bool or np.all(np.isfinite(arr))))

    return check


def goal_cases(w: World) -> list[Case]:
    cases = []
    for fname in ("compute_reward", "compute_terminated", "compute_truncated", "is_success"):

        def call(a, d, f=fname):
            return _goal_functions(_env(GOAL_ID))[f](a, d)

        for shape in ((3,), (4, 3), (2, 2, 3)):
            rng = np.random.default_rng(len(shape))
            good = rng.normal(size=shape)
            cases.append(
                Case("goal_env", f"{fname}(finite {shape})",
                     lambda g=good, c=call: c(g, 0.5 * g), False, _good_answer(shape))
            )  # fmt: skip
            for which in ("achieved_goal", "desired_goal"):
                for bad_name, bad in NON_FINITE.items():
                    for at in ("first", "last"):
                        goal = good.copy().reshape(-1)
                        goal[0 if at == "first" else -1] = bad
                        goal = goal.reshape(shape)
                        args = (goal, good) if which == "achieved_goal" else (good, goal)
                        cases.append(
                            Case("goal_env", f"{fname}({which}={bad_name} at {at}, {shape})",
                                 lambda a=args, c=call: c(*a))
                        )  # fmt: skip
        for which in ("achieved_goal", "desired_goal"):
            for bad_name, bad in NOT_GOALS.items():
                args = (bad, np.zeros(3)) if which == "achieved_goal" else (np.zeros(3), bad)
                cases.append(
                    Case("goal_env", f"{fname}({which}={bad_name})", lambda a=args, c=call: c(*a))
                )  # fmt: skip
        for name, (ag, dg) in {
            "(2,) goals": (np.zeros(2), np.zeros(2)),
            "(4, 3) vs (3, 3)": (np.zeros((4, 3)), np.zeros((3, 3))),
            "scalar goals": (0.0, 0.0),
        }.items():
            cases.append(
                Case("goal_env", f"{fname}({name})", lambda a=ag, d=dg, c=call: c(a, d))
            )  # fmt: skip
    return cases


def _reset(env_id: str, options):
    return lambda: _env(env_id).reset(seed=0, options=options)


def _mid(env_id: str) -> tuple[float, np.ndarray]:
    env = _env(env_id)
    k = env.n_steps // 2
    return k / env.control_hz, env.track.means[k].copy()


def options_cases(w: World) -> list[Case]:
    cases = []
    bad = {
        "unknown key": {"scene_offst": [0.0, 0.0, 0.0]},
        "scene_offset=nan": {"scene_offset": [np.nan, 0.0, 0.0]},
        "scene_offset=inf": {"scene_offset": [0.0, np.inf, 0.0]},
        "scene_offset outside the box": {"scene_offset": [0.5, 0.0, 0.0]},
        "scene_offset=(2,)": {"scene_offset": [0.0, 0.0]},
        "scene_offset=str": {"scene_offset": "abc"},
        "duration=nan": {"duration": float("nan")},
        "duration=0": {"duration": 0.0},
        "duration=-1": {"duration": -1.0},
        "duration=1e9": {"duration": 1e9},
        "control_hz=7": {"control_hz": 7.0},
        "control_hz=str": {"control_hz": "20"},
    }
    for name, options in bad.items():
        cases.append(Case("reset_options", f"{GOAL_ID}: {name}", _reset(GOAL_ID, options)))
    for not_a_dict in ("abc", [("duration", 1.0)], 3):
        cases.append(
            Case("reset_options", f"{GOAL_ID}: options={not_a_dict!r}",
                 _reset(GOAL_ID, not_a_dict))
        )  # fmt: skip
    for env_id in ("spil/KukaWriting-v0", "spil/KukaPolishing-v0"):
        for gap in (0.0, 5e-5):

            def twice(e=env_id, g=gap):
                t, p = _mid(e)
                return _reset(e, {"via_points": [(t, p), (t + g, p + 0.01)]})()

            cases.append(Case("reset_options", f"{env_id}: two via-points {gap} s apart", twice))

        def apart(e=env_id):
            t, p = _mid(e)
            return _reset(e, {"via_points": [(t, p), (t + 0.05, p)]})()

        cases.append(
            Case("reset_options", f"{env_id}: two via-points 0.05 s apart", apart, False,
                 lambda res: isinstance(res, tuple) and len(res) == 2)
        )  # fmt: skip
    for options in ({"duration": 3.0}, {"scene_offset": [0.0, 0.0, 0.0]}):
        cases.append(
            Case("reset_options", f"spil/ICubSequencing-v0: {sorted(options)}",
                 _reset("spil/ICubSequencing-v0", options))
        )  # fmt: skip
    return cases


def _creator(env_id: str, **extra):
    """What ``gym.make(env_id, **extra)`` calls, called directly."""

    def call():
        import warnings

        import gymnasium as gym
        from gymnasium.envs.registration import load_env_creator

        import spil.envs  # noqa: F401  (registers the ids)

        spec = gym.spec(env_id)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            return load_env_creator(spec.entry_point)(**{**spec.kwargs, **extra})  # type: ignore[arg-type]

    return call


def id_cases(w: World) -> list[Case]:
    from spil.envs.registration import RENAMED_IDS

    cases = []
    for old_id, new_id in RENAMED_IDS.items():
        if "Writing" in old_id:  # one valid build per alias kind (each builds a world)

            def same(env, new=new_id) -> bool:
                import gymnasium as gym

                try:
                    kw = gym.spec(new).kwargs
                    return env.task.reward_type == kw["reward_type"] and (
                        env.goal_conditioned == kw.get("goal_conditioned", False)
                    )
                finally:
                    env.close()

            cases.append(Case("env_ids", f"{old_id} builds {new_id}", _creator(old_id), False,
                              same))  # fmt: skip
        for name, extra in {
            "unknown keyword": {"no_such_argument": 1},
            "reward_type=shaped": {"reward_type": "shaped"},
            "goal_conditioned=yes": {"goal_conditioned": "yes"},
            "control_hz=nan": {"control_hz": float("nan")},
        }.items():
            cases.append(Case("env_ids", f"{old_id}: {name}", _creator(old_id, **extra)))
    for env_id in ("spil/KukaWriting-v0", "spil/KukaPolishingVariedDense-v0"):
        cases.append(
            Case("env_ids", f"{env_id}: unknown keyword", _creator(env_id, no_such_argument=1))
        )  # fmt: skip
    return cases


def all_cases(w: World) -> list[Case]:
    return goal_cases(w) + options_cases(w) + id_cases(w)
