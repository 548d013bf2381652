"""Input validation shared by the public functions of spil.

Every public entry point validates its arrays here so that bad input fails
early with a message naming the argument and the shape that was expected,
instead of propagating into a silently wrong answer.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeGuard

import numpy as np
from numpy.typing import ArrayLike


def as_float_array(
    value: object,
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
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array: {exc}") from None
    _check_real_dtype(raw, name)
    try:
        arr = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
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


def as_sample_weight(sample_weight: ArrayLike | None, n: int) -> np.ndarray:
    """Per-point weights ``(n,)``, all strictly positive; ``None`` means ones (eq. 6.5)."""
    if sample_weight is None:
        return np.ones(n)
    w = as_float_array(sample_weight, "sample_weight", shape=(n,))
    if np.any(w <= 0):
        raise ValueError("sample_weight must be strictly positive")
    return w


def _check_real_dtype(arr: np.ndarray, name: str) -> None:
    """Refuse strings, complex numbers and booleans where real numbers are expected.

    numpy would parse ``"1.5"``, drop an imaginary part with only a ``ComplexWarning`` and
    read ``True`` as 1: each a silently wrong answer, so each is a ``TypeError`` here.
    """
    kind = arr.dtype.kind
    if kind in "USV":
        raise TypeError(f"{name} must be numeric, got strings or bytes (dtype {arr.dtype})")
    if kind == "c":
        raise TypeError(f"{name} must be real, got complex values (dtype {arr.dtype})")
    if kind == "b":
        raise TypeError(f"{name} must be numeric, got booleans")
    if kind == "O":
        for item in arr.ravel():
            if isinstance(item, (str, bytes, bool, np.bool_, complex, np.complexfloating)):
                raise TypeError(f"{name} must be real numbers, got an element {item!r}")
            if item is None:
                raise TypeError(f"{name} must be real numbers, got None")


def _is_real_scalar(value: object) -> TypeGuard[int | float | np.integer | np.floating]:
    if isinstance(value, (bool, np.bool_)):
        return False
    return isinstance(value, (int, float, np.integer, np.floating))


def check_real(
    value: object,
    name: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    strict: bool = False,
    allow_inf: bool = False,
) -> float:
    """Return ``value`` as a float after checking it is a real number in range.

    Parameters
    ----------
    value : object
        The user input; ``int``/``float`` and numpy's real scalars are accepted.
    name : str
        Argument name used in error messages.
    minimum, maximum : float, optional
        Inclusive bounds (``minimum`` exclusive when ``strict``).
    strict : bool
        ``value > minimum`` instead of ``>=``.
    allow_inf : bool
        Accept ``+inf`` (never NaN).

    Raises
    ------
    TypeError
        Strings, bytes, booleans, complex numbers, arrays, None.
    ValueError
        NaN, inf (unless allowed) or out of range.
    """
    if not _is_real_scalar(value):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if np.isnan(v) or (np.isinf(v) and not (allow_inf and v > 0)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {minimum}, got {value!r}")
    if maximum is not None and v > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value!r}")
    return v


def check_positive(value: object, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float after checking it is finite and (strictly) positive."""
    if not _is_real_scalar(value):
        raise TypeError(f"{name} must be a real scalar, got {type(value).__name__} {value!r}")
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return v


def check_int(value: object, name: str, minimum: int = 1, maximum: int | None = None) -> int:
    """Return ``value`` as an int after checking it is an integer in ``[minimum, maximum]``.

    Floats are refused even when integral (``2.0``): a count is an integer.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int >= {minimum}, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be an int <= {maximum}, got {value!r}")
    return int(value)


# Largest |value| accepted where values are squared (kernel inputs, times, data whose
# covariances are formed): (1e150)^2 = 1e300 still fits float64, 1e155^2 does not.
MAX_MAGNITUDE = 1e150


def check_magnitude(arr: np.ndarray, name: str, limit: float = MAX_MAGNITUDE) -> np.ndarray:
    """Refuse values beyond ``+-limit``: their squares would overflow to inf and NaN."""
    if arr.size:
        top = float(np.max(np.abs(arr)))
        if top > limit:
            raise ValueError(
                f"{name} has a value of magnitude {top:.3g}, beyond {limit:.0e}: its square "
                "would overflow float64; rescale the data (e.g. other units)"
            )
    return arr


# Memory a single array may take before a size is refused (check_size): 4 GiB.
MAX_ARRAY_BYTES = 4 * 2**30


def check_size(n_bytes: float, what: str, limit: float = MAX_ARRAY_BYTES) -> None:
    """Refuse an allocation whose estimated size ``n_bytes`` passes ``limit``.

    The message gives the estimate, so a typo such as ``n_points=10**9`` fails at once
    instead of allocating until the machine dies.
    """
    if n_bytes > limit:
        raise ValueError(
            f"{what} would need about {n_bytes / 2**30:.3g} GiB, more than the limit of "
            f"{limit / 2**30:.3g} GiB (spil._util.checks.MAX_ARRAY_BYTES)"
        )


def check_choice(value: object, name: str, choices: Sequence[str]) -> str:
    """Check that ``value`` is one of ``choices``."""
    if not isinstance(value, str):
        raise TypeError(f"{name} must be one of {sorted(choices)}, got {type(value).__name__}")
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}")
    return value
