"""The probabilistic reference trajectory ``D_N = {x_n, (mu_n, Sigma_n)}`` of eq. (2.10).

It is the data type every estimator in :mod:`imitation` consumes: GMR produces
it from demonstrations, the structured-prediction estimator and the baselines
are fitted on it.
"""

from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int, check_magnitude
from spil._util.linalg import is_spd, symmetrize
from spil.io import FileFormatError, load_npz, save_npz


def set_read_only(obj: object, **arrays: np.ndarray) -> None:
    """Store ``arrays`` on the frozen dataclass ``obj``, each made read-only (validated once,
    in ``__post_init__``, so nothing may change them afterwards)."""
    for name, value in arrays.items():
        value.setflags(write=False)
        object.__setattr__(obj, name, value)


class InputPoints:
    """The counts shared by the references: ``inputs (N, D_in)`` is set by the dataclass."""

    inputs: np.ndarray

    @property
    def n_points(self) -> int:
        return self.inputs.shape[0]

    @property
    def input_dim(self) -> int:
        return self.inputs.shape[1]


@dataclass(frozen=True)
class ReferenceTrajectory(InputPoints):
    """A Gaussian per input point: ``N(mu_n, Sigma_n)`` at input ``x_n`` (eq. 2.10).

    Parameters
    ----------
    inputs : array_like, shape (N,) or (N, D_in)
        Inputs ``x_n`` (time, phase or any multi-dimensional input).
    means : array_like, shape (N, D)
        Means ``mu_n``.
    covariances : array_like, shape (N, D, D)
        Covariances ``Sigma_n``; each must be symmetric positive definite.
    duration : float, optional
        Real duration in seconds when ``inputs`` is a normalised time.

    Raises
    ------
    TypeError
        If an array is not numeric or ``duration`` is not a real number.
    ValueError
        On wrong shapes (including zero input or output dimensions), NaN/inf, covariances
        that are not SPD, or a ``duration`` that is not positive and finite.
    """

    inputs: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    duration: float | None = None

    def __post_init__(self) -> None:
        # inputs are squared in kernels and means in second moments (eq. 7.5): beyond 1e150
        # they overflow, so they are refused here rather than as NaN in a prediction
        x = check_magnitude(as_float_array(self.inputs, "inputs", ndim=(1, 2)), "inputs")
        if x.ndim == 1:
            x = x[:, None]
        n = x.shape[0]
        if n < 1:
            raise ValueError("inputs must contain at least one point")
        if x.shape[1] < 1:
            raise ValueError(
                f"inputs must have shape (N,) or (N, D_in) with D_in >= 1, got {x.shape}"
            )
        mu = check_magnitude(as_float_array(self.means, "means", ndim=2), "means")
        if mu.shape[0] != n:
            raise ValueError(f"means must have shape (N, D) = ({n}, D), got {mu.shape}")
        d = mu.shape[1]
        if d < 1:
            raise ValueError(f"means must have shape (N, D) = ({n}, D) with D >= 1, got {mu.shape}")
        cov = as_float_array(self.covariances, "covariances", shape=(n, d, d))
        if not is_spd(cov):
            raise ValueError("covariances must all be symmetric positive definite")
        if self.duration is not None:
            object.__setattr__(self, "duration", check_duration(self.duration))
        set_read_only(self, inputs=x, means=mu, covariances=symmetrize(cov))

    @property
    def output_dim(self) -> int:
        return self.means.shape[1]

    def in_seconds(self) -> ReferenceTrajectory:
        """The same reference with normalised-time inputs mapped to seconds (``x * duration``).

        Kernel parameters are tied to the input's unit: the thesis's ``kappa = 6`` (9.1.1)
        is meant for time in seconds, where a 5-s LASA letter spans many kernel widths.
        """
        if self.duration is None:
            raise ValueError("in_seconds needs a reference with a known duration")
        if self.input_dim != 1:
            raise ValueError(f"in_seconds needs a 1-D time input, got input_dim={self.input_dim}")
        return ReferenceTrajectory(
            self.inputs * self.duration, self.means, self.covariances, self.duration
        )

    def subsample(self, step: int) -> ReferenceTrajectory:
        """Every ``step``-th point (always keeping the last one)."""
        step = check_int(step, "step")
        idx = np.unique(np.r_[np.arange(0, self.n_points, step), self.n_points - 1])
        return ReferenceTrajectory(
            self.inputs[idx], self.means[idx], self.covariances[idx], self.duration
        )

    def with_points(
        self, inputs: ArrayLike, means: ArrayLike, covariances: ArrayLike
    ) -> ReferenceTrajectory:
        """This reference with ``J`` rows appended (via-points, eq. 6.4); ``self`` is unchanged.

        Parameters
        ----------
        inputs : array_like, shape (J,) or (J, D_in)
        means : array_like, shape (J, D)
        covariances : array_like, shape (J, D, D)
            SPD.

        Raises
        ------
        TypeError, ValueError
            As the constructor, for the new rows; ``ValueError`` if their input or output
            dimension differs from this reference's.

        Notes
        -----
        Only the new rows are validated (as a reference of their own): this reference's rows
        were checked when it was built, and re-running the SPD check on all ``N + J`` rows
        would be most of the cost of an online via-point update.
        """
        # (np.asarray keeps strings and objects as they are: the constructor refuses them)
        new = ReferenceTrajectory(np.asarray(inputs), np.asarray(means), np.asarray(covariances))
        if (new.input_dim, new.output_dim) != (self.input_dim, self.output_dim):
            raise ValueError(
                f"the new rows must have input and output dimensions ({self.input_dim}, "
                f"{self.output_dim}), got ({new.input_dim}, {new.output_dim})"
            )
        return ReferenceTrajectory._validated(
            np.concatenate([self.inputs, new.inputs]),
            np.concatenate([self.means, new.means]),
            np.concatenate([self.covariances, new.covariances]),
            self.duration,
        )

    @classmethod
    def _validated(cls, inputs, means, covariances, duration) -> ReferenceTrajectory:
        """A reference of arrays already validated by the constructor (not re-checked).

        The frozen-dataclass way of building an instance without ``__post_init__``; private,
        so only this class's own methods can vouch for the arrays.
        """
        out = object.__new__(cls)
        set_read_only(out, inputs=inputs, means=means, covariances=covariances)
        object.__setattr__(out, "duration", duration)
        return out

    def save(self, path: str | os.PathLike) -> None:
        """Save as ``.npz`` (atomic, no pickle)."""
        extra = {} if self.duration is None else {"duration": np.float64(self.duration)}
        save_npz(path, inputs=self.inputs, means=self.means, covariances=self.covariances, **extra)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ReferenceTrajectory:
        """Load a reference written by :meth:`save`; :class:`~spil.io.FileFormatError`
        naming the file if it is not one (or its arrays are not a valid reference)."""
        data = load_npz(path, required=("inputs", "means", "covariances"))
        try:
            duration = float(data["duration"]) if "duration" in data else None
            return cls(data["inputs"], data["means"], data["covariances"], duration)
        except (TypeError, ValueError) as exc:
            raise FileFormatError(path, f"is not a valid reference trajectory ({exc})") from None


def check_duration(duration) -> float:
    """``duration`` as a float after checking it is a positive finite real number."""
    if isinstance(duration, (bool, np.bool_)) or not isinstance(duration, numbers.Real):
        raise TypeError(
            f"duration must be a positive finite number (seconds) or None, "
            f"got {type(duration).__name__}"
        )
    value = float(duration)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"duration must be a positive finite number, got {duration!r}")
    return value
