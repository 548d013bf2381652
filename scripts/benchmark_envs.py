"""Throughput of the spil environments, with panda-gym's PandaReach-v3 measured beside them.

For every registered id (``spil.envs.ENV_IDS``) and for ``PandaReach-v3`` (panda-gym 3.0.7, a
bench-only dependency imported here only), all through ``gymnasium.make`` with the
default wrappers:

* ``steps_per_s``: env steps per second with uniformly random actions (drawn before the
  round), timing only the ``step`` calls: the clocks are read around each run of steps
  between resets (resets on truncation/termination are excluded and timed separately);
* ``steps_per_s_incl_resets``: the same loop including its resets;
* ``reset_s``: median ``reset()`` time; for the KUKA ids also ``reset_via_points_s``, a
  reset that adapts the prior to two via-points (estimator refit + phase-grid evaluation);
* ``make_s``: construction time (one measurement; includes the first GMR fit);
* ``sim_s_per_wall_s``: simulated seconds per wall second, ``steps_per_s`` times the
  simulated time of one step (``1 / control_hz`` for the KUKA ids, 1/120 s; 0.04 s for
  PandaReach-v3, 20 ticks of 2 ms).

The pybullet ceiling (KUKA ids, per action type ``cartesian_residual`` and ``joint_tanh``):
an episode of random actions is run once with every ``pybullet`` function wrapped by a
recorder, which keeps the calls the env makes (function, arguments, result). Replaying
that list, from the same saved state, through the bare pybullet functions is the cost of
the env's physics and queries with no Python of its own: the control law's torques are in
the recorded ``setJointMotorControlArray`` arguments. A first replay asserts that every
query returns exactly what the env saw (the replay reproduces the trajectory bit for bit);
the timed ones follow, each right after a round of the env itself (a fresh instance, no
recorder; the replay repeats the episode for about as many steps), one BLAS thread.
``ceiling_fraction`` is the median over rounds of ``env steps/s / replay steps/s`` of the
paired rounds (target >= 0.5; every round's ratio in ``ceiling_fraction_rounds``), in
``ceiling[id][action_type]`` with the per-step call count. Every rate
is also given in CPU time of this process (``cpu_steps_per_s``, ``ceiling_fraction_cpu``,
``cpu_ratio_vs_panda_reach``): on a shared machine the wall clock also counts the time
other processes hold the core, which CPU time does not.

Rounds alternate between the environments so that load changes on a shared machine hit
all of them alike; each figure is the median over ``--repeats`` rounds of ``--steps``
steps. The comparison is ``ratio_vs_panda_reach[id] = steps_per_s[id] /
steps_per_s[PandaReach-v3]`` (target >= 6 for the KUKA ids). ``OPENBLAS_NUM_THREADS=1``
is set before numpy loads (``_bench``).

Per-id benchmark functions live in :data:`BENCHMARKS`; an id without an entry gets
:func:`benchmark_generic`. Add an entry there to measure an environment differently
(for instance the iCub's rollout-cost timings).

Usage::

    python scripts/benchmark_envs.py [--json PATH] [--steps N] [--repeats R] [--quick]
        [--ids ID,...] [--no-panda] [--no-ceiling]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from collections.abc import Callable, Iterator
from typing import Any, cast

import _bench  # noqa: F401  (pins BLAS threads before numpy loads)
import gymnasium as gym
import numpy as np

import spil.envs
from spil.io import save_json

PANDA_ID = "PandaReach-v3"
PANDA_STEP_S = 0.04  # s: panda-gym's 20 physics ticks of 2 ms per step
KUKA_IDS = ("spil/KukaWriting-v0", "spil/KukaPolishing-v0")
ACTION_TYPES = ("cartesian_residual", "joint_tanh")


class _Runner:
    """One environment under benchmark: keeps it alive across rounds."""

    def __init__(self, env_id: str, make: Callable[[], gym.Env], seed: int) -> None:
        self.env_id = env_id
        start = time.perf_counter()
        self.env = make()
        self.make_s = time.perf_counter() - start
        self.env.action_space.seed(seed)
        self.env.reset(seed=seed)
        self.rates, self.rates_incl, self.resets = [], [], []
        self.cpu_rates: list[float] = []
        self.episodes: list[tuple[float, int]] = []  # (seconds, steps) of each

    def round(self, n_steps: int) -> None:
        """``n_steps`` steps of actions drawn before the round; the clocks are read around
        each run of steps between two resets, not around every step (a ``process_time``
        read costs about 1.4 us here, which the replay's rounds do not pay per step)."""
        env = self.env
        actions = [env.action_space.sample() for _ in range(n_steps)]
        step_time = cpu_time = 0.0
        start_all = time.perf_counter()
        i = 0
        while i < n_steps:
            ended = False
            c0, t0 = time.process_time(), time.perf_counter()
            while i < n_steps and not ended:
                _, _, terminated, truncated, _ = env.step(actions[i])
                ended = terminated or truncated
                i += 1
            step_time += time.perf_counter() - t0
            cpu_time += time.process_time() - c0
            if ended:
                t0 = time.perf_counter()
                env.reset()
                self.resets.append(time.perf_counter() - t0)
        total = time.perf_counter() - start_all
        self.rates.append(n_steps / step_time)
        self.cpu_rates.append(n_steps / cpu_time)
        self.rates_incl.append(n_steps / total)
        t0 = time.perf_counter()
        env.reset()
        self.resets.append(time.perf_counter() - t0)

    def episode(self) -> None:
        """One whole Gymnasium episode, ``reset()`` and random actions (drawn before) up to
        its end (truncation or termination), timed as one."""
        env = self.env
        spec = env.spec
        n = spec.max_episode_steps if spec is not None and spec.max_episode_steps else 10_000
        actions = [env.action_space.sample() for _ in range(n)]
        t0 = time.perf_counter()
        env.reset()
        steps = 0
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            steps += 1
            if terminated or truncated:
                break
        self.episodes.append((time.perf_counter() - t0, steps))
        env.reset()  # the next round starts a fresh episode

    def summary(self) -> dict:
        return {
            "steps_per_s": statistics.median(self.rates),
            "cpu_steps_per_s": statistics.median(self.cpu_rates),
            "steps_per_s_incl_resets": statistics.median(self.rates_incl),
            "reset_s": statistics.median(self.resets),
            "make_s": self.make_s,
            "episode_s": statistics.median(t for t, _ in self.episodes),
            "episode_steps": statistics.median(n for _, n in self.episodes),
            # an episode may end early (PandaReach-v3 terminates on success): its steps
            # per second, reset included, is the figure that compares
            "episode_steps_per_s": statistics.median(n / t for t, n in self.episodes),
        }

    def close(self) -> None:
        self.env.close()


def step_seconds(env: gym.Env) -> float | None:
    """Simulated time of one ``step`` (s), or ``None`` if the env does not say."""
    u: Any = env.unwrapped  # any env: its attributes are probed
    if hasattr(u, "control_hz"):  # spil.envs.core.env.RobotTaskEnv
        return 1.0 / u.control_hz
    task: Any = getattr(u, "task", None)
    if hasattr(task, "dt"):  # the iCub sequencing env
        return float(task.dt)
    return None


def ticks_per_step(env: gym.Env) -> int | None:
    """Physics ticks (``stepSimulation`` calls) of one ``step``, or ``None`` for an env
    without physics (the iCub's kinematic episode)."""
    u: Any = env.unwrapped  # any env: its attributes are probed
    if hasattr(u, "n_substeps"):  # spil.envs.core.env.RobotTaskEnv
        return int(u.n_substeps)
    sim: Any = getattr(u, "sim", None)
    if hasattr(sim, "n_substeps"):  # panda-gym's PyBullet
        return int(sim.n_substeps)
    return None


def add_rates(entry: dict, env: gym.Env, step_s: float | None) -> None:
    """``ticks_per_step``, ``physics_ticks_per_s`` and ``sim_s_per_wall_s`` of ``entry``
    (which has ``steps_per_s`` and ``cpu_steps_per_s``)."""
    ticks = ticks_per_step(env)
    if ticks is not None:
        entry["ticks_per_step"] = ticks
        entry["physics_ticks_per_s"] = entry["steps_per_s"] * ticks
        entry["cpu_physics_ticks_per_s"] = entry["cpu_steps_per_s"] * ticks
    if step_s is not None:
        entry["step_sim_s"] = step_s
        entry["sim_s_per_wall_s"] = entry["steps_per_s"] * step_s


# (entry key, ratio key): every rate compared with PandaReach-v3's of the same run
RATES = (
    ("steps_per_s", "ratio_vs_panda_reach"),
    ("cpu_steps_per_s", "cpu_ratio_vs_panda_reach"),
    ("physics_ticks_per_s", "tick_ratio_vs_panda_reach"),
    ("cpu_physics_ticks_per_s", "cpu_tick_ratio_vs_panda_reach"),
    ("sim_s_per_wall_s", "sim_s_ratio_vs_panda_reach"),
)


def add_ratios(entry: dict, panda: dict) -> None:
    """Each rate of :data:`RATES` that ``entry`` has, as a ratio to ``panda``'s."""
    for key, ratio in RATES:
        if key in entry and key in panda:
            entry[ratio] = entry[key] / panda[key]


@contextlib.contextmanager
def recording_pybullet(calls: list) -> Iterator[Callable[[bool], None]]:
    """Record the pybullet calls of every env built inside the block: while switched on
    (the yielded ``switch(True)``), ``(function, args, kwargs, result)`` is appended to
    ``calls`` for each of them.

    Every pybullet call of the spil envs goes through a ``BulletClient``, whose
    ``__getattr__`` returns the module function with the client id bound; it is wrapped
    here, so that the functions the robot binds at construction are recorders too, and
    ``function`` is that bound function (what the replay calls).
    """
    from pybullet_utils.bullet_client import BulletClient

    on = [False]
    original = BulletClient.__getattr__

    def wrap(fn):
        def recorder(*args, **kwargs):
            out = fn(*args, **kwargs)
            if on[0]:
                calls.append((fn, args, kwargs, out))
            return out

        return recorder

    def getattr_recording(self, name):
        attribute = original(self, name)
        return wrap(attribute) if callable(attribute) else attribute

    BulletClient.__getattr__ = getattr_recording

    def switch(value: bool) -> None:
        on[0] = value

    try:
        yield switch
    finally:
        BulletClient.__getattr__ = original


def _name(fn) -> str:
    return getattr(fn, "__name__", None) or fn.func.__name__


class _Ceiling:
    """The pybullet calls of one recorded KUKA episode, replayed without the env."""

    def __init__(self, env_id: str, action_type: str, n_steps: int, seed: int) -> None:
        import pybullet

        self.env_id, self.action_type = env_id, action_type
        calls: list = []
        with recording_pybullet(calls) as switch:
            env = gym.make(env_id, action_type=action_type)
            try:
                env.reset(seed=seed)
                env.action_space.seed(seed)
                u: Any = env.unwrapped  # a RobotTaskEnv
                n_steps = min(n_steps, u.n_steps)
                client = u.sim.client._client
                self.state = pybullet.saveState(physicsClientId=client)
                self.client = client
                actions = [env.action_space.sample() for _ in range(n_steps)]
                switch(True)
                for a in actions:
                    env.step(a)
                switch(False)
                # keep the env (and its physics client) alive with the recorded calls
                self.env = env
            except BaseException:
                env.close()
                raise
        self.n_steps = n_steps
        self.calls = [(fn, args, kwargs) for fn, args, kwargs, _ in calls]
        self.calls_per_step = len(calls) / n_steps
        self.names = sorted({_name(fn) for fn, *_ in calls})
        self._check(calls)
        self.rates: list[float] = []
        self.cpu_rates: list[float] = []

    def _restore(self) -> None:
        import pybullet

        pybullet.restoreState(stateId=self.state, physicsClientId=self.client)
        pybullet.performCollisionDetection(physicsClientId=self.client)

    def _check(self, calls: list) -> None:
        """Replay once, asserting every query returns what the env saw (bit for bit)."""
        self._restore()
        for fn, args, kwargs, out in calls:
            got = fn(*args, **kwargs)
            if got != out:
                raise AssertionError(
                    f"the replay of {self.env_id} ({self.action_type}) diverged at "
                    f"{_name(fn)}: {got!r} != {out!r}"
                )

    def round(self, n_steps: int) -> None:
        """Replay the episode (from its saved state) until about ``n_steps`` steps ran."""
        calls = self.calls
        wall = cpu = 0.0
        repeats = max(1, round(n_steps / self.n_steps))
        for _ in range(repeats):
            self._restore()
            c0, t0 = time.process_time(), time.perf_counter()
            for fn, args, kwargs in calls:
                fn(*args, **kwargs)
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
        self.rates.append(repeats * self.n_steps / wall)
        self.cpu_rates.append(repeats * self.n_steps / cpu)

    def close(self) -> None:
        self.env.close()


def ceiling_summary(ceiling: _Ceiling, runner: _Runner) -> dict:
    """Medians of the env and replay rounds, and the median of their paired ratios (each
    env round is followed by its replay round, so that a load change hits both), in wall
    clock and in CPU time of this process (which a loaded machine disturbs less)."""
    env_rate, replay_rate = statistics.median(runner.rates), statistics.median(ceiling.rates)
    env_cpu = statistics.median(runner.cpu_rates)
    replay_cpu = statistics.median(ceiling.cpu_rates)
    return {
        "steps_per_s": env_rate,
        "replay_steps_per_s": replay_rate,
        "ceiling_fraction": statistics.median(
            e / r for e, r in zip(runner.rates, ceiling.rates, strict=True)
        ),
        "ceiling_fraction_rounds": [
            e / r for e, r in zip(runner.rates, ceiling.rates, strict=True)
        ],
        "cpu_steps_per_s": env_cpu,
        "replay_cpu_steps_per_s": replay_cpu,
        "ceiling_fraction_cpu": statistics.median(
            e / r for e, r in zip(runner.cpu_rates, ceiling.cpu_rates, strict=True)
        ),
        "pybullet_calls_per_step": ceiling.calls_per_step,
        "pybullet_functions": ceiling.names,
        "replayed_steps": ceiling.n_steps,
    }


def benchmark_generic(env_id: str, runner: _Runner) -> dict:
    """Extra figures for an id without a dedicated benchmark: none."""
    return {}


def benchmark_kuka(env_id: str, runner: _Runner, repeats: int = 7) -> dict:
    """Reset time with two via-points (prior adaptation at reset)."""
    env = runner.env
    track = cast(Any, env.unwrapped).track  # a RobotTaskEnv's
    n = len(track.times) - 1
    via = [
        (track.times[int(0.3 * n)], track.means[int(0.3 * n)] + np.array([0.0, 0.01, 0.0])),
        (track.times[int(0.7 * n)], track.means[int(0.7 * n)] + np.array([0.01, 0.0, 0.0])),
    ]
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        env.reset(options={"via_points": via})
        times.append(time.perf_counter() - t0)
    env.reset()
    return {"reset_via_points_s": statistics.median(times[1:])}


def benchmark_icub_episode(env_id: str, runner: _Runner) -> dict:
    """Whole-episode timings of the iCub sequencing env (``scripts/benchmark_icub_episode.py``)."""
    from benchmark_icub_episode import benchmark_icub

    return benchmark_icub()


# Per-id extra benchmarks: id -> callable(env_id, runner) -> dict of additional figures.
BENCHMARKS: dict[str, Callable[[str, _Runner], dict]] = {
    "spil/KukaWriting-v0": benchmark_kuka,
    "spil/KukaPolishing-v0": benchmark_kuka,
    "spil/ICubSequencing-v0": benchmark_icub_episode,
}


def _make_panda() -> gym.Env:
    import panda_gym  # noqa: F401  (bench-only dependency: registers PandaReach-v3)

    from spil.envs.core.sim import silenced_c_output

    with silenced_c_output():  # panda-gym's client prints its argv from C
        return gym.make(PANDA_ID)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--json", default=None, help="write the results here (else print only)")
    parser.add_argument("--steps", type=int, default=2000, help="steps per round")
    parser.add_argument("--repeats", type=int, default=5, help="rounds")
    parser.add_argument(
        "--ids", default="", help="comma-separated registered spil/ ids (default ENV_IDS)"
    )
    parser.add_argument("--no-panda", action="store_true", help="skip PandaReach-v3")
    parser.add_argument("--quick", action="store_true", help="300 steps x 3 rounds")
    parser.add_argument(
        "--no-ceiling", action="store_true", help="skip the pybullet-replay ceiling"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.quick:
        args.steps, args.repeats = 300, 3
    ids = [i for i in args.ids.split(",") if i] or list(spil.envs.ENV_IDS)
    registered = [i for i in gym.registry if i.startswith("spil/")]
    unknown = set(ids) - set(registered)
    if unknown:
        parser.error(f"unknown ids {sorted(unknown)}; registered: {sorted(registered)}")

    runners = [_Runner(i, lambda i=i: gym.make(i), args.seed) for i in ids]
    if not args.no_panda:
        runners.append(_Runner(PANDA_ID, _make_panda, args.seed))
    # (ceiling, env runner of the same id and action type); the default action type's
    # runner is the main one, the others get their own env
    pairs: list[tuple[_Ceiling, _Runner]] = []
    try:
        if not args.no_ceiling:
            for env_id in (i for i in ids if i in KUKA_IDS):
                for action_type in ACTION_TYPES:
                    runner = next(x for x in runners if x.env_id == env_id)
                    if cast(Any, runner.env.unwrapped).action_type != action_type:
                        runner = _Runner(
                            f"{env_id}[{action_type}]",
                            lambda i=env_id, a=action_type: gym.make(i, action_type=a),
                            args.seed,
                        )
                    ceiling = _Ceiling(env_id, action_type, args.steps, args.seed)
                    pairs.append((ceiling, runner))
        for r in range(args.repeats):
            run_round(runners, pairs, args.steps)
            print(
                f"round {r + 1}/{args.repeats}: "
                + ", ".join(f"{x.env_id} {x.rates[-1]:.0f}/s" for x in runners)
                + "".join(
                    f", {c.env_id}[{c.action_type}] {x.rates[-1]:.0f}/s of {c.rates[-1]:.0f}/s"
                    for c, x in pairs
                ),
                flush=True,
            )
        results = {}
        for runner in runners:
            entry = runner.summary()
            extra = BENCHMARKS.get(runner.env_id, benchmark_generic)
            if runner.env_id != PANDA_ID:
                entry.update(extra(runner.env_id, runner))
            seconds = PANDA_STEP_S if runner.env_id == PANDA_ID else step_seconds(runner.env)
            add_rates(entry, runner.env, seconds)
            results[runner.env_id] = entry
        ceilings: dict[str, dict] = {}
        for ceiling, runner in pairs:
            entry = ceiling_summary(ceiling, runner)
            add_rates(entry, runner.env, step_seconds(runner.env))
            ceilings.setdefault(ceiling.env_id, {})[ceiling.action_type] = entry
    finally:
        for runner in {id(x): x for x in runners + [x for _, x in pairs]}.values():
            runner.close()
        for ceiling, _ in pairs:
            ceiling.close()

    out = summarise(results, ceilings, args.steps, args.repeats)
    print_summary(out)
    if args.json:
        save_json(args.json, out)  # makes the parent folders
    return out


def run_round(runners: list[_Runner], pairs: list[tuple[_Ceiling, _Runner]], steps: int) -> None:
    """One round: every env's steps (each followed by its replay ceilings) and episode."""
    for runner in runners:
        runner.round(steps)
        for ceiling, paired in pairs:
            if paired is runner:
                ceiling.round(steps)
        runner.episode()
    for ceiling, runner in pairs:
        if runner not in runners:
            runner.round(steps)
            ceiling.round(steps)


def summarise(results: dict, ceilings: dict, steps: int, rounds: int) -> dict:
    """The JSON: every entry with its ratios to PandaReach-v3 (:data:`RATES`), the
    summary ratios per id and the iCub's episode against PandaReach-v3's episode."""
    out: dict[str, Any] = {
        "envs": {k: v for k, v in results.items() if k != PANDA_ID},
        "steps_per_round": steps,
        "rounds": rounds,
        "machine": _bench.machine_notes(),
        "note": (
            "steps_per_s times step() calls only, random actions, gymnasium.make wrappers; "
            "median over alternating rounds; ratios against PandaReach-v3 in the same run"
        ),
    }
    if PANDA_ID in results:
        panda = results[PANDA_ID]
        out[PANDA_ID] = panda
        entries = list(out["envs"].values()) + [e for t in ceilings.values() for e in t.values()]
        for entry in entries:
            add_ratios(entry, panda)
        for _, ratio in RATES:
            out[ratio] = {k: v[ratio] for k, v in out["envs"].items() if ratio in v}
        for entry in out["envs"].values():
            # whole Gymnasium episodes (reset included) against PandaReach-v3's
            entry["episode_ratio_vs_panda_reach"] = (
                entry["episode_steps_per_s"] / panda["episode_steps_per_s"]
            )
        kuka = [v for k, v in out["ratio_vs_panda_reach"].items() if "Kuka" in k]
        kuka += [e["ratio_vs_panda_reach"] for t in ceilings.values() for e in t.values()]
        if kuka:
            out["min_kuka_ratio_vs_panda_reach"] = min(kuka)
        ticks = [e["tick_ratio_vs_panda_reach"] for t in ceilings.values() for e in t.values()]
        if ticks:
            out["min_kuka_tick_ratio_vs_panda_reach"] = min(ticks)
    if ceilings:
        out["ceiling"] = ceilings
        out["min_ceiling_fraction"] = min(
            e["ceiling_fraction"] for t in ceilings.values() for e in t.values()
        )
    return out


def print_summary(out: dict) -> None:
    """One line per id (steps/s, and per step / tick / simulated second against
    PandaReach-v3) and one per ceiling."""
    for k, v in {**out["envs"], PANDA_ID: out.get(PANDA_ID)}.items():
        if v is None:
            continue
        tail = "".join(
            f" {name} {v[key]:.2f}x"
            for name, key in (
                ("step", "ratio_vs_panda_reach"),
                ("tick", "tick_ratio_vs_panda_reach"),
                ("sim-s", "sim_s_ratio_vs_panda_reach"),
                ("episode", "episode_ratio_vs_panda_reach"),
            )
            if key in v
        )
        print(f"{k:28s} {v['steps_per_s']:8.0f} steps/s reset {1e3 * v['reset_s']:6.2f} ms{tail}")
    for env_id, per_type in out.get("ceiling", {}).items():
        for action_type, e in per_type.items():
            print(
                f"{env_id} [{action_type}]: {e['steps_per_s']:.0f} steps/s, replay of its "
                f"{e['pybullet_calls_per_step']:.0f} pybullet calls per step "
                f"{e['replay_steps_per_s']:.0f} steps/s: ceiling fraction "
                f"{e['ceiling_fraction']:.2f} (CPU time {e['ceiling_fraction_cpu']:.2f})"
                + (
                    f", per tick {e['tick_ratio_vs_panda_reach']:.2f}x PandaReach-v3"
                    if "tick_ratio_vs_panda_reach" in e
                    else ""
                )
            )


if __name__ == "__main__":
    main()
