"""Input validation shared by the public functions of spil.

Every public entry point validates its arrays here so that bad input fails
early with a message naming the argument and the shape that was expected,
instead of propagating into a silently wrong answer.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike


def as_float_array(
    value: ArrayLike,
    name: str,
    *,
    ndim: int | Sequence[int] | None = None,
    shape: Sequence[int | None] | None = None,
    finite: bool = True,
) -> np.ndarray:
    """Convert ``value`` to a float64 array and validate it.

    Parameters
    ----------
    value : array_like
        The user input.
    name : str
        Argument name used in error messages.
    ndim : int or sequence of int, optional
        Allowed numbers of dimensions.
    shape : sequence of int or None, optional
        Expected shape; ``None`` entries match any size.
    finite : bool
        Reject NaN and inf (default).

    Raises
    ------
    TypeError
        If ``value`` is not numeric.
    ValueError
        If the number of dimensions, the shape or the finiteness is wrong.
    """
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be a numeric array, got {type(value).__name__}")
    if isinstance(value, (list, tuple)):
        try:
            kind = np.asarray(value).dtype.kind
        except (TypeError, ValueError):
            kind = ""  # ragged: the conversion below reports it
        if kind in ("U", "S"):
            raise TypeError(f"{name} must be a numeric array, got text {value!r:.60}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array: {exc}") from None
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            raise ValueError(
                f"{name} must have {' or '.join(map(str, allowed))} dimension(s), "
                f"got shape {arr.shape}"
            )
    if shape is not None:
        expected = tuple(shape)
        ok = arr.ndim == len(expected) and all(
            e is None or e == s for e, s in zip(expected, arr.shape)
        )
        if not ok:
            pretty = "(" + ", ".join("*" if e is None else str(e) for e in expected)
            pretty += ",)" if len(expected) == 1 else ")"
            raise ValueError(f"{name} must have shape {pretty}, got {arr.shape}")
    if finite and not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def as_sample_weight(sample_weight: ArrayLike, n: int) -> np.ndarray:
    """Per-point weights ``(n,)``, all strictly positive; ``None`` means ones (eq. 6.5)."""
    if sample_weight is None:
        return np.ones(n)
    w = as_float_array(sample_weight, "sample_weight", shape=(n,))
    if np.any(w <= 0):
        raise ValueError("sample_weight must be strictly positive")
    return w


def check_positive(value: object, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float after checking it is finite and (strictly) positive."""
    if isinstance(value, (bool, str, bytes)) or not np.isscalar(value):
        raise TypeError(f"{name} must be a real scalar, got {type(value).__name__}")
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return v


def check_int(value: object, name: str, minimum: int = 1) -> int:
    """Return ``value`` as an int after checking it is an integer ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int >= {minimum}, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def check_choice(value: object, name: str, choices: Sequence[str]) -> str:
    """Check that ``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}")
    return value
