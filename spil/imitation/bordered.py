"""A fitted kernel system grown by extra rows without refactorising it (online via-points).

A fitted estimator holds the Cholesky factor of its ``N x N`` system ``A``. Adding ``J`` rows
(via-points, eq. 6.6) gives the bordered system

    A' = [[A, B], [B^T, C]],      B (N, J),  C (J, J),

which we never factorise. With ``M = A^{-1} B`` and the Schur complement ``S = C - B^T M``
(``J x J``, SPD whenever ``A'`` is), block elimination solves ``A' [y_1; y_2] = [f_1; f_2]`` as

    y_2 = S^{-1} (f_2 - M^T f_1),       y_1 = A^{-1} f_1 - M y_2.

Adding ``J`` rows costs one solve with the fitted factor for ``J`` right-hand sides
(``O(N^2 J)``) plus ``O(N J^2 + J^3)`` to border the Cholesky factor of ``S``; and when
``A^{-1} f_1`` is already known (the fitted model's precomputed coefficients) a new right-hand
side costs ``O(N J P)``. Rows can be added repeatedly: ``M`` and the factor of ``S`` grow by
bordering, the fitted factor is only read.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import get_blas_funcs

# the double-precision triangular solves (BLAS dtrsm / dtrsv), looked up once
dtrsm, dtrsv = get_blas_funcs(("trsm", "trsv"), dtype=np.float64)

__all__ = ["BorderedSystem"]

_FEW_COLUMNS = 8


class BorderedSystem:
    """The system ``[[A, B], [B^T, C]]`` given the Cholesky factor of ``A`` (immutable).

    Parameters
    ----------
    base_cho : tuple
        ``scipy.linalg.cho_factor`` output for ``A`` (``N x N``); it is never modified.

    Attributes
    ----------
    n_base : int
        ``N``.
    n_border : int
        ``J``, the number of rows added so far.
    border_ : ndarray, shape (N, J)
        ``B``.
    solved_border_ : ndarray, shape (N, J)
        ``M = A^{-1} B``.
    schur_chol_ : ndarray, shape (J, J)
        Lower Cholesky factor of ``S = C - B^T M``.
    """

    def __init__(self, base_cho: tuple[np.ndarray, bool]) -> None:
        self.base_cho = base_cho
        n = base_cho[0].shape[0]
        self.n_base = n
        self.border_ = np.zeros((n, 0))
        self.solved_border_ = np.zeros((n, 0))
        self.schur_chol_ = np.zeros((0, 0))

    @property
    def n_border(self) -> int:
        return self.border_.shape[1]

    def base_solve(self, rhs: np.ndarray) -> np.ndarray:
        """``A^{-1} rhs`` with the fitted factor.

        Calls the BLAS triangular solves directly: for the few right-hand sides of an
        online update, ``scipy.linalg.cho_solve``'s LAPACK wrapper costs about three times
        as much at ``N = 1000``.
        """
        factor, lower = self.base_cho
        rhs = np.asarray(rhs, dtype=float)
        # The factor is used through whichever of (F, lower) / (F, upper) views is
        # contiguous, so BLAS never copies it.
        if factor.flags.f_contiguous:
            tri, low = factor, bool(lower)
        else:
            tri, low = factor.T, not bool(lower)
        first, second = (0, 1) if low else (1, 0)  # solve L then L^T (or U^T then U)
        if rhs.ndim == 1:
            z = dtrsv(tri, rhs, lower=int(low), trans=first)
            return dtrsv(tri, z, lower=int(low), trans=second, overwrite_x=1)
        if rhs.shape[1] <= _FEW_COLUMNS:
            # OpenBLAS's trsm is no faster than column-wise trsv for a handful of columns
            # (and slower in practice at N = 1000); keep the per-column path for online updates.
            out = np.empty(rhs.shape, order="F")
            for k in range(rhs.shape[1]):
                z = dtrsv(tri, rhs[:, k], lower=int(low), trans=first)
                out[:, k] = dtrsv(tri, z, lower=int(low), trans=second, overwrite_x=1)
            return out
        z = dtrsm(1.0, tri, rhs, lower=int(low), trans_a=first)
        return dtrsm(1.0, tri, z, lower=int(low), trans_a=second, overwrite_b=1)

    def extend(
        self, border_base: np.ndarray, border_old: np.ndarray, corner: np.ndarray
    ) -> BorderedSystem:
        """A new system with ``J_new`` more rows.

        Parameters
        ----------
        border_base : ndarray, shape (N, J_new)
            New columns against the fitted rows.
        border_old : ndarray, shape (J, J_new)
            New columns against the rows added before.
        corner : ndarray, shape (J_new, J_new)
            The new rows' own block (kernel plus their regulariser).

        Raises
        ------
        ValueError
            If the grown system is not positive definite (e.g. a duplicated hard constraint).
        """
        b_new = np.asarray(border_base, dtype=float)
        j_new = b_new.shape[1]
        if b_new.shape[0] != self.n_base:
            raise ValueError(f"border_base must have shape ({self.n_base}, J), got {b_new.shape}")
        c_old = np.asarray(border_old, dtype=float).reshape(self.n_border, j_new)
        corner = np.asarray(corner, dtype=float).reshape(j_new, j_new)
        m_new = self.base_solve(b_new)
        s22 = corner - b_new.T @ m_new
        if self.n_border:
            s12 = c_old - self.solved_border_.T @ b_new
            l21 = dtrsm(1.0, np.asfortranarray(self.schur_chol_), s12, lower=1).T
            s22 = s22 - l21 @ l21.T
        else:
            l21 = np.zeros((j_new, 0))
        # A pivot at rounding level means the new rows repeat old ones (e.g. two hard
        # constraints at one input): refuse rather than return a meaningless solve.
        scale = float(np.abs(corner.diagonal()).max()) if j_new else 0.0
        tiny = 1e-12 * max(scale, 1e-300)
        try:
            l22 = np.linalg.cholesky(0.5 * (s22 + s22.T))
            if (l22.diagonal() ** 2 <= tiny).any():
                raise np.linalg.LinAlgError
        except np.linalg.LinAlgError:
            raise ValueError(
                "the added rows make the kernel system singular (two hard constraints at the "
                "same input, or weights so large that the Schur complement lost positivity)"
            ) from None
        out = BorderedSystem.__new__(BorderedSystem)
        out.base_cho = self.base_cho
        out.n_base = self.n_base
        out.border_ = np.hstack([self.border_, b_new])
        out.solved_border_ = np.hstack([self.solved_border_, m_new])
        j = self.n_border
        chol = np.zeros((j + j_new, j + j_new))
        chol[:j, :j] = self.schur_chol_
        chol[j:, :j] = l21
        chol[j:, j:] = l22
        out.schur_chol_ = chol
        return out

    def _schur_solve(self, rhs: np.ndarray) -> np.ndarray:
        # Direct BLAS: for these J x J systems the wrappers' overhead would dominate.
        chol = np.asfortranarray(self.schur_chol_)
        z = dtrsm(1.0, chol, np.asfortranarray(rhs), lower=1, trans_a=0)
        return dtrsm(1.0, chol, z, lower=1, trans_a=1, overwrite_b=1)

    def solve(self, rhs: np.ndarray, base_solution: np.ndarray | None = None) -> np.ndarray:
        """``A'^{-1} rhs`` for ``rhs (N + J, P)``.

        Parameters
        ----------
        rhs : ndarray, shape (N + J, P)
        base_solution : ndarray, shape (N, P), optional
            ``A^{-1} rhs[:N]`` if already known; then the cost is ``O(N J P)``.
        """
        f = np.asarray(rhs, dtype=float)
        vector = f.ndim == 1
        if vector:
            f = f[:, None]
        n = self.n_base
        if f.shape[0] != n + self.n_border:
            raise ValueError(f"rhs must have {n + self.n_border} rows, got {f.shape[0]}")
        y1 = self.base_solve(f[:n]) if base_solution is None else np.asarray(base_solution)
        y1 = y1.reshape(n, -1)
        if self.n_border == 0:
            out = y1
        else:
            y2 = self._schur_solve(f[n:] - self.solved_border_.T @ f[:n])
            out = np.vstack([y1 - self.solved_border_ @ y2, y2])
        return out[:, 0] if vector else out
