"""The small base every spil estimator shares: parameters, ``repr`` and the fitted check.

Conventions (scikit-learn's, see ``sklearn/base.py``):

- ``__init__`` only stores its arguments, under the same names: :meth:`BaseEstimator.get_params`
  reads them back from the signature, :meth:`BaseEstimator.set_params` replaces them and
  ``repr`` shows the ones that differ from their defaults. ``type(est)(**est.get_params())``
  is an unfitted copy. An estimator declares its hyperparameters once, as the fields of
  ``@dataclass(eq=False, repr=False)``, whose generated ``__init__`` is that store (``eq`` and
  ``repr`` off: estimators compare by identity, stay hashable and keep this ``repr``); a
  subclass with its own ``__init__`` (one that builds something) writes it out.
- Validation happens in one place, ``fit`` (a decision: as in scikit-learn, so that
  ``set_params`` and a constructor can never leave an estimator half-validated; the error
  still names the argument).
- Learned state ends with ``_``; a method that needs it calls :func:`check_is_fitted`, which
  raises :class:`NotFittedError`.

``NotFittedError`` subclasses ``ValueError`` and ``AttributeError`` (like scikit-learn's) and
also ``RuntimeError``, which spil's estimators raised before it existed, so code catching any
of the three keeps working.
"""

from __future__ import annotations

import functools
import inspect
from typing import Any

__all__ = ["BaseEstimator", "NotFittedError", "check_is_fitted"]


class NotFittedError(ValueError, AttributeError, RuntimeError):
    """A method needing fitted state was called before ``fit``."""


class BaseEstimator:
    """Parameters from the ``__init__`` signature, ``get_params`` / ``set_params``, ``repr``.

    Subclasses set ``_fitted_attribute``, the learned attribute whose presence means fitted
    (:func:`check_is_fitted` reads it).
    """

    _fitted_attribute: str = ""

    @classmethod
    def _param_names(cls) -> tuple[str, ...]:
        return _param_names(cls)

    def get_params(self) -> dict[str, Any]:
        """The hyperparameters, as given to ``__init__`` (or :meth:`set_params`)."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any):
        """Replace hyperparameters by name and return ``self`` (they are checked by ``fit``).

        Raises
        ------
        ValueError
            If a name is not a parameter of this estimator.
        """
        valid = self._param_names()
        for name, value in params.items():
            if name not in valid:
                raise ValueError(
                    f"invalid parameter {name!r} for {type(self).__name__}; valid: {list(valid)}"
                )
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        defaults = _param_defaults(type(self))
        shown = []
        for name, value in self.get_params().items():
            default = defaults.get(name, inspect.Parameter.empty)
            if _same(value, default):
                continue
            shown.append(f"{name}={value!r}")
        return f"{type(self).__name__}({', '.join(shown)})"


@functools.cache
def _param_defaults(cls: type) -> dict[str, Any]:
    """``{name: default}`` of ``cls.__init__``'s parameters (cached: a signature costs ~50 us).

    A ``**kwargs`` that ``__init__`` forwards to its parent's adds the parent's parameters,
    except the ones the class fixes itself (its ``_fixed_params``).
    """
    init = cls.__init__
    if init is object.__init__:
        return {}
    out: dict[str, Any] = {}
    forwards = False
    for p in inspect.signature(init).parameters.values():
        if p.name == "self":
            continue
        if p.kind is p.VAR_POSITIONAL:
            raise TypeError(f"{cls.__name__}.__init__ must name every parameter (no *args)")
        if p.kind is p.VAR_KEYWORD:
            forwards = True
        elif not p.name.startswith("_"):  # private arguments are not hyperparameters
            out[p.name] = p.default
    if forwards:
        parent = next(b for b in cls.__mro__[1:] if "__init__" in vars(b))
        fixed = set(getattr(cls, "_fixed_params", ()))
        for name, default in _param_defaults(parent).items():
            if name not in out and name not in fixed:
                out[name] = default
    return out


def _param_names(cls: type) -> tuple[str, ...]:
    return tuple(_param_defaults(cls))


def _same(value: object, default: object) -> bool:
    if value is default:
        return True
    try:
        return bool(type(value) is type(default) and value == default)
    except (TypeError, ValueError):  # arrays compare elementwise
        return False


def check_is_fitted(estimator: object, attribute: str | None = None) -> None:
    """Raise :class:`NotFittedError` unless ``estimator`` has been fitted.

    Parameters
    ----------
    estimator : object
    attribute : str, optional
        The learned attribute to look for; default the class's ``_fitted_attribute``, else
        any attribute ending in ``_``.
    """
    name = attribute or getattr(estimator, "_fitted_attribute", "")
    if name:
        fitted = hasattr(estimator, name)
    else:
        fitted = any(k.endswith("_") and not k.startswith("__") for k in vars(estimator))
    if not fitted:
        raise NotFittedError(
            f"this {type(estimator).__name__} is not fitted yet; call fit() before using it"
        )
