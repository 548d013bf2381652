"""Compiled physics-tick control behind :mod:`spil.envs.core.fast` (imported only with numba).

One call computes what a KUKA env does between reading pybullet and sending torques at a
physics tick: the passive DS controller of :class:`spil.envs.core.control.PassiveDSController`
(slerp reference, damping matrix, null-space projector, backward-Euler damping) or the joint
servo of :class:`spil.envs.core.control.JointServoController`, followed by the joint-limit
guard of :class:`spil.envs.core.limits.JointLimitGuard` (prediction, disturbance observer,
fast-path test, effort clip). The guard's active-set brake, which only runs next to a
limit, is left to the numpy code (the kernel returns ``1`` and the velocity it predicted);
so is a tick whose linear systems cannot be factorised (a NaN state, return ``-1``).

The numpy classes are the twins: the same operations, in their order, except the 6x6 and
7x7 solves (Cholesky and partial-pivoting LU written out here instead of LAPACK's blocked
routines) and the matrix products (plain loops instead of BLAS); they agree to rounding
(about 1e-13 relative, tested). No ``fastmath``.

Layouts (all float64, owned by the numpy classes, which keep their state in them):

``ctrl_params`` (:attr:`PassiveDSController.params`): ``[d1, d2, h, v_eps, k_rot, d_rot,
k_null, d_null, slerp_w, dt]`` then the posture ``(n)``; ``ctrl_state``: the slerp
reference quaternion ``(4)``.
``servo_params`` (:attr:`JointServoController.params`): ``[kv, kd, v_max]`` then the band
``lower (n)``, ``upper (n)``.
``guard_params`` (:attr:`JointLimitGuard.params`): ``[dt, deceleration, observer]`` then
``lower (n)``, ``upper (n)`` (the guard's edges), ``effort (n)``; ``guard_state``:
``[has_predicted, active, saturated]`` then ``predicted (n)``, ``disturbance (n)``,
``v_free (n)``, ``torque (n)`` (the torque to send).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, error_model="numpy")

C_SCALARS = 10  # scalar entries of ctrl_params before the posture
G_SCALARS = 3  # scalar entries of guard_params and guard_state before the per-joint blocks
S_SCALARS = 3  # scalar entries of servo_params before the band


@_jit
def _matrix(rows):  # pragma: no cover - compiled
    """A nested tuple of floats (pybullet's matrices) as a C array: the one place that
    indexes the tuples, so that the loops below compile as array code."""
    r, c = len(rows), len(rows[0])
    out = np.empty((r, c))
    for i in range(r):
        row = rows[i]
        for j in range(c):
            out[i, j] = row[j]
    return out


@_jit
def _lu_solve(a, b, n):  # pragma: no cover - compiled
    """Solve ``a x = b`` in place (``a`` (n, n) and ``b`` (n,) overwritten); False if singular."""
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        if big == 0.0 or not math.isfinite(big):
            return False
        if p != k:
            for j in range(n):
                a[k, j], a[p, j] = a[p, j], a[k, j]
            b[k], b[p] = b[p], b[k]
        piv = a[k, k]
        for i in range(k + 1, n):
            f = a[i, k] / piv
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
                b[i] -= f * b[k]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= a[i, j] * b[j]
        b[i] = s / a[i, i]
    return True


@_jit
def _guard(tau, q, dq, m, bias, params, state, n):  # pragma: no cover - compiled
    """The guard up to its brake: 0 done (the torque in ``state`` is final), 1 brake
    needed (the controller's torque and ``v_free`` are in ``state``), -1 singular ``M``."""
    dt = params[0]
    g = G_SCALARS
    lower, upper, effort = params[g : g + n], params[g + n : g + 2 * n], params[g + 2 * n :]
    pred = state[g : g + n]
    dist = state[g + n : g + 2 * n]
    v_free = state[g + 2 * n : g + 3 * n]
    out = state[g + 3 * n : g + 4 * n]
    a = np.empty((n, n))
    acc = np.empty(n)
    for i in range(n):
        acc[i] = tau[i] - bias[i]
        for j in range(n):
            a[i, j] = m[i, j]
    if not _lu_solve(a, acc, n):
        return -1
    observer = params[2] != 0.0
    if observer and state[0] != 0.0:
        for i in range(n):
            dist[i] = (dq[i] - pred[i]) / dt
    s = math.inf
    speed = 0.0
    for i in range(n):
        v_free[i] = dq[i] + dt * (acc[i] + dist[i])
        s = min(s, upper[i] - q[i])
        speed = max(speed, abs(v_free[i]))
    for i in range(n):
        s = min(s, q[i] - lower[i])
    for i in range(n):
        out[i] = tau[i]
    if not (s > 0.0 and min(0.5 * s / dt, math.sqrt(2.0 * params[1] * s)) >= speed):
        return 1
    state[1] = 0.0
    saturated = False
    for i in range(n):
        if abs(out[i]) > effort[i]:
            saturated = True
    state[2] = 1.0 if saturated else 0.0
    if saturated:
        for i in range(n):
            out[i] = min(max(out[i], -effort[i]), effort[i])
    if observer:
        if saturated:
            for i in range(n):
                acc[i] = out[i] - bias[i]
                for j in range(n):
                    a[i, j] = m[i, j]
            if not _lu_solve(a, acc, n):
                return -1
        for i in range(n):
            pred[i] = dq[i] + dt * acc[i]
        state[0] = 1.0
    return 0


@_jit
def passive_ds_tick(
    q, dq, x, quat, jac, m, bias, mu0, mu1, v0, v1, w, extra, push, normal, target, cp, cs, gp, gs
):  # pragma: no cover - compiled
    """One tick of :meth:`CartesianResidualAction.run` (controller, then guard).

    ``mu0, mu1, v0, v1`` (3,): the segment, interpolated at ``w``; ``extra``
    the residual velocity, ``push`` the push speed along ``-normal``; ``target`` the
    target quaternion. Returns the guard's code (see :func:`_guard`), -1 also when
    ``J J^T + 1e-4 I`` or ``M + dt B`` cannot be factorised (NaN state): then neither
    state array was changed, and the caller runs the numpy tick instead, which behaves
    as it always did on such input.
    """
    n = len(q)
    jac, m = _matrix(jac), _matrix(m)
    d1, d2, h, v_eps = cp[0], cp[1], cp[2], cp[3]
    k_rot, d_rot, k_null, d_null = cp[4], cp[5], cp[6], cp[7]
    slerp_w, dt = cp[8], cp[9]
    posture = cp[C_SCALARS : C_SCALARS + n]
    # desired velocity, eq. (9.2) with feed-forward (as desired_velocity, interpolated)
    des = np.empty(3)
    for i in range(3):
        mu = mu0[i] + w * (mu1[i] - mu0[i])
        v = v0[i] + w * (v1[i] - v0[i])
        des[i] = v + h * (mu - x[i]) + (extra[i] - push * normal[i])
    # slerp reference (control.slerp)
    r = cs
    a0, a1, a2, a3 = r[0], r[1], r[2], r[3]
    b0, b1, b2, b3 = target[0], target[1], target[2], target[3]
    dot = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
    if dot < 0.0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
        dot = -dot
    if dot > 0.9995:
        c0, c1, c2, c3 = (
            a0 + slerp_w * (b0 - a0),
            a1 + slerp_w * (b1 - a1),
            a2 + slerp_w * (b2 - a2),
            a3 + slerp_w * (b3 - a3),
        )
    else:
        omega = math.acos(dot)
        so = math.sin(omega)
        f0, f1 = math.sin((1.0 - slerp_w) * omega) / so, math.sin(slerp_w * omega) / so
        c0, c1, c2, c3 = f0 * a0 + f1 * b0, f0 * a1 + f1 * b1, f0 * a2 + f1 * b2, f0 * a3 + f1 * b3
    nn = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3)
    ax, ay, az, aw = c0 / nn, c1 / nn, c2 / nn, c3 / nn  # the new reference
    # rotation error log(q_r q^-1) (control.rotation_error / quat_log)
    bx, by, bz, bw = -quat[0], -quat[1], -quat[2], quat[3]
    ex = aw * bx + ax * bw + ay * bz - az * by
    ey = aw * by - ax * bz + ay * bw + az * bx
    ez = aw * bz + ax * by - ay * bx + az * bw
    ew = aw * bw - ax * bx - ay * by - az * bz
    if ew < 0.0:
        ex, ey, ez, ew = -ex, -ey, -ez, -ew
    en = math.sqrt(ex * ex + ey * ey + ez * ez)
    scale = 2.0 if en < 1e-12 else 2.0 * math.atan2(en, ew) / en
    # gain [D, d_rot I] (control.damping_matrix) and wrench
    gain = np.zeros((6, 6))
    speed = math.sqrt(des[0] * des[0] + des[1] * des[1] + des[2] * des[2])
    if speed <= 0.0 or d1 == d2:
        for i in range(3):
            gain[i, i] = d2
    else:
        s = min(1.0, speed / v_eps)
        c = (d1 - d2) * s / (speed * speed)
        for i in range(3):
            for j in range(3):
                gain[i, j] = (d2 if i == j else 0.0) + c * (des[i] * des[j])
    for i in range(3, 6):
        gain[i, i] = d_rot
    wrench = np.empty(6)
    for i in range(3):
        wrench[i] = gain[i, 0] * des[0] + gain[i, 1] * des[1] + gain[i, 2] * des[2]
    wrench[3] = k_rot * (scale * ex)
    wrench[4] = k_rot * (scale * ey)
    wrench[5] = k_rot * (scale * ez)
    # J J^T + 1e-4 I, Cholesky, X = (J J^T + l^2 I)^-1 J
    jjt = np.empty((6, 6))
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += jac[i, k] * jac[j, k]
            jjt[i, j] = acc
            jjt[j, i] = acc
        jjt[i, i] += 1e-4
    low = np.zeros((6, 6))
    for j in range(6):
        acc = jjt[j, j]
        for k in range(j):
            acc -= low[j, k] * low[j, k]
        if not acc > 0.0:
            return -1
        d = math.sqrt(acc)
        low[j, j] = d
        for i in range(j + 1, 6):
            acc = jjt[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            low[i, j] = acc / d
    xs = np.empty((6, n))
    for col in range(n):
        for i in range(6):
            acc = jac[i, col]
            for k in range(i):
                acc -= low[i, k] * xs[k, col]
            xs[i, col] = acc / low[i, i]
        for i in range(5, -1, -1):
            acc = xs[i, col]
            for k in range(i + 1, 6):
                acc -= low[k, i] * xs[k, col]
            xs[i, col] = acc / low[i, i]
    # N^T = I - J^T X, tau_0, B = J^T G J + d_null N^T
    null_t = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(6):
                acc += jac[k, i] * xs[k, j]
            null_t[i, j] = (1.0 if i == j else 0.0) - acc
    e = np.empty(n)
    for i in range(n):
        e[i] = q[i] - posture[i]
    tau0 = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(6):
            acc += jac[k, i] * wrench[k]
        acc2 = 0.0
        for j in range(n):
            acc2 += null_t[i, j] * e[j]
        tau0[i] = acc - k_null * acc2
    gj = np.empty((6, n))
    for i in range(6):
        for j in range(n):
            acc = 0.0
            for k in range(6):
                acc += gain[i, k] * jac[k, j]
            gj[i, j] = acc
    b_mat = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(6):
                acc += jac[k, i] * gj[k, j]
            b_mat[i, j] = acc + d_null * null_t[i, j]
    # backward-Euler damping: (M + dt B) dq+ = M dq + dt tau_0
    a = np.empty((n, n))
    rhs = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            a[i, j] = m[i, j] + dt * b_mat[i, j]
            acc += m[i, j] * dq[j]
        rhs[i] = acc + dt * tau0[i]
    if not _lu_solve(a, rhs, n):
        return -1
    tau = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += b_mat[i, j] * rhs[j]
        tau[i] = tau0[i] - acc + bias[i]
    code = _guard(tau, q, dq, m, bias, gp, gs, n)
    if code >= 0:  # the tick is done: keep the new reference (on -1 nothing changed)
        r[0], r[1], r[2], r[3] = ax, ay, az, aw
    return code


@_jit
def servo_tick(q, dq, q_target, dq_ff, m, bias, sp, gp, gs):  # pragma: no cover - compiled
    """One tick of :meth:`JointTanhAction.run`: servo torque, then the guard (see above)."""
    n = len(q)
    m = _matrix(m)
    kv, kd, v_max = sp[0], sp[1], sp[2]
    lo, hi = sp[S_SCALARS : S_SCALARS + n], sp[S_SCALARS + n : S_SCALARS + 2 * n]
    u = np.empty(n)
    for i in range(n):
        v = kv * (q_target[i] - q[i]) + dq_ff[i]
        v = min(max(v, kv * (lo[i] - q[i])), kv * (hi[i] - q[i]))
        v = min(max(v, -v_max), v_max)
        u[i] = kd * (v - dq[i])
    tau = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += m[i, j] * u[j]
        tau[i] = acc + bias[i]
    return _guard(tau, q, dq, m, bias, gp, gs, n)


@_jit
def servo_reference(
    q, x, quat, jac, mu, v, normal, target, push, a, scale, mp, q_target, dq_ff
):  # pragma: no cover - compiled
    """The step-level part of :meth:`JointTanhAction.run`: :meth:`JointTanhAction.reference`
    (one damped resolved-rate step towards ``mu``, the prior's velocity ``v`` mapped the
    same way) and :meth:`JointTanhAction.targets` (the tanh-space offset ``scale * a``),
    written into ``q_target`` and ``dq_ff``.

    ``mp``: the tanh map's ``[t_max]`` then ``lower (n)``, ``upper (n)`` (its band),
    ``q_o (n)``, ``q_e (n)``. Returns ``False`` (nothing written) when ``J J^T + 1e-4 I``
    cannot be factorised or the reference is not finite (NaN state): the caller then runs
    the numpy step, which reports such input as it always did.
    """
    n = len(q)
    jac = _matrix(jac)
    ax, ay, az, aw = target[0], target[1], target[2], target[3]
    bx, by, bz, bw = -quat[0], -quat[1], -quat[2], quat[3]
    ex = aw * bx + ax * bw + ay * bz - az * by
    ey = aw * by - ax * bz + ay * bw + az * bx
    ez = aw * bz + ax * by - ay * bx + az * bw
    ew = aw * bw - ax * bx - ay * by - az * bz
    if ew < 0.0:
        ex, ey, ez, ew = -ex, -ey, -ez, -ew
    en = math.sqrt(ex * ex + ey * ey + ez * ez)
    sc = 2.0 if en < 1e-12 else 2.0 * math.atan2(en, ew) / en
    c = 0.1 * push
    rhs = np.zeros((6, 2))
    for i in range(3):
        rhs[i, 0] = mu[i] - x[i] - c * normal[i]
        rhs[i, 1] = v[i]
    rhs[3, 0], rhs[4, 0], rhs[5, 0] = sc * ex, sc * ey, sc * ez
    jjt = np.empty((6, 6))
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += jac[i, k] * jac[j, k]
            jjt[i, j] = acc
            jjt[j, i] = acc
        jjt[i, i] += 1e-4
    low = np.zeros((6, 6))
    for j in range(6):
        acc = jjt[j, j]
        for k in range(j):
            acc -= low[j, k] * low[j, k]
        if not acc > 0.0:
            return False
        d = math.sqrt(acc)
        low[j, j] = d
        for i in range(j + 1, 6):
            acc = jjt[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            low[i, j] = acc / d
    for col in range(2):
        for i in range(6):
            acc = rhs[i, col]
            for k in range(i):
                acc -= low[i, k] * rhs[k, col]
            rhs[i, col] = acc / low[i, i]
        for i in range(5, -1, -1):
            acc = rhs[i, col]
            for k in range(i + 1, 6):
                acc -= low[k, i] * rhs[k, col]
            rhs[i, col] = acc / low[i, i]
    t_max = mp[0]
    lo, hi = mp[1 : 1 + n], mp[1 + n : 1 + 2 * n]
    q_o, q_e = mp[1 + 2 * n : 1 + 3 * n], mp[1 + 3 * n : 1 + 4 * n]
    qt = np.empty(n)
    ff = np.empty(n)
    for i in range(n):
        step = 0.0
        step_ff = 0.0
        for k in range(6):
            step += jac[k, i] * rhs[k, 0]
            step_ff += jac[k, i] * rhs[k, 1]
        q_ref = q[i] + step
        if not math.isfinite(q_ref):
            return False
        qc = min(max(q_ref, lo[i]), hi[i])
        t = min(max((qc - q_o[i]) / q_e[i], -t_max), t_max)
        xi = math.atanh(t) + scale * a[i]
        t = min(max(math.tanh(xi), -t_max), t_max)
        qt[i] = q_o[i] + q_e[i] * t
        ff[i] = step_ff
    for i in range(n):
        q_target[i] = qt[i]
        dq_ff[i] = ff[i]
    return True
