"""The stable-baselines3 learners spil trains and loads, and the JSON spec that rebuilds one.

Five algorithms (:data:`ALGORITHMS`): SAC, TD3 and PPO from stable-baselines3, TQC and ARS
(with its linear policy) from sb3-contrib. Their hyperparameters (:data:`HYPERPARAMS`) are
rl-baselines3-zoo's tuned values for the pybullet locomotion tasks
(``HalfCheetahBulletEnv-v0`` in the zoo's ``hyperparams/<algo>.yml``), with the changes
this problem forces, each stated at its entry:

* PPO runs 4 environments instead of 16 (a 2-core machine; it also keeps 10 episodes per
  update, so the 100-episode budget gets 10 policy updates instead of 2).
* SAC, TQC and TD3 warm up for 10 episodes (``learning_starts_episodes``: the zoo's
  ``learning_starts = 10000`` steps would be half of the 100-episode budget at T = 200;
  the zoo's own real-robot entry also uses "10 episodes of warm-up").
* TD3 runs without the zoo's ``TimeFeatureWrapper`` (every algorithm sees the env's own
  observation, which already holds the episode's phase on the spil ids).

On a goal-conditioned id (a ``Dict`` observation with ``observation``, ``achieved_goal`` and
``desired_goal`` and a ``compute_reward``, e.g. ``spil/KukaWritingVariedGoalSparse-v0``) SAC, TQC
and TD3 use ``MultiInputPolicy`` with SB3's ``HerReplayBuffer`` (the zoo's HER setting:
4 relabelled goals per transition, strategy ``"future"``), PPO ``MultiInputPolicy``
alone; ARS's policies take a flat ``Box`` only, so it refuses a ``Dict`` id. gSDE
(``use_sde``) needs a ``Box`` action space: on a discrete one (``CartPole-v1``) the zoo's
``use_sde=True`` is dropped unless asked for explicitly, which is then an error.

A run is described by a **spec** (:func:`model_spec`): a JSON-safe dict of the algorithm,
the policy, the env id and kwargs, the SB3 constructor arguments as JSON values, the HER
and normalisation settings, the seed and the spaces. :func:`build_model` makes the SB3
model from a spec, for a new run and for a saved one alike
(:mod:`spil.policy_search.sb3_files` loads only tensors into it), so nothing but names from
this module's tables ever becomes a Python object.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from spil.policy_search._env_checks import EnvIdError, EnvInfo, probe_env

__all__ = [
    "ALGORITHMS",
    "HYPERPARAMS",
    "HER_KWARGS",
    "SPEC_FORMAT",
    "Algorithm",
    "EnvIdError",
    "EnvInfo",
    "probe_env",
    "describe_space",
    "model_spec",
    "check_spec",
    "build_model",
    "silent_logger",
]

SPEC_FORMAT = "spil.sb3_model/1"


@dataclass(frozen=True)
class Algorithm:
    """What spil needs to know of one SB3 learner.

    Attributes
    ----------
    name : str
        The ``--algo`` name.
    module, class_name : str
        Where the class lives (imported on first use).
    off_policy : bool
        A replay buffer (HER on goal ids).
    actions : tuple of str
        The action-space classes it takes (``"Box"``, ``"Discrete"``, ...).
    dict_observations : bool
        Takes ``Dict`` observations (``MultiInputPolicy``).
    gsde : bool
        Has ``use_sde`` (generalised state-dependent exploration).
    policy : str
        The policy of a ``Box`` observation.
    """

    name: str
    module: str
    class_name: str
    off_policy: bool
    actions: tuple[str, ...]
    dict_observations: bool
    gsde: bool
    policy: str = "MlpPolicy"

    def load_class(self) -> Any:
        """The algorithm's class (ImportError naming the package if it is missing)."""
        try:
            return getattr(importlib.import_module(self.module), self.class_name)
        except ImportError as exc:
            package = self.module.replace("_", "-")
            raise ImportError(f"{self.name} needs {package}: pip install {package}") from exc

    def policies(self) -> tuple[str, ...]:
        """Policy names a spec of this algorithm may use."""
        return (self.policy, "MultiInputPolicy") if self.dict_observations else (self.policy,)


_ANY_ACTIONS = ("Box", "Discrete", "MultiDiscrete", "MultiBinary")
ALGORITHMS: dict[str, Algorithm] = {
    "ppo": Algorithm("ppo", "stable_baselines3", "PPO", False, _ANY_ACTIONS, True, True),
    "sac": Algorithm("sac", "stable_baselines3", "SAC", True, ("Box",), True, True),
    "tqc": Algorithm("tqc", "sb3_contrib", "TQC", True, ("Box",), True, True),
    "td3": Algorithm("td3", "stable_baselines3", "TD3", True, ("Box",), True, False),
    "ars": Algorithm(
        "ars", "sb3_contrib", "ARS", False, ("Box", "Discrete"), False, False, "LinearPolicy"
    ),
}

_SAC_LIKE = {
    "normalize": False,
    "n_envs": 1,
    "learning_rate": 7.3e-4,
    "buffer_size": 300_000,
    "batch_size": 256,
    "ent_coef": "auto",
    "gamma": 0.98,
    "tau": 0.02,
    "learning_starts_episodes": 10,  # zoo: learning_starts = 10000 steps
    "use_sde": True,
    "policy_kwargs": {"log_std_init": -3.0, "net_arch": [400, 300]},
}

#: The zoo's pybullet settings per algorithm, plus spil's own keys: ``normalize`` (``True``:
#: observations and rewards, ``"obs"``: observations only), ``n_envs``,
#: ``learning_starts_episodes``, ``action_noise_std`` (Gaussian action noise) and
#: ``device``. Every other key is an SB3 constructor argument.
HYPERPARAMS: dict[str, dict] = {
    "ppo": {
        # rl-zoo3 ppo.yml, HalfCheetahBulletEnv-v0 (&pybullet-defaults)
        "normalize": True,
        "n_envs": 4,  # zoo: 16
        "n_steps": 512,
        "batch_size": 128,
        "gamma": 0.99,
        "gae_lambda": 0.9,
        "n_epochs": 20,
        "ent_coef": 0.0,
        "sde_sample_freq": 4,
        "max_grad_norm": 0.5,
        "vf_coef": 0.5,
        "learning_rate": 3e-5,
        "use_sde": True,
        "clip_range": 0.4,
        "policy_kwargs": {
            "log_std_init": -2.0,
            "ortho_init": False,
            "activation_fn": "relu",
            "net_arch": {"pi": [256, 256], "vf": [256, 256]},
        },
    },
    # rl-zoo3 sac.yml, HalfCheetahBulletEnv-v0 (&pybullet-defaults)
    "sac": {**_SAC_LIKE, "train_freq": 8, "gradient_steps": 8},
    # rl-zoo3 tqc.yml, HalfCheetahBulletEnv-v0
    "tqc": {**_SAC_LIKE, "train_freq": 64, "gradient_steps": 64},
    "td3": {
        # rl-zoo3 td3.yml, HalfCheetahBulletEnv-v0 (without its TimeFeatureWrapper)
        "normalize": False,
        "n_envs": 1,
        "gamma": 0.99,
        "buffer_size": 1_000_000,
        "action_noise_std": 0.1,  # zoo: noise_type normal, noise_std 0.1
        "learning_starts_episodes": 10,  # zoo: learning_starts = 10000 steps
        "batch_size": 100,
        "learning_rate": 1e-3,
        "train_freq": 1000,
        "gradient_steps": 1000,
        "policy_kwargs": {"net_arch": [400, 300]},
    },
    "ars": {
        # rl-zoo3 ars.yml, HalfCheetahBulletEnv-v0 (&pybullet-defaults), LinearPolicy
        "normalize": "obs",  # zoo: dict(norm_obs=True, norm_reward=False)
        "n_envs": 1,
        "learning_rate": 0.02,
        "delta_std": 0.03,
        "n_delta": 32,
        "n_top": 4,
        "alive_bonus_offset": 0,
    },
}

#: SB3 ``HerReplayBuffer`` options on goal ids (the zoo's HER entries).
HER_KWARGS = {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
#: spil's own keys of a hyperparameter dict (not SB3 constructor arguments).
_SPIL_KEYS = ("normalize", "n_envs", "learning_starts_episodes", "action_noise_std", "device")
#: Constructor arguments a spec never sets: spil passes them itself.
_RESERVED = (
    "policy",
    "env",
    "seed",
    "device",
    "verbose",
    "tensorboard_log",
    "_init_setup_model",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "action_noise",
)
_ACTIVATIONS = ("relu", "tanh", "gelu", "elu", "leaky_relu")
_POLICY_KEYS = (
    "net_arch",
    "log_std_init",
    "ortho_init",
    "activation_fn",
    "n_critics",
    "n_quantiles",
    "squash_output",
    "with_bias",
    "use_expln",
    "full_std",
    "clip_mean",
    "share_features_extractor",
)
#: Largest replay buffer a spec may ask for (transitions).
MAX_BUFFER_SIZE = 10_000_000


def describe_space(space: Any) -> dict:
    """A JSON description of a Gymnasium space: its class, shape, ``n`` and sub-spaces."""
    kind = type(space).__name__
    out: dict[str, Any] = {"type": kind}
    if kind == "Dict":
        out["spaces"] = {k: describe_space(v) for k, v in sorted(space.spaces.items())}
        return out
    out["shape"] = [int(s) for s in (space.shape or ())]
    if hasattr(space, "n"):
        out["n"] = np.asarray(space.n).tolist()
    return out


def _json_value(value: Any, name: str) -> Any:
    """``value`` as plain JSON (tuples become lists); TypeError naming ``name`` otherwise."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        if not np.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
        return float(value)
    if isinstance(value, (list, tuple)):
        return [_json_value(v, f"{name}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, Mapping) and all(isinstance(k, str) for k in value):
        return {k: _json_value(v, f"{name}[{k!r}]") for k, v in value.items()}
    raise TypeError(
        f"{name} must be a JSON value (number, string, bool, list or dict), so that the run "
        f"can be rebuilt without pickle; got {type(value).__name__} {value!r}"
    )


def _merged(algo: str, overrides: Mapping | None) -> dict:
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")
    if overrides is not None and not isinstance(overrides, Mapping):
        raise TypeError(f"hyperparams must be a dict, got {type(overrides).__name__}")
    defaults = dict(HYPERPARAMS[algo])
    if overrides and "learning_starts" in overrides:  # an explicit count of steps wins
        defaults.pop("learning_starts_episodes", None)
    merged = {**defaults, **dict(overrides or {})}
    return {k: _json_value(v, f"hyperparams[{k!r}]") for k, v in merged.items()}


def _resolve_sde(algorithm: Algorithm, params: dict, explicit: bool, action_space: Any) -> None:
    """Drop or check ``use_sde`` (and ``sde_sample_freq``) against the algorithm and the
    action space: the zoo's ``use_sde=True`` is dropped where gSDE cannot run, an explicit
    one is an error there."""
    want = params.get("use_sde")
    box = type(action_space).__name__ == "Box"
    if algorithm.gsde and (box or not want):
        return
    if want and explicit:
        where = "a continuous Box action space" if algorithm.gsde else "an algorithm that has it"
        raise ValueError(
            f"use_sde=True (gSDE) needs {where}: {algorithm.name} on the action space "
            f"{action_space}"
        )
    params.pop("use_sde", None)
    params.pop("sde_sample_freq", None)


def model_spec(
    algo: str,
    env: EnvInfo,
    env_kwargs: Mapping | None = None,
    hyperparams: Mapping | None = None,
    *,
    seed: int = 0,
) -> dict:
    """The spec of a new run of ``algo`` on the probed env ``env`` (:func:`probe_env`).

    Parameters
    ----------
    algo : str
        A key of :data:`ALGORITHMS`.
    env : EnvInfo
    env_kwargs : dict, optional
        The kwargs ``env`` was probed with (recorded in the spec).
    hyperparams : dict, optional
        Overrides of :data:`HYPERPARAMS` (SB3 constructor arguments or spil's own keys), as
        JSON values.
    seed : int

    Raises
    ------
    ValueError, TypeError
        For an algorithm that cannot act in the env's spaces, a hyperparameter SB3's class
        does not take, or a value the spec cannot hold; the message names it.
    """
    params = _merged(algo, hyperparams)
    algorithm = ALGORITHMS[algo]
    obs_kind, act_kind = type(env.observation_space).__name__, type(env.action_space).__name__
    if act_kind not in algorithm.actions:
        raise ValueError(
            f"{algo} needs a {' or '.join(algorithm.actions)} action space; {env.env_id} has "
            f"{env.action_space}"
        )
    if obs_kind == "Dict" and not algorithm.dict_observations:
        raise ValueError(
            f"{algo}'s policies take a flat Box observation; {env.env_id} has a Dict one"
        )
    explicit = hyperparams is not None and "use_sde" in hyperparams
    _resolve_sde(algorithm, params, explicit, env.action_space)
    spil = {k: params.pop(k) for k in _SPIL_KEYS if k in params}
    if "learning_starts_episodes" in spil:
        params["learning_starts"] = _count(spil["learning_starts_episodes"], "hyperparams", 0) * (
            env.T
        )
    her = dict(HER_KWARGS) if algorithm.off_policy and env.goal_conditioned else None
    spec = {
        "format": SPEC_FORMAT,
        "algo": algo,
        "policy": "MultiInputPolicy" if obs_kind == "Dict" else algorithm.policy,
        "env_id": env.env_id,
        "env_kwargs": _json_value(dict(env_kwargs or {}), "env_kwargs"),
        "kwargs": params,
        "action_noise_std": spil.get("action_noise_std"),
        "her": her,
        "normalize": spil.get("normalize", False),
        "n_envs": spil.get("n_envs", 1),
        "seed": seed,
        "observation_space": describe_space(env.observation_space),
        "action_space": describe_space(env.action_space),
        "T": env.T,
    }
    return check_spec(spec)


def _count(value: Any, name: str, minimum: int) -> int:
    from spil._util.checks import check_int

    return check_int(value, name, minimum)


def _check_policy_kwargs(kwargs: Any) -> dict:
    if not isinstance(kwargs, dict):
        raise TypeError(f"policy_kwargs must be a dict, got {kwargs!r}")
    unknown = set(kwargs) - set(_POLICY_KEYS)
    if unknown:
        raise ValueError(f"policy_kwargs {sorted(unknown)} are not among {list(_POLICY_KEYS)}")
    act = kwargs.get("activation_fn")
    if act is not None and act not in _ACTIVATIONS:
        raise ValueError(f"policy_kwargs activation_fn must be one of {_ACTIVATIONS}, got {act!r}")
    return kwargs


def check_spec(spec: Any) -> dict:
    """``spec`` after checking it is one :func:`build_model` can build (e.g. a spec read from
    a file): known algorithm, policy and keys, JSON values, SB3 constructor arguments of
    the algorithm's class only, a bounded replay buffer.

    Raises
    ------
    ValueError, TypeError
        Naming the entry that is wrong.
    """
    if not isinstance(spec, dict) or spec.get("format") != SPEC_FORMAT:
        raise ValueError(f"not a {SPEC_FORMAT} model spec")
    algo = spec.get("algo")
    if algo not in ALGORITHMS:
        raise ValueError(f"spec algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")
    algorithm = ALGORITHMS[algo]
    if spec.get("policy") not in algorithm.policies():
        raise ValueError(
            f"spec policy must be one of {algorithm.policies()}, got {spec.get('policy')!r}"
        )
    kwargs = spec.get("kwargs")
    if not isinstance(kwargs, dict):
        raise TypeError("spec kwargs must be a dict")
    _json_value(kwargs, "spec kwargs")
    allowed = set(inspect.signature(algorithm.load_class()).parameters) - set(_RESERVED)
    unknown = sorted(set(kwargs) - allowed)
    if unknown:
        raise ValueError(
            f"hyperparams {unknown} are not arguments of {algorithm.class_name} (nor spil's own "
            f"{list(_SPIL_KEYS)})"
        )
    _check_policy_kwargs(kwargs.get("policy_kwargs", {}))
    if "buffer_size" in kwargs:
        _count(kwargs["buffer_size"], "hyperparams 'buffer_size'", 1)
        if kwargs["buffer_size"] > MAX_BUFFER_SIZE:
            raise ValueError(
                f"buffer_size must be <= {MAX_BUFFER_SIZE}, got {kwargs['buffer_size']}"
            )
    her = spec.get("her")
    if her is not None and (
        not algorithm.off_policy or not isinstance(her, dict) or set(her) - set(HER_KWARGS)
    ):
        raise ValueError(f"spec her must be null or a dict with keys among {list(HER_KWARGS)}")
    noise = spec.get("action_noise_std")
    if noise is not None and (
        not algorithm.off_policy
        or isinstance(noise, bool)
        or not isinstance(noise, (int, float))
        or not noise >= 0
    ):
        raise ValueError(f"action_noise_std must be a number >= 0 (off-policy only), got {noise!r}")
    if spec.get("normalize") not in (True, False, "obs"):
        raise ValueError(f"normalize must be true, false or 'obs', got {spec.get('normalize')!r}")
    _count(spec.get("n_envs"), "n_envs", 1)
    _count(spec.get("seed"), "seed", 0)
    _count(spec.get("T"), "spec T", 1)
    if not isinstance(spec.get("env_id"), str) or not isinstance(spec.get("env_kwargs"), dict):
        raise TypeError("spec env_id must be a string and env_kwargs a dict")
    return spec


def _policy_kwargs(raw: dict) -> dict:
    import torch

    out = dict(raw)
    act = out.get("activation_fn")
    if isinstance(act, str):
        table = {
            "relu": torch.nn.ReLU,
            "tanh": torch.nn.Tanh,
            "gelu": torch.nn.GELU,
            "elu": torch.nn.ELU,
            "leaky_relu": torch.nn.LeakyReLU,
        }
        out["activation_fn"] = table[act]
    return out


def build_model(spec: dict, venv: Any, *, device: str = "cpu", for_training: bool = True) -> Any:
    """The SB3 model a checked spec describes, on ``venv`` (its spaces must be the spec's).

    ``for_training=False`` (loading a policy to run it) allocates a replay buffer of one
    transition instead of ``buffer_size`` (the buffer is not used) and leaves the seeds
    alone: SB3 would otherwise reseed ``venv`` with the training seed.
    """
    check_spec(spec)
    for key, space in (
        ("observation_space", venv.observation_space),
        ("action_space", venv.action_space),
    ):
        if describe_space(space) != spec[key]:
            raise ValueError(
                f"the env's {key.replace('_', ' ')} {describe_space(space)} is not the one the "
                f"model was trained on, {spec[key]}"
            )
    algorithm = ALGORITHMS[spec["algo"]]
    kwargs = dict(spec["kwargs"])
    kwargs["policy_kwargs"] = _policy_kwargs(kwargs.get("policy_kwargs", {}))
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if not for_training and "buffer_size" in kwargs:
        kwargs["buffer_size"] = 1
    if spec.get("her"):
        from stable_baselines3 import HerReplayBuffer

        kwargs["replay_buffer_class"] = HerReplayBuffer
        kwargs["replay_buffer_kwargs"] = dict(spec["her"])
    if spec.get("action_noise_std"):
        from stable_baselines3.common.noise import NormalActionNoise

        n = int(np.prod(venv.action_space.shape))
        kwargs["action_noise"] = NormalActionNoise(
            np.zeros(n), float(spec["action_noise_std"]) * np.ones(n)
        )
    cls = algorithm.load_class()
    seed = spec["seed"] if for_training else None
    model = cls(spec["policy"], venv, seed=seed, device=device, verbose=0, **kwargs)
    model.set_logger(silent_logger())  # a run routes it into its folder (train_sb3)
    return model


def silent_logger() -> Any:
    """An SB3 logger with no output and no folder.

    SB3 makes a logger of its own at the first ``learn`` of a model without one, and that
    logger creates an ``SB3-<date>`` folder in the system temp dir even when it writes
    nothing; every model spil builds gets this one instead (or a run's own, in its folder).
    """
    from stable_baselines3.common.logger import Logger

    return Logger(folder=None, output_formats=[])
