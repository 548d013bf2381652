"""Method configurations in one place (spil.policy_search.configs) and the views the sweep
reads. Budget: < 1 s."""

import dataclasses
import json
from pathlib import Path

import pytest

from spil.policy_search import sweep
from spil.policy_search.configs import METHOD_CONFIGS, PI2Config

TUNING = Path(__file__).resolve().parents[1] / "results" / "compare_policy_search_tuning.json"


def test_every_method_has_a_config_and_the_sweep_reads_it():
    for method, config in METHOD_CONFIGS.items():
        assert sweep.method_options(method) == config.optimizer.options()
        assert sweep.METHOD_TASKS.get(method) == config.task
        assert sweep.METHOD_STARTS.get(method) == config.start
    assert set(sweep.METHODS) <= set(METHOD_CONFIGS)
    with pytest.raises(ValueError, match="method must be one of"):
        sweep.method_options("pi3")


def test_options_are_fresh_copies_and_configs_are_frozen():
    options = sweep.method_options("pi2_best")
    options["weighting"]["eliteness"] = -1.0
    options["n_samples"] = 0
    assert sweep.method_options("pi2_best")["weighting"]["eliteness"] == 10.0
    assert sweep.method_options("pi2_best")["n_samples"] == 10
    sac = sweep.method_options("sac_episode")
    sac["policy_kwargs"]["net_arch"].append(1)
    assert sweep.method_options("sac")["policy_kwargs"]["net_arch"] == [400, 300]
    with pytest.raises(dataclasses.FrozenInstanceError):
        METHOD_CONFIGS["pi2_best"].optimizer.covariance = 1.0
    assert PI2Config().options() == {
        "covariance": 1e-2,
        "n_samples": 5,
        "weighting": {"kind": "exponential", "temperature": 0.3},
        "exploration": {"kind": "fixed"},
    }


@pytest.mark.parametrize("method", ["pi2_best", "cma"])
def test_the_tuned_configs_are_the_tuning_studys_choices(method):
    study = json.loads(TUNING.read_text())
    chosen = study[f"chosen_{method}"]
    best = min(
        (v for v in study["variants"].values() if v["method"] == method),
        key=lambda v: v["median"],
    )
    assert chosen["median"] == best["median"]
    recorded = dict(chosen["options"])
    config = METHOD_CONFIGS[method]
    assert recorded.pop("task") == config.task
    assert recorded.pop("theta0") == config.start
    assert recorded.pop("reuse", 0) == 0 and recorded.pop("importance", True) is True
    assert recorded == config.optimizer.options()
    assert study["tuning_seeds"] == list(range(100, 110))
