"""spil: structured-prediction imitation learning for robots.

One import namespace for the three packages, in data-flow order:

- :mod:`spil.imitation`: demonstrations -> GMM/GMR reference -> structured-prediction
  estimators, adaptation, manifolds, DMP / CDMP and the ProMP / KMP baselines;
- :mod:`spil.envs`: pybullet Gymnasium environments (``import spil.envs`` registers the
  ``spil/`` ids);
- :mod:`spil.policy_search`: PI^BB and its peers;
- :mod:`spil.io`: the file formats all three write (atomic ``.npz`` / JSON with a format
  version, loaded without pickle).

The subpackages are imported on first use, so ``import spil`` alone is cheap.
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # what static tools see; at run time __getattr__ imports on first use
    from spil import envs, imitation, io, policy_search

try:
    __version__: str = version("spil-robotics")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

_SUBPACKAGES = ("imitation", "envs", "policy_search", "io")

__all__ = ["__version__", "imitation", "envs", "policy_search", "io"]  # __version__ + _SUBPACKAGES


def __getattr__(name: str):
    if name in _SUBPACKAGES:
        return import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
