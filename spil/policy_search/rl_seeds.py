"""The seeds of the RL benchmark: training, tuning and evaluation, pairwise disjoint.

* **Training** runs use seeds ``0, 1, ...`` (:data:`TRAIN_SEEDS`): SB3 seeds the model and
  the training envs with it (env ``i`` of ``n_envs`` resets first with ``seed + i``, then
  draws its tasks from its own ``np_random`` stream).
* **Tuning** trials train with :data:`TUNING_TRAIN_SEEDS` and are scored on episodes reset
  with :data:`TUNING_EVAL_SEEDS`.
* **References** (the no-learning ``prior``, ``random``, ``constant`` and ``oracle``
  controllers of each task family and level) run one episode per seed of
  :data:`REFERENCE_SEEDS`.
* **Evaluation** points of every benchmark cell run one episode per seed of
  :data:`EVAL_SEEDS`, the same held-out tasks at every point, for every learner, mode and
  training seed (so comparisons between cells are paired on the tasks).

No reset seed of one set is a reset seed of another (:func:`check_disjoint`); a training
run's later episodes come from its env's random stream, not from a reset seed.
"""

from __future__ import annotations

from collections.abc import Iterable

#: Training seeds of the benchmark cells (the first ``n`` are used for ``n`` seeds).
TRAIN_SEEDS = tuple(range(10))
#: Training seeds of the tuning trials.
TUNING_TRAIN_SEEDS = tuple(range(100, 110))
#: Reset seeds of the episodes that score a tuning trial.
TUNING_EVAL_SEEDS = tuple(range(2_000_000, 2_000_020))
#: Reset seeds of the held-out evaluation episodes of every benchmark cell.
EVAL_SEEDS = tuple(range(1_000_000, 1_000_020))
#: Reset seeds of the no-learning references' episodes (``--references-only``): the first
#: ``n`` for ``n`` episodes, the same for every reference of an (id, level) (paired).
REFERENCE_SEEDS = tuple(range(3_000_000, 3_001_000))
#: Largest number of training envs of one run (PPO's ``n_envs``): training run ``s`` resets
#: its envs first with seeds ``s .. s + MAX_ENVS - 1``.
MAX_ENVS = 16


def reset_seeds_of_training(seeds: Iterable[int], n_envs: int = MAX_ENVS) -> set[int]:
    """The first reset seeds the training envs of runs ``seeds`` use."""
    return {s + i for s in seeds for i in range(n_envs)}


def check_disjoint() -> None:
    """Raise ``AssertionError`` unless training, tuning and evaluation seeds are disjoint."""
    train = reset_seeds_of_training(TRAIN_SEEDS)
    tune = reset_seeds_of_training(TUNING_TRAIN_SEEDS) | set(TUNING_EVAL_SEEDS)
    evaluation = set(EVAL_SEEDS)
    references = set(REFERENCE_SEEDS)
    assert not (train | tune | evaluation) & references, "reference seeds overlap the others"
    assert not train & tune, "training and tuning seeds overlap"
    assert not train & evaluation, "training and evaluation seeds overlap"
    assert not tune & evaluation, "tuning and evaluation seeds overlap"
