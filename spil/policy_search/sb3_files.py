"""stable-baselines3 models and their statistics on disk, loaded without unpickling anything.

An SB3 ``.zip`` stores parts of a model with (cloud)pickle — the ``data`` member's
``":serialized:"`` entries (spaces, the policy class, schedules) — so ``SB3.load`` on a
file someone else could have written runs their code, and a checksum beside the file only
shows it is intact, not who wrote it. spil therefore never deserialises those entries:

* :func:`save_model` writes SB3's own zip (still loadable by ``SAC.load`` & co. for anyone
  who trusts it) with one more member, ``spil.json``: the run's spec
  (:func:`spil.policy_search.sb3_algos.model_spec`) and its counters (timesteps, gradient
  updates, episodes).
* :func:`load_model` reads ``spil.json`` (checked against
  :func:`~spil.policy_search.sb3_algos.check_spec`), rebuilds the model from it on the
  given env (:func:`~spil.policy_search.sb3_algos.build_model`, whose spaces must match the
  spec's) and loads only tensors: SB3's ``load_from_zip_file(load_data=False)``, which
  opens the zip's ``.pth`` members with ``torch.load(weights_only=True)`` and skips
  ``data``. The names of the loaded state dicts and variables must be exactly the model's.
  A zip without ``spil.json`` (trained elsewhere) is refused;
  :func:`load_model_trusting_pickle` loads it with SB3's own loader, with a warning — the
  explicit opt-in for a file the user vouches for.
* VecNormalize statistics (:func:`save_vecnormalize` / :func:`load_vecnormalize`) and
  replay buffers (:func:`save_replay_buffer` / :func:`load_replay_buffer`, HER's included)
  are plain arrays in spil ``.npz`` files (``allow_pickle=False``), checked against the
  shapes of the freshly built objects they are loaded into.
"""

from __future__ import annotations

import json
import os
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from spil.io import FileFormatError, load_npz, save_npz
from spil.policy_search._files import CorruptStateError
from spil.policy_search.sb3_algos import build_model, check_spec

__all__ = [
    "SPEC_MEMBER",
    "save_model",
    "read_spec",
    "load_model",
    "load_model_trusting_pickle",
    "save_vecnormalize",
    "load_vecnormalize",
    "save_replay_buffer",
    "load_replay_buffer",
]

#: The zip member holding the spec and counters of a model saved by spil.
SPEC_MEMBER = "spil.json"
#: Largest ``spil.json`` read (bytes).
_SPEC_BYTES = 1 << 20


def _fsync(path: Path) -> None:
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def save_model(model: Any, path: str | os.PathLike, spec: dict) -> Path:
    """Save ``model`` to the SB3 zip ``path`` atomically, with ``spec`` and its counters."""
    path = Path(path)
    record = {
        **spec,
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
        "episode_num": int(getattr(model, "_episode_num", 0)),
    }
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    model.save(tmp)
    with zipfile.ZipFile(tmp, "a") as archive:
        archive.writestr(SPEC_MEMBER, json.dumps(record, allow_nan=False, indent=1))
    _fsync(tmp)
    os.replace(tmp, path)
    return path


def read_spec(path: str | os.PathLike) -> dict | None:
    """The checked spec of a zip :func:`save_model` wrote (``None`` for a zip without one).

    Raises
    ------
    CorruptStateError
        If ``path`` is not a zip, or its ``spil.json`` is not a valid spec.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            if SPEC_MEMBER not in archive.namelist():
                return None
            info = archive.getinfo(SPEC_MEMBER)
            if info.file_size > _SPEC_BYTES:
                raise CorruptStateError(f"{path}: {SPEC_MEMBER} is larger than {_SPEC_BYTES} B")
            record = json.loads(archive.read(SPEC_MEMBER), parse_constant=_no_constant)
        check_spec(record)
        for key in ("num_timesteps", "n_updates", "episode_num"):
            value = record.get(key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{key} must be an int >= 0, got {value!r}")
    except (zipfile.BadZipFile, OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CorruptStateError(f"{path} is not a readable SB3 zip: {exc}") from None
    except (ValueError, TypeError, ImportError) as exc:
        if isinstance(exc, CorruptStateError):
            raise
        raise CorruptStateError(f"{path}: {SPEC_MEMBER} is not a valid model spec: {exc}") from None
    return record


def _no_constant(name: str) -> None:
    raise ValueError(f"non-finite number {name} in a model spec")


def _load_tensors(path: Path, device: str) -> tuple[dict, dict]:
    """The zip's state dicts and torch variables, through ``torch.load(weights_only=True)``."""
    import pickle

    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        _, params, variables = load_from_zip_file(path, load_data=False, device=device)
    except (pickle.UnpicklingError, RuntimeError, ValueError, EOFError, OSError) as exc:
        raise CorruptStateError(
            f"{path}: its parameter files are not plain tensors (refused, nothing was run): "
            f"{type(exc).__name__}: {str(exc)[:200]}"
        ) from None
    return params, dict(variables or {})


def _set_tensors(model: Any, path: Path, params: dict, variables: dict, device: str) -> None:
    """Load ``params`` / ``variables`` into ``model`` once their names are exactly its own."""
    import torch
    from stable_baselines3.common.save_util import recursive_getattr

    want_params, want_variables = model._get_torch_save_params()
    if set(params) != set(want_params) or set(variables) != set(want_variables):
        raise CorruptStateError(
            f"{path} holds parameters {sorted(params)} and variables {sorted(variables)}; "
            f"the model has {sorted(want_params)} and {sorted(want_variables)}"
        )
    try:
        model.set_parameters(params, exact_match=True, device=device)
        for name, value in variables.items():
            target = recursive_getattr(model, name)
            if not isinstance(value, torch.Tensor) or value.shape != target.shape:
                raise ValueError(f"variable {name} is not a tensor of shape {tuple(target.shape)}")
            target.data = value.data.to(target.device)
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise CorruptStateError(f"{path}: its tensors do not fit the model: {exc}") from None


def load_model(
    path: str | os.PathLike, venv: Any, *, device: str = "cpu", for_training: bool = False
) -> tuple[Any, dict]:
    """``(model, spec)`` of a zip :func:`save_model` wrote, on ``venv``; nothing unpickled.

    Parameters
    ----------
    path : path
    venv : VecEnv
        The env the model acts in (built from the spec's env id); its spaces must be the
        spec's (ValueError otherwise).
    device : str
    for_training : bool
        Restore the counters (timesteps, updates, episodes) and allocate the full replay
        buffer, to continue training; ``False`` (run the policy) allocates none.

    Raises
    ------
    CorruptStateError
        For a zip without a spec (trained elsewhere: :func:`load_model_trusting_pickle`), a
        bad spec, parameter files that are not plain tensors, or tensors that do not fit.
    """
    path = Path(path)
    spec = read_spec(path)
    if spec is None:
        raise CorruptStateError(
            f"{path} holds no {SPEC_MEMBER} (it was not saved by spil), so it can be loaded "
            "only by unpickling it; refusing (opt in only for a file you produced)"
        )
    params, variables = _load_tensors(path, device)
    model = build_model(spec, venv, device=device, for_training=for_training)
    _set_tensors(model, path, params, variables, device)
    if for_training:
        model.num_timesteps = spec["num_timesteps"]
        model._n_updates = spec["n_updates"]
        model._episode_num = spec["episode_num"]
    if getattr(model, "use_sde", False):
        model.policy.reset_noise()
    return model, spec


def load_model_trusting_pickle(path: str | os.PathLike, venv: Any, algo: str, device: str = "cpu"):
    """SB3's own ``load`` of a foreign zip: **runs code the file contains**; warns."""
    from spil.policy_search.sb3_algos import ALGORITHMS

    warnings.warn(
        f"loading {path} with SB3's loader, which unpickles it: only do this for a file you "
        "produced yourself",
        UserWarning,
        stacklevel=2,
    )
    return ALGORITHMS[algo].load_class().load(path, env=venv, device=device)


# ------------------------------------------------------------------ VecNormalize statistics
def _rms_arrays(prefix: str, rms: Any) -> dict[str, np.ndarray]:
    return {
        f"{prefix}mean": np.asarray(rms.mean, dtype=np.float64),
        f"{prefix}var": np.asarray(rms.var, dtype=np.float64),
        f"{prefix}count": np.asarray(rms.count, dtype=np.float64),
    }


def save_vecnormalize(venv: Any, path: str | os.PathLike) -> Path:
    """Write a ``VecNormalize``'s statistics and settings to the ``.npz`` ``path``."""
    arrays = {
        "norm_obs": np.bool_(venv.norm_obs),
        "norm_reward": np.bool_(venv.norm_reward),
        "clip_obs": np.float64(venv.clip_obs),
        "clip_reward": np.float64(venv.clip_reward),
        "gamma": np.float64(venv.gamma),
        "epsilon": np.float64(venv.epsilon),
        "returns": np.asarray(venv.returns, dtype=np.float64),
        **_rms_arrays("ret_", venv.ret_rms),
    }
    if venv.norm_obs:
        if isinstance(venv.obs_rms, dict):
            for key, rms in venv.obs_rms.items():
                arrays.update(_rms_arrays(f"obs.{key}.", rms))
        else:
            arrays.update(_rms_arrays("obs_", venv.obs_rms))
    return save_npz(path, **arrays)


def _fill_rms(rms: Any, arrays: dict, prefix: str, path: Path) -> None:
    mean, var, count = (arrays.get(f"{prefix}{k}") for k in ("mean", "var", "count"))
    shape = np.shape(rms.mean)
    if mean is None or var is None or count is None:
        raise CorruptStateError(f"{path}: missing the {prefix!r} statistics")
    ok = (
        np.shape(mean) == shape
        and np.shape(var) == shape
        and np.shape(count) == ()
        and np.all(np.isfinite(mean))
        and np.all(np.isfinite(var))
        and np.all(var >= 0)
        and np.isfinite(count)
        and count > 0
    )
    if not ok:
        raise CorruptStateError(f"{path}: the {prefix!r} statistics do not fit shape {shape}")
    rms.mean, rms.var, rms.count = mean.astype(np.float64), var.astype(np.float64), float(count)


def load_vecnormalize(path: str | os.PathLike, venv: Any, *, training: bool = False) -> Any:
    """A ``VecNormalize`` around ``venv`` with the statistics of :func:`save_vecnormalize`.

    ``training=False`` (evaluation) freezes the statistics and leaves rewards unscaled.
    """
    from stable_baselines3.common.vec_env import VecNormalize

    path = Path(path)
    try:
        arrays = load_npz(path)
        flags = {k: arrays[k].item() for k in ("norm_obs", "norm_reward")}
        settings = {k: float(arrays[k]) for k in ("clip_obs", "clip_reward", "gamma", "epsilon")}
    except (FileFormatError, KeyError, ValueError, TypeError) as exc:
        raise CorruptStateError(f"{path} is not a VecNormalize statistics file: {exc}") from None
    if not all(np.isfinite(v) and v > 0 for v in settings.values()) or settings["gamma"] > 1:
        raise CorruptStateError(f"{path}: bad VecNormalize settings {settings}")
    norm = VecNormalize(
        venv,
        training=training,
        norm_obs=bool(flags["norm_obs"]),
        norm_reward=bool(flags["norm_reward"]),
        clip_obs=settings["clip_obs"],
        clip_reward=settings["clip_reward"],
        gamma=settings["gamma"],
        epsilon=settings["epsilon"],
    )
    if norm.norm_obs:
        if isinstance(norm.obs_rms, dict):
            for key, rms in norm.obs_rms.items():
                _fill_rms(rms, arrays, f"obs.{key}.", path)
        else:
            _fill_rms(norm.obs_rms, arrays, "obs_", path)
    _fill_rms(norm.ret_rms, arrays, "ret_", path)
    returns = arrays.get("returns")
    if training and returns is not None and np.shape(returns) == np.shape(norm.returns):
        norm.returns = returns.astype(np.float64)
    if not training:
        norm.norm_reward = False
    return norm


# ------------------------------------------------------------------ replay buffers
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
_HER_ARRAYS = ("ep_start", "ep_length", "_current_ep_start")


def _buffer_fields(buffer: Any) -> dict[str, np.ndarray]:
    """Name -> array of every stored field (``observations.<key>`` for a dict buffer)."""
    out: dict[str, np.ndarray] = {}
    for name in (*_BUFFER_ARRAYS, *_HER_ARRAYS):
        value = getattr(buffer, name, None)
        if isinstance(value, dict):
            out.update({f"{name}.{k}": v for k, v in value.items()})
        elif isinstance(value, np.ndarray):
            out[name] = value
    return out


def save_replay_buffer(model: Any, path: str | os.PathLike) -> Path:
    """Write the filled part of ``model``'s replay buffer to the ``.npz`` ``path``."""
    buffer = model.replay_buffer
    if getattr(buffer, "copy_info_dict", False):
        raise ValueError("a HER buffer that stores info dicts cannot be saved without pickle")
    n = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {
        name: (arr if name == "_current_ep_start" else arr[:n])
        for name, arr in _buffer_fields(buffer).items()
    }
    return save_npz(path, pos=np.int64(buffer.pos), full=np.bool_(buffer.full), **arrays)


def load_replay_buffer(model: Any, path: str | os.PathLike) -> None:
    """Fill ``model``'s (freshly built) replay buffer from :func:`save_replay_buffer`'s file."""
    path = Path(path)
    buffer = model.replay_buffer
    try:
        arrays = load_npz(path, required=("pos", "full"))
        pos, full = int(arrays.pop("pos")), bool(arrays.pop("full"))
    except (FileFormatError, ValueError, TypeError) as exc:
        raise CorruptStateError(f"{path} is not a replay buffer file: {exc}") from None
    fields = _buffer_fields(buffer)
    n = buffer.buffer_size if full else pos
    if set(arrays) != set(fields) or not 0 <= pos < buffer.buffer_size or (not full and n != pos):
        raise CorruptStateError(f"{path} does not hold this model's replay buffer")
    for name, target in fields.items():
        stored = arrays[name]
        rows = target if name == "_current_ep_start" else target[:n]
        if stored.shape != rows.shape or stored.dtype != target.dtype:
            raise CorruptStateError(
                f"{path}: {name} has shape {stored.shape} ({stored.dtype}), the buffer needs "
                f"{rows.shape} ({target.dtype})"
            )
        rows[...] = stored
    buffer.pos, buffer.full = pos, full
