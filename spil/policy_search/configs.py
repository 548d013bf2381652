"""Every method configuration of the policy-search comparison, in one place.

A method is a :class:`MethodConfig`: an optimiser setting (:class:`PI2Config`,
:class:`CMAConfig` or :class:`SB3Config`), the policy class it runs on (``n_basis``, bases
per joint of the open-loop policy, ``None``: the problem's own) and, for the black-box
methods, its ``Theta_0`` on the iCub task (``start``, a spec of
:func:`spil.policy_search.problems.initial_parameters`; ``None``: 0). :data:`METHOD_CONFIGS`
holds the comparison's methods; :mod:`spil.policy_search.sweep` (``method_options``,
``METHOD_TASKS``, ``METHOD_STARTS``) and ``scripts/compare_policy_search.py`` read them from
here. The choices and the study behind them are documented at each entry
(``results/compare_policy_search_tuning.json``: seeds 100-109, 1,000 rollouts per run).

The dataclasses are frozen; :meth:`~PI2Config.options` returns a fresh dict each call, so
changing a returned dict never changes a configuration.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = [
    "PI2Config",
    "CMAConfig",
    "SB3Config",
    "MethodConfig",
    "METHOD_CONFIGS",
    "POSTURE_START",
    "SAC_PER_EPISODE",
]


@dataclass(frozen=True)
class PI2Config:
    """Options of :class:`spil.policy_search.pi2.PI2` (see its parameters)."""

    covariance: float = 1e-2
    n_samples: int = 5
    weighting: Mapping = field(default_factory=lambda: {"kind": "exponential", "temperature": 0.3})
    exploration: Mapping = field(default_factory=lambda: {"kind": "fixed"})
    reuse: int = 0
    importance: bool = True

    def options(self) -> dict:
        """The keyword options ``make_optimizer`` takes (a deep copy)."""
        out = {
            "covariance": self.covariance,
            "n_samples": self.n_samples,
            "weighting": dict(self.weighting),
            "exploration": dict(self.exploration),
        }
        if self.reuse or not self.importance:
            out.update(reuse=self.reuse, importance=self.importance)
        return copy.deepcopy(out)


@dataclass(frozen=True)
class CMAConfig:
    """Options of :class:`spil.policy_search.cma_es.CMAES` (pycma defaults otherwise)."""

    sigma0: float
    popsize: int
    diagonal: bool = False

    def options(self) -> dict:
        return {"sigma0": self.sigma0, "popsize": self.popsize, "diagonal": self.diagonal}


@dataclass(frozen=True)
class SB3Config:
    """An SB3 algorithm and its overrides of
    :data:`spil.policy_search.sb3_baselines.HYPERPARAMS`."""

    algo: str
    overrides: Mapping = field(default_factory=dict)

    def options(self) -> dict:
        from spil.policy_search.sb3_baselines import HYPERPARAMS

        return copy.deepcopy({**HYPERPARAMS[self.algo], **self.overrides})


@dataclass(frozen=True)
class MethodConfig:
    """One method of the comparison: optimiser, policy class and start."""

    optimizer: PI2Config | CMAConfig | SB3Config
    n_basis: int | None = None
    start: Mapping | None = None

    @property
    def task(self) -> dict | None:
        """Task options merged into the problem (``{"n_basis": O}``) or ``None``."""
        return None if self.n_basis is None else {"n_basis": int(self.n_basis)}


#: Theta_0 fitted to the null-space feedback towards the joint reference
#: (SequencingTask.posture_parameters, gain 16 / s, lookahead 3 steps); J_KL before any
#: rollout 1518 with 20 bases per joint, 1533 with 30 and 1502 with 40 (the closed loop
#: itself: 1502; plain IK 4765).
POSTURE_START = {"kind": "posture", "gain": 16.0, "lookahead": 3}

#: SAC's schedule at 1,000 rollouts: one update phase per episode of 20 gradient steps
#: instead of the zoo's 8 steps every 8 env steps (200 per episode), which would take 4.1 h
#: per 1,000-episode seed here (results/sac_budget.json: 0.6 h with this schedule on an
#: idle core). Another SAC than the 100-rollout one, reported apart from it.
SAC_PER_EPISODE = {"train_freq": (1, "episode"), "gradient_steps": 20}

_PI2_ZERO = PI2Config(
    covariance=1e-2,
    n_samples=5,
    weighting={"kind": "range", "eliteness": 10.0},
    exploration={"kind": "block", "learning_rate": 0.5, "floor": 1e-4},
)

METHOD_CONFIGS: Mapping[str, MethodConfig] = {
    # The thesis setting (Sec. 10.3): Theta_0 = 0, Sigma_eps = 1e-2 I, lambda = 0.3, L = 5,
    # on the thesis's O = 5 bases per joint.
    "pi2_thesis": MethodConfig(PI2Config()),
    # The tuning study's choice over all 34 settings of PI2_GRID, median J_KL 1460 on the
    # tuning seeds (1482 at 100 rollouts): the posture start, O = 40 (280 parameters),
    # range weights h = 10, per-joint block adaptation (rate 0.5, floor 1e-4),
    # Sigma_0 = 3e-3 I and L = 10. From the same start 30 bases give 1460-1462, 20 bases
    # 1464-1475 and 10 bases 1500; the other levers (L = 5 / 20, Sigma_0 from 1e-3 to
    # 1e-2, rate 0.2, h = 5, reuse of two updates, diagonal adaptation, a gentler feedback)
    # land between 1464 and 1475.
    "pi2_best": MethodConfig(
        PI2Config(
            covariance=3e-3,
            n_samples=10,
            weighting=_PI2_ZERO.weighting,
            exploration=_PI2_ZERO.exploration,
        ),
        n_basis=40,
        start=POSTURE_START,
    ),
    # The choice over all 34 settings of CMA_GRID (the same tuning budget): the posture
    # start, O = 40, sigma0 = 0.015, popsize 5; median 1459 (1479 at 100 rollouts). 30
    # bases give 1459-1460, 20 bases 1466-1474 (sigma0 0.005-0.05, popsize 5-20).
    "cma": MethodConfig(CMAConfig(0.015, 5), n_basis=40, start=POSTURE_START),
    # The choice among the settings that start at Theta_0 = 0 (first two rounds, 20
    # settings), median 1610: O = 20, range weights h = 10, block adaptation (rate 0.5),
    # Sigma_0 = 1e-2 I, L = 5. The runner-up levers (diagonal adaptation, adaptive
    # temperature, rank weights, reuse with importance weights, L = 10, smaller Sigma_0)
    # land between 1634 and 1700; 5 bases give 1942 and 10 bases 1638.
    "pi2_zero": MethodConfig(_PI2_ZERO, n_basis=20),
    # pycma's CMA-ES from Theta_0 = 0 (20 settings of bases, sigma0 and popsize): O = 20,
    # sigma0 = 0.05, popsize 5; median 1599 (1718 with sigma0 = 0.1, 1917 with 5 bases).
    "cma_zero": MethodConfig(CMAConfig(0.05, 5), n_basis=20),
    # Separable CMA-ES on the problem's own bases (an option of the comparison, off by
    # default).
    "cma_diag": MethodConfig(CMAConfig(0.05, 5, diagonal=True)),
    "ppo": MethodConfig(SB3Config("ppo")),
    "sac": MethodConfig(SB3Config("sac")),
    "sac_episode": MethodConfig(SB3Config("sac", SAC_PER_EPISODE)),
}
