"""Kernels on Euclidean inputs (thesis ch. 3 and 9.1.1).

The estimators use the Gaussian (RBF) kernel ``k(x, x') = exp(-kappa * ||x - x'||^2)`` with
``kappa = 6`` by default (thesis 9.1.1), as one value, :class:`GaussianKernel`: its matrix,
the row-rescaled matrix that cannot underflow, and the derivative kernels of Table 7.2 are
its methods, and ``kappa`` is validated once, when the kernel is made. Estimators take it as
their ``kernel`` hyperparameter (a number there is a ``kappa``; ``kappa=`` stays a keyword
convenience mapping to the same object, see :func:`as_kernel`).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_magnitude, check_positive
from spil.imitation.derivative_kernels import finite_difference_kernel, rbf_derivative_kernel

DEFAULT_KAPPA = 6.0


@dataclass(frozen=True)
class GaussianKernel:
    """The Gaussian kernel ``k(x, x') = exp(-kappa ||x - x'||^2)`` (thesis 9.1.1).

    Parameters
    ----------
    kappa : float
        Inverse squared length scale, ``> 0`` and finite, in the unit of the inputs
        (``1/s^2`` for time in seconds).

    Raises
    ------
    TypeError, ValueError
        If ``kappa`` is not a positive finite real number.
    """

    kappa: float = DEFAULT_KAPPA

    def __post_init__(self) -> None:
        # the frozen-dataclass idiom: the validated value is stored once
        object.__setattr__(self, "kappa", check_positive(self.kappa, "kappa"))

    def __call__(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Kernel matrix ``k(a_i, b_j)``, shape ``(n, m)``, of inputs ``(n,)``/``(n, D_in)``."""
        a = as_inputs(a, "a")
        return self.matrix(a, as_inputs(b, "b", dim=a.shape[1]))

    def matrix(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``exp(-kappa ||a_i - b_j||^2)`` of validated ``a (n, D_in)``, ``b (m, D_in)``."""
        d2 = squared_distances(a, b)
        d2 *= -self.kappa
        return np.exp(d2, out=d2)

    def scaled_sq_distances(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``kappa ||a_i - b_j||^2`` (the exponent), shape ``(n, m)``."""
        return self.kappa * squared_distances(a, b)

    def rescaled(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row-rescaled kernel matrix that cannot underflow.

        Returns ``(k_tilde, log_scale)`` with ``k(a_i, b_j) = k_tilde[i, j] exp(-log_scale[i])``
        and ``max_j k_tilde[i, j] = 1``. Far from the data the plain kernel underflows to
        zero for every ``j`` and any ratio of kernel sums becomes 0/0; ratios of row-rescaled
        sums are unaffected by the positive per-row factor. ``log_scale = kappa d_min^2``,
        ``d_min`` the distance from ``a_i`` to its nearest ``b_j``.
        """
        d2 = squared_distances(a, b)
        d2_min = d2.min(axis=1)
        # in place: -kappa * (d2 - d2_min), then exp
        d2 -= d2_min[:, None]
        d2 *= -self.kappa
        return np.exp(d2, out=d2), self.kappa * d2_min

    def sq_distance_from_log_scale(self, log_scale: ArrayLike) -> np.ndarray:
        """``d_min^2`` back from the ``log_scale`` of :meth:`rescaled`."""
        return np.asarray(log_scale, dtype=float) / self.kappa

    def derivative(
        self,
        t: ArrayLike,
        s: ArrayLike,
        order_t: int | ArrayLike = 0,
        order_s: int | ArrayLike = 0,
        row_log_scale: ArrayLike | None = None,
    ) -> np.ndarray:
        """Mixed derivatives ``d^a/dt^a d^b/ds^b k(t, s)`` of scalar inputs (Table 7.2, analytic).

        See :func:`spil.imitation.derivative_kernels.rbf_derivative_kernel`.
        """
        return rbf_derivative_kernel(t, s, self.kappa, order_t, order_s, row_log_scale)

    def finite_difference(
        self, t: ArrayLike, s: ArrayLike, order_t: int = 0, order_s: int = 0, delta: float = 1e-3
    ) -> np.ndarray:
        """Table 7.2 literally: nested central differences of the kernel with step ``delta``.

        See :func:`spil.imitation.derivative_kernels.finite_difference_kernel`.
        """
        return finite_difference_kernel(t, s, self.kappa, order_t, order_s, delta)


def as_kernel(
    kernel: GaussianKernel | float | None, kappa: float = DEFAULT_KAPPA
) -> GaussianKernel:
    """The estimators' ``kernel`` hyperparameter as a :class:`GaussianKernel`.

    ``kernel`` is a GaussianKernel, or a number taken as its ``kappa``. Left at ``None`` it
    is ``GaussianKernel(kappa)``: ``kappa=`` is the keyword convenience for the same object
    (default ``DEFAULT_KAPPA``); a ``kappa`` other than the default beside a ``kernel`` is
    refused rather than silently ignored.

    Raises
    ------
    TypeError
        If ``kernel`` is neither a GaussianKernel nor a real number, or ``kappa`` is not a
        real number.
    ValueError
        If both are given, or on an invalid ``kappa``.
    """
    if kernel is None:
        return GaussianKernel(kappa)
    if not (isinstance(kappa, float | int) and kappa == DEFAULT_KAPPA):
        raise ValueError("give kernel or kappa, not both (kappa=k means kernel=GaussianKernel(k))")
    if isinstance(kernel, GaussianKernel):
        return kernel
    if isinstance(kernel, numbers.Real) and not isinstance(kernel, (bool, np.bool_)):
        return GaussianKernel(kernel)
    raise TypeError(
        f"kernel must be a GaussianKernel or a number (its kappa), got {type(kernel).__name__}"
    )


def as_inputs(x: ArrayLike, name: str = "inputs", dim: int | None = None) -> np.ndarray:
    """Validate kernel inputs: ``(N,)`` or ``(N, D_in)`` -> ``(N, D_in)`` float64."""
    arr = check_magnitude(as_float_array(x, name, ndim=(0, 1, 2)), name)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr[:, None] if dim in (None, 1) else arr[None, :]
    if dim is not None and arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (Q, {dim}), got {arr.shape}")
    return arr


def squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise squared distances ``(n, m)`` between the rows of ``a (n, d)`` and ``b (m, d)``.

    Low input dimensions (time, phase) use exact differences, which keep full relative
    precision near zero distance; higher ones use the Gram expansion (clipped at zero).
    """
    if a.shape[1] <= 3:
        out = None
        for j in range(a.shape[1]):
            diff = a[:, j, None] - b[None, :, j]
            diff *= diff
            if out is None:
                out = diff
            else:
                out += diff
        return np.zeros((a.shape[0], b.shape[0])) if out is None else out
    sq = np.einsum("ij,ij->i", a, a)[:, None] + np.einsum("ij,ij->i", b, b)[None, :]
    return np.maximum(sq - 2.0 * (a @ b.T), 0.0)


def rbf_kernel(a: ArrayLike, b: ArrayLike, kappa: float = DEFAULT_KAPPA) -> np.ndarray:
    """Gaussian kernel matrix ``exp(-kappa ||a_i - b_j||^2)``, shape ``(n, m)``
    (``GaussianKernel(kappa)(a, b)``)."""
    return GaussianKernel(kappa)(a, b)


def rbf_kernel_rescaled(
    a: np.ndarray, b: np.ndarray, kappa: float
) -> tuple[np.ndarray, np.ndarray]:
    """``GaussianKernel(kappa).rescaled(a, b)``: the row-rescaled kernel that cannot underflow."""
    return GaussianKernel(kappa).rescaled(a, b)
