"""Constrained DMP (CDMP): the DMP integrated in tanh space, Eqs. (11.1)-(11.2).

A CDMP is a :class:`~spil.imitation.dmp.dmp.DMP` whose output map is
:class:`~spil.imitation.dmp.tanh_space.TanhJointMap`: the demonstration is mapped
into tanh space with Eq. (11.2) (after clipping into the band
``q_o +- q_e (1 - margin)``, since ``arctanh`` diverges at the limits), the
forcing term is fitted and the transformation system integrated there, and
every produced position goes back through Eq. (11.1).  Goal changes, weight
perturbations and coupling terms therefore all act in tanh space, and whatever
finite values they take the joint positions stay strictly inside
``(q_min, q_max)`` (see :mod:`spil.imitation.dmp.tanh_space` for why "strictly" holds
in float64 too).

References
----------
Duan, Ou, Rojas, Gan, Calinon, Caldwell, Tsagarakis (2018). Constrained DMPs for
safe robot learning. (Thesis chapter 11.)
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from spil.imitation.dmp.dmp import DMP
from spil.imitation.dmp.tanh_space import TanhJointMap


class LimitClippingWarning(UserWarning):
    """:meth:`CDMP.fit` clipped demonstration samples into the reachable joint band."""


class CDMP(DMP):
    """DMP in tanh space whose joint positions never leave ``(q_min, q_max)``.

    Parameters
    ----------
    q_min, q_max : array_like, shape (D,)
        Joint limits.
    margin : float
        Fraction of the half range kept free at each limit (see
        :class:`~spil.imitation.dmp.tanh_space.TanhJointMap`).
    **kwargs
        Hyperparameters of :class:`~spil.imitation.dmp.dmp.DMP` (``n_basis``, ``alpha``, ...).

    Attributes
    ----------
    joint_map : TanhJointMap
    n_clipped_ : int
        Number of demonstration samples (per joint, summed) clipped into the band by ``fit``;
        when it is not zero ``fit`` also emits a :class:`LimitClippingWarning`.
    """

    # the parent's parameters forwarded by **kwargs are CDMP's too, but for its fixed map
    _fixed_params = ("output_map",)
    _STATE = (*DMP._STATE, "n_clipped_")

    def __init__(
        self, q_min: ArrayLike, q_max: ArrayLike, *, margin: float = 1e-4, **kwargs: Any
    ) -> None:
        if "output_map" in kwargs:
            raise TypeError("CDMP fixes its output map to the tanh joint map; use DMP instead")
        self.q_min = q_min
        self.q_max = q_max
        self.margin = margin
        self.joint_map = TanhJointMap(q_min, q_max, margin=margin)
        super().__init__(output_map=self.joint_map, **kwargs)

    def fit(self, t: ArrayLike, y: ArrayLike) -> CDMP:
        """Fit in tanh space; see :meth:`DMP.fit`.

        Samples outside the band ``q_o +- q_e (1 - margin)`` (at or beyond a limit) are
        clipped into it; their number is ``n_clipped_`` and a :class:`LimitClippingWarning`
        says how many there are per joint and limit.
        """
        super().fit(t, y)
        q = np.asarray(y, dtype=float)
        above = np.count_nonzero(q > self.joint_map.upper, axis=0)
        below = np.count_nonzero(q < self.joint_map.lower, axis=0)
        self.n_clipped_ = int(above.sum() + below.sum())
        if self.n_clipped_:
            warnings.warn(_clipping_message(self.joint_map, above, below), LimitClippingWarning, 2)
        return self


def _clipping_message(joint_map: TanhJointMap, above: np.ndarray, below: np.ndarray) -> str:
    parts = []
    for j in np.flatnonzero(above + below):
        if above[j]:
            parts.append(
                f"joint {j}: {above[j]} above the upper band edge {joint_map.upper[j]:.6g}"
            )
        if below[j]:
            parts.append(
                f"joint {j}: {below[j]} below the lower band edge {joint_map.lower[j]:.6g}"
            )
    total = int(above.sum() + below.sum())
    return (
        f"CDMP.fit clipped {total} demonstration sample(s) into the reachable band "
        f"q_o +- q_e (1 - margin), margin={joint_map.margin:g}: " + "; ".join(parts)
    )
