"""Discrete dynamic movement primitive (DMP), Eqs. (11.3)-(11.8).

The primitive is assembled from four separate pieces, as in dmpbbo:

* the canonical system (:class:`~spil.imitation.dmp.canonical.CanonicalSystem`, Eq. 11.8),
  one for all degrees of freedom;
* the forcing-term function approximator
  (:class:`~spil.imitation.dmp.forcing.NormalizedGaussianBasis`, Eqs. 11.5-11.7);
* the transformation system with goal dynamics
  (:class:`~spil.imitation.dmp.transformation.SpringDamperSystem`, Eqs. 11.3-11.4),
  one spring-damper per degree of freedom, vectorised;
* an output map from the integration space to the commanded space: the identity
  for the DMP, the tanh joint map of Eq. (11.1) for the CDMP
  (:class:`~spil.imitation.dmp.cdmp.CDMP` is this class with that map).

Goal scaling and the ``g == y0`` degeneracy
-------------------------------------------
Eq. (11.6) multiplies the forcing term by ``(g_t - y0)``.  If the demonstration
ends where it starts, that factor is zero and no weights can reproduce it.  We
write the factor relative to the demonstration,

    f = ((g_t - y0) / a) * sum_j w_j Psi_j(s) s / sum_k Psi_k(s),   a = g_demo - y0_demo,

which is Eq. (11.6) with ``Theta = w / a`` whenever ``a != 0``, makes the factor 1
on the demonstration, and gives ``w`` the units of the forcing term (so a weight
perturbation means the same for every degree of freedom).  A degree of freedom
whose demonstrated amplitude satisfies ``|a| <= max(amplitude_tol * range, 1e-12)``
(``range`` its peak-to-peak excursion) is *not* goal-scaled: its factor is held at 1, so it
reproduces its demonstrated shape whatever the new goal.  ``amplitude_scaled_``
records which degrees of freedom are scaled.

Weights exposed to policy search
--------------------------------
:meth:`DMP.get_weights` returns the weights as a flat vector, degree-of-freedom
major (``weights_.ravel()``, shape ``(D * p,)``), followed by the ``D`` goal
coordinates in the integration space when ``learn_goal=True`` (``n_weights`` values);
:meth:`DMP.set_weights` writes such a vector back and :meth:`DMP.with_weights` returns a new
primitive with it (movement_primitives' ``get_weights`` / ``set_weights`` convention).
:meth:`DMP.rollout` accepts a batch of such vectors, ``weights=`` of shape
``(B, n_weights)``, and integrates all of them at once. ``get_params`` returns the
hyperparameters, as for every spil estimator (:mod:`spil.imitation.base`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_choice, check_positive
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.dmp.canonical import CanonicalSystem
from spil.imitation.dmp.forcing import NormalizedGaussianBasis, lwr_weights, ridge_weights
from spil.imitation.dmp.output_map import IdentityMap
from spil.imitation.dmp.transformation import SpringDamperSystem, goal_trajectory

if TYPE_CHECKING:
    from spil.imitation.dmp.tanh_space import TanhJointMap

PARAM_LIMIT = 1e100
"""Weights are saturated at this magnitude before use so that no finite input overflows."""

MAX_STEPS = 10_000_000
"""Most samples one rollout may have: beyond it the arrays would not fit in memory."""

_TAU_RANGE = (1e-6, 1e6)

Coupling = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Rollout:
    """Result of :meth:`DMP.rollout`.

    Arrays have shape ``(T, D)``, or ``(B, T, D)`` for a batched rollout.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Time stamps (seconds), starting at 0.
    position, velocity, acceleration : ndarray
        Commanded trajectory in the output space (joint space for a CDMP).
    internal_position, internal_velocity, internal_acceleration : ndarray
        The same in the space the transformation system is integrated in
        (tanh space for a CDMP), real-time derivatives.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    internal_position: np.ndarray
    internal_velocity: np.ndarray
    internal_acceleration: np.ndarray


@dataclass(eq=False, repr=False)
class DMP(BaseEstimator):
    """Discrete DMP learned from one demonstration (Ijspeert et al., 2013), Eqs. (11.3)-(11.8).

    Parameters
    ----------
    n_basis : int
        Number of Gaussian kernels ``p`` of the forcing term.
    alpha : float
        Damping gain of Eq. (11.3).
    beta : float, optional
        Stiffness ratio; default ``alpha / 4`` (critical damping).
    alpha_s : float, optional
        Canonical-system decay of Eq. (11.8); default ``alpha / 3``.
    alpha_g : float, optional
        Goal-dynamics gain of Eq. (11.4); default ``alpha / 2``.
    overlap : float
        Height at which neighbouring kernels cross.
    method : {"ridge", "lwr"}
        Weight estimator (see :mod:`spil.imitation.dmp.forcing`).
    reg : float
        Regularisation per demonstration sample.
    amplitude_tol : float
        Relative demonstrated amplitude below which a degree of freedom is not
        goal-scaled (see the module docstring).
    learn_goal : bool
        Append the goal (integration space) to the parameter vector.
    output_map : object, optional
        Output map (``IdentityMap`` by default); see :mod:`spil.imitation.dmp.output_map`.

    Attributes
    ----------
    weights_ : ndarray, shape (D, p)
    start_, goal_ : ndarray, shape (D,)
        Demonstrated start and goal, output space.
    internal_start_, internal_goal_ : ndarray, shape (D,)
        The same in the integration space.
    amplitude_ : ndarray, shape (D,)
        Demonstrated ``g - y0`` in the integration space.
    amplitude_scaled_ : ndarray of bool, shape (D,)
    tau_ : float
        Demonstrated duration (s); the default temporal scaling.
    dt_ : float
        Median demonstrated sampling step (s); the default rollout step.

    Notes
    -----
    Integration is exact for the spring-damper and second order for the forcing
    term; see :mod:`spil.imitation.dmp.transformation`.  Without a coupling term a
    rollout is one vectorised filter call (any batch size); with one it runs
    step by step.

    Examples
    --------
    >>> dmp = DMP(n_basis=20).fit(t, y)                 # t (T,), y (T, D)
    >>> out = dmp.rollout(goal=new_goal, tau=2 * dmp.tau_)
    >>> batch = dmp.rollout(weights=dmp.get_weights() + noise)   # noise (B, n_weights)
    """

    n_basis: int = 20
    _: KW_ONLY
    alpha: float = 25.0
    beta: float | None = None
    alpha_s: float | None = None
    alpha_g: float | None = None
    overlap: float = 0.5
    method: str = "ridge"
    reg: float = 1e-8
    amplitude_tol: float = 1e-3
    learn_goal: bool = False
    output_map: IdentityMap | TanhJointMap | None = None

    # ------------------------------------------------------------------ building blocks
    def _components(self):
        alpha = check_positive(self.alpha, "alpha")
        beta = alpha / 4.0 if self.beta is None else check_positive(self.beta, "beta")
        alpha_s = alpha / 3.0 if self.alpha_s is None else check_positive(self.alpha_s, "alpha_s")
        alpha_g = alpha / 2.0 if self.alpha_g is None else check_positive(self.alpha_g, "alpha_g")
        canonical = CanonicalSystem(alpha_s)
        basis = NormalizedGaussianBasis(self.n_basis, alpha_s, self.overlap)
        system = SpringDamperSystem(alpha, beta)
        output_map = IdentityMap() if self.output_map is None else self.output_map
        return canonical, basis, system, alpha_g, output_map

    _fitted_attribute = "weights_"
    # the learned state, all of it (with_weights builds a new primitive from it)
    _STATE = (
        "weights_",
        "internal_start_",
        "internal_goal_",
        "start_",
        "goal_",
        "amplitude_",
        "amplitude_scaled_",
        "tau_",
        "dt_",
        "n_dims_",
        "_blocks",
        "_feature_cache",
    )

    # ------------------------------------------------------------------ learning
    def fit(self, t: ArrayLike, y: ArrayLike) -> DMP:
        """Learn the forcing weights from one demonstration by linear regression.

        Velocities and accelerations are estimated with second-order finite
        differences (``numpy.gradient``) of the positions mapped into the
        integration space; the forcing target is
        ``f = tau^2 y_ddot - alpha (beta (g - y) - tau y_dot)`` (Eq. 11.3 with P = 0).
        Rollouts start at rest unless ``start_velocity`` is given, so a demonstration
        that starts moving is reproduced only after a short transient.

        Parameters
        ----------
        t : array_like, shape (T,)
            Strictly increasing time stamps (s), ``T >= 3``.
        y : array_like, shape (T, D)
            Demonstrated positions in the output space.

        Returns
        -------
        self
        """
        check_choice(self.method, "method", ("ridge", "lwr"))
        reg = check_positive(self.reg, "reg", allow_zero=True)
        amplitude_tol = check_positive(self.amplitude_tol, "amplitude_tol", allow_zero=True)
        canonical, basis, system, alpha_g, output_map = self._components()
        t = as_float_array(t, "t", ndim=1)
        if t.size < 3:
            raise ValueError(f"t must have at least 3 samples, got {t.size}")
        y = as_float_array(y, "y", shape=(t.size, None))
        if output_map.n_dims is not None and y.shape[1] != output_map.n_dims:
            raise ValueError(
                f"y must have shape (T, D) = ({t.size}, {output_map.n_dims}) to match the "
                f"output map, got {y.shape}"
            )
        steps = np.diff(t)
        if np.any(steps <= 0):
            raise ValueError("t must be strictly increasing")

        xi = output_map.to_internal(y)
        tau = float(t[-1] - t[0])
        u = (t - t[0]) / tau
        z = np.gradient(xi, u, axis=0, edge_order=2)  # dxi/du = tau * dxi/dt
        dz = np.gradient(z, u, axis=0, edge_order=2)
        start, goal = xi[0], xi[-1]
        target = dz - system.alpha * (system.beta * (goal - xi) - z)

        s = canonical.phase(u)
        if self.method == "ridge":
            weights = ridge_weights(basis.features(s), target, reg * t.size)
        else:
            weights = lwr_weights(basis.kernels(s), s, target, reg * t.size)

        amplitude = goal - start
        excursion = np.ptp(xi, axis=0)
        self.weights_ = weights
        self.internal_start_ = start.copy()
        self.internal_goal_ = goal.copy()
        self.start_ = output_map.to_output(start)
        self.goal_ = output_map.to_output(goal)
        self.amplitude_ = amplitude
        # The absolute floor keeps (g - y0) / a finite for any clipped goal (see PARAM_LIMIT).
        self.amplitude_scaled_ = np.abs(amplitude) > np.maximum(amplitude_tol * excursion, 1e-12)
        self.tau_ = tau
        self.dt_ = float(np.median(steps))
        self.n_dims_ = y.shape[1]
        self._blocks = (canonical, basis, system, alpha_g, output_map)
        self._feature_cache: dict = {}
        return self

    # ------------------------------------------------------------------ weights
    @property
    def n_weights(self) -> int:
        """Length of the flat weight vector of :meth:`get_weights`."""
        check_is_fitted(self)
        return self.weights_.size + (self.n_dims_ if self.learn_goal else 0)

    def get_weights(self) -> np.ndarray:
        """Flat weight vector ``(n_weights,)``: weights (DoF-major), then the goal if learned."""
        check_is_fitted(self)
        theta = self.weights_.ravel()
        if self.learn_goal:
            theta = np.concatenate([theta, self.internal_goal_])
        return theta.copy()

    def set_weights(self, weights: ArrayLike) -> DMP:
        """Write the flat weight vector ``weights (n_weights,)`` back (in place); returns self.

        The inverse of :meth:`get_weights`; :meth:`with_weights` leaves ``self`` unchanged.
        """
        check_is_fitted(self)
        theta = as_float_array(weights, "weights", shape=(self.n_weights,))
        nw = self.weights_.size
        self.weights_ = theta[:nw].reshape(self.weights_.shape).copy()
        if self.learn_goal:
            self.internal_goal_ = theta[nw:].copy()
            self.goal_ = self._blocks[4].to_output(self.internal_goal_)
        return self

    def with_weights(self, weights: ArrayLike) -> DMP:
        """A new primitive with the flat weight vector ``weights (n_weights,)``."""
        check_is_fitted(self)
        new = type(self)(**self.get_params())
        for name in self._STATE:
            setattr(new, name, getattr(self, name))  # arrays are replaced, never written into
        return new.set_weights(weights)

    # ------------------------------------------------------------------ rollout
    def _features(self, n_steps: int, du: float):
        key = (n_steps, du)
        cached = self._feature_cache.get(key)
        if cached is None:
            canonical, basis = self._blocks[0], self._blocks[1]
            u = np.arange(n_steps) * du
            cached = (
                u,
                basis.features(canonical.phase(u + 0.5 * du)),
                basis.features(canonical.phase(u)),
            )
            if len(self._feature_cache) > 8:
                self._feature_cache.clear()
            self._feature_cache[key] = cached
        return cached

    def _internal_point(self, value, name: str, default: np.ndarray) -> np.ndarray:
        output_map = self._blocks[4]
        if value is None:
            return default[None, :]
        arr = as_float_array(value, name, ndim=(1, 2))
        if arr.shape[-1] != self.n_dims_:
            raise ValueError(
                f"{name} must have shape (D,) or (B, D) with D = {self.n_dims_}, got {arr.shape}"
            )
        arr = output_map.to_internal(arr)
        lo, hi = output_map.internal_bounds(self.n_dims_)
        return np.atleast_2d(np.clip(arr, lo, hi))

    def rollout(
        self,
        n_steps: int | None = None,
        *,
        dt: float | None = None,
        tau: float | None = None,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        goal_start: ArrayLike | None = None,
        start_velocity: ArrayLike | None = None,
        weights: ArrayLike | None = None,
        coupling: Coupling | None = None,
    ) -> Rollout:
        """Integrate the primitive from any start, goal and temporal scaling.

        Parameters
        ----------
        n_steps : int, optional
            Number of samples ``T`` (default: enough to cover ``tau``), at most
            :data:`MAX_STEPS`.
        dt : float, optional
            Sampling step in seconds (default: the demonstration's).  Without
            ``n_steps``, ``tau / dt + 1`` must not exceed :data:`MAX_STEPS`.
        tau : float, optional
            Temporal scaling = movement duration in seconds, in ``[1e-6, 1e6]``
            (default: the demonstration's duration).
        start, goal : array_like, shape (D,) or (B, D), optional
            Start position and final goal ``g_o`` in the output space (defaults: the
            demonstration's).  A CDMP clips them into its reachable band.
        goal_start : array_like, shape (D,) or (B, D), optional
            Initial goal ``g(0)`` of the goal dynamics (11.4); default ``goal``
            (no goal transient).
        start_velocity : array_like, shape (D,) or (B, D), optional
            Initial velocity in the output space (default zero).
        weights : array_like, shape (n_weights,) or (B, n_weights), optional
            Flat weight vectors to roll out instead of the fitted ones (see
            :meth:`get_weights`); a 2-D array is integrated as one batch.
        coupling : callable, optional
            Coupling term ``P(t, y, y_dot)`` of Eq. (11.3), evaluated on the state
            of the integration space (tanh space for a CDMP): ``t`` a float,
            ``y`` and ``y_dot`` of shape ``(D,)`` (or ``(B, D)`` when batched);
            returns an array broadcastable to that shape.  It must return finite
            values.

        Returns
        -------
        Rollout
            Arrays of shape ``(T, D)``, or ``(B, T, D)`` if any input is batched.

        Raises
        ------
        ValueError
            Among others, if the rollout would have more than :data:`MAX_STEPS` samples.
        """
        check_is_fitted(self)
        tau, dt, n_steps = self._timing(n_steps, dt, tau)
        w, y0, z0, g_o, g_0 = self._internal_inputs(
            weights, start, goal, goal_start, start_velocity, tau
        )
        batched = (weights is not None and np.ndim(weights) == 2) or any(
            a is not None and np.ndim(a) == 2 for a in (start, goal, goal_start, start_velocity)
        )
        u, y, z, dz = self._integrate(
            int(n_steps), dt / tau, tau, w, y0, z0, g_o, g_0, coupling, batched
        )
        yd = z / tau
        ydd = dz / tau**2
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(yd)) and np.all(np.isfinite(ydd))):
            raise ValueError(
                "rollout overflowed float64 (absurd goal, weights, coupling or tau); "
                "reduce their magnitude"
            )
        q, qd, qdd = self._blocks[4].forward(y, yd, ydd)
        if not batched:
            y, yd, ydd, q, qd, qdd = (a[0] for a in (y, yd, ydd, q, qd, qdd))
        return Rollout(u * tau, q, qd, qdd, y, yd, ydd)

    def _timing(self, n_steps, dt, tau) -> tuple[float, float, int]:
        """``(tau, dt, n_steps)`` of :meth:`rollout`, defaults filled in and checked."""
        tau = self.tau_ if tau is None else check_positive(tau, "tau")
        if not _TAU_RANGE[0] <= tau <= _TAU_RANGE[1]:
            raise ValueError(f"tau must lie in [{_TAU_RANGE[0]}, {_TAU_RANGE[1]}] s, got {tau!r}")
        dt = self.dt_ if dt is None else check_positive(dt, "dt")
        if n_steps is None:
            n_float = tau / dt + 1.0  # checked before rounding: tau / dt may be huge
            if not n_float <= MAX_STEPS:
                raise ValueError(
                    f"dt={dt!r} s is too small for tau={tau!r} s: the rollout would have "
                    f"{n_float:.3g} steps, more than MAX_STEPS = {MAX_STEPS:.0e}; "
                    "use a larger dt or pass n_steps"
                )
            return tau, dt, int(round(tau / dt)) + 1
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
            raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
        if n_steps > MAX_STEPS:
            raise ValueError(f"n_steps must be at most MAX_STEPS = {MAX_STEPS:.0e}, got {n_steps}")
        return tau, dt, int(n_steps)

    def _internal_inputs(self, flat, start, goal, goal_start, start_velocity, tau: float):
        """``(weights (B, D, p), y0 (B, D), z0 (B, D), g_o, g_0 or None)`` of :meth:`rollout`
        in the integration space, defaults filled in and batch sizes checked."""
        weights, goal_from_params = self._split_weights(flat)
        if goal_from_params is not None and goal is not None:
            raise ValueError("goal is part of weights (learn_goal=True); do not pass goal as well")
        y0 = self._internal_point(start, "start", self.internal_start_)
        if goal_from_params is not None:
            g_o = goal_from_params
        else:
            g_o = self._internal_point(goal, "goal", self.internal_goal_)
        g_0 = None
        if goal_start is not None:
            g_0 = self._internal_point(goal_start, "goal_start", self.internal_goal_)
        z0 = self._internal_velocity(start_velocity, y0, tau)
        n_batch = _batch_size(weights, y0, g_o, z0, g_0)
        y0 = np.broadcast_to(y0, (n_batch, self.n_dims_))
        z0 = np.broadcast_to(z0, (n_batch, self.n_dims_))
        return weights, y0, z0, g_o, g_0

    def _split_weights(self, flat) -> tuple[np.ndarray, np.ndarray | None]:
        """Weights ``(B, D, p)`` and, with ``learn_goal``, the goal ``(B, D)`` from flat
        weight vectors ``(n_weights,)`` or ``(B, n_weights)``."""
        if flat is None:
            return self.weights_[None], None
        p = as_float_array(flat, "weights", ndim=(1, 2))
        if p.shape[-1] != self.n_weights:
            raise ValueError(
                f"weights must have shape (n_weights,) or (B, n_weights) with n_weights = "
                f"{self.n_weights}, got {p.shape}"
            )
        p = np.atleast_2d(p)
        nw = self.weights_.size
        weights = np.clip(p[:, :nw], -PARAM_LIMIT, PARAM_LIMIT).reshape(-1, *self.weights_.shape)
        if not self.learn_goal:
            return weights, None
        lo, hi = self._blocks[4].internal_bounds(self.n_dims_)
        goal = np.clip(p[:, nw:], np.maximum(lo, -PARAM_LIMIT), np.minimum(hi, PARAM_LIMIT))
        return weights, goal

    def _internal_velocity(self, start_velocity, y0: np.ndarray, tau: float) -> np.ndarray:
        """Scaled internal velocity ``z0 = tau * dy/dt`` ``(B, D)`` from an output velocity."""
        if start_velocity is None:
            return np.zeros((1, self.n_dims_))
        v = as_float_array(start_velocity, "start_velocity", ndim=(1, 2))
        if v.shape[-1] != self.n_dims_:
            raise ValueError(
                f"start_velocity must have shape (D,) or (B, D) with D = {self.n_dims_}, "
                f"got {v.shape}"
            )
        with np.errstate(over="ignore"):
            z0 = tau * self._blocks[4].velocity_to_internal(y0, v)
        return np.atleast_2d(np.clip(z0, -PARAM_LIMIT, PARAM_LIMIT))

    def _integrate(self, n_steps, du, tau, weights, y0, z0, g_o, g_0, coupling, batched):
        """Drive and integrate the transformation system; returns ``u, y, z, dz/du``."""
        _, _, system, alpha_g, _ = self._blocks
        u, feat_mid, feat_smp = self._features(n_steps, du)
        n_batch, d = y0.shape
        if g_0 is None:  # constant goal: one row broadcasts over time
            g_mid = g_smp = g_o[:, None, :]
        else:
            g_mid = goal_trajectory(u + 0.5 * du, g_o, g_0, alpha_g)
            g_smp = goal_trajectory(u, g_o, g_0, alpha_g)
        scaled = self.amplitude_scaled_
        amp = np.where(scaled, self.amplitude_, 1.0)
        with np.errstate(over="ignore", invalid="ignore"):
            # goal factor (g_t - y0) / a of Eq. (11.6), see the module docstring
            scale_mid = np.where(scaled, (g_mid - y0[:, None, :]) / amp, 1.0)
            if g_0 is None:
                scale_smp = scale_mid
            else:
                scale_smp = np.where(scaled, (g_smp - y0[:, None, :]) / amp, 1.0)
            if weights.shape[0] == 1:
                shape_mid = (feat_mid @ weights[0].T)[None]
                shape_smp = (feat_smp @ weights[0].T)[None]
            else:
                wt = weights.transpose(0, 2, 1)
                shape_mid, shape_smp = feat_mid @ wt, feat_smp @ wt
            f_mid = _saturate(scale_mid * shape_mid)
            f_smp = _saturate(scale_smp * shape_smp)
            drive = np.broadcast_to(system.stiffness * g_mid + f_mid, (n_batch, n_steps, d))

            if coupling is None:
                y, z = system.simulate(drive, y0, z0, du)
                extra = f_smp
            else:
                t_grid = u * tau
                couplings = np.empty((n_steps, n_batch, d))

                def step_coupling(k, y_k, z_k):
                    if not batched:
                        y_k, z_k = y_k[0], z_k[0]
                    return _store_coupling(coupling(float(t_grid[k]), y_k, z_k / tau), couplings[k])

                y, z = system.simulate_coupled(drive, y0, z0, du, step_coupling)
                step_coupling(n_steps - 1, y[:, -1], z[:, -1])
                # checked once afterwards: a non-finite value only corrupts this rollout
                finite = np.isfinite(couplings).reshape(n_steps, -1).all(axis=1)
                if not finite.all():
                    first = float(t_grid[np.argmin(finite)])
                    raise ValueError(f"coupling returned NaN or inf at t = {first:.6g} s")
                extra = f_smp + _saturate(couplings.transpose(1, 0, 2))
            dz = system.acceleration(y, z, g_smp, extra)
        return u, y, z, dz


def _saturate(values: np.ndarray) -> np.ndarray:
    # NaN (only reachable through an overflowing goal of an unbounded output map)
    # passes through and is reported by the finiteness check at the end of rollout.
    return np.clip(values, -PARAM_LIMIT, PARAM_LIMIT)


def _store_coupling(value, out: np.ndarray) -> np.ndarray:
    """Store a coupling value into ``out`` ``(B, D)`` (broadcasting) and return ``out``."""
    try:
        out[...] = value
    except (TypeError, ValueError) as exc:
        expected = out.shape[1:] if out.shape[0] == 1 else out.shape
        shape = np.shape(value) if not isinstance(value, str) else "a string"
        raise ValueError(
            f"coupling must return a numeric array broadcastable to {expected}, got {shape}: {exc}"
        ) from None
    return out


def _batch_size(*arrays: np.ndarray | None) -> int:
    """The common batch size ``B`` of the leading axes (size 1 broadcasts; ``None`` skipped)."""
    sizes = {a.shape[0] for a in arrays if a is not None} - {1}
    if len(sizes) > 1:
        raise ValueError(f"inconsistent batch sizes {sorted(sizes)} across the inputs")
    return sizes.pop() if sizes else 1
