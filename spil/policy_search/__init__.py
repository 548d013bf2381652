"""spil.policy_search: PI^BB (Eq. 10.16) and peers for optimising open-loop policy parameters.

Ask/tell optimisers (:class:`PI2`, :class:`CMAES`; the protocol is
:class:`AskTellOptimizer`) are driven by
:func:`run_policy_search` with a pure ``rollout(theta, seed) -> cost`` function; the cost
weighting, mean update and exploration update are separate pieces
(:mod:`spil.policy_search.weighting`, :mod:`spil.policy_search.updates`).
"""

from spil.policy_search.cma_es import CMAES
from spil.policy_search.pi2 import PI2
from spil.policy_search.protocol import AskTellOptimizer
from spil.policy_search.runner import SearchResult, rollout_seed, run_policy_search
from spil.policy_search.updates import (
    BlockDiagonalAdaptation,
    DecayingExploration,
    DiagonalAdaptation,
    FixedExploration,
    FullAdaptation,
    joint_block_labels,
    weighted_mean_update,
)
from spil.policy_search.weighting import (
    ExponentialWeighting,
    RangeNormalizedWeighting,
    effective_sample_size,
)

__all__ = [
    "PI2",
    "CMAES",
    "AskTellOptimizer",
    "run_policy_search",
    "rollout_seed",
    "SearchResult",
    "ExponentialWeighting",
    "RangeNormalizedWeighting",
    "effective_sample_size",
    "weighted_mean_update",
    "FixedExploration",
    "DecayingExploration",
    "DiagonalAdaptation",
    "BlockDiagonalAdaptation",
    "FullAdaptation",
    "joint_block_labels",
]
