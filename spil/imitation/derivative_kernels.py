"""Time-derivative kernels of the Gaussian kernel (Table 7.2, eqs. 7.15, 7.20-7.21, 7.26-7.29).

For a scalar input ``t`` and ``k(t, s) = exp(-kappa (t - s)^2)`` the feature-space inner
products of Table 7.2 are mixed partial derivatives of the kernel,

    dot-phi(t)^T phi(s)      = d/dt k(t, s),
    dot-phi(t)^T dot-phi(s)  = d^2/(dt ds) k(t, s),   ...

i.e. ``d^a/dt^a d^b/ds^b k(t, s) = (-1)^b h^{(a+b)}(t - s)`` with ``h(r) = exp(-kappa r^2)`` and
``h^{(n)}(r) = (-sqrt(kappa))^n H_n(sqrt(kappa) r) h(r)`` (``H_n`` the physicists' Hermite
polynomials). The thesis writes them as central differences with a step ``delta`` (Table 7.2,
whose ``delta -> 0`` limits these are); we use the analytic derivatives, which are exact, cost
the same and have no step to tune: a predicted velocity is then exactly the time derivative
of the predicted position. :func:`finite_difference_kernel` keeps the thesis's variant (its
error is ``O(delta^2)``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int, check_positive

__all__ = ["rbf_derivative_kernel", "finite_difference_kernel", "hermite_derivatives"]


def hermite_derivatives(
    r: np.ndarray, kappa: float, max_order: int, log_shift: np.ndarray | float = 0.0
) -> np.ndarray:
    """``h^{(n)}(r) exp(log_shift)`` for ``n = 0..max_order``, ``h(r) = exp(-kappa r^2)``.

    Returns shape ``(max_order + 1, *r.shape)``.
    """
    max_order = check_int(max_order, "max_order", 0)
    sk = np.sqrt(kappa)
    u = sk * r
    base = np.exp(log_shift - kappa * r * r)
    out = np.empty((max_order + 1, *r.shape))
    h_prev, h_curr = np.zeros_like(u), np.ones_like(u)  # H_{-1} (unused), H_0
    for n in range(max_order + 1):
        out[n] = (-sk) ** n * h_curr * base
        # H_{n+1} = 2 u H_n - 2 n H_{n-1}
        h_prev, h_curr = h_curr, 2.0 * u * h_curr - 2.0 * n * h_prev
    return out


def _orders(order, n: int, name: str) -> np.ndarray:
    o = np.broadcast_to(np.asarray(order), (n,))
    if not np.issubdtype(o.dtype, np.integer) or np.any(o < 0):
        raise ValueError(f"{name} must be non-negative integers (scalar or shape ({n},))")
    return o.astype(int)


def _times(t, name: str) -> np.ndarray:
    arr = as_float_array(t, name, ndim=(0, 1, 2))
    if arr.ndim == 2:
        if arr.shape[1] != 1:
            raise ValueError(f"{name} must be scalar times, shape (N,) or (N, 1), got {arr.shape}")
        arr = arr[:, 0]
    return np.atleast_1d(arr)


def rbf_derivative_kernel(
    t: ArrayLike,
    s: ArrayLike,
    kappa: float,
    order_t: int | ArrayLike = 0,
    order_s: int | ArrayLike = 0,
    row_log_scale: ArrayLike | None = None,
) -> np.ndarray:
    """Mixed derivatives ``d^a/dt^a d^b/ds^b exp(-kappa (t - s)^2)`` (Table 7.2, analytic).

    Parameters
    ----------
    t : array_like, shape (n,) or (n, 1)
    s : array_like, shape (m,) or (m, 1)
    kappa : float
    order_t : int or array_like of int, shape (n,)
        Derivative order ``a`` for each row (0 position, 1 velocity, 2 acceleration, ...).
    order_s : int or array_like of int, shape (m,)
        Derivative order ``b`` for each column.
    row_log_scale : array_like, shape (n,), optional
        Multiply row ``i`` by ``exp(row_log_scale[i])`` inside the exponential, so that ratios
        of kernel sums stay finite where the plain kernel underflows.

    Returns
    -------
    ndarray, shape (n, m)
    """
    kappa = check_positive(kappa, "kappa")
    t = _times(t, "t")
    s = _times(s, "s")
    a = _orders(order_t, t.shape[0], "order_t")
    b = _orders(order_s, s.shape[0], "order_s")
    r = t[:, None] - s[None, :]
    total = a[:, None] + b[None, :]
    shift = 0.0 if row_log_scale is None else np.asarray(row_log_scale, dtype=float)[:, None]
    derivs = hermite_derivatives(r, kappa, int(total.max(initial=0)), shift)
    out = np.take_along_axis(derivs, total[None], axis=0)[0]
    return out * np.where(b % 2 == 1, -1.0, 1.0)[None, :]


def _central_stencil(order: int, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Shifts and weights of ``order`` nested central differences ``(f(t+d) - f(t-d)) / 2d``."""
    k = np.arange(order + 1)
    shifts = (order - 2 * k) * delta
    binomial = np.array([math.comb(order, int(i)) for i in k], dtype=float)
    weights = (-1.0) ** k * binomial / (2.0 * delta) ** order
    return shifts, weights


def finite_difference_kernel(
    t: ArrayLike,
    s: ArrayLike,
    kappa: float,
    order_t: int = 0,
    order_s: int = 0,
    delta: float = 1e-3,
) -> np.ndarray:
    """Table 7.2 literally: nested central differences of the kernel with step ``delta``.

    Same signature as :func:`rbf_derivative_kernel`, which it approaches as ``O(delta^2)``.
    Orders are scalars here (one block of Table 7.2 at a time).
    """
    kappa = check_positive(kappa, "kappa")
    delta = check_positive(delta, "delta")
    t = _times(t, "t")
    s = _times(s, "s")
    if not (np.isscalar(order_t) and np.isscalar(order_s)):
        raise ValueError("finite_difference_kernel takes scalar orders")
    st, wt = _central_stencil(check_int(order_t, "order_t", 0), delta)
    ss, ws = _central_stencil(check_int(order_s, "order_s", 0), delta)
    out = np.zeros((t.shape[0], s.shape[0]))
    for dt, cw in zip(st, wt):
        for ds, cv in zip(ss, ws):
            r = (t[:, None] + dt) - (s[None, :] + ds)
            # h(r) rounded as in hermite_derivatives (kappa r first): at order 0 both agree
            # exactly
            out += cw * cv * np.exp(-kappa * r * r)
    return out
