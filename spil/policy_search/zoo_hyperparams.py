"""The benchmark's hyperparameters as rl-baselines3-zoo YAML files, shipped in the package.

``spil/envs/hyperparams/<algo>.yml`` holds one entry per env id in rl-zoo3's format (the
file ``python -m rl_zoo3.train --algo <algo> --env <id> --gym-packages spil.envs
--conf-file <file>`` reads), and every cell of ``scripts/benchmark_rl.py`` trains with it.
The entries of one file are the same hyperparameters for every id: only what depends on
the id's episode length ``T`` (``learning_starts``, ``n_timesteps``) and on its spaces
(``policy``, HER on goal ids) differs.

The two formats map one to one (:func:`zoo_entry`, :func:`spil_hyperparams`):

=========================================  ==================================================
spil (:data:`~spil.policy_search.sb3_algos.HYPERPARAMS`)  rl-zoo3
=========================================  ==================================================
``normalize: True``                         ``normalize: true``
``normalize: "obs"``                        ``normalize: "dict(norm_obs=True, norm_reward=False)"``
``learning_starts_episodes: k``             ``learning_starts: k * T``
``action_noise_std: s``                     ``noise_type: normal``, ``noise_std: s``
``policy_kwargs: {"activation_fn": "relu"}``  ``policy_kwargs: "dict(activation_fn=nn.ReLU)"``
(chosen from the env's spaces)              ``policy``, ``replay_buffer_class``,
                                            ``replay_buffer_kwargs``
=========================================  ==================================================

The zoo evaluates its ``dict(...)`` strings with Python's ``eval``; spil never does: the
strings are read by :func:`parse_call`, which accepts only ``dict(...)`` calls, literals,
lists, tuples and the ``nn.<Activation>`` names of :data:`ACTIVATION_NAMES`.
"""

from __future__ import annotations

import ast
import keyword
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from spil.policy_search.sb3_algos import ALGORITHMS, HER_KWARGS, HYPERPARAMS

#: Where the shipped files live (package data of ``spil.envs``).
HYPERPARAMS_DIR = Path(__file__).resolve().parents[1] / "envs" / "hyperparams"
#: spil's activation names and the ``torch.nn`` classes the zoo's strings name.
ACTIVATION_NAMES = {
    "relu": "ReLU",
    "tanh": "Tanh",
    "gelu": "GELU",
    "elu": "ELU",
    "leaky_relu": "LeakyReLU",
}
#: Keys of a zoo entry that are not SB3 constructor arguments.
ZOO_KEYS = (
    "n_timesteps",
    "policy",
    "normalize",
    "n_envs",
    "noise_type",
    "noise_std",
    "policy_kwargs",
    "replay_buffer_class",
    "replay_buffer_kwargs",
)
_OBS_ONLY = "dict(norm_obs=True, norm_reward=False)"


def hyperparams_file(algo: str) -> Path:
    """The shipped rl-zoo3 YAML file of ``algo`` (``spil/envs/hyperparams/<algo>.yml``)."""
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")
    return HYPERPARAMS_DIR / f"{algo}.yml"


# --- the zoo's dict(...) strings, both ways --------------------------------------------


def parse_call(text: str) -> Any:
    """The value of a zoo ``"dict(...)"`` string, without ``eval``.

    Accepts ``dict(key=value, ...)`` calls, numbers (signed), strings, booleans, ``None``,
    lists, tuples and ``nn.<Activation>`` (returned as spil's name, e.g. ``"relu"``).

    Raises
    ------
    ValueError
        Naming the string, for anything else (a function call, a name, an attribute).
    """
    try:
        tree = ast.parse(text, mode="eval").body
    except SyntaxError:
        raise ValueError(f"{text!r} is not a Python expression") from None
    return _literal(tree, text)


def _literal(node: ast.AST, text: str) -> Any:
    if isinstance(node, ast.Constant) and isinstance(
        node.value, (int, float, str, bool, type(None))
    ):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        value = _literal(node.operand, text)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return -value
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_literal(e, text) for e in node.elts]
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
        if not node.args and all(k.arg for k in node.keywords):
            return {str(k.arg): _literal(k.value, text) for k in node.keywords}
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
        names = {v: k for k, v in ACTIVATION_NAMES.items()}
        if node.value.id == "nn" and node.attr in names:
            return names[node.attr]
    raise ValueError(
        f"{text!r}: only dict(...) calls, literals, lists and nn.<Activation> "
        f"({sorted(ACTIVATION_NAMES.values())}) are read"
    )


def render_call(value: Any, key: str = "") -> str:
    """The zoo's string for ``value`` (dicts as ``dict(...)``; the inverse of
    :func:`parse_call`; ``activation_fn`` values as ``nn.<Activation>``).

    Raises
    ------
    ValueError
        For a mapping key that cannot be a keyword argument of ``dict(...)`` (not an
        identifier, or a Python keyword such as ``or``).
    """
    if isinstance(value, Mapping):
        for name in value:
            if not (isinstance(name, str) and name.isidentifier()) or keyword.iskeyword(name):
                raise ValueError(
                    f"hyperparameter name {name!r} cannot be a keyword of dict(...) in the "
                    "zoo's file (use a Python identifier that is not a keyword)"
                )
        return "dict(" + ", ".join(f"{k}={render_call(v, k)}" for k, v in value.items()) + ")"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(render_call(v) for v in value) + "]"
    if key == "activation_fn":
        return f"nn.{ACTIVATION_NAMES[value]}"
    return repr(value)


# --- spil <-> zoo entries -------------------------------------------------------------


def zoo_entry(
    algo: str,
    hyperparams: Mapping | None,
    *,
    T: int,
    goal_conditioned: bool,
    n_timesteps: int,
) -> dict:
    """The rl-zoo3 entry of spil ``hyperparams`` (overrides of :data:`HYPERPARAMS`) for an
    id of episode length ``T`` (see the module table)."""
    algorithm = ALGORITHMS[algo]
    params = dict(HYPERPARAMS[algo])
    if hyperparams and "learning_starts" in hyperparams:
        params.pop("learning_starts_episodes", None)
    params.update(hyperparams or {})
    params.pop("device", None)
    policy = "MultiInputPolicy" if goal_conditioned else algorithm.policy
    entry: dict[str, Any] = {"n_timesteps": int(n_timesteps), "policy": policy}
    normalize = params.pop("normalize", False)
    if normalize:
        entry["normalize"] = True if normalize is True else _OBS_ONLY
    entry["n_envs"] = int(params.pop("n_envs", 1))
    if "learning_starts_episodes" in params:
        entry["learning_starts"] = int(params.pop("learning_starts_episodes")) * int(T)
    noise = params.pop("action_noise_std", None)
    if noise:
        entry.update(noise_type="normal", noise_std=float(noise))
    if goal_conditioned and algorithm.off_policy:
        entry["replay_buffer_class"] = "HerReplayBuffer"
        entry["replay_buffer_kwargs"] = render_call(HER_KWARGS)
    policy_kwargs = params.pop("policy_kwargs", None)
    entry.update(params)
    if policy_kwargs:
        entry["policy_kwargs"] = render_call(policy_kwargs)
    return entry


def spil_hyperparams(algo: str, entry: Mapping) -> dict:
    """spil's hyperparameters (for ``train_sb3(hyperparams=...)``) of one zoo entry.

    ``n_timesteps``, ``policy`` and the replay-buffer keys are left out (spil chooses the
    policy and HER from the env's spaces); ``learning_starts`` stays a count of steps.

    Raises
    ------
    ValueError
        For a key that is neither the zoo's nor an argument of the algorithm's SB3 class, a
        noise type other than ``normal``, a ``normalize`` spil cannot express, or a string
        :func:`parse_call` refuses.
    """
    import inspect

    allowed = set(inspect.signature(ALGORITHMS[algo].load_class()).parameters)
    unknown = sorted(set(entry) - set(ZOO_KEYS) - allowed)
    if unknown:
        raise ValueError(f"{algo}: {unknown} are neither rl-zoo3 keys nor arguments of its class")
    out: dict[str, Any] = {}
    for key, value in entry.items():
        if key in ("n_timesteps", "policy", "replay_buffer_class", "replay_buffer_kwargs"):
            continue
        if key == "normalize":
            out["normalize"] = _normalize(value)
        elif key == "noise_type":
            if value != "normal":
                raise ValueError(f"{algo}: noise_type {value!r}: only 'normal' is read")
        elif key == "noise_std":
            out["action_noise_std"] = float(value)
        elif key == "policy_kwargs":
            out["policy_kwargs"] = parse_call(value) if isinstance(value, str) else dict(value)
        else:
            out[key] = value
    return out


def _normalize(value: Any) -> bool | str:
    if isinstance(value, bool):
        return value
    if isinstance(value, str):
        parsed = parse_call(value)
        if parsed == {"norm_obs": True, "norm_reward": False}:
            return "obs"
        if parsed in ({"norm_obs": True, "norm_reward": True}, {}):
            return True
    raise ValueError(f"normalize {value!r}: spil reads true, false or {_OBS_ONLY!r}")


# --- files ------------------------------------------------------------------------------


def read_zoo_file(path: str | Path) -> dict[str, dict]:
    """The entries of an rl-zoo3 YAML file (``yaml.safe_load``: no Python tags run)."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not a YAML file ({exc})") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ValueError(f"{path}: an rl-zoo3 file maps env ids to dicts of hyperparameters")
    return data


def load_hyperparams(algo: str, env_id: str, path: str | Path | None = None) -> dict:
    """spil's hyperparameters of ``algo`` on ``env_id`` from a zoo file (default: the
    shipped :func:`hyperparams_file`; a deprecated alias reads its new id's entry)."""
    from spil.envs.registration import canonical_id

    path = hyperparams_file(algo) if path is None else Path(path)
    entries = read_zoo_file(path)
    if env_id not in entries:
        env_id = canonical_id(env_id)
    if env_id not in entries:
        raise KeyError(f"{path} has no entry for {env_id!r}; it has {sorted(entries)}")
    return spil_hyperparams(algo, entries[env_id])


def render_file(entries: Mapping[str, Mapping], header: Sequence[str] = ()) -> str:
    """YAML text of zoo ``entries`` (id -> entry), with ``header`` as comment lines."""
    lines = [f"# {h}".rstrip() for h in header]
    for env_id, entry in entries.items():
        lines.append(f"{env_id}:")
        for key, value in entry.items():
            lines.append(f"  {key}: {_yaml_scalar(value)}")
        lines.append("")
    return "\n".join(lines)


def _yaml_scalar(value: Any) -> str:
    import json

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        return text if "." in text or "e" not in text else f"!!float {text}"
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def write_hyperparams(
    algo: str,
    hyperparams: Mapping | None,
    env_ids: Sequence[str],
    *,
    n_timesteps: int,
    header: Sequence[str] = (),
    path: str | Path | None = None,
) -> Path:
    """Write ``algo``'s zoo file: the same ``hyperparams`` for every id of ``env_ids``
    (probed for ``T`` and their spaces), checked to read back to the same values."""
    from spil.io import save_text
    from spil.policy_search._env_checks import probe_env

    entries = {}
    for env_id in env_ids:
        env = probe_env(env_id)
        if ALGORITHMS[algo].dict_observations or not env.goal_conditioned:
            entries[env_id] = zoo_entry(
                algo,
                hyperparams,
                T=env.T,
                goal_conditioned=env.goal_conditioned,
                n_timesteps=n_timesteps,
            )
    text = render_file(entries, header)
    target = hyperparams_file(algo) if path is None else Path(path)
    save_text(target, text)
    for env_id, entry in entries.items():
        if read_zoo_file(target)[env_id] != entry:
            raise AssertionError(f"{target}: the entry of {env_id} does not read back")
    return target
