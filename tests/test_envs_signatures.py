"""Every id's arguments are explicit (``env_signature``: the names ``gym.make`` takes, with
the id's defaults, none hidden behind ``**kwargs``), and a bad name or a bad reset option
is refused with a message that lists every accepted one. Budget: a few seconds."""

import inspect
import re

import gymnasium as gym
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.config import EnvConfig
from spil.envs.icub.env import ICubSequencingEnv
from spil.envs.registration import ENV_IDS, GOAL_OPTIONS, RENAMED_IDS, RL_ENV_IDS, env_signature

TASK_IDS = [i for i in ENV_IDS + RL_ENV_IDS if i.startswith("spil/Kuka")]


def _listed(message: str) -> set[str]:
    """The quoted names of an error message (not of the kwargs Gymnasium appends)."""
    return set(re.findall(r"'(\w+)'", message.split(" was raised from")[0]))


@pytest.mark.filterwarnings("ignore:.*is deprecated:DeprecationWarning")
@pytest.mark.parametrize("env_id", TASK_IDS + sorted(RENAMED_IDS))
def test_a_task_ids_signature_is_every_name_make_takes(env_id):
    sig = env_signature(env_id)
    names = set(sig.parameters)
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in sig.parameters.values())
    assert set(EnvConfig.option_names()) | {"render_mode"} <= names
    assert (set(GOAL_OPTIONS) <= names) == (env_id in RL_ENV_IDS or env_id in RENAMED_IDS)
    spec = gym.spec(env_id)
    for key, value in spec.kwargs.items():  # the id's own defaults
        if key in names:
            assert sig.parameters[key].default == value
    with pytest.raises(TypeError) as err:
        gym.make(env_id, no_such_argument=1)
    # the error lists every name but render_mode (which gym.make takes itself)
    assert _listed(str(err.value)) - {"no_such_argument"} == names - {"render_mode"}


def test_the_icub_signature_is_its_class():
    sig = env_signature("spil/ICubSequencing-v0")
    assert set(sig.parameters) == set(inspect.signature(ICubSequencingEnv).parameters)
    assert not any(
        p.kind is inspect.Parameter.VAR_KEYWORD
        for p in inspect.signature(ICubSequencingEnv).parameters.values()
    )


@pytest.mark.parametrize("env_id", ["spil/KukaWriting-v0", "spil/KukaPolishingVariedGoalSparse-v0"])
def test_a_bad_reset_option_lists_every_accepted_key(env_id):
    env = gym.make(env_id)
    try:
        with pytest.raises(ValueError, match="unknown reset options") as err:
            env.reset(options={"scene_offst": [0.0, 0.0, 0.0]})
        expected = {"via_points", "duration", "control_hz", "demonstrations"}
        if env_id in RL_ENV_IDS:
            expected.add("scene_offset")
        assert _listed(str(err.value)) - {"scene_offst"} == expected
    finally:
        env.close()


def test_the_icub_says_it_takes_no_reset_options():
    env = gym.make("spil/ICubSequencing-v0")
    try:
        with pytest.raises(ValueError, match="takes no options"):
            env.reset(options={"duration": 3.0})
    finally:
        env.close()
