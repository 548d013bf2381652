"""Problems an optimiser can be run on: a registered env, or a synthetic toy cost.

A problem is a small picklable description (so it can be shipped to a process pool or a
Ray worker) that builds, *inside the worker*, the pure ``rollout(theta, seed) -> cost``
function, and says how many parameters and steps per episode there are.

:class:`EnvProblem` runs an open-loop basis policy ``a_t = Theta^T Phi(t)`` for one
episode and returns ``-return`` (``= J_KL`` on ``spil/ICubSequencing-v0``, whose reward is
``-KL_t``). It uses the env's own ``rollout_cost(theta, seed)`` when it offers one,
otherwise the actions of the env's ``basis_policy(theta)`` (with its ``theta_shape``), and
for an env with neither (e.g. ``spil/KukaWriting-v0`` and ``spil/KukaPolishing-v0``) the
generic :class:`GaussianBasisPolicy` over its ``Box`` action space.

In dmpbbo's terms (Stulp's Task / TaskSolver split) the iCub task is already split: the
cost of a parameter vector is :class:`spil.envs.icub.task.SequencingTask` (no env, no
pybullet; :class:`ICubTaskProblem` exposes it as ``rollout(theta, seed)`` and a batched
``rollout.batch``), the Gymnasium env ``spil/ICubSequencing-v0`` is only the step-by-step
env the SB3 baselines use, and the optimiser loop is
:func:`spil.policy_search.runner.run_policy_search` over the ask/tell protocol.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from spil.policy_search._env_checks import episode_length, probe_env
from spil.policy_search.toy import ToySequencingCost
from spil.policy_search.updates import joint_block_labels

__all__ = [
    "ToyProblem",
    "ICubTaskProblem",
    "EnvProblem",
    "EnvRollout",
    "GaussianBasisPolicy",
    "Problem",
    "make_problem",
    "calibrate_exploration",
    "default_exploration",
    "THESIS_COVARIANCE",
    "initial_parameters",
]


@dataclass(frozen=True)
class ToyProblem:
    """:class:`~spil.policy_search.toy.ToySequencingCost` as a problem (PI^BB / CMA-ES only)."""

    n_basis: int = 5
    n_joints: int = 7
    T: int = 200
    seed: int = 0
    name: str = "toy_sequencing"
    env_id = None

    def make_rollout(self) -> ToySequencingCost:
        """The pure ``rollout(theta, seed) -> cost``."""
        return ToySequencingCost(self.n_basis, self.n_joints, self.T, seed=self.seed)

    @property
    def theta_shape(self) -> tuple[int, int]:
        return (self.n_basis, self.n_joints)

    @property
    def kwargs(self) -> dict:
        """No options (the problems' common interface)."""
        return {}

    def block_labels(self) -> np.ndarray:
        """Per-joint block labels of ``Theta`` (see :func:`joint_block_labels`)."""
        return joint_block_labels(self.n_basis, self.n_joints)


class _ICubTaskRollout:
    """The iCub ``J_KL`` with fixed task options (task cached per process).

    A call evaluates one ``theta``; :meth:`batch` a population (the ``L`` samples an
    optimiser asks for) in one call of :func:`spil.envs.icub.task.rollout_costs`, which runs
    the compiled rollout loops when numba is installed. Both equal
    :func:`spil.envs.icub.task.rollout_cost` to rounding (tested to 1e-12 relative).
    """

    def __init__(self, task_kwargs: dict) -> None:
        self.task_kwargs = dict(task_kwargs)

    def __call__(self, theta: ArrayLike, seed: int = 0) -> float:
        theta = np.asarray(theta, dtype=np.float64)
        return float(self.batch(theta.reshape(1, theta.size), [seed])[0])

    def batch(self, thetas: ArrayLike, seeds: ArrayLike | None = None) -> np.ndarray:
        """Costs (B,) of the rows of ``thetas`` (B, n); ``seeds`` (B,) as for the call."""
        from spil.envs.icub.task import rollout_costs

        thetas = np.asarray(thetas, dtype=np.float64)
        return rollout_costs(thetas.reshape(len(thetas), -1), seeds, **self.task_kwargs)

    def map(self, rollout: Any, thetas: Any, seeds: Any) -> np.ndarray:
        """``map``-like ``(rollout, thetas, seeds) -> costs`` for the runner's ``map_fn``:
        one batched call when ``rollout`` is this object, else ``map(rollout, ...)``."""
        if rollout is not self:
            return np.asarray(list(map(rollout, thetas, seeds)), dtype=np.float64)
        return self.batch(np.asarray(list(thetas), dtype=np.float64), list(seeds))


@functools.lru_cache(maxsize=64)
def _check_env_kwargs(env_id: str, items: tuple) -> None:
    """Build ``env_id`` with the options ``items`` once: what it refuses is refused (with its
    own message: TypeError / ValueError naming the option)."""
    probe_env(env_id, dict(items))


@dataclass(frozen=True)
class ICubTaskProblem:
    """The iCub sequencing cost ``J_KL(Theta)`` of ``spil/ICubSequencing-v0``, evaluated by
    its numpy rollout (:mod:`spil.envs.icub.task`, no pybullet) for the black-box methods; SB3
    methods run on the registered env ``env_id`` with the same options.
    """

    task_kwargs: tuple = ()
    env_id: str = "spil/ICubSequencing-v0"
    name: str = ""

    def __post_init__(self) -> None:
        # The task rollout never builds the env, but takes only what the env takes: the
        # env's own constructor validates the options (once per process and options).
        _check_env_kwargs(self.env_id, tuple(sorted(self.task_kwargs)))
        if not self.name:
            suffix = "".join(f"_{k}{v}" for k, v in sorted(self.task_kwargs))
            object.__setattr__(self, "name", "icub_sequencing" + suffix)

    @property
    def kwargs(self) -> dict:
        return dict(self.task_kwargs)

    def task(self) -> Any:
        """The (per-process cached) :class:`spil.envs.icub.task.SequencingTask`."""
        from spil.envs.icub.task import _cached_task

        return _cached_task(tuple(sorted(self.task_kwargs)))

    def make_rollout(self) -> Callable[[ArrayLike, int], float]:
        """The pure ``rollout(theta, seed) -> cost``."""
        return _ICubTaskRollout(self.kwargs)

    @property
    def theta_shape(self) -> tuple[int, int]:
        task = self.task()
        return (task.n_basis, task.n_joints)

    @property
    def T(self) -> int:
        return int(self.task().n_steps)

    def block_labels(self) -> np.ndarray:
        """Per-joint block labels of ``Theta`` (see :func:`joint_block_labels`)."""
        return joint_block_labels(*self.theta_shape)


def initial_parameters(problem: Problem, spec: str | dict | None = None) -> np.ndarray:
    """``Theta_0`` of a black-box run, shape ``problem.theta_shape``.

    Parameters
    ----------
    problem : Problem
    spec : None, "zeros" or dict
        ``None`` / ``"zeros"``: the thesis's ``Theta_0 = 0`` (plain IK on the iCub task).
        ``{"kind": "posture", "gain": g, "lookahead": k}`` (iCub task only): the basis fit
        of the null-space feedback towards the joint reference
        (:meth:`spil.envs.icub.task.SequencingTask.posture_parameters`), a start computed
        from the prior alone (no cost evaluation).

    Raises
    ------
    ValueError
        For an unknown kind, or ``"posture"`` on a problem other than the iCub task.
    TypeError
        For a ``spec`` that is neither, or bad options of the kind.
    """
    if spec is None or spec == "zeros" or (isinstance(spec, dict) and spec.get("kind") == "zeros"):
        return np.zeros(problem.theta_shape)
    if not isinstance(spec, dict) or "kind" not in spec:
        raise TypeError(f"theta0 must be None, 'zeros' or a dict with a 'kind' key, got {spec!r}")
    params = dict(spec)
    kind = params.pop("kind")
    if kind != "posture":
        raise ValueError(f"theta0 kind must be 'zeros' or 'posture', got {kind!r}")
    if not isinstance(problem, ICubTaskProblem):
        raise ValueError(f"theta0 kind 'posture' needs the iCub task, not {problem.name!r}")
    try:
        return problem.task().posture_parameters(**params)
    except TypeError as exc:
        raise TypeError(f"bad options for theta0 'posture': {exc}") from None


class GaussianBasisPolicy:
    """Generic open-loop basis policy for an env without one of its own.

    :class:`spil.policy_search.basis.BasisPolicy` over the env's ``Box`` action space and
    the episode's phase ``t / (T - 1)``: ``a_t = c + r * tanh(Theta^T Phi(t))`` with
    ``Phi(t)`` the ``O`` normalised Gaussian bases of Eq. (10.3), ``Theta`` of shape
    ``(O, action_dim)``, and ``c``, ``r`` the centre and half-width of the box. Every action
    therefore lies in the box, and ``Theta = 0`` gives its centre (the zero action of a
    symmetric box: on the KUKA envs, the prior alone). A dimension with an infinite bound
    gets the unsquashed ``Theta^T Phi(t)`` (clipped to its finite bound, if it has one).

    Parameters
    ----------
    action_space : gymnasium.spaces.Box, shape (action_dim,)
    n_basis : int
        ``O``, bases per action dimension (5 as in the thesis).
    """

    def __init__(self, action_space: Any, n_basis: int = 5) -> None:
        from gymnasium import spaces

        from spil.policy_search.basis import BasisPolicy

        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise TypeError(
                "the generic open-loop basis policy needs a 1-D Box action space, "
                f"got {action_space!r}"
            )
        if isinstance(n_basis, bool) or not isinstance(n_basis, (int, np.integer)) or n_basis < 1:
            raise ValueError(f"n_basis must be an int >= 1, got {n_basis!r}")
        self.policy = BasisPolicy(
            int(n_basis),
            int(action_space.shape[0]),
            duration=1.0,
            low=np.asarray(action_space.low, dtype=np.float64),
            high=np.asarray(action_space.high, dtype=np.float64),
        )
        self.n_basis = self.policy.n_basis
        self.low, self.high = self.policy.low, self.policy.high

    @property
    def theta_shape(self) -> tuple[int, int]:
        """Shape ``(O, action_dim)`` of ``Theta``."""
        return self.policy.theta_shape

    def actions(self, theta: ArrayLike, n_steps: int) -> np.ndarray:
        """The actions of a whole episode of ``n_steps`` steps, shape ``(n_steps, action_dim)``.

        ``theta`` has shape ``(O, action_dim)`` or ``(O * action_dim,)``.
        """
        theta = self.policy.as_theta(theta)
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
            raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
        return self.policy.actions(theta, np.linspace(0.0, 1.0, int(n_steps)))


def _env_policy_api(
    unwrapped: Any, n_basis: int
) -> tuple[tuple[int, ...], Callable | None, Callable | None, GaussianBasisPolicy | None]:
    """``(theta_shape, rollout_cost, basis_policy, generic)`` of an env (absent ones None).

    The env's own policy (``theta_shape`` or ``n_basis``, with ``rollout_cost`` or
    ``basis_policy``) wins; otherwise the generic :class:`GaussianBasisPolicy` is used.
    """
    cost = getattr(unwrapped, "rollout_cost", None)
    basis = getattr(unwrapped, "basis_policy", None)
    shape = getattr(unwrapped, "theta_shape", None)
    if shape is None and hasattr(unwrapped, "n_basis"):
        shape = (int(unwrapped.n_basis), int(unwrapped.action_space.shape[0]))
    if shape is not None and (cost is not None or basis is not None):
        return tuple(int(s) for s in shape), cost, basis, None
    try:
        generic = GaussianBasisPolicy(unwrapped.action_space, n_basis)
    except TypeError as exc:
        raise TypeError(
            f"{type(unwrapped).__name__} exposes no open-loop basis policy (theta_shape with "
            f"rollout_cost(theta, seed) or basis_policy(theta)), and {exc}"
        ) from None
    return generic.theta_shape, None, None, generic


class EnvRollout:
    """Pure ``rollout(theta, seed) -> cost`` over a registered env (built lazily per process).

    The env instance is private to this object and never shared between threads; each
    call resets it with ``seed``, so calls are independent of each other and of order.

    Parameters
    ----------
    env_id : str
    env_kwargs : dict, optional
    n_basis : int
        Bases per action dimension of the generic :class:`GaussianBasisPolicy`, used only
        when the env has no open-loop basis policy of its own.
    """

    def __init__(self, env_id: str, env_kwargs: dict | None = None, n_basis: int = 5) -> None:
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs or {})
        self.n_basis = n_basis
        self._env = None

    def __getstate__(self) -> dict:
        return {
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
            "n_basis": self.n_basis,
            "_env": None,
        }

    def _ensure(self) -> Any:
        if self._env is None:
            import gymnasium

            import spil.envs  # noqa: F401  (registers the spil/ ids)

            self._env = gymnasium.make(self.env_id, **self.env_kwargs)
            try:
                api = _env_policy_api(self._env.unwrapped, self.n_basis)
            except Exception:
                self.close()
                raise
            self.theta_shape, self._cost, self._basis, self._generic = api
        return self._env

    def __call__(self, theta: ArrayLike, seed: int = 0) -> float:
        env = self._ensure()
        theta = np.asarray(theta, dtype=np.float64).reshape(self.theta_shape)
        if self._cost is not None:
            return float(self._cost(theta, seed))
        obs, _ = env.reset(seed=int(seed))
        if self._generic is not None:
            policy = self._generic.actions(theta, episode_length(env))
        else:
            assert self._basis is not None  # _env_policy_api gives one of the three
            policy = self._basis(theta)
        if not callable(policy):
            actions = np.asarray(policy)
            policy = actions.__getitem__
        total, t = 0.0, 0
        while True:
            obs, reward, terminated, truncated, _ = env.step(policy(t))
            total += float(reward)
            t += 1
            if terminated or truncated:
                return -total

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


@dataclass(frozen=True)
class EnvProblem:
    """A registered spil env id (and kwargs) as an optimisation problem.

    ``n_basis`` sets the bases per action dimension of the generic
    :class:`GaussianBasisPolicy` (envs with their own basis policy ignore it).
    """

    env_id: str
    env_kwargs: tuple = field(default=())
    name: str = ""
    n_basis: int = 5

    def __post_init__(self) -> None:
        if not self.name:
            suffix = "".join(f"_{k}{v}" for k, v in sorted(self.env_kwargs))
            if self.n_basis != 5:
                suffix += f"_basis{self.n_basis}"
            object.__setattr__(self, "name", self.env_id.replace("/", "_") + suffix)

    @property
    def kwargs(self) -> dict:
        return dict(self.env_kwargs)

    def make_rollout(self) -> EnvRollout:
        """The pure ``rollout(theta, seed) -> cost`` (builds its env on first call)."""
        return EnvRollout(self.env_id, self.kwargs, n_basis=self.n_basis)

    @cached_property
    def _info(self) -> tuple[tuple[int, ...], int | None]:
        roll = self.make_rollout()
        env = roll._ensure()
        try:
            env.reset(seed=0)
            T = episode_length(env)
        except (TypeError, ValueError):
            T = None
        finally:
            shape = roll.theta_shape
            roll.close()
        return shape, T

    @property
    def theta_shape(self) -> tuple[int, ...]:
        return self._info[0]

    @property
    def T(self) -> int | None:
        """Steps per episode (``None`` if the env does not declare it)."""
        return self._info[1]

    def block_labels(self) -> np.ndarray:
        """Per-action-dimension block labels of ``Theta`` (see :func:`joint_block_labels`)."""
        n_basis, n_joints = self.theta_shape
        return joint_block_labels(n_basis, n_joints)


#: Anything :func:`make_problem` returns.
Problem = ToyProblem | ICubTaskProblem | EnvProblem

#: The thesis's exploration, ``Sigma_eps = 1e-2 I`` (Sec. 10.3).
THESIS_COVARIANCE = 1e-2
#: Standard deviations :func:`calibrate_exploration` tries, largest first.
CALIBRATION_STDS = (0.1, 0.03, 0.01, 0.003, 0.001)


def calibrate_exploration(
    rollout: Callable[[np.ndarray, int], float],
    theta_shape: tuple[int, ...],
    *,
    stds: tuple[float, ...] = CALIBRATION_STDS,
    n_probes: int = 3,
    tolerance: float = 0.25,
    seed: int = 0,
) -> dict:
    """The largest isotropic exploration that keeps rollouts near the cost at ``Theta = 0``.

    The thesis's ``Sigma_eps = 1e-2 I`` is a standard deviation of 0.1 in the units of the
    iCub policy's parameters; the generic :class:`GaussianBasisPolicy` works in units of the
    action box's half-width, and how far such an action moves the robot depends on the env
    (on the KUKA ``joint_tanh`` envs a full action is half the tanh joint range, and a
    standard deviation of 0.1 already makes every sample cost 10-30 times the plain policy's
    ``|J|``; on ``cartesian_residual`` it changes the cost by < 0.1 %). This picks, for each
    std ``s`` in ``stds`` (largest first), ``n_probes`` perturbations ``eps ~ N(0, s^2 I)``
    and accepts the first ``s`` whose median cost is at most
    ``J(0) + tolerance * |J(0)|``: exploration large enough to matter, small enough that the
    weighted mean is not dragged to the least bad of a set of wrecked samples. Measured on
    ``spil/KukaWriting-v0`` with ``action_type="joint_tanh"`` (``J(0) = -8141``): the
    median of 3 probes is about 3.5e4 at 0.03, -5.2e3 at 0.01 and -7.8e3 at 0.003, which is
    the std chosen.

    Parameters
    ----------
    rollout : callable ``(theta (n,), seed) -> cost``
    theta_shape : tuple
        Shape of ``Theta``; the probes are its flattening, ``n = prod(theta_shape)``.
    stds : tuple of float
        Candidates, tried in the given order; the last is returned if none passes.
    n_probes : int
        Rollouts per candidate (they do not count towards a run's budget; the result
        reports how many were spent).
    tolerance : float
        Allowed median cost increase, relative to ``|J(0)|`` (default 0.25).
    seed : int
        Seeds the perturbations and the probe rollouts.

    Returns
    -------
    dict
        ``{"covariance": s**2, "std": s, "plain_cost": J(0), "probes": {str(s): costs},
        "rollouts": n}``.
    """
    from spil._util.checks import check_int, check_positive

    n_probes = check_int(n_probes, "n_probes", 1)
    tolerance = check_positive(tolerance, "tolerance")
    if not stds:
        raise ValueError("stds must hold at least one standard deviation")
    stds = tuple(check_positive(v, "stds") for v in stds)
    rng = np.random.default_rng(seed)
    n = int(np.prod(theta_shape))
    plain = float(rollout(np.zeros(n), seed))
    bound = plain + tolerance * abs(plain)
    probes: dict[str, list[float]] = {}
    chosen = stds[-1]
    for std in stds:
        costs = [float(rollout(std * rng.standard_normal(n), seed)) for _ in range(n_probes)]
        probes[repr(std)] = costs
        finite = [c for c in costs if np.isfinite(c)]
        if len(finite) == len(costs) and np.median(finite) <= bound:
            chosen = std
            break
    return {
        "covariance": chosen**2,
        "std": chosen,
        "plain_cost": plain,
        "probes": probes,
        "rollouts": 1 + n_probes * len(probes),
    }


def default_exploration(problem: Problem, rollout: Callable | None = None) -> dict:
    """The default PI^BB exploration of ``problem``.

    The thesis's ``1e-2`` (``"source": "thesis"``) on the iCub task and the toy cost, whose
    parameters are the thesis's; :func:`calibrate_exploration` (``"source": "calibrated"``)
    on any other env, driven by the generic :class:`GaussianBasisPolicy` or its own.
    """
    if isinstance(problem, (ToyProblem, ICubTaskProblem)):
        return {"covariance": THESIS_COVARIANCE, "source": "thesis"}
    rollout = problem.make_rollout() if rollout is None else rollout
    report = calibrate_exploration(rollout, problem.theta_shape)
    return {**report, "source": "calibrated"}


def make_problem(name: str, env_kwargs: dict | None = None, *, n_basis: int = 5) -> Problem:
    """The problem called ``name``.

    Parameters
    ----------
    name : str
        ``"toy"``: :class:`ToyProblem`; ``"spil/ICubSequencing-v0"`` (or ``"icub"``):
        :class:`ICubTaskProblem`; any other name is taken as a registered env id
        (:class:`EnvProblem`, e.g. ``"spil/KukaWriting-v0"``).
    env_kwargs : dict, optional
        Options of the env (or of the iCub task, e.g. ``{"n_basis": 10}``).
    n_basis : int
        Bases per action dimension of the generic :class:`GaussianBasisPolicy`, for envs
        without an open-loop basis policy of their own.

    Returns
    -------
    ToyProblem, ICubTaskProblem or EnvProblem

    Raises
    ------
    spil.policy_search._env_checks.EnvIdError
        For a name that is no registered env id.
    TypeError, ValueError
        For env kwargs the env refuses (its own validation: the env is built once).
    """
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise TypeError(f"env_kwargs must be a dict, got {type(env_kwargs).__name__}")
    items = tuple(sorted((env_kwargs or {}).items()))
    if name in ("toy", "toy_sequencing"):
        if items:
            raise ValueError(f"the toy problem takes no env_kwargs, got {dict(items)}")
        return ToyProblem()
    if name in ("icub", "spil/ICubSequencing-v0"):
        return ICubTaskProblem(items)
    _check_env_kwargs(name, items)
    return EnvProblem(name, items, n_basis=n_basis)
