"""The shipped hyperparameter files (spil/envs/hyperparams/<algo>.yml, rl-zoo3 format): they
parse, hold the same values for every id, read back to the spil hyperparameters they were
written from, are accepted by SB3's classes, and by rl-zoo3 where it is installed; the
zoo's ``dict(...)`` strings are read without ``eval``.

Budget: a few seconds (a few env probes, no training).
"""

import keyword

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

import spil.envs
from spil.policy_search.sb3_algos import HYPERPARAMS
from spil.policy_search.sb3_baselines import sb3_run_spec
from spil.policy_search.zoo_hyperparams import (
    HYPERPARAMS_DIR,
    ZOO_KEYS,
    hyperparams_file,
    load_hyperparams,
    parse_call,
    read_zoo_file,
    render_call,
    spil_hyperparams,
    zoo_entry,
)

ALGOS = ("sac", "tqc", "td3", "ppo", "ars")
PER_ID = ("learning_starts", "policy", "replay_buffer_class", "replay_buffer_kwargs")


def _goal(env_id):
    return "Goal" in env_id


@pytest.mark.parametrize("algo", ALGOS)
def test_every_file_parses_with_one_set_of_values_for_every_id(algo):
    path = hyperparams_file(algo)
    assert path.parent == HYPERPARAMS_DIR and path.is_file()
    raw = yaml.safe_load(path.read_text())  # no Python tags in the files
    entries = read_zoo_file(path)
    assert raw == entries
    ids = [i for i in spil.envs.RL_ENV_IDS if algo != "ars" or not _goal(i)]
    assert list(entries) == ids
    common = [{k: v for k, v in e.items() if k not in PER_ID} for e in entries.values()]
    assert all(c == common[0] for c in common)
    for env_id, entry in entries.items():
        assert entry["policy"] == (
            "MultiInputPolicy" if _goal(env_id) else {"ars": "LinearPolicy"}.get(algo, "MlpPolicy")
        )
        assert ("replay_buffer_class" in entry) == (_goal(env_id) and algo in ("sac", "tqc", "td3"))
        T = 120 if "Polishing" in env_id else 100
        if "learning_starts_episodes" in HYPERPARAMS[algo]:
            assert entry["learning_starts"] == HYPERPARAMS[algo]["learning_starts_episodes"] * T
        # the file is the zoo form of the spil values it was written from
        again = zoo_entry(
            algo,
            spil_hyperparams(algo, entry),
            T=T,
            goal_conditioned=_goal(env_id),
            n_timesteps=entry["n_timesteps"],
        )
        assert again == entry


@pytest.mark.parametrize("algo", ALGOS)
def test_sb3_accepts_the_shipped_values_on_a_box_and_a_goal_id(algo):
    for env_id in ("spil/KukaWritingVariedDense-v0", "spil/KukaPolishingVariedGoalSparse-v0"):
        if algo == "ars" and _goal(env_id):
            continue
        hp = load_hyperparams(algo, env_id)
        spec = sb3_run_spec(algo, env_id, hyperparams=hp)
        if "learning_starts" in hp:
            assert spec["kwargs"]["learning_starts"] == hp["learning_starts"]
        assert (spec["her"] is not None) == (_goal(env_id) and algo != "ppo")


def test_unknown_keys_and_other_noise_are_refused():
    with pytest.raises(ValueError, match="neither rl-zoo3 keys"):
        spil_hyperparams("sac", {"learning_rat": 1e-3})
    with pytest.raises(ValueError, match="noise_type"):
        spil_hyperparams("td3", {"noise_type": "ornstein-uhlenbeck", "noise_std": 0.1})
    with pytest.raises(KeyError, match="no entry"):
        load_hyperparams("sac", "spil/Nope-v0")
    assert set(ZOO_KEYS) >= {"n_timesteps", "policy", "policy_kwargs", "normalize"}


def test_zoo_strings_are_read_without_eval():
    text = (
        "dict(log_std_init=-2, ortho_init=False, activation_fn=nn.ReLU, "
        "net_arch=dict(pi=[256, 256], vf=[64]))"
    )
    assert parse_call(text) == {
        "log_std_init": -2,
        "ortho_init": False,
        "activation_fn": "relu",
        "net_arch": {"pi": [256, 256], "vf": [64]},
    }
    assert parse_call("dict(norm_obs=True, norm_reward=False)") == {
        "norm_obs": True,
        "norm_reward": False,
    }
    for evil in (
        "__import__('os').system('true')",
        "dict(a=open('/etc/passwd'))",
        "dict(**x)",
        "nn.Module",
        "dict(a=lambda: 1)",
        "dict(a=",
    ):
        with pytest.raises(ValueError):
            parse_call(evil)


# names a zoo file can hold as dict(...) keywords: identifiers that are not keywords
_NAMES = st.from_regex(r"[a-z_][a-z_0-9]{0,5}", fullmatch=True).filter(
    lambda name: not keyword.iskeyword(name)
)
values = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-1000, 1000),
        st.floats(-1e6, 1e6, allow_nan=False),
        st.text(max_size=5),
    ),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(_NAMES, children, max_size=3),
    max_leaves=8,
)


@given(st.dictionaries(_NAMES, values, max_size=4))
def test_render_and_parse_are_inverse(d):
    assert parse_call(render_call(d)) == d


@pytest.mark.parametrize("name", ["or", "lambda", "None", "two words", "1st", ""])
def test_render_refuses_names_that_cannot_be_keywords(name):
    with pytest.raises(ValueError, match="cannot be a keyword"):
        render_call({name: 1})


def test_rl_zoo3_reads_the_files_if_installed(tmp_path):
    """rl-zoo3's own reading (its ExperimentManager, as ``rl_zoo3.train`` does before it
    builds the model): every entry parses, and every key left for the model is an argument
    of the algorithm's class. A dry parse: nothing trains."""
    import argparse
    import inspect

    zoo = pytest.importorskip("rl_zoo3.exp_manager")
    from rl_zoo3.utils import ALGOS as ZOO_ALGOS

    for algo in ALGOS:
        path = hyperparams_file(algo)
        for env_id in read_zoo_file(path):
            manager = zoo.ExperimentManager(
                argparse.Namespace(), algo, env_id, str(tmp_path), config=str(path), verbose=0
            )
            hyperparams, _ = manager.read_hyperparameters()
            kwargs = manager._preprocess_hyperparams(hyperparams)[0]
            allowed = set(inspect.signature(ZOO_ALGOS[algo].__init__).parameters)
            assert set(kwargs) - allowed <= {"policy", "noise_type", "noise_std"}
            assert manager.n_timesteps == 10_000
