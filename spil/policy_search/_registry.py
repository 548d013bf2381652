"""One mechanism for the pluggable pieces of an update: classes looked up by a ``kind`` name.

The cost weightings (:mod:`spil.policy_search.weighting`) and the exploration updates
(:mod:`spil.policy_search.updates`) are each a family of small classes with a class
attribute ``kind`` and ``get_params() -> {"kind": kind, **options}``. A
:class:`KindRegistry` holds one family and builds a member from what a user or a
configuration file gives: an instance (returned as is), a kind string (default options) or
a ``{"kind": ..., **options}`` dict — so ``make(obj.get_params())`` rebuilds ``obj``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, TypeVar

__all__ = ["KindRegistry"]

T = TypeVar("T")
C = TypeVar("C", bound=type)


class KindRegistry(Generic[T]):
    """The classes of one family, by their ``kind``.

    Parameters
    ----------
    what : str
        The argument the spec is given as (``"weighting"``, ``"exploration"``), for messages.
    base : type
        The family's base class; an instance of it is returned unchanged by :meth:`make`.
    """

    def __init__(self, what: str, base: type[T]) -> None:
        self.what = what
        self.base = base
        self._classes: dict[str, Callable[..., T]] = {}

    def register(self, cls: C) -> C:
        """Class decorator: file ``cls`` under its ``kind`` attribute (unique)."""
        kind = getattr(cls, "kind", None)
        if not isinstance(kind, str) or not kind or kind in self._classes:
            raise ValueError(f"{cls.__name__}.kind must be a new, non-empty name, got {kind!r}")
        self._classes[kind] = cls
        return cls

    @property
    def kinds(self) -> list[str]:
        """The registered kinds, sorted."""
        return sorted(self._classes)

    def make(self, spec: object) -> T:
        """``spec`` if it is an instance of the family, else the class its kind names, built
        with the dict's other entries as keyword options.

        Raises
        ------
        TypeError
            For a spec that is none of an instance, a string or a dict with a ``"kind"``
            key, or for options the class does not take (the message names them).
        ValueError
            For an unknown kind (the message lists the known ones).
        """
        if isinstance(spec, self.base):
            return spec
        if isinstance(spec, str):
            spec = {"kind": spec}
        if not isinstance(spec, dict) or "kind" not in spec:
            raise TypeError(
                f"{self.what} must be a {self.base.__name__}, one of the kinds {self.kinds} or a "
                f"dict with a 'kind' key, got {spec!r}"
            )
        params: dict[str, Any] = dict(spec)
        kind = params.pop("kind")
        if not isinstance(kind, str) or kind not in self._classes:
            raise ValueError(f"{self.what} kind must be one of {self.kinds}, got {kind!r}")
        try:
            return self._classes[kind](**params)
        except TypeError as exc:
            raise TypeError(f"bad options for {self.what} {kind!r}: {exc}") from None
