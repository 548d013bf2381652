"""Compiled IK rollouts behind :meth:`spil.envs.icub.task.SequencingTask.rollouts_q_jac`
(imported only with numba, the ``fast`` extra).

One call runs the whole closed-loop IK of :class:`spil.envs.icub.ik.NullSpaceIK` (step,
then Newton corrections until the hand is within ``tol``) for every rollout of a batch,
with the forward kinematics of :class:`spil.envs.icub.kinematics.SerialChainKinematics`
as one pass down the chain. The numpy twin is the batched path of the task (and the
per-step loop of :meth:`~spil.envs.icub.task.SequencingTask.rollout`); they agree to
rounding (tested). No ``fastmath``: the operations are the numpy path's, in its order
except for the chain product, which is sequential here (Hillis-Steele in numpy).
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, error_model="numpy")
# the named steps of a kernel, inlined into it (as in spil.envs.core._tick_kernels)
_step = numba.njit(cache=True, error_model="numpy", inline="always")


@_jit
def _forward(q, rod, trans, axes_pre, tail, x, jac, pts, axs, m):  # pragma: no cover - compiled
    """Tip ``x (3,)`` and Jacobian ``jac (3, d)`` at ``q (d,)``; ``pts``, ``axs``, ``m`` scratch."""
    d = q.shape[0]
    r00, r01, r02 = 1.0, 0.0, 0.0
    r10, r11, r12 = 0.0, 1.0, 0.0
    r20, r21, r22 = 0.0, 0.0, 1.0
    p0, p1, p2 = 0.0, 0.0, 0.0
    for i in range(d):
        t0, t1, t2 = trans[i, 0], trans[i, 1], trans[i, 2]
        p0, p1, p2 = (
            r00 * t0 + r01 * t1 + r02 * t2 + p0,
            r10 * t0 + r11 * t1 + r12 * t2 + p1,
            r20 * t0 + r21 * t1 + r22 * t2 + p2,
        )
        pts[i, 0], pts[i, 1], pts[i, 2] = p0, p1, p2
        a0, a1, a2 = axes_pre[i, 0], axes_pre[i, 1], axes_pre[i, 2]
        axs[i, 0] = r00 * a0 + r01 * a1 + r02 * a2
        axs[i, 1] = r10 * a0 + r11 * a1 + r12 * a2
        axs[i, 2] = r20 * a0 + r21 * a1 + r22 * a2
        s, c = np.sin(q[i]), 1.0 - np.cos(q[i])
        for k in range(9):
            m[k] = rod[i, 0, k] + s * rod[i, 1, k] + c * rod[i, 2, k]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
            r00 * m[0] + r01 * m[3] + r02 * m[6],
            r00 * m[1] + r01 * m[4] + r02 * m[7],
            r00 * m[2] + r01 * m[5] + r02 * m[8],
            r10 * m[0] + r11 * m[3] + r12 * m[6],
            r10 * m[1] + r11 * m[4] + r12 * m[7],
            r10 * m[2] + r11 * m[5] + r12 * m[8],
            r20 * m[0] + r21 * m[3] + r22 * m[6],
            r20 * m[1] + r21 * m[4] + r22 * m[7],
            r20 * m[2] + r21 * m[5] + r22 * m[8],
        )
    x[0] = r00 * tail[0] + r01 * tail[1] + r02 * tail[2] + p0
    x[1] = r10 * tail[0] + r11 * tail[1] + r12 * tail[2] + p1
    x[2] = r20 * tail[0] + r21 * tail[1] + r22 * tail[2] + p2
    for i in range(d):
        e0, e1, e2 = x[0] - pts[i, 0], x[1] - pts[i, 1], x[2] - pts[i, 2]
        jac[0, i] = axs[i, 1] * e2 - axs[i, 2] * e1
        jac[1, i] = axs[i, 2] * e0 - axs[i, 0] * e2
        jac[2, i] = axs[i, 0] * e1 - axs[i, 1] * e0


@_step
def _gram(j, d):  # pragma: no cover - compiled
    """The upper triangle ``(G00, G01, G02, G11, G12, G22)`` of ``G = J J^T`` for ``J``
    (3, d), each entry summed over the columns in order (the cost's ``J J^T`` is the same
    sum, fused there with the loop over ``H``'s entries)."""
    a = b = c = e = f = ii = 0.0
    for i in range(d):
        u0, u1, u2 = j[0, i], j[1, i], j[2, i]
        a += u0 * u0
        b += u0 * u1
        c += u0 * u2
        e += u1 * u1
        f += u1 * u2
        ii += u2 * u2
    return a, b, c, e, f, ii


@_jit
def _damped_step(jac, q, rhs, tanh, q_e, q_o, damping, out, jz):  # pragma: no cover - compiled
    """``out = J_z^+ rhs`` with the damped inverse of the IK; ``False`` if not SPD.

    ``rhs`` is the Cartesian residual (3,); ``J_z`` (scratch ``jz``) the internal-coordinate
    Jacobian.
    """
    d = q.shape[0]
    for i in range(d):
        scale = q_e[i] - (q[i] - q_o[i]) ** 2 / q_e[i] if tanh else 1.0
        for r in range(3):
            jz[r, i] = jac[r, i] * scale
    a, b, c, e, f, ii = _gram(jz, d)
    a += damping
    e += damping
    ii += damping
    dd, gg, h = b, c, f  # symmetric
    co_a, co_b, co_c = e * ii - f * h, f * gg - dd * ii, dd * h - e * gg
    det = a * co_a + b * co_b + c * co_c
    if not det > 0:
        return False
    # y = G^{-1} rhs (adjugate over determinant), then out = J_z^T y
    y0 = (co_a * rhs[0] + (c * h - b * ii) * rhs[1] + (b * f - c * e) * rhs[2]) / det
    y1 = (co_b * rhs[0] + (a * ii - c * gg) * rhs[1] + (c * dd - a * f) * rhs[2]) / det
    y2 = (co_c * rhs[0] + (b * gg - a * h) * rhs[1] + (a * e - b * dd) * rhs[2]) / det
    for i in range(d):
        out[i] = jz[0, i] * y0 + jz[1, i] * y1 + jz[2, i] * y2
    return True


@_jit
def _kl_step(q, jac, mean, cov, trace, precision, offset, null_var, u, jv):  # pragma: no cover
    """``KL_t`` of :meth:`spil.envs.icub.task.SequencingTask.kl_step` (NaN if ``|J J^T| <= 0``).

    ``mean (d,)``, ``cov (d, d)``, ``trace``, ``precision (3, 3)`` and ``offset`` are the
    step's joint-mixture moments, Cartesian precision and constant; ``u``/``jv`` scratch.
    """
    d = q.shape[0]
    uu = 0.0
    for i in range(d):
        u[i] = q[i] - mean[i]
        uu += u[i] * u[i]
    for r in range(3):
        for k in range(d):
            acc = 0.0
            for m in range(d):
                acc += jac[r, m] * cov[m, k]
            jv[r, k] = acc
    ju0 = ju1 = ju2 = 0.0
    h00 = h01 = h02 = h11 = h12 = h22 = 0.0
    a = b = c = e = f = ii = 0.0
    for k in range(d):
        j0, j1, j2 = jac[0, k], jac[1, k], jac[2, k]
        ju0 += j0 * u[k]
        ju1 += j1 * u[k]
        ju2 += j2 * u[k]
        h00 += jv[0, k] * j0
        h01 += jv[0, k] * j1
        h02 += jv[0, k] * j2
        h11 += jv[1, k] * j1
        h12 += jv[1, k] * j2
        h22 += jv[2, k] * j2
        a += j0 * j0
        b += j0 * j1
        c += j0 * j2
        e += j1 * j1
        f += j1 * j2
        ii += j2 * j2
    h00 += ju0 * ju0
    h01 += ju0 * ju1
    h02 += ju0 * ju2
    h11 += ju1 * ju1
    h12 += ju1 * ju2
    h22 += ju2 * ju2
    co_a, co_b, co_c = e * ii - f * f, f * c - b * ii, b * f - e * c
    det = a * co_a + b * co_b + c * co_c
    if not det > 0:
        return np.nan
    # tr(G^{-1} H) with the symmetric adjugate of G
    adj_bc = c * f - b * ii
    adj_ac = a * ii - c * c
    adj_ab = b * c - a * f
    adj_bb = a * e - b * b
    tr_gh = (
        co_a * h00 + adj_ac * h11 + adj_bb * h22 + 2.0 * (adj_bc * h01 + co_c * h02 + adj_ab * h12)
    ) / det
    range_part = (
        precision[0, 0] * h00
        + precision[1, 1] * h11
        + precision[2, 2] * h22
        + (precision[0, 1] + precision[1, 0]) * h01
        + (precision[0, 2] + precision[2, 0]) * h02
        + (precision[1, 2] + precision[2, 1]) * h12
    )
    null_trace = trace + uu - tr_gh
    return offset + 0.5 * (range_part + null_trace / null_var - np.log(det))


@_jit
def _scratch(d):  # pragma: no cover - compiled
    """The state and scratch arrays of a rollout for ``d`` joints (allocated once a call):
    ``z, q (d), x (3), jac (3, d), dz, nv (d), rhs (3), pts, axs (d, 3), m (9), jz (3, d),
    u (d), jv (3, d)``."""
    return (
        np.empty(d), np.empty(d), np.empty(3), np.empty((3, d)), np.empty(d), np.empty(d),
        np.empty(3), np.empty((d, 3)), np.empty((d, 3)), np.empty(9), np.empty((3, d)),
        np.empty(d), np.empty((3, d)),
    )  # fmt: skip


@_jit
def ik_rollouts(
    vel, z0, x0, jac0, target, rod, trans, axes_pre, tail, tanh, q_e, q_o, lo, hi, soft_lo,
    soft_hi, tol2,
    max_corrections, damping, mix_mean, mix_cov, mix_trace, precision, offset, null_var,
    store, qs, jacs,
):  # pragma: no cover - compiled  # fmt: skip
    """IK rollouts and their ``J_KL``: ``(costs (B,), status (B,), step (B,))``.

    ``vel (B, T, d)`` is the null-space displacement per step (velocity times ``dt``);
    ``lo``/``hi`` bound the internal coordinates (``-+xi_clip`` in tanh space, the joint
    limits otherwise); ``soft_lo``/``soft_hi`` are the null-space band of
    :meth:`spil.envs.icub.ik.NullSpaceIK.null_scale`; ``mix_*``, ``precision`` and
    ``offset`` are the per-grid-point cost terms of the task. With ``store`` the
    configurations and Jacobians of steps ``1..T`` fill ``qs (B, T, d)`` and
    ``jacs (B, T, 3, d)``. ``status`` is 0 for a finished rollout, 1 if the damped IK Gram
    matrix lost positive definiteness, 2 if ``|J J^T| <= 0`` in the cost, with ``step`` the
    grid index where that happened.
    """
    n_b, n_t, d = vel.shape
    costs = np.zeros(n_b)
    status = np.zeros(n_b, dtype=np.int64)
    fail_step = np.zeros(n_b, dtype=np.int64)
    z, q, x, jac, dz, nv, rhs, pts, axs, m, jz, u, jv = _scratch(d)
    for b in range(n_b):
        z[:] = z0
        x[:] = x0
        jac[:, :] = jac0
        total = 0.0
        for t in range(n_t):
            for i in range(d):
                q[i] = q_o[i] + q_e[i] * np.tanh(z[i]) if tanh else z[i]
            # J^+ (x* - x) + alpha (I - J^+ J) v, alpha from the null-space band
            for r in range(3):
                acc = 0.0
                for i in range(d):
                    scale = q_e[i] - (q[i] - q_o[i]) ** 2 / q_e[i] if tanh else 1.0
                    acc += jac[r, i] * scale * vel[b, t, i]
                rhs[r] = acc
            if not _damped_step(jac, q, rhs, tanh, q_e, q_o, damping, nv, jz):
                status[b], fail_step[b] = 1, t + 1
                break
            for r in range(3):
                rhs[r] = target[t + 1, r] - x[r]
            if not _damped_step(jac, q, rhs, tanh, q_e, q_o, damping, dz, jz):
                status[b], fail_step[b] = 1, t + 1
                break
            alpha = 1.0
            for i in range(d):
                nv[i] = vel[b, t, i] - nv[i]
                if nv[i] != 0.0:
                    p = z[i] + dz[i]
                    room = soft_hi[i] - p if nv[i] > 0.0 else soft_lo[i] - p
                    alpha = min(alpha, room / nv[i])
            alpha = max(alpha, 0.0)
            for i in range(d):
                z[i] = min(max(z[i] + (dz[i] + alpha * nv[i]), lo[i]), hi[i])
                q[i] = q_o[i] + q_e[i] * np.tanh(z[i]) if tanh else z[i]
            _forward(q, rod, trans, axes_pre, tail, x, jac, pts, axs, m)
            for _ in range(max_corrections):
                e0 = target[t + 1, 0] - x[0]
                e1 = target[t + 1, 1] - x[1]
                e2 = target[t + 1, 2] - x[2]
                if e0 * e0 + e1 * e1 + e2 * e2 <= tol2:
                    break
                rhs[0], rhs[1], rhs[2] = e0, e1, e2
                if not _damped_step(jac, q, rhs, tanh, q_e, q_o, damping, dz, jz):
                    status[b], fail_step[b] = 1, t + 1
                    break
                for i in range(d):
                    z[i] = min(max(z[i] + dz[i], lo[i]), hi[i])
                    q[i] = q_o[i] + q_e[i] * np.tanh(z[i]) if tanh else z[i]
                _forward(q, rod, trans, axes_pre, tail, x, jac, pts, axs, m)
            if status[b]:
                break
            kl = _kl_step(
                q, jac, mix_mean[t + 1], mix_cov[t + 1], mix_trace[t + 1], precision[t + 1],
                offset[t + 1], null_var, u, jv,
            )  # fmt: skip
            if not kl == kl:
                status[b], fail_step[b] = 2, t + 1
                break
            total += kl
            if store:
                qs[b, t] = q
                jacs[b, t] = jac
        costs[b] = total if status[b] == 0 else np.nan
    return costs, status, fail_step
