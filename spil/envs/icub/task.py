"""The sequencing problem of Algorithm 4 as a numpy-only rollout (no pybullet needed).

:class:`SequencingTask` holds everything that does not depend on the null-space command,
computed once: per-task GMMs (5 states) on ``(t, x)`` and ``(t, q)`` of the demonstrations
and their GMR references (Algorithm 4, line 2), the activation schedule (line 3), the blended
Cartesian path (10.2) and the joint mixture (10.5) on the control grid, the ``g``-free part
of the cost (10.8) and the bases ``Phi(t)`` of (10.3). A rollout (lines 8-12) is then only the
IK loop plus the closed-form KL per step.

Time grid: ``t_i = i / rate``, ``i = 0..T`` with ``T = duration * rate`` (200 at the default
10 Hz over 20 s). The robot starts at ``t_0`` on the blended path in the posture closest to
the first task's joint reference; step ``i`` moves the hand to the path at ``t_{i+1}`` and
costs ``KL_{i+1}``, so ``J_KL = sum_{i=1..T} KL_i`` (10.6).

Actions are the null-space velocity ``N_t`` (10.3) normalised to ``[-1, 1]`` and scaled by
``max_null_speed`` (rad/s in ``"plain"`` joint space, 1/s of tanh coordinate ``xi`` in
``"tanh"`` space; near the middle of a joint's range ``dq = q_e dxi``).

Batched rollouts. :meth:`SequencingTask.rollout` is the reference: a Python loop over the
steps of one rollout. :func:`rollout_costs` (and the method of the same name) evaluates a
stack of ``Theta`` at once, equal to :func:`rollout_cost` row by row to rounding (tested to
1e-12 relative): with numba installed (the ``fast`` extra) by the compiled loops of
:mod:`spil.envs.icub._rollout_kernels` (IK and cost per step in one pass, about 0.3 ms per
rollout here against 30-40 ms for the reference loop; the envs' one switch decides,
:func:`spil.envs.core.backend.resolve`), otherwise by numpy vectorised over the
rollouts (the Newton corrections of a step applied to the rollouts that still need them),
which pays from batches of tens of rollouts. ``scripts/benchmark_icub_rollouts.py``
measures both.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int, check_positive
from spil._util.compiled import load_compiled
from spil._util.linalg import logdet_spd, spd_inverse
from spil.envs.core.backend import resolve
from spil.envs.icub.demonstrations import TASK_DURATIONS, TASKS, load_demonstrations
from spil.envs.icub.ik import _DAMPING, NullSpaceIK, inverse3
from spil.envs.icub.robot import DEFAULT_ACTIVE_JOINTS, check_active_joints, hand_kinematics
from spil.imitation.gmm import GaussianMixture
from spil.imitation.gmm_kl import mixture_self_term
from spil.imitation.gmr import GaussianMixtureRegression
from spil.imitation.sequencing import (
    ActivationSchedule,
    SequencedReference,
    normalized_gaussian_basis,
    sequence_references,
)

CARTESIAN_NOISE = 0.005  # m, noise floor of the (t, x) task models
JOINT_NOISE = 0.01  # rad, noise floor of the (t, q) task models

__all__ = [
    "SequencingTask",
    "cached_task",
    "fit_task_models",
    "n_parameters",
    "rollout_cost",
    "rollout_costs",
]


@lru_cache(maxsize=8)
def fit_task_models(
    active_joints: tuple[str, ...] = DEFAULT_ACTIVE_JOINTS, n_states: int = 5
) -> dict[str, tuple[GaussianMixtureRegression, GaussianMixtureRegression]]:
    """GMR of each task on ``(t, x)`` and on ``(t, q)`` from the shipped demonstrations.

    GMMs with ``n_states`` components, time in seconds of the task's own clock, initialised
    on consecutive time slices (deterministic).

    Noise floors (``reg_covar``, added to every GMM covariance): (5 mm)^2 on ``(t, x)`` and
    (0.01 rad)^2 on ``(t, q)``. The generated demonstrations are exact kinematic samples, and
    on the table the wiping height does not vary at all; without a floor the Cartesian
    reference would claim sub-millimetre certainty there, and the KL cost (10.8) would be
    dominated by the range-space mismatch between the joint and Cartesian models (which the
    null-space parameters cannot change) instead of the posture. 5 mm is about the hand
    spread that the joint-space variance of the demonstrations implies (0.02-0.04 rad on a
    0.3 m lever arm). The joint floor also keeps the wrist columns (constant in the
    demonstrations) positive definite when the wrist is active.
    """
    demos = load_demonstrations()
    out = {}
    for task in TASKS:
        d = demos[task]
        t = np.tile(d.times, d.n_demos)[:, None]
        models = []
        for y, reg in (
            (d.positions, CARTESIAN_NOISE**2),
            (d.joint_columns(active_joints), JOINT_NOISE**2),
        ):
            data = np.hstack([t, y.reshape(-1, y.shape[-1])])
            gmm = GaussianMixture(
                n_states, init_params="slices", reg_covar=reg, random_state=0
            ).fit(data)
            models.append(GaussianMixtureRegression(gmm, input_dims=(0,)))
        out[task] = tuple(models)
    return out


def _predictor(gmr: GaussianMixtureRegression):
    return lambda s: gmr.predict(np.asarray(s, float)[:, None])


class SequencingTask:
    """Blended-path IK rollouts and their KL cost (Algorithm 4, lines 2-12).

    Parameters
    ----------
    active_joints : sequence of str
        Default: torso (3) and right arm (4); append the wrist joints for a 10-DoF chain.
    joint_space : {"tanh", "plain"}
        IK coordinates; ``"tanh"`` keeps every joint inside its limits.
    control_rate : float
        Steps per second (Hz).
    schedule : ActivationSchedule, optional
        Default: 20 s, cleaning from 7.5 s to 12.5 s inside pick-and-place (Figure 10.4).
    n_states : int
        GMM states per task model (thesis: 5).
    null_std : float
        ``sigma_n`` of the null-space covariance completing eq. (10.4) (rad); see
        :mod:`spil.envs.icub.ik`.
    max_null_speed : float
        Null-space speed of a unit action (default 0.25 rad/s). With the thesis's exploration
        ``Sigma_eps = 1e-2 I`` on ``Theta`` about 40 % of random perturbations of ``Theta = 0``
        lower ``J_KL`` at this scale (none at 1 rad/s, where 20 s of drift at 0.1 rad/s
        already overshoots the demonstrated postures), while a posture-tracking null-space
        feedback still reaches the same cost as without the bound.
    n_basis : int
        Bases ``O`` of the open-loop policy ``a_t = Theta^T Phi(t)``.
    ik_tol : float
        Cartesian tolerance (m) of the Newton corrections.
    """

    def __init__(
        self,
        *,
        active_joints: Sequence[str] = DEFAULT_ACTIVE_JOINTS,
        joint_space: str = "tanh",
        control_rate: float = 10.0,
        schedule: ActivationSchedule | None = None,
        n_states: int = 5,
        null_std: float = 0.1,
        max_null_speed: float = 0.25,
        n_basis: int = 5,
        ik_tol: float = 1e-4,
    ) -> None:
        self.active_joints = check_active_joints(active_joints)
        self.control_rate = check_positive(control_rate, "control_rate")
        self.schedule = ActivationSchedule() if schedule is None else schedule
        if not isinstance(self.schedule, ActivationSchedule):
            raise TypeError("schedule must be an ActivationSchedule")
        if self.schedule.n_tasks != len(TASKS):
            raise ValueError(f"schedule must have n_tasks = {len(TASKS)} ({TASKS})")
        self.null_std = check_positive(null_std, "null_std")
        self.max_null_speed = check_positive(max_null_speed, "max_null_speed")
        self.kinematics = hand_kinematics(self.active_joints)
        self.ik = NullSpaceIK(self.kinematics, joint_space, tol=ik_tol)
        self.joint_space = self.ik.joint_space
        self.lower, self.upper = self.ik.lower, self.ik.upper
        self.dt = 1.0 / self.control_rate
        n_steps = self.schedule.duration * self.control_rate
        if abs(n_steps - round(n_steps)) > 1e-9 or round(n_steps) < 1:
            raise ValueError("schedule.duration * control_rate must be a positive integer")
        self.n_steps = int(round(n_steps))
        self.times = np.arange(self.n_steps + 1) * self.dt
        models = fit_task_models(self.active_joints, int(n_states))
        self.reference: SequencedReference = sequence_references(
            self.schedule,
            self.times,
            [TASK_DURATIONS[t] for t in TASKS],
            [_predictor(models[t][0]) for t in TASKS],
            [_predictor(models[t][1]) for t in TASKS],
        )
        self.n_basis = int(n_basis)
        self.basis = normalized_gaussian_basis(
            self.times[:-1], self.n_basis, self.schedule.duration
        )
        self._precompute_cost_terms()
        self._initial_state()

    # ------------------------------------------------------------------ setup
    @property
    def n_joints(self) -> int:
        return len(self.active_joints)

    @property
    def n_parameters(self) -> int:
        """Size of ``Theta`` (``O x d``)."""
        return self.n_basis * self.n_joints

    def _precompute_cost_terms(self) -> None:
        ref = self.reference
        mix = ref.joint
        self._cart_precision = spd_inverse(ref.cartesian_covariance)
        self._cart_logdet = logdet_spd(ref.cartesian_covariance)
        self._mix_mean, self._mix_cov = mix.moments()
        self._mix_trace = np.trace(self._mix_cov, axis1=1, axis2=2)
        mean_logdet = np.sum(mix.weights * logdet_spd(mix.covariances), axis=1)
        self._cost_offset = (
            mixture_self_term(mix.weights, mix.means, mix.covariances)
            - 0.5 * (mean_logdet + self.n_joints)
            + 0.5 * (self._cart_logdet + (self.n_joints - 3) * np.log(self.null_std**2))
        )

    def _initial_state(self) -> None:
        mix = self.reference.joint
        posture = mix.means[0, np.argmax(mix.weights[0])]
        q0, x0 = self.ik.solve(posture, self.reference.cartesian_mean[0], posture, iterations=300)
        self.q0 = q0
        self.z0 = self.ik.to_internal(q0)
        self.x0, self.jac0 = self.kinematics.forward(self.ik.to_joint(self.z0))

    # ------------------------------------------------------------------- cost
    def kl_terms(self, steps: ArrayLike, q: ArrayLike, jac: ArrayLike) -> np.ndarray:
        """Per-step cost ``KL_t`` (10.8 with 10.15) at grid indices ``steps`` (n,).

        ``q`` (n, d) and ``jac`` (n, 3, d) are the IK configuration and hand Jacobian; the
        propagated Gaussian is ``g = N(q, Sigma^C)`` with the regularised (10.4).

        Notes
        -----
        ``sum_k pi_k KL(f_k || g)`` depends on the mixture only through its mean ``m`` and
        covariance ``V`` (the ``pi``-weighted sum of ``tr(A Sigma_k) + (mu_k - q)^T A (mu_k - q)``
        is ``tr(A (V + u u^T))`` with ``u = q - m`` and ``A = Sigma^C^{-1}``), and with the
        closed-form ``A = J^T Sigma_x^{-1} J + (I - J^T G^{-1} J) / sigma_n^2``, ``G = J J^T``,
        everything reduces to 3 x 3 algebra on ``H = J (V + u u^T) J^T``. Tested against
        :func:`spil.imitation.gmm_kl.kl_gmm_gaussian` with the explicit covariance.

        The propagated Gaussian needs ``J`` of full row rank (:mod:`spil.envs.icub.ik`): at a
        singular configuration ``|G| = 0``, ``Sigma^C`` is degenerate and ``KL_t`` infinite.
        No regularisation is added (it would change the cost everywhere); a step whose
        Gram matrix is not positive definite raises ``FloatingPointError`` instead.
        """
        steps, q, jac = np.asarray(steps), np.asarray(q, dtype=float), np.asarray(jac, dtype=float)
        jt = np.swapaxes(jac, -1, -2)
        u = q - self._mix_mean[steps]
        ju = (jac @ u[:, :, None])[:, :, 0]
        h = jac @ self._mix_cov[steps] @ jt + ju[:, :, None] * ju[:, None, :]
        gram = jac @ jt
        sign, logdet_gram = np.linalg.slogdet(gram)
        if not np.all(sign > 0):  # before the solve, which would fail on a singular G
            raise FloatingPointError(_singular_message(steps[np.argmin(sign > 0)]))
        range_part = np.sum(self._cart_precision[steps] * h, axis=(1, 2))
        null_trace = (
            self._mix_trace[steps]
            + np.sum(u * u, axis=1)
            - np.trace(np.linalg.solve(gram, h), axis1=1, axis2=2)
        )
        return self._cost_offset[steps] + 0.5 * (
            range_part + null_trace / self.null_std**2 - logdet_gram
        )

    def kl_step(self, step: int, q: np.ndarray, jac: np.ndarray) -> float:
        """:meth:`kl_terms` for one step (same algebra on 2-D arrays, for the env's loop).

        Raises ``FloatingPointError`` at a singular configuration (see :meth:`kl_terms`).
        """
        u = q - self._mix_mean[step]
        ju = jac @ u
        h = jac @ self._mix_cov[step] @ jac.T + ju[:, None] * ju
        try:  # inverse3 checks |G| > 0 before dividing by it; the cost takes log |G|
            gram_inv, gram_det = inverse3(jac @ jac.T)
        except FloatingPointError:
            raise FloatingPointError(_singular_message(step)) from None
        null_trace = self._mix_trace[step] + u @ u - (gram_inv * h).sum()
        return float(
            self._cost_offset[step]
            + 0.5 * ((self._cart_precision[step] * h).sum() + null_trace / self.null_std**2)
            - 0.5 * np.log(gram_det)
        )

    # ---------------------------------------------------------------- rollout
    def actions_from_parameters(self, theta: ArrayLike) -> np.ndarray:
        """Open-loop actions ``a_t = Theta^T Phi(t_t)``, shape (T, d) (not yet clipped).

        ``theta`` has shape (O, d) or (O * d,) (basis-major).
        """
        theta = as_float_array(theta, "theta", ndim=(1, 2))
        if theta.size != self.n_parameters:
            raise ValueError(
                f"theta must have O * d = {self.n_basis} * {self.n_joints} = "
                f"{self.n_parameters} entries, got shape {theta.shape}"
            )
        return self.basis @ theta.reshape(self.n_basis, self.n_joints)

    def posture_feedback_actions(self, gain: float = 16.0, lookahead: int = 3) -> np.ndarray:
        """Normalised actions (T, d) of a null-space feedback towards the joint reference.

        At step ``i`` the action points the tanh coordinate ``xi`` (``q`` itself in
        ``"plain"`` joint space) from the current configuration towards the mean ``m_t`` of
        the joint mixture (10.5) ``lookahead`` steps ahead,
        ``a_i = clip(gain (xi(m_{i+1+lookahead}) - xi_i) / max_null_speed, -1, 1)``,
        and the IK (10.4) runs with it exactly as in :meth:`rollout`. Only the prior (the
        GMR joint references and the schedule) and the kinematics are used: no ``J_KL`` is
        evaluated. The lookahead lets the speed-bounded null-space motion start before the
        reference moves; past the end of the grid the last mean is the goal.

        Parameters
        ----------
        gain : float
            Feedback gain (1/s), > 0.
        lookahead : int
            Steps of anticipation, >= 0.

        Returns
        -------
        ndarray, shape (T, d)
            Actions in [-1, 1]; :meth:`rollout` of them reproduces the closed loop.
        """
        gain = check_positive(gain, "gain")
        lookahead = check_int(lookahead, "lookahead", 0)
        ik, target, last = self.ik, self.reference.cartesian_mean, self.n_steps
        goals = ik.to_internal(self._mix_mean[np.minimum(np.arange(1, last + 1) + lookahead, last)])
        z, x, jac = self.z0, self.x0, self.jac0
        actions = np.empty((self.n_steps, self.n_joints))
        for i in range(self.n_steps):
            actions[i] = np.clip(gain * (goals[i] - z) / self.max_null_speed, -1.0, 1.0)
            vel = self.null_velocity(actions[i])
            z, _, x, jac, _ = ik.step(z, x, jac, target[i + 1], vel, self.dt)
        return actions

    def posture_parameters(self, gain: float = 16.0, lookahead: int = 3) -> np.ndarray:
        """A ``Theta_0`` from the prior: the basis fit of :meth:`posture_feedback_actions`.

        Algorithm 4 (line 4) leaves ``Theta_0`` to the user (the thesis uses 0, plain IK).
        This start is the least-squares ``Theta (O, d)`` with ``Phi Theta`` closest to the
        feedback's actions, so the open-loop policy replays the reference-tracking motion up
        to the basis's resolution (at the defaults with 20 bases per joint its ``J_KL`` is
        within 2 % of the closed loop's, 1518 against 1502, and a third below plain IK's).
        It costs one IK pass and no cost evaluation.

        Raises
        ------
        TypeError, ValueError
            For a non-real or non-positive ``gain``, a non-int or negative ``lookahead``.

        Returns
        -------
        ndarray, shape (O, d)
        """
        actions = self.posture_feedback_actions(gain, lookahead)
        theta, *_ = np.linalg.lstsq(self.basis, actions, rcond=None)
        return theta

    def null_velocity(self, action: ArrayLike) -> np.ndarray:
        """Null-space velocity of a normalised action (clipped to [-1, 1])."""
        return np.minimum(np.maximum(action, -1.0), 1.0) * self.max_null_speed

    def rollout(self, actions: ArrayLike) -> dict[str, Any]:
        """Run the IK over the whole grid with ``actions`` (T, d).

        Returns ``q`` (T+1, d), ``x`` (T+1, 3), ``kl`` (T,), ``cartesian_error`` (T+1,) and
        ``J_KL``.
        """
        actions = as_float_array(actions, "actions", shape=(self.n_steps, self.n_joints))
        vel = self.null_velocity(actions)
        target = self.reference.cartesian_mean
        z, x, jac = self.z0, self.x0, self.jac0
        qs = np.empty((self.n_steps + 1, self.n_joints))
        xs = np.empty((self.n_steps + 1, 3))
        jacs = np.empty((self.n_steps, 3, self.n_joints))
        qs[0], xs[0] = self.ik.to_joint(z), x
        step = self.ik.step
        for i in range(self.n_steps):
            z, q, x, jac, _ = step(z, x, jac, target[i + 1], vel[i], self.dt)
            qs[i + 1], xs[i + 1], jacs[i] = q, x, jac
        kl = self.kl_terms(np.arange(1, self.n_steps + 1), qs[1:], jacs)
        return {
            "q": qs,
            "x": xs,
            "kl": kl,
            "cartesian_error": np.linalg.norm(xs - target, axis=1),
            "J_KL": float(kl.sum()),
        }

    def rollout_cost(self, theta: ArrayLike, seed: int | None = None) -> float:
        """``J_KL(Theta)`` (10.6) of the open-loop basis policy; pure and deterministic.

        ``seed`` is accepted for the policy-search interface; the rollout has no noise.
        """
        return float(self.rollout(self.actions_from_parameters(theta))["J_KL"])

    # ------------------------------------------------------- batched rollouts
    def _as_theta_stack(self, thetas: ArrayLike) -> np.ndarray:
        thetas = as_float_array(thetas, "thetas")
        n = self.n_parameters
        if thetas.ndim == 3 and thetas.shape[1:] == (self.n_basis, self.n_joints):
            return thetas.reshape(len(thetas), n)
        if thetas.ndim != 2 or thetas.shape[1] != n:
            raise ValueError(
                f"thetas must have shape (B, O * d) = (B, {n}) or (B, {self.n_basis}, "
                f"{self.n_joints}), got {thetas.shape}"
            )
        return thetas

    def rollouts_q_jac(
        self, thetas: ArrayLike, *, compiled: bool | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """IK configurations (B, T, d) and hand Jacobians (B, T, 3, d) of ``B`` rollouts.

        Steps ``1..T`` of :meth:`rollout` for every row of ``thetas`` (B, O * d) at once.
        The Newton corrections of a step are applied only to the rollouts whose hand is
        still farther than ``ik_tol`` from the target, exactly as
        :meth:`spil.envs.icub.ik.NullSpaceIK.step` does for one.

        Parameters
        ----------
        thetas : array_like, shape (B, O * d) or (B, O, d)
        compiled : bool, optional
            ``True``: the compiled loops (numba, the ``fast`` extra; ``ImportError``
            without it); ``False``: numpy, vectorised over the rollouts; default: the
            envs' one switch, :func:`spil.envs.core.backend.resolve` (compiled when numba
            is installed and ``SPIL_DISABLE_NUMBA`` unset), if numba imports. Both agree
            with :meth:`rollout` to rounding (tested); the compiled path is 10-40x faster
            (``scripts/benchmark_icub_rollouts.py``).

        Raises
        ------
        FloatingPointError
            If the damped IK Gram matrix of a rollout is not positive definite.
        """
        thetas = self._as_theta_stack(thetas)
        b, d = len(thetas), self.n_joints
        weights = thetas.reshape(b, self.n_basis, d)
        vel = self.null_velocity(self.basis @ weights) * self.dt  # (B, T, d)
        if _use_compiled(compiled):
            _, qs, jacs = self._rollouts_compiled(vel, store=True)
            assert qs is not None and jacs is not None  # stored
            return qs, jacs
        return self._rollouts_numpy(vel)

    def _rollouts_compiled(
        self, vel: np.ndarray, store: bool
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """``(J_KL (B,), q (B, T, d), jac (B, T, 3, d))`` by the compiled loops (no arrays
        without ``store``)."""
        kernels = _kernels()
        if kernels is None:
            raise ImportError("the compiled rollouts need numba (pip install spil-robotics[fast])")
        b, t, d = vel.shape
        shape_q, shape_j = ((b, t, d), (b, t, 3, d)) if store else ((1, 1, d), (1, 1, 3, d))
        qs, jacs = np.empty(shape_q), np.empty(shape_j)
        costs, status, steps = kernels.ik_rollouts(
            np.ascontiguousarray(vel), *self._kernel_arguments(), bool(store), qs, jacs
        )
        if np.any(status == 2):
            raise FloatingPointError(_singular_message(steps[np.argmax(status == 2)]))
        if np.any(status == 1):
            raise FloatingPointError(
                f"rollouts {np.flatnonzero(status == 1).tolist()}: the damped IK Gram matrix "
                "is not positive definite"
            )
        return costs, (qs if store else None), (jacs if store else None)

    def _kernel_arguments(self) -> tuple:
        """The task's constant arguments of the compiled rollout (built once)."""
        if getattr(self, "_kernel_args", None) is None:
            ik, kin = self.ik, self.kinematics
            d = self.n_joints
            if ik.joint_space == "tanh":
                lo, hi = np.full(d, -ik.xi_clip), np.full(d, ik.xi_clip)
            else:
                lo, hi = ik.lower, ik.upper

            def c(a):
                return np.ascontiguousarray(a, dtype=np.float64)

            self._kernel_args = (
                c(self.z0),
                c(self.x0),
                c(self.jac0),
                c(self.reference.cartesian_mean),
                c(kin._rodrigues),
                c(kin._pre_trans),
                c(kin._axes_after_pre),
                c(kin._template[d + 1, :3, 3]),
                ik.joint_space == "tanh",
                c(ik._q_e),
                c(ik._q_o),
                c(lo),
                c(hi),
                c(ik._soft_lo),
                c(ik._soft_hi),
                float(ik.tol**2),
                int(ik.max_corrections),
                float(_DAMPING),
                c(self._mix_mean),
                c(self._mix_cov),
                c(self._mix_trace),
                c(self._cart_precision),
                c(self._cost_offset),
                float(self.null_std**2),
            )
        return self._kernel_args

    def _rollouts_numpy(self, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, _, d = vel.shape
        ik, kin = self.ik, self.kinematics
        target = self.reference.cartesian_mean
        tol2 = ik.tol**2
        z = np.repeat(self.z0[None], b, axis=0)
        x = np.repeat(self.x0[None], b, axis=0)
        jac = np.repeat(self.jac0[None], b, axis=0)
        qs = np.empty((b, self.n_steps, d))
        jacs = np.empty((b, self.n_steps, 3, d))
        for i in range(self.n_steps):
            goal = target[i + 1]
            q = ik.to_joint(z)
            jz = _internal_jacobian(ik, q, jac)
            v = vel[:, i]
            # J^+ (x* - x) + alpha (I - J^+ J) v, alpha from the null-space band (ik module)
            pinv = _damped_pinv_batch(jz)
            r = _matvec(pinv, goal - x)
            n = v - _matvec(pinv, _matvec(jz, v))
            z = ik._update(z, r + ik.null_scale(z + r, n)[:, None] * n)
            q = ik.to_joint(z)
            x, jac = kin.forward_batch(q)
            active = np.arange(b)
            for _ in range(ik.max_corrections):
                err = goal - x[active]
                need = np.einsum("bi,bi->b", err, err) > tol2
                active, err = active[need], err[need]
                if not active.size:
                    break
                jz = _internal_jacobian(ik, q[active], jac[active])
                z[active] = ik._update(z[active], _matvec(_damped_pinv_batch(jz), err))
                q[active] = ik.to_joint(z[active])
                x[active], jac[active] = kin.forward_batch(q[active])
            qs[:, i], jacs[:, i] = q, jac
        return qs, jacs

    def rollout_costs(
        self,
        thetas: ArrayLike,
        seeds: ArrayLike | None = None,
        *,
        compiled: bool | None = None,
    ) -> np.ndarray:
        """``J_KL`` of ``B`` parameter vectors at once: :meth:`rollout_cost` of each row.

        Parameters
        ----------
        thetas : array_like, shape (B, O * d) or (B, O, d)
        seeds : array_like of int, shape (B,), optional
            Accepted for the policy-search interface (the rollout has no noise).
        compiled : bool, optional
            Path of the IK loop (see :meth:`rollouts_q_jac`).

        Returns
        -------
        ndarray, shape (B,)
            Equal to ``[rollout_cost(t) for t in thetas]`` up to rounding (tested to 1e-12
            relative).

        Raises
        ------
        FloatingPointError
            If any rollout reaches a singular configuration (as :meth:`rollout_cost`).
        """
        thetas = self._as_theta_stack(thetas)
        if seeds is not None and np.shape(seeds) != (len(thetas),):
            raise ValueError(
                f"seeds must have shape (B,) = ({len(thetas)},), got {np.shape(seeds)}"
            )
        b, t, d = len(thetas), self.n_steps, self.n_joints
        if b == 0:
            return np.zeros(0)
        if _use_compiled(compiled):
            vel = self.null_velocity(self.basis @ thetas.reshape(b, self.n_basis, d)) * self.dt
            return self._rollouts_compiled(vel, store=False)[0]
        qs, jacs = self.rollouts_q_jac(thetas, compiled=False)
        steps = np.tile(np.arange(1, t + 1), b)
        kl = self.kl_terms(steps, qs.reshape(b * t, d), jacs.reshape(b * t, 3, d))
        return kl.reshape(b, t).sum(axis=1)


@functools.cache
def _kernels():
    """The compiled rollout module, or ``None`` without a working numba (imported once)."""
    return load_compiled("spil.envs.icub._rollout_kernels", "the numpy rollouts")


def _use_compiled(compiled: bool | None) -> bool:
    """Whether the rollouts run compiled: ``compiled``, or by default the envs' one switch
    (:func:`spil.envs.core.backend.resolve`) when the kernels import."""
    if compiled is None:
        return resolve("auto") == "compiled" and _kernels() is not None
    return bool(compiled)


def _matvec(mat: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """``mat @ vec`` row by row: (B, m, n) x (B, n) -> (B, m)."""
    return (mat @ vec[:, :, None])[:, :, 0]


def _internal_jacobian(ik: NullSpaceIK, q: np.ndarray, jac: np.ndarray) -> np.ndarray:
    """:meth:`NullSpaceIK._internal_jacobian` of a stack: ``J`` (B, 3, d) scaled per joint."""
    if ik.joint_space == "tanh":
        return jac * (ik._q_e - (q - ik._q_o) ** 2 / ik._q_e)[:, None, :]
    return jac


def _inverse3_batch(gram: np.ndarray) -> np.ndarray:
    """:func:`spil.envs.icub.ik.inverse3` of a stack (B, 3, 3): the same adjugate formulas."""
    (a, b, c), (d, e, f), (g, h, i) = np.moveaxis(gram, (1, 2), (0, 1))
    co_a, co_b, co_c = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co_a + b * co_b + c * co_c
    if not np.all(det > 0):  # also catches NaN
        raise FloatingPointError(f"gram must be SPD, a determinant is {det.min()!r}")
    adj = np.stack(
        [
            np.stack([co_a, c * h - b * i, b * f - c * e], axis=-1),
            np.stack([co_b, a * i - c * g, c * d - a * f], axis=-1),
            np.stack([co_c, b * g - a * h, a * e - b * d], axis=-1),
        ],
        axis=1,
    )
    return adj / det[:, None, None]


def _damped_pinv_batch(jac: np.ndarray) -> np.ndarray:
    """The IK's damped inverse ``J^T (J J^T + lambda^2 I)^{-1}`` of a stack (B, 3, d)."""
    gram = jac @ np.swapaxes(jac, 1, 2)
    gram[:, [0, 1, 2], [0, 1, 2]] += _DAMPING
    return np.swapaxes(_inverse3_batch(gram) @ jac, 1, 2)


def _singular_message(step) -> str:
    return (
        f"the hand Jacobian is rank deficient at step {int(step)} (J J^T is not positive "
        "definite): the propagated covariance (10.4) and KL_t are undefined there"
    )


@lru_cache(maxsize=4)
def _cached_task(items: tuple) -> SequencingTask:
    return SequencingTask(**dict(items))


def cached_task(**task_kwargs: Any) -> SequencingTask:
    """A per-process shared :class:`SequencingTask` for these options (built on first use)."""
    return _cached_task(tuple(sorted(task_kwargs.items())))


def rollout_cost(theta: ArrayLike, seed: int | None = None, **task_kwargs: Any) -> float:
    """``J_KL(Theta)`` with a per-process cached :class:`SequencingTask` (for process pools).

    Examples
    --------
    >>> import numpy as np
    >>> from spil.envs.icub.task import n_parameters, rollout_cost
    >>> cost = rollout_cost(np.zeros(n_parameters()))   # plain IK (Theta = 0)
    """
    return _cached_task(tuple(sorted(task_kwargs.items()))).rollout_cost(theta, seed)


def rollout_costs(
    thetas: ArrayLike, seeds: ArrayLike | None = None, **task_kwargs: Any
) -> np.ndarray:
    """``J_KL`` of a stack of ``Theta`` (B, O * d) with the cached task (one batched rollout).

    Equal to :func:`rollout_cost` of each row (see :meth:`SequencingTask.rollout_costs`).
    """
    return _cached_task(tuple(sorted(task_kwargs.items()))).rollout_costs(thetas, seeds)


def n_parameters(**task_kwargs: Any) -> int:
    """Number of entries of ``Theta`` for the given task options (35 by default)."""
    return _cached_task(tuple(sorted(task_kwargs.items()))).n_parameters
