"""Trajectory priors for the environments: adapters around the spil estimators.

An environment needs, at every control step of an episode, the prior's desired
tool position ``mu(t)`` (3,), its velocity (3,) and covariance ``Sigma(t)`` (3, 3),
and it needs a prior adapted to via-points at reset. :class:`TrajectoryPrior` is
that interface; :meth:`TrajectoryPrior.track` evaluates it on a whole phase grid
in one batched estimator call, so that no estimator runs inside ``step``.

Two adapters:

* :class:`EuclideanEstimatorPrior` wraps
  :class:`spil.imitation.estimator.StructuredPredictionEstimator` fitted on a
  :class:`~spil.imitation.reference.ReferenceTrajectory` (``D``-dimensional outputs),
  optionally mapped into the world by an :class:`AffineEmbedding` (a planar letter
  placed on a board).
* :class:`ManifoldEstimatorPrior` wraps
  :class:`spil.imitation.manifolds.estimator.ManifoldStructuredPredictionEstimator`
  on a :class:`~spil.imitation.manifolds.sphere.Sphere` given in world coordinates.

Phase and time: the estimators' input is the normalised time ``s in [0, 1]`` of
the reference; an episode of duration ``T`` plays it at ``t = s T``, so
velocities are ``d mu / d s / T``. Via-points are given in episode time (s).

Via-points with a velocity. The position-only estimators cannot constrain a
derivative, so a via-point ``(t_v, p_v, v_v)`` becomes the two position
constraints ``p_v -+ v_v delta / 2`` at ``t_v -+ delta / 2`` (a central
difference, ``delta = 0.02 T`` by default), which fixes the mean's secant
velocity over ``delta`` to ``v_v``.

Covariance floor. LASA demonstrations converge to one end point, where the GMR
covariance collapses to the GMM's ``reg_covar``; a prior that certain would
turn the log-likelihood reward into a wall. World covariances are therefore
floored at ``covariance_floor**2`` per eigenvalue (default (2 mm)^2, about the
controller's tracking accuracy).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from spil._util.checks import as_float_array, check_positive
from spil._util.linalg import symmetrize
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.via_points import ViaPoint

if TYPE_CHECKING:
    from spil.imitation.estimator import StructuredPredictionEstimator
    from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
    from spil.imitation.manifolds.reference import ManifoldReference
    from spil.imitation.manifolds.sphere import Sphere

_LOG_2PI = float(np.log(2.0 * np.pi))


# The environments' via-points are the library's one via-point type, with the input in
# episode seconds; the old name stays an alias.
ViaPointSpec = ViaPoint


# s: via-points closer in time than this are at one time (a control step is >= 0.5 ms).
MIN_VIA_POINT_GAP = 1e-4


def parse_via_points(
    via_points: ViaPoint | tuple | dict | Sequence[ViaPoint | tuple | dict] | None,
    duration: float,
) -> tuple[ViaPoint, ...]:
    """Accept ``None``, one via-point or a sequence of them.

    Each via-point is a :class:`spil.imitation.via_points.ViaPoint` (input: the time),
    a tuple ``(time, position[, velocity])`` or a dict with keys ``"time"``, ``"position"``
    and optionally ``"velocity"``; ``time`` in seconds within ``[0, duration]``, positions
    (3,) in metres (world). The prior's ``via_weight`` sets how hard they are, so a
    ViaPoint given here must leave ``covariance`` and ``weight`` at their defaults.
    Two via-points less than :data:`MIN_VIA_POINT_GAP` (0.1 ms) apart in time are refused
    (a ``ValueError`` naming both), whatever the task: the writing prior's hard via-points
    have no solution there, and the polishing prior's soft ones would silently average
    them.
    """
    if via_points is None:
        return ()
    if isinstance(via_points, (ViaPoint, dict)) or (
        isinstance(via_points, tuple) and len(via_points) in (2, 3) and np.isscalar(via_points[0])
    ):
        via_points = [via_points]
    out = []
    for i, vp in enumerate(via_points):
        if isinstance(vp, ViaPoint):
            if vp.covariance is not None or vp.velocity_covariance is not None or not vp.is_hard:
                raise ValueError(
                    f"via_points[{i}]: the prior's via_weight sets how hard via-points are; "
                    "leave the ViaPoint's covariance and weight at their defaults"
                )
            if vp.position is None:
                raise ValueError(f"via_points[{i}] needs a position")
            t, p, v = vp.time, vp.position, vp.velocity
        elif isinstance(vp, dict):
            unknown = set(vp) - {"time", "position", "velocity"}
            if unknown or "time" not in vp or "position" not in vp:
                raise ValueError(
                    f"via_points[{i}] must have keys 'time', 'position' and optionally "
                    f"'velocity', got {sorted(vp)}"
                )
            t, p, v = vp["time"], vp["position"], vp.get("velocity")
        elif isinstance(vp, (tuple, list)) and len(vp) in (2, 3):
            t, p, v = vp[0], vp[1], (vp[2] if len(vp) == 3 else None)
        else:
            raise TypeError(
                f"via_points[{i}] must be (time, position[, velocity]) or a dict, got {vp!r}"
            )
        t = float(as_float_array(t, f"via_points[{i}].time", ndim=0))
        if not 0.0 <= t <= duration:
            raise ValueError(f"via_points[{i}].time must lie in [0, {duration}] s, got {t}")
        p = as_float_array(p, f"via_points[{i}].position", shape=(3,))
        if v is not None:
            v = as_float_array(v, f"via_points[{i}].velocity", shape=(3,))
        out.append(ViaPoint(np.atleast_1d(t), p, v))
    order = sorted(range(len(out)), key=lambda i: out[i].time)
    for i, j in zip(order, order[1:]):
        if out[j].time - out[i].time < MIN_VIA_POINT_GAP:
            raise ValueError(
                f"via_points[{i}] and via_points[{j}] are at the same time "
                f"({out[i].time:g} s and {out[j].time:g} s, less than {MIN_VIA_POINT_GAP:g} s "
                "apart): the tool cannot be at two points at once; merge them"
            )
    return tuple(out[i] for i in order)


def via_position(vp: ViaPoint) -> np.ndarray:
    """The position of a parsed via-point (:func:`parse_via_points` gives every one)."""
    if vp.position is None:
        raise ValueError(f"via-point at {vp.time} s has no position")
    return vp.position


@dataclass(frozen=True)
class PriorTrack:
    """A prior evaluated on an episode's phase grid ``s_k = k / K``, ``k = 0..K``.

    Attributes
    ----------
    times : ndarray (K + 1,)
        Episode times (s).
    means : ndarray (K + 1, 3)
        Desired tool positions (m).
    velocities : ndarray (K + 1, 3)
        ``d mu / d t`` (m/s).
    covariances : ndarray (K + 1, 3, 3)
        SPD covariances (m^2).
    cholesky : ndarray (K + 1, 3, 3)
        Lower Cholesky factors of ``covariances``.
    tril : ndarray (K + 1, 6)
        Their lower triangles, row by row (``cholesky[k][np.tril_indices(3)]``), derived.
    log_norm : ndarray (K + 1,)
        ``log N(mu_k | mu_k, Sigma_k)``, the normalising constants, derived.
    time_floats : list of float
        ``times`` as Python floats, derived.
    segments : ndarray (K, 12)
        Step ``k``'s segment ``[mu_k, mu_k+1, v_k, v_k+1]``, what the action types
        interpolate over the step's physics ticks, derived.
    """

    times: np.ndarray
    means: np.ndarray
    velocities: np.ndarray
    covariances: np.ndarray
    cholesky: np.ndarray
    # derived in __post_init__
    tril: np.ndarray = field(init=False, repr=False, compare=False)
    log_norm: np.ndarray = field(init=False, repr=False, compare=False)
    time_floats: list[float] = field(init=False, repr=False, compare=False)
    segments: np.ndarray = field(init=False, repr=False, compare=False)
    _log_norm: list[float] = field(init=False, repr=False, compare=False)
    _means: list[list[float]] = field(init=False, repr=False, compare=False)
    _chol: list[list[list[float]]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        log_norm = -0.5 * (3 * _LOG_2PI) - np.log(np.diagonal(self.cholesky, axis1=1, axis2=2)).sum(
            axis=1
        )
        object.__setattr__(self, "log_norm", log_norm)
        object.__setattr__(self, "_log_norm", log_norm.tolist())
        object.__setattr__(self, "time_floats", self.times.tolist())
        # Plain floats for the per-step reward (a 3x3 substitution costs less in Python
        # than one numpy call).
        object.__setattr__(self, "_means", self.means.tolist())
        object.__setattr__(self, "_chol", self.cholesky.tolist())
        rows, cols = np.tril_indices(3)
        object.__setattr__(self, "tril", self.cholesky[:, rows, cols])
        m, v = self.means, self.velocities
        object.__setattr__(self, "segments", np.concatenate((m[:-1], m[1:], v[:-1], v[1:]), axis=1))

    def mean_floats(self, k: int) -> tuple[float, float, float]:
        """``means[k]`` as Python floats (the per-step info's arithmetic)."""
        m0, m1, m2 = self._means[k]
        return m0, m1, m2

    def log_likelihood(self, k: int, x: np.ndarray) -> float:
        """``log N(x | mu_k, Sigma_k)`` for a tool position ``x`` (3,).

        The Mahalanobis term is ``||z||^2`` with ``L_k z = x - mu_k`` solved by forward
        substitution (no inverse is formed), written out for the 3x3 lower factor:
        ``z_0 = r_0 / L_00``, ``z_1 = (r_1 - L_10 z_0) / L_11``,
        ``z_2 = (r_2 - L_20 z_0 - L_21 z_1) / L_22``.
        """
        (l00, _, _), (l10, l11, _), (l20, l21, l22) = self._chol[k]
        m0, m1, m2 = self._means[k]
        x0, x1, x2 = np.asarray(x, dtype=float).tolist()
        z0 = (x0 - m0) / l00
        z1 = ((x1 - m1) - l10 * z0) / l11
        z2 = ((x2 - m2) - l20 * z0 - l21 * z1) / l22
        return self._log_norm[k] - 0.5 * (z0 * z0 + z1 * z1 + z2 * z2)


class TrajectoryPrior(ABC):
    """A time-indexed Gaussian prior over the tool position, in world coordinates.

    Attributes
    ----------
    duration : float
        Episode duration the phase ``[0, 1]`` is played over (s).
    covariance_floor : float
        Minimum standard deviation per eigen-direction (m).
    via_points : tuple of ViaPoint
        Via-points this prior was adapted to.
    """

    duration: float
    covariance_floor: float
    via_points: tuple[ViaPoint, ...] = ()

    @abstractmethod
    def predict(self, phases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World means ``(Q, 3)`` and covariances ``(Q, 3, 3)`` at phases ``(Q,)``."""

    @abstractmethod
    def with_via_points(
        self, via_points: ViaPoint | tuple | dict | Sequence[ViaPoint | tuple | dict] | None
    ) -> TrajectoryPrior:
        """A new prior adapted to ``via_points`` (see :func:`parse_via_points`)."""

    @abstractmethod
    def with_duration(self, duration: float) -> TrajectoryPrior:
        """The same prior played over another duration (s)."""

    def velocities(self, phases: np.ndarray, means: np.ndarray) -> np.ndarray:
        """``d mu / d t`` (Q, 3) by differences over a sorted phase grid (overridable)."""
        return np.gradient(means, phases * self.duration, axis=0)

    def track(self, n_steps: int) -> PriorTrack:
        """Evaluate on ``n_steps + 1`` uniform phases in one batched call."""
        phases = np.linspace(0.0, 1.0, int(n_steps) + 1)
        means, covs = self.predict(phases)
        covs = _floor(symmetrize(covs), self.covariance_floor**2)
        return PriorTrack(
            times=phases * self.duration,
            means=means,
            velocities=self.velocities(phases, means),
            covariances=covs,
            cholesky=np.linalg.cholesky(covs),
        )

    # Point queries (plotting, tests); environments use :meth:`track`.
    def mean(self, phase: float) -> np.ndarray:
        return self.predict(np.array([float(phase)]))[0][0]

    def covariance(self, phase: float) -> np.ndarray:
        cov = self.predict(np.array([float(phase)]))[1]
        return _floor(symmetrize(cov), self.covariance_floor**2)[0]


def _floor(covs: np.ndarray, floor: float) -> np.ndarray:
    lam, vec = np.linalg.eigh(covs)
    return symmetrize((vec * np.maximum(lam, floor)[:, None, :]) @ np.swapaxes(vec, 1, 2))


def _expand_velocity_constraints(
    vps: Sequence[ViaPoint], duration: float, delta_fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """Via-points as (phases (J,), world positions (J, 3)), velocities as central differences."""
    phases, points = [], []
    half = 0.5 * delta_fraction
    for vp in vps:
        s = vp.time / duration
        p = via_position(vp)
        if vp.velocity is None:
            phases.append(s)
            points.append(p)
            continue
        step = vp.velocity * (half * duration)
        lo, hi = max(s - half, 0.0), min(s + half, 1.0)
        phases += [lo, hi]
        points += [p - step * (s - lo) / half, p + step * (hi - s) / half]
    return np.asarray(phases, dtype=float), np.asarray(points, dtype=float).reshape(-1, 3)


@dataclass(frozen=True)
class AffineEmbedding:
    """``world = origin + basis @ y`` for estimator outputs ``y`` (D,), plus a normal variance.

    Parameters
    ----------
    origin : (3,)
        World position of ``y = 0`` (m).
    basis : (3, D)
        Columns: world directions of the output axes, already scaled (m per output unit).
    normal_std : float
        Standard deviation added along the directions orthogonal to ``basis`` (m), so
        that the world covariance is SPD even for planar outputs.
    """

    origin: np.ndarray
    basis: np.ndarray
    normal_std: float = 1e-3
    _normal_cov: np.ndarray = field(init=False, repr=False, compare=False)
    _pinv: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        origin = as_float_array(self.origin, "origin", shape=(3,))
        basis = as_float_array(self.basis, "basis", ndim=2)
        if basis.shape[0] != 3 or basis.shape[1] > 3:
            raise ValueError(f"basis must have shape (3, D) with D <= 3, got {basis.shape}")
        if np.linalg.matrix_rank(basis) != basis.shape[1]:
            raise ValueError("basis must have full column rank")
        q, _ = np.linalg.qr(basis, mode="complete")
        normal = q[:, basis.shape[1] :]
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "basis", basis)
        object.__setattr__(self, "_normal_cov", self.normal_std**2 * normal @ normal.T)
        object.__setattr__(self, "_pinv", np.linalg.pinv(basis))

    def to_world(self, means: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.origin + means @ self.basis.T
        c = np.einsum("ia,qab,jb->qij", self.basis, covs, self.basis) + self._normal_cov
        return m, c

    def from_world(self, points: np.ndarray) -> np.ndarray:
        """Least-squares inverse (points off the embedded plane are projected), (J, D)."""
        return (np.asarray(points, dtype=float) - self.origin) @ self._pinv.T


class EuclideanEstimatorPrior(TrajectoryPrior):
    """The structured-prediction estimator on a reference, mapped into the world.

    Parameters
    ----------
    reference : ReferenceTrajectory
        Inputs: normalised time ``(N, 1)`` in ``[0, 1]``.
    embedding : AffineEmbedding
        Output-to-world map.
    duration : float
        Episode duration (s).
    estimator_params : dict, optional
        Keyword arguments of :class:`~spil.imitation.estimator.StructuredPredictionEstimator`
        (default KL mode, ``reg = 1e-6`` and ``kappa = 6 T_ref^2``: the thesis's
        ``kappa = 6`` applies to time in seconds, and the reference's input is the phase
        ``t / T_ref``; ``kappa = 6`` on the phase would smooth a 5 s letter away).
    via_weight : float
        Repetition weight ``w_j`` of a via-point (eqs. 6.4-6.6); ``inf`` (default) makes
        it a hard constraint.
    covariance_floor : float
        See the module docstring (m).
    velocity_delta : float
        Width of the central difference of a via-velocity, as a fraction of the phase.

    Notes
    -----
    Via-points go through :meth:`StructuredPredictionEstimator.with_via_points`
    (the fitted kernel system is bordered by the via rows, no refit), always from the
    un-adapted estimator, so adapting twice equals adapting once to all via-points.
    ``self`` is left untouched.
    """

    def __init__(
        self,
        reference: ReferenceTrajectory,
        embedding: AffineEmbedding,
        duration: float,
        *,
        estimator_params: dict | None = None,
        via_weight: float = np.inf,
        covariance_floor: float = 2e-3,
        velocity_delta: float = 0.02,
        _via_points: tuple[ViaPoint, ...] = (),
        _estimator: StructuredPredictionEstimator | None = None,
        _base_estimator: StructuredPredictionEstimator | None = None,
    ) -> None:
        from spil.imitation.estimator import StructuredPredictionEstimator

        if not isinstance(reference, ReferenceTrajectory):
            raise TypeError(
                f"reference must be a ReferenceTrajectory, got {type(reference).__name__}"
            )
        if not isinstance(embedding, AffineEmbedding):
            raise TypeError(f"embedding must be an AffineEmbedding, got {type(embedding).__name__}")
        if embedding.basis.shape[1] != reference.output_dim:
            raise ValueError(
                f"embedding maps {embedding.basis.shape[1]}-D outputs, the reference has "
                f"{reference.output_dim}"
            )
        self.reference = reference
        self.embedding = embedding
        self.duration = check_positive(duration, "duration")
        ref_duration = reference.duration if reference.duration is not None else 1.0
        params: dict[str, Any] = {"kappa": 6.0 * ref_duration**2, "reg": 1e-6, "mode": "kl"}
        params.update(estimator_params or {})
        self.estimator_params = params
        if not (via_weight > 0):
            raise ValueError(f"via_weight must be > 0 (inf: hard constraint), got {via_weight}")
        self.via_weight = float(via_weight)
        self.covariance_floor = check_positive(covariance_floor, "covariance_floor")
        self.velocity_delta = check_positive(velocity_delta, "velocity_delta")
        self.via_points = tuple(_via_points)
        if _base_estimator is None:
            _base_estimator = StructuredPredictionEstimator(**params).fit(reference)
        self.base_estimator_ = _base_estimator
        self.estimator_ = _base_estimator if _estimator is None else _estimator

    def _kwargs(self) -> dict:
        return dict(
            estimator_params=self.estimator_params,
            via_weight=self.via_weight,
            covariance_floor=self.covariance_floor,
            velocity_delta=self.velocity_delta,
        )

    def predict(self, phases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        means, covs = self.estimator_.predict(np.asarray(phases, dtype=float))
        return self.embedding.to_world(means, covs)

    def with_duration(self, duration: float) -> EuclideanEstimatorPrior:
        base = EuclideanEstimatorPrior(
            self.reference,
            self.embedding,
            duration,
            **self._kwargs(),
            _base_estimator=self.base_estimator_,
        )
        return base.with_via_points(self.via_points) if self.via_points else base

    def with_via_points(
        self, via_points: ViaPoint | tuple | dict | Sequence[ViaPoint | tuple | dict] | None
    ) -> EuclideanEstimatorPrior:
        vps = parse_via_points(via_points, self.duration)
        if not vps:
            return self
        all_vps = parse_via_points(self.via_points + vps, self.duration)  # sorted, gaps checked
        phases, world = _expand_velocity_constraints(all_vps, self.duration, self.velocity_delta)
        outputs = self.embedding.from_world(world)
        est = self.base_estimator_.with_via_points(
            [
                ViaPoint(np.array([s]), position=y, weight=self.via_weight)
                for s, y in zip(phases, outputs)
            ]
        )
        return EuclideanEstimatorPrior(
            self.reference,
            self.embedding,
            self.duration,
            **self._kwargs(),
            _via_points=all_vps,
            _estimator=est,
            _base_estimator=self.base_estimator_,
        )


class ManifoldEstimatorPrior(TrajectoryPrior):
    """The manifold structured-prediction estimator (Algorithm 3) on a world-frame sphere.

    Parameters
    ----------
    reference : spil.imitation.manifolds.reference.ManifoldReference
        Reference on a :class:`~spil.imitation.manifolds.sphere.Sphere` whose centre and
        radius are the ball's, in world coordinates (m); inputs are normalised time.
    duration : float
        Episode duration (s).
    estimator_params : dict, optional
        Keyword arguments of the estimator besides the manifold (default ``reg = 1e-6``,
        ``kappa = 6 T_ref^2``, the thesis's ``kappa = 6`` for time in seconds).
    normal_std : float
        Standard deviation added along the sphere normal (m): the estimator's
        covariances are tangent (rank 2); the reward needs a 3-D SPD covariance.
    via_weight, covariance_floor, velocity_delta
        As for :class:`EuclideanEstimatorPrior`. Via-points off the sphere are
        projected radially onto it.
    """

    def __init__(
        self,
        reference: ManifoldReference,
        duration: float,
        *,
        estimator_params: dict | None = None,
        normal_std: float = 1e-3,
        via_weight: float = 1e6,
        covariance_floor: float = 2e-3,
        velocity_delta: float = 0.02,
        _via_points: tuple[ViaPoint, ...] = (),
        _estimator: ManifoldStructuredPredictionEstimator | None = None,
        _base_estimator: ManifoldStructuredPredictionEstimator | None = None,
    ) -> None:
        from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
        from spil.imitation.manifolds.reference import ManifoldReference

        if not isinstance(reference, ManifoldReference):
            raise TypeError(
                f"reference must be a ManifoldReference, got {type(reference).__name__}"
            )
        self.reference = reference
        self.manifold = cast("Sphere", reference.manifold)  # the ball (centre and radius)
        self.duration = check_positive(duration, "duration")
        ref_duration = reference.duration if reference.duration is not None else 1.0
        params: dict[str, Any] = {"kappa": 6.0 * ref_duration**2, "reg": 1e-6}
        params.update(estimator_params or {})
        self.estimator_params = params
        self.normal_std = check_positive(normal_std, "normal_std")
        self.via_weight = check_positive(via_weight, "via_weight")
        self.covariance_floor = check_positive(covariance_floor, "covariance_floor")
        self.velocity_delta = check_positive(velocity_delta, "velocity_delta")
        self.via_points = tuple(_via_points)
        if _base_estimator is None:
            _base_estimator = ManifoldStructuredPredictionEstimator(
                self.manifold, **self.estimator_params
            ).fit(reference)
        self.base_estimator_ = _base_estimator
        self.estimator_ = _base_estimator if _estimator is None else _estimator

    def _kwargs(self) -> dict:
        return dict(
            estimator_params=self.estimator_params,
            normal_std=self.normal_std,
            via_weight=self.via_weight,
            covariance_floor=self.covariance_floor,
            velocity_delta=self.velocity_delta,
        )

    def predict(self, phases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        means, covs = self.estimator_.predict(np.asarray(phases, dtype=float))[:2]
        n = (means - self.manifold.center) / self.manifold.radius
        covs = covs + self.normal_std**2 * n[:, :, None] * n[:, None, :]
        return means, covs

    def velocities(self, phases: np.ndarray, means: np.ndarray) -> np.ndarray:
        """Tangent central differences ``(Log_mu_k(mu_k+1) - Log_mu_k(mu_k-1)) / (2 dt)``."""
        m = self.manifold
        t = phases * self.duration
        fwd = m.log(means[:-1], means[1:])  # at k, towards k + 1
        bwd = m.log(means[1:], means[:-1])  # at k + 1, towards k
        vel = np.zeros_like(means)
        dt = np.diff(t)[:, None]
        vel[1:-1] = (fwd[1:] - bwd[:-1]) / (dt[1:] + dt[:-1])
        vel[0] = fwd[0] / dt[0]
        vel[-1] = -bwd[-1] / dt[-1]
        return vel

    def with_duration(self, duration: float) -> ManifoldEstimatorPrior:
        base = ManifoldEstimatorPrior(
            self.reference, duration, **self._kwargs(), _base_estimator=self.base_estimator_
        )
        return base.with_via_points(self.via_points) if self.via_points else base

    def with_via_points(
        self, via_points: ViaPoint | tuple | dict | Sequence[ViaPoint | tuple | dict] | None
    ) -> ManifoldEstimatorPrior:
        vps = parse_via_points(via_points, self.duration)
        if not vps:
            return self
        all_vps = parse_via_points(self.via_points + vps, self.duration)  # sorted, gaps checked
        phases, world = _expand_velocity_constraints(all_vps, self.duration, self.velocity_delta)
        est = self.base_estimator_.with_via_points(
            phases, self.manifold.project(world), weight=self.via_weight
        )
        return ManifoldEstimatorPrior(
            self.reference,
            self.duration,
            **self._kwargs(),
            _via_points=all_vps,
            _estimator=est,
            _base_estimator=self.base_estimator_,
        )
