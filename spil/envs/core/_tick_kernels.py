"""The compiled tick backend's kernels (:mod:`spil.envs.core.backend`; imported only with numba).

One call computes what a KUKA env does between reading pybullet and sending torques at a
physics tick: the passive DS controller of :class:`spil.envs.core.control.PassiveDSController`
(slerp reference, damping matrix, null-space projector, backward-Euler damping) or the joint
servo of :class:`spil.envs.core.control.JointServoController`, followed by the joint-limit
guard of :class:`spil.envs.core.limits.JointLimitGuard` (prediction, disturbance observer,
fast-path test, the active-set brake next to a limit, effort clip). A tick whose linear
systems cannot be factorised (a NaN state, return ``-1``) is left to the numpy code.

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

from spil.envs.core import readings

_jit = numba.njit(cache=True, error_model="numpy")
# the named steps of a kernel: inlined into it (numba's own inlining; LLVM's alone leaves
# the calls and their array arguments, ~8% of a tick)
_step = numba.njit(cache=True, error_model="numpy", inline="always")

C_SCALARS = 10  # scalar entries of ctrl_params before the posture
G_SCALARS = 3  # scalar entries of guard_params and guard_state before the per-joint blocks
S_SCALARS = 3  # scalar entries of servo_params before the band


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
def _damped_cholesky(jac, n, jjt, low):  # pragma: no cover - compiled
    """The lower Cholesky factor of ``J J^T + 1e-4 I`` (6x6) into ``low`` (``jjt`` is
    scratch); False if it is not positive definite (a NaN state)."""
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += jac[i, k] * jac[j, k]
            jjt[i, j] = acc
            jjt[j, i] = acc
        jjt[i, i] += 1e-4
    low[:, :] = 0.0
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
    return True


@_jit
def _cholesky_solve(low, b):  # pragma: no cover - compiled
    """Solve ``L L^T x = b`` in place for every column of ``b`` (6, c)."""
    for col in range(b.shape[1]):
        for i in range(6):
            acc = b[i, col]
            for k in range(i):
                acc -= low[i, k] * b[k, col]
            b[i, col] = acc / low[i, i]
        for i in range(5, -1, -1):
            acc = b[i, col]
            for k in range(i + 1, 6):
                acc -= low[k, i] * b[k, col]
            b[i, col] = acc / low[i, i]


@_jit
def _bound(s, dt, deceleration):  # pragma: no cover - compiled
    """:meth:`JointLimitGuard._bound` of one joint's distance ``s`` to an edge."""
    linear = s / (2.0 * dt)
    if s >= 0.0:
        return min(linear, math.sqrt(2.0 * deceleration * s))
    return linear


@_jit
def _brake(out, q, v_free, m, params, state, n):  # pragma: no cover - compiled
    """:meth:`JointLimitGuard._brake` on ``out`` (in place): the joints whose end-of-tick
    velocity ``v_free`` beats their bound are put on it, the active set growing until no
    other joint beats its own. False if ``M`` cannot be inverted."""
    dt, deceleration = params[0], params[1]
    g = G_SCALARS
    lower, upper = params[g : g + n], params[g + n : g + 2 * n]
    v_min, v_max = np.empty(n), np.empty(n)
    active = np.zeros(n, dtype=np.bool_)
    any_active = False
    for i in range(n):
        v_min[i] = -_bound(q[i] - lower[i], dt, deceleration)
        v_max[i] = _bound(upper[i] - q[i], dt, deceleration)
        active[i] = v_free[i] > v_max[i] or v_free[i] < v_min[i]
        any_active = any_active or active[i]
    state[1] = 1.0 if any_active else 0.0
    if not any_active:
        return True
    m_inv = np.empty((n, n))  # np.linalg.inv: M^-1 column by column
    a = np.empty((n, n))
    col = np.empty(n)
    for j in range(n):
        for i in range(n):
            col[i] = 1.0 if i == j else 0.0
            for c in range(n):
                a[i, c] = m[i, c]
        if not _lu_solve(a, col, n):
            return False
        for i in range(n):
            m_inv[i, j] = col[i]
    target = np.empty(n)
    for i in range(n):
        target[i] = min(max(v_free[i], v_min[i]), v_max[i])
    idx = np.empty(n, dtype=np.int64)
    delta = np.empty(n)
    k = 0
    for _ in range(n):
        k = 0
        for i in range(n):
            if active[i]:
                idx[k] = i
                k += 1
        sub = np.empty((k, k))
        for r in range(k):
            delta[r] = (target[idx[r]] - v_free[idx[r]]) / dt
            for c in range(k):
                sub[r, c] = m_inv[idx[r], idx[c]]
        if not _lu_solve(sub, delta, k):
            return False
        more = False
        for i in range(n):
            acc = 0.0
            for r in range(k):
                acc += m_inv[i, idx[r]] * delta[r]
            v = v_free[i] + dt * acc
            if (v > v_max[i] + 1e-12 or v < v_min[i] - 1e-12) and not active[i]:
                target[i] = min(max(v, v_min[i]), v_max[i])
                active[i] = True  # only joint i's own test reads active[i]
                more = True
        if not more:
            break
    for r in range(k):
        out[idx[r]] += delta[r]
    return True


@_step
def _acceleration(tau, bias, m, n, a, acc):  # pragma: no cover - compiled
    """``acc = M^-1 (tau - b)`` (``a`` is scratch, overwritten by the factorisation); False
    if ``M`` is singular."""
    for i in range(n):
        acc[i] = tau[i] - bias[i]
        for j in range(n):
            a[i, j] = m[i, j]
    return _lu_solve(a, acc, n)


@_jit
def _guard(tau, q, dq, m, bias, params, state, n, work):  # pragma: no cover - compiled
    """The guard on the controller's torque ``tau``: 0 done (the torque to send is in
    ``state``), -1 singular ``M`` (NaN state)."""
    dt = params[0]
    g = G_SCALARS
    lower, upper, effort = params[g : g + n], params[g + n : g + 2 * n], params[g + 2 * n :]
    pred = state[g : g + n]
    dist = state[g + n : g + 2 * n]
    v_free = state[g + 2 * n : g + 3 * n]
    out = state[g + 3 * n : g + 4 * n]
    a = work[0 : n * n].reshape((n, n))
    acc = work[n * n : n * n + n]
    if not _acceleration(tau, bias, m, n, a, acc):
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
    braked = not (s > 0.0 and min(0.5 * s / dt, math.sqrt(2.0 * params[1] * s)) >= speed)
    if braked:
        if not _brake(out, q, v_free, m, params, state, n):
            return -1
    else:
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
        if (saturated or braked) and not _acceleration(out, bias, m, n, a, acc):
            return -1
        for i in range(n):
            pred[i] = dq[i] + dt * acc[i]
        state[0] = 1.0
    return 0


_work_size = _jit(readings.work_size)


@_jit
def passive_ds_tick(
    q, dq, x, quat, jac, m, bias, mu0, mu1, v0, v1, w, extra, push, normal, target, cp, cs, gp, gs
):  # pragma: no cover - compiled
    """:func:`_passive_ds` with its own scratch space."""
    work = np.empty(_work_size(len(q)))
    return _passive_ds(
        q, dq, x, quat, jac, m, bias, mu0, mu1, v0, v1, w, extra, push, normal, target,
        cp, cs, gp, gs, work,
    )  # fmt: skip


@_jit
def _passive_ds(
    q, dq, x, quat, jac, m, bias, mu0, mu1, v0, v1, w, extra, push, normal, target, cp, cs, gp,
    gs, work,
):  # fmt: skip  # pragma: no cover - compiled
    """One tick of :meth:`CartesianResidualAction.run` (controller, then guard); ``work``
    (:func:`spil.envs.core.readings.work_size` floats) holds the temporaries.

    ``mu0, mu1, v0, v1`` (3,): the segment, interpolated at ``w``; ``extra``
    the residual velocity, ``push`` the push speed along ``-normal``; ``target`` the
    target quaternion. Returns the guard's code (see :func:`_guard`), -1 also when
    ``J J^T + 1e-4 I`` or ``M + dt B`` cannot be factorised (NaN state): then neither
    state array was changed, and the caller runs the numpy tick instead, which behaves
    as it always did on such input.

    The steps are those of :meth:`PassiveDSController.torques`, one helper each: the
    desired velocity (eq. 9.2), the slerp reference and its rotation error, the gain
    ``[D, d_rot I]`` and the wrench, the null-space projector, ``tau_0`` and ``B``, and the
    backward-Euler damping; then the guard.
    """
    n = len(q)
    d1, d2, h, v_eps = cp[0], cp[1], cp[2], cp[3]
    k_rot, d_rot, k_null, d_null = cp[4], cp[5], cp[6], cp[7]
    slerp_w, dt = cp[8], cp[9]
    posture = cp[C_SCALARS : C_SCALARS + n]
    # the temporaries, one block of work each
    des, gain, wrench = work[0:3], work[3:39].reshape((6, 6)), work[39:45]
    jjt, low = work[45:81].reshape((6, 6)), work[81:117].reshape((6, 6))
    o = 117
    xs, o = work[o : o + 6 * n].reshape((6, n)), o + 6 * n
    gj, o = work[o : o + 6 * n].reshape((6, n)), o + 6 * n
    null_t, o = work[o : o + n * n].reshape((n, n)), o + n * n
    b_mat, o = work[o : o + n * n].reshape((n, n)), o + n * n
    a, o = work[o : o + n * n].reshape((n, n)), o + n * n
    e, tau0, rhs, tau = (
        work[o : o + n],
        work[o + n : o + 2 * n],
        work[o + 2 * n : o + 3 * n],
        work[o + 3 * n : o + 4 * n],
    )
    o += 4 * n
    _desired_velocity(x, mu0, mu1, v0, v1, w, h, extra, push, normal, des)
    ax, ay, az, aw = _slerp(cs, target, slerp_w)  # the new reference
    rx, ry, rz = _rotation_vector(ax, ay, az, aw, quat)
    _gain_and_wrench(des, d1, d2, v_eps, d_rot, k_rot, rx, ry, rz, gain, wrench)
    if not _damped_cholesky(jac, n, jjt, low):
        return -1
    _null_space(jac, low, n, xs, null_t)
    _task_torque(jac, wrench, null_t, q, posture, k_null, n, e, tau0)
    _velocity_gain(jac, gain, null_t, d_null, n, gj, b_mat)
    if not _backward_euler(m, dq, b_mat, tau0, bias, dt, n, a, rhs, tau):
        return -1
    code = _guard(tau, q, dq, m, bias, gp, gs, n, work[o:])
    if code >= 0:  # the tick is done: keep the new reference (on -1 nothing changed)
        cs[0], cs[1], cs[2], cs[3] = ax, ay, az, aw
    return code


@_step
def _desired_velocity(x, mu0, mu1, v0, v1, w, h, extra, push, normal, des):  # pragma: no cover
    """Eq. (9.2) with feed-forward, the segment interpolated at ``w``, into ``des`` (3,)
    (:meth:`PassiveDSController.desired_velocity`)."""
    for i in range(3):
        mu = mu0[i] + w * (mu1[i] - mu0[i])
        v = v0[i] + w * (v1[i] - v0[i])
        des[i] = v + h * (mu - x[i]) + (extra[i] - push * normal[i])


@_step
def _slerp(r, target, w):  # pragma: no cover - compiled
    """The reference ``r`` (4,) moved towards ``target`` (4,) by :func:`control.slerp` at
    ``w``, as four floats (``r`` is not written)."""
    a0, a1, a2, a3 = r[0], r[1], r[2], r[3]
    b0, b1, b2, b3 = target[0], target[1], target[2], target[3]
    dot = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
    if dot < 0.0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
        dot = -dot
    if dot > 0.9995:
        c0, c1, c2, c3 = (
            a0 + w * (b0 - a0),
            a1 + w * (b1 - a1),
            a2 + w * (b2 - a2),
            a3 + w * (b3 - a3),
        )
    else:
        omega = math.acos(dot)
        so = math.sin(omega)
        f0, f1 = math.sin((1.0 - w) * omega) / so, math.sin(w * omega) / so
        c0, c1, c2, c3 = f0 * a0 + f1 * b0, f0 * a1 + f1 * b1, f0 * a2 + f1 * b2, f0 * a3 + f1 * b3
    nn = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3)
    return c0 / nn, c1 / nn, c2 / nn, c3 / nn


@_step
def _rotation_vector(ax, ay, az, aw, quat):  # pragma: no cover - compiled
    """``log(q_a q^-1)`` (3 floats) of ``q_a = (ax, ay, az, aw)`` and ``quat`` (4,)
    (:func:`control.rotation_error`, :func:`control.quat_log`: the shortest way)."""
    bx, by, bz, bw = -quat[0], -quat[1], -quat[2], quat[3]
    ex = aw * bx + ax * bw + ay * bz - az * by
    ey = aw * by - ax * bz + ay * bw + az * bx
    ez = aw * bz + ax * by - ay * bx + az * bw
    ew = aw * bw - ax * bx - ay * by - az * bz
    if ew < 0.0:
        ex, ey, ez, ew = -ex, -ey, -ez, -ew
    en = math.sqrt(ex * ex + ey * ey + ez * ez)
    scale = 2.0 if en < 1e-12 else 2.0 * math.atan2(en, ew) / en
    return scale * ex, scale * ey, scale * ez


@_step
def _gain_and_wrench(
    des, d1, d2, v_eps, d_rot, k_rot, rx, ry, rz, gain, wrench
):  # pragma: no cover
    """The velocity gain ``[D(des), d_rot I]`` (6, 6) (:func:`control.damping_matrix`) and
    the wrench ``[D des, k_rot r]`` (6,) for the rotation error ``r``."""
    gain[:, :] = 0.0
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
    for i in range(3):
        wrench[i] = gain[i, 0] * des[0] + gain[i, 1] * des[1] + gain[i, 2] * des[2]
    wrench[3] = k_rot * rx
    wrench[4] = k_rot * ry
    wrench[5] = k_rot * rz


@_step
def _null_space(jac, low, n, xs, null_t):  # pragma: no cover - compiled
    """``N^T = I - J^T X`` (n, n) with ``X = (J J^T + l^2 I)^-1 J`` (6, n) into ``xs``, from
    the Cholesky factor ``low`` of ``J J^T + l^2 I``."""
    xs[:, :] = jac
    _cholesky_solve(low, xs)
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(6):
                acc += jac[k, i] * xs[k, j]
            null_t[i, j] = (1.0 if i == j else 0.0) - acc


@_step
def _task_torque(jac, wrench, null_t, q, posture, k_null, n, e, tau0):  # pragma: no cover
    """``tau_0 = J^T wrench - k_null N^T (q - posture)`` into ``tau0`` (``e`` is scratch)."""
    for i in range(n):
        e[i] = q[i] - posture[i]
    for i in range(n):
        acc = 0.0
        for k in range(6):
            acc += jac[k, i] * wrench[k]
        acc2 = 0.0
        for j in range(n):
            acc2 += null_t[i, j] * e[j]
        tau0[i] = acc - k_null * acc2


@_step
def _velocity_gain(jac, gain, null_t, d_null, n, gj, b_mat):  # pragma: no cover - compiled
    """``B = J^T G J + d_null N^T`` into ``b_mat`` (``gj`` = ``G J`` is scratch)."""
    for i in range(6):
        for j in range(n):
            acc = 0.0
            for k in range(6):
                acc += gain[i, k] * jac[k, j]
            gj[i, j] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(6):
                acc += jac[k, i] * gj[k, j]
            b_mat[i, j] = acc + d_null * null_t[i, j]


@_step
def _backward_euler(m, dq, b_mat, tau0, bias, dt, n, a, rhs, tau):  # pragma: no cover
    """``tau = tau_0 - B dq+ + b`` with ``(M + dt B) dq+ = M dq + dt tau_0`` (``a`` and
    ``rhs`` are scratch); False if ``M + dt B`` is singular."""
    for i in range(n):
        acc = 0.0
        for j in range(n):
            a[i, j] = m[i, j] + dt * b_mat[i, j]
            acc += m[i, j] * dq[j]
        rhs[i] = acc + dt * tau0[i]
    if not _lu_solve(a, rhs, n):
        return False
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += b_mat[i, j] * rhs[j]
        tau[i] = tau0[i] - acc + bias[i]
    return True


@_jit
def servo_tick(q, dq, q_target, dq_ff, m, bias, sp, gp, gs):  # pragma: no cover - compiled
    """:func:`_servo` with its own scratch space."""
    work = np.empty(_work_size(len(q)))
    return _servo(q, dq, q_target, dq_ff, m, bias, sp, gp, gs, work)


@_jit
def _servo(q, dq, q_target, dq_ff, m, bias, sp, gp, gs, work):  # pragma: no cover - compiled
    """One tick of :meth:`JointTanhAction.run`: servo torque, then the guard (see above)."""
    n = len(q)
    kv, kd, v_max = sp[0], sp[1], sp[2]
    lo, hi = sp[S_SCALARS : S_SCALARS + n], sp[S_SCALARS + n : S_SCALARS + 2 * n]
    u = work[0:n]
    for i in range(n):
        v = kv * (q_target[i] - q[i]) + dq_ff[i]
        v = min(max(v, kv * (lo[i] - q[i])), kv * (hi[i] - q[i]))
        v = min(max(v, -v_max), v_max)
        u[i] = kd * (v - dq[i])
    tau = work[n : 2 * n]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += m[i, j] * u[j]
        tau[i] = acc + bias[i]
    return _guard(tau, q, dq, m, bias, gp, gs, n, work[2 * n :])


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
    rx, ry, rz = _rotation_vector(target[0], target[1], target[2], target[3], quat)
    c = 0.1 * push
    rhs = np.zeros((6, 2))
    for i in range(3):
        rhs[i, 0] = mu[i] - x[i] - c * normal[i]
        rhs[i, 1] = v[i]
    rhs[3, 0], rhs[4, 0], rhs[5, 0] = rx, ry, rz
    jjt, low = np.empty((6, 6)), np.empty((6, 6))
    if not _damped_cholesky(jac, n, jjt, low):
        return False
    _cholesky_solve(low, rhs)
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


# ------------------------------------------------------------ from the reading array
# The entry points below take what pybullet reported as one float64 array (the layout of
# spil.envs.core.readings.ReadingLayout) and the surface as a geometry array
# (spil.envs.core.geometry), and call the kernels above.


@_jit
def tool_point(buf, n, tool):  # pragma: no cover - compiled
    """The tool point (3,): the link position plus the link quaternion applied to ``tool``
    (the arithmetic of :func:`spil.envs.core.robot._tool_point`)."""
    out = np.empty(3)
    _tool_point_into(buf, n, tool, out)
    return out


@_jit
def _tool_point_into(buf, n, tool, out):  # pragma: no cover - compiled
    """:func:`tool_point` into ``out`` (3,)."""
    p, o = 2 * n, 2 * n + 3
    x, y, z, w = buf[o], buf[o + 1], buf[o + 2], buf[o + 3]
    vx, vy, vz = tool[0], tool[1], tool[2]
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    out[0] = buf[p] + (vx + w * tx + (y * tz - z * ty))
    out[1] = buf[p + 1] + (vy + w * ty + (z * tx - x * tz))
    out[2] = buf[p + 2] + (vz + w * tz + (x * ty - y * tx))


@_jit
def _shepperd(r00, r01, r02, r10, r11, r12, r20, r21, r22, out):  # pragma: no cover
    """:func:`spil.envs.core.control._shepperd` into ``out`` (4,)."""
    tr = r00 + r11 + r22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q0, q1, q2, q3 = (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q0, q1, q2, q3 = 0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q0, q1, q2, q3 = (r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q0, q1, q2, q3 = (r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s
    nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    out[0], out[1], out[2], out[3] = q0 / nq, q1 / nq, q2 / nq, q3 / nq


@_jit
def _frame_quaternion(zx, zy, zz, hx, hy, hz, out):  # pragma: no cover - compiled
    """:func:`spil.envs.core.control.frame_quaternion_floats` into ``out`` (4,)."""
    nz = math.sqrt(zx * zx + zy * zy + zz * zz)
    zx, zy, zz = zx / nz, zy / nz, zz / nz
    xx = xy = xz = nx = 0.0
    for _ in range(2):
        d = hx * zx + hy * zy + hz * zz
        xx, xy, xz = hx - d * zx, hy - d * zy, hz - d * zz
        nx = math.sqrt(xx * xx + xy * xy + xz * xz)
        if nx > 1e-9:
            break
        if abs(zx) < 0.9:
            hx, hy, hz = 1.0, 0.0, 0.0
        else:
            hx, hy, hz = 0.0, 1.0, 0.0
    xx, xy, xz = xx / nx, xy / nx, xz / nx
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    _shepperd(xx, yx, zx, xy, yy, zy, xz, yz, zz, out)


@_jit
def contact(x, geom, normal, target):  # pragma: no cover - compiled
    """Normal (3,) and target orientation (4,) at ``x`` into ``normal`` and ``target``;
    returns the signed distance (the layout of :mod:`spil.envs.core.geometry`)."""
    ox, oy, oz = x[0] - geom[1], x[1] - geom[2], x[2] - geom[3]  # the surface's frame
    if geom[0] == 0.0:  # plane: a the normal, b a point
        for i in range(3):
            normal[i] = geom[4 + i]
        for i in range(4):
            target[i] = geom[11 + i]
        return geom[4] * (ox - geom[7]) + geom[5] * (oy - geom[8]) + geom[6] * (oz - geom[9])
    dx, dy, dz = ox - geom[4], oy - geom[5], oz - geom[6]
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    nx, ny, nz = dx / r, dy / r, dz / r
    normal[0], normal[1], normal[2] = nx, ny, nz
    _frame_quaternion(-nx, -ny, -nz, geom[15], geom[16], geom[17], target)
    return r - geom[10]


@_jit
def passive_ds_reading_tick(buf, seg, a, w, consts, cp, cs, gp, gs, work):  # pragma: no cover
    """:func:`passive_ds_tick` on a reading array, the segment ``seg`` = ``[mu0, mu1, v0,
    v1]`` (12) and the action ``a``. ``consts`` = ``[speed, push, tool (3), geometry]``: the
    residual velocity is ``speed * a``, the tool point the link pose applied to ``tool`` (its
    offset in the link frame), the contact geometry from the geometry block; ``work``
    (:func:`spil.envs.core.readings.work_size` floats) holds the temporaries. The same
    return codes."""
    speed, push, tool, geom = consts[0], consts[1], consts[2:5], consts[5:23]
    n = (len(gp) - G_SCALARS) // 3
    x, normal, target, extra = work[0:3], work[3:6], work[6:10], work[10:13]
    _tool_point_into(buf, n, tool, x)
    contact(x, geom, normal, target)
    for i in range(3):
        extra[i] = speed * a[i]
    o, j, mm = 2 * n + 3, 2 * n + 7, 8 * n + 7
    return _passive_ds(
        buf[0:n], buf[n : 2 * n], x, buf[o : o + 4], buf[j : j + 6 * n].reshape((6, n)),
        buf[mm : mm + n * n].reshape((n, n)), buf[mm + n * n : mm + n * n + n],
        seg[0:3], seg[3:6], seg[6:9], seg[9:12], w, extra, push, normal, target,
        cp, cs, gp, gs, work[16:],
    )  # fmt: skip


@_jit
def servo_reading_tick(buf, q_target, dq_ff, sp, gp, gs, work):  # pragma: no cover - compiled
    """:func:`servo_tick` on a reading array (joint state, mass matrix and bias)."""
    n = len(q_target)
    mm = 8 * n + 7
    return _servo(
        buf[0:n], buf[n : 2 * n], q_target, dq_ff, buf[mm : mm + n * n].reshape((n, n)),
        buf[mm + n * n : mm + n * n + n], sp, gp, gs, work,
    )  # fmt: skip


@_jit
def servo_reading_reference(buf, seg, a, consts, q_target, dq_ff, work):  # pragma: no cover
    """:func:`servo_reference` on a reading array (joint state, link pose, Jacobian),
    towards the end of the segment ``seg`` = ``[mu0, mu1, v0, v1]`` (12). ``consts`` =
    ``[push, scale, tool (3), geometry, the tanh map's parameters]``."""
    push, scale, tool, geom, mp = consts[0], consts[1], consts[2:5], consts[5:23], consts[23:]
    n = len(q_target)
    x, normal, target = work[0:3], work[3:6], work[6:10]
    _tool_point_into(buf, n, tool, x)
    contact(x, geom, normal, target)
    o, j = 2 * n + 3, 2 * n + 7
    return servo_reference(
        buf[0:n], x, buf[o : o + 4], buf[j : j + 6 * n].reshape((6, n)), seg[3:6], seg[9:12],
        normal, target, push, a, scale, mp, q_target, dq_ff,
    )  # fmt: skip


@_jit
def step_outcome(k, phase, buf, table, consts, obs, out):  # pragma: no cover - compiled
    """What a KUKA env reports after a step, from the reading of its end (joint state and
    tool link pose): ``out`` = ``[x (3), signed distance, tracking error, log N(x | mu_k,
    Sigma_k), smallest joint-limit margin, margins (n)]`` and the float32 observation
    ``obs`` ``[q, q_dot, x, phase, prior row]`` clipped into its bounds (the arithmetic of
    :meth:`spil.envs.core.env.RobotTaskEnv._observation`,
    :meth:`~spil.envs.core.env.RobotTaskEnv._info` and
    :meth:`spil.envs.core.priors.PriorTrack.log_likelihood`).

    ``table`` (K + 1, 13 + w): step ``k``'s ``[mu_k (3), L_k row by row (9), log-normaliser,
    the observation's prior entries (w)]``; ``consts``: ``[tool (3), geometry, lower (n),
    upper (n), observation low (m), observation high (m)]`` (the float32 bounds as float64).

    Returns 0, or 1 if the joint state is not finite, 2 if the observation is not (then
    ``obs`` and ``out`` are incomplete and the caller raises).
    """
    n = len(out) - 7
    m = len(obs)
    tool, geom = consts[0:3], consts[3:21]
    lower, upper = consts[21 : 21 + n], consts[21 + n : 21 + 2 * n]
    obs_low, obs_high = consts[21 + 2 * n : 21 + 2 * n + m], consts[21 + 2 * n + m :]
    for i in range(2 * n):
        if not math.isfinite(buf[i]):
            return 1
    x = tool_point(buf, n, tool)
    normal, target = np.empty(3), np.empty(4)
    d = contact(x, geom, normal, target)
    row = table[k]
    m0, m1, m2 = row[0], row[1], row[2]
    r0, r1, r2 = x[0] - m0, x[1] - m1, x[2] - m2
    out[0], out[1], out[2], out[3] = x[0], x[1], x[2], d
    out[4] = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    z0 = r0 / row[3]
    z1 = (r1 - row[6] * z0) / row[7]
    z2 = (r2 - row[9] * z0 - row[10] * z1) / row[11]
    out[5] = row[12] - 0.5 * (z0 * z0 + z1 * z1 + z2 * z2)
    smallest = math.inf
    for i in range(n):
        margin = min(buf[i] - lower[i], upper[i] - buf[i])
        out[7 + i] = margin
        smallest = min(smallest, margin)
    out[6] = smallest
    if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])):
        return 2
    if not math.isfinite(phase):
        return 2
    width = len(row) - 13
    prior_obs = row[13:]
    for i in range(width):
        if not math.isfinite(prior_obs[i]):
            return 2
    # float64 values, then float32 (a finite value beyond float32 becomes inf), then clipped
    for i in range(2 * n):
        obs[i] = buf[i]
    for i in range(3):
        obs[2 * n + i] = x[i]
    obs[2 * n + 3] = phase
    for i in range(width):
        obs[2 * n + 4 + i] = prior_obs[i]
    for i in range(m):
        obs[i] = min(max(obs[i], obs_low[i]), obs_high[i])
    return 0


@_jit
def servo_reference_tick(
    buf, seg, a, consts, q_target, dq_ff, sp, gp, gs, work
):  # pragma: no cover - compiled
    """The first tick of a :meth:`JointTanhAction.run` step in one call:
    :func:`servo_reading_reference`, then :func:`servo_reading_tick` at the same state (the
    reading holds the Jacobian, mass matrix and bias of that state). Returns the tick's
    code, or -2 (nothing written) if the reference step failed: the caller then computes
    the targets in numpy and runs the tick with :func:`servo_reading_tick`."""
    if not servo_reading_reference(buf, seg, a, consts, q_target, dq_ff, work):
        return -2
    return servo_reading_tick(buf, q_target, dq_ff, sp, gp, gs, work)
