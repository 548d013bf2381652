"""No file can run code: a pickle payload planted in every place a loader looks, with the
hashes beside it forged to match, never runs.

The payload is a pickle whose ``__reduce__`` writes a marker file. It is planted in an SB3
zip's ``data`` entries, parameter files and torch variables, in the VecNormalize
statistics and replay buffers (``.npz`` and the old ``.pkl`` names), in the policy-search
state and in ``theta.npz``, and the JSON records beside them (``curve.json``,
``result.json``, ``checkpoint.json``) are rewritten with the planted files' true sha256
(the forged-hash attack). Every loader refuses or ignores the payload; the marker never
appears.
"""

from __future__ import annotations

import base64
import importlib.util
import io
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest

from spil.io import load_json, save_json
from spil.policy_search._files import sha256_file, sha256_json

pytest.importorskip("stable_baselines3")
# torch notes the payload's pickle protocol before refusing it
pytestmark = pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
TINY_PPO = "n_envs=1,n_steps=200,batch_size=100,n_epochs=1,normalize=True"
TINY_SAC = "buffer_size=1000,batch_size=32,learning_starts_episodes=1,gradient_steps=1"


class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _payload(marker: Path) -> bytes:
    return pickle.dumps(_Payload(marker))


def _payload_npz(path: Path, marker: Path) -> None:
    """An .npz whose arrays are object arrays holding the payload (np.save pickles them)."""
    arr = np.empty(1, dtype=object)
    arr[0] = _Payload(marker)
    with open(path, "wb") as fh:
        np.savez(fh, payload=arr, mean=arr, theta=arr, obs_mean=arr, pos=arr, full=arr)


def _load(name):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rewrite_zip(path: Path, replace: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members.update(replace)
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)


def _poisoned_data(marker: Path, original: bytes) -> bytes:
    """The zip's ``data`` JSON with every serialised entry replaced by the payload."""
    data = json.loads(original)
    blob = base64.b64encode(_payload(marker)).decode()
    for key, value in data.items():
        if isinstance(value, dict) and ":serialized:" in value:
            data[key] = {**value, ":serialized:": blob}
    data["planted"] = {":type:": "x", ":serialized:": blob}
    return json.dumps(data).encode()


def _forge(curve_path: Path, out: Path, key: str) -> None:
    """Record the files' true sha256 in the JSON beside them (the forged-hash attack)."""
    record = load_json(curve_path)
    record.pop("format_version", None)
    record[key] = {
        name: sha256_file(out / name) for name in record.get(key) or {} if (out / name).exists()
    }
    save_json(curve_path, record)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A genuine tiny PPO run (normalised) and SAC run (replay buffer) to plant into."""
    train = _load("train_sb3")
    made = {}
    for algo, hp in (("ppo", TINY_PPO), ("sac", TINY_SAC)):
        out = tmp_path_factory.mktemp(algo)
        train.main(
            [
                *["--env", "Pendulum-v1", "--algo", algo, "--episodes", "1", "--eval-every", "1"],
                *["--hp", hp, "--no-tensorboard", "--no-progress", "--out", str(out)],
            ]
        )
        made[algo] = out
    return made


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


ZIP_PLANTS = ["data", "policy.pth", "pytorch_variables.pth", "extra.pth", "all"]


def _plant_in_zip(path: Path, marker: Path, where: str) -> None:
    """The payload in the zip's ``data`` entries, a parameter file, the torch variables, a
    member of its own, or all of them."""
    with zipfile.ZipFile(path) as z:
        data = z.read("data")
    evil = _payload(marker)
    plants = {
        "data": {"data": _poisoned_data(marker, data)},
        "policy.pth": {"policy.pth": evil},
        "pytorch_variables.pth": {"pytorch_variables.pth": evil},
        "extra.pth": {"extra.pth": evil},
    }
    plants["all"] = {k: v for p in plants.values() for k, v in p.items()}
    _rewrite_zip(path, plants[where])


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("where", ZIP_PLANTS)
def test_resume_from_a_planted_checkpoint_with_forged_hashes_runs_nothing(
    runs, tmp_path, algo, where
):
    out = _copy(runs[algo], tmp_path / "run")
    marker = tmp_path / "MARKER"
    ckpt = out / "checkpoint.zip"
    _plant_in_zip(ckpt, marker, where)
    for name in ("checkpoint_vecnormalize.npz", "checkpoint_replay_buffer.npz"):
        if (out / name).exists() and where == "all":
            _payload_npz(out / name, marker)
    _forge(out / "curve.json", out, "checkpoint_sha256")
    train = _load("train_sb3")
    hp = TINY_PPO if algo == "ppo" else TINY_SAC
    argv = [
        *["--env", "Pendulum-v1", "--algo", algo, "--episodes", "2", "--eval-every", "1"],
        *["--hp", hp, "--no-tensorboard", "--no-progress", "--out", str(out), "--resume"],
    ]
    if where == "data":  # the tensors are genuine: the run resumes, the data is never read
        assert train.main(argv)["episodes"] == [0, 1, 2]
    else:
        with pytest.raises(SystemExit, match="not plain tensors|not a VecNormalize|not a replay"):
            train.main(argv)
    assert not marker.exists()


@pytest.mark.parametrize("name", ["checkpoint_vecnormalize.pkl", "checkpoint_replay_buffer.pkl"])
def test_a_curve_naming_old_pickle_files_is_refused(runs, tmp_path, name):
    out = _copy(runs["sac"], tmp_path / "run")
    marker = tmp_path / "MARKER"
    (out / name).write_bytes(_payload(marker))
    curve = load_json(out / "curve.json")
    curve.pop("format_version", None)
    curve["checkpoint_sha256"][name] = sha256_file(out / name)
    save_json(out / "curve.json", curve)
    train = _load("train_sb3")
    with pytest.raises(SystemExit, match="pickle file of an older spil"):
        train.main(
            [
                *["--env", "Pendulum-v1", "--algo", "sac", "--episodes", "2", "--hp", TINY_SAC],
                *["--no-tensorboard", "--no-progress", "--out", str(out), "--resume"],
            ]
        )
    assert not marker.exists()


@pytest.mark.parametrize("where", [*ZIP_PLANTS, "vecnormalize.npz", "vecnormalize.pkl"])
def test_enjoy_of_a_planted_model_with_a_forged_result_runs_nothing(runs, tmp_path, capsys, where):
    out = _copy(runs["ppo"], tmp_path / "run")
    marker = tmp_path / "MARKER"
    model = out / "model.zip"
    argv = ["--env", "Pendulum-v1", "--model", str(model), "--no-render"]
    if where in ZIP_PLANTS:
        _plant_in_zip(model, marker, where)
    elif where == "vecnormalize.npz":
        _payload_npz(out / where, marker)
    else:
        (out / where).write_bytes(_payload(marker))
        argv += ["--vecnormalize", str(out / where)]
    _forge(out / "result.json", out, "model_sha256")
    enjoy = _load("enjoy")
    if where == "data":
        assert enjoy.main(argv)["episodes"][0]["steps"] == 200
    else:
        with pytest.raises(SystemExit):
            enjoy.main(argv)
        assert "error" in capsys.readouterr().err
    assert not marker.exists()


def test_policy_search_state_and_theta_payloads_run_nothing(tmp_path, capsys):
    from spil.policy_search import PI2
    from spil.policy_search.runner import run_policy_search
    from spil.policy_search.toy import ToySequencingCost

    marker = tmp_path / "MARKER"
    ckpt = tmp_path / "ckpt"
    cost = ToySequencingCost(T=30)
    run_policy_search(PI2(np.zeros(35), seed=0), cost, 2, checkpoint_dir=ckpt, progress=False)
    pointer = load_json(ckpt / "checkpoint.json")
    pointer.pop("format_version", None)
    _payload_npz(ckpt / pointer["arrays_file"], marker)
    pointer["arrays_sha256"] = sha256_file(ckpt / pointer["arrays_file"])
    pointer.pop("checksum")
    pointer["checksum"] = sha256_json(pointer)
    save_json(ckpt / "checkpoint.json", pointer)
    with pytest.raises(ValueError, match="pickled objects"):
        run_policy_search(PI2(np.zeros(35), seed=0), cost, 3, checkpoint_dir=ckpt, progress=False)
    theta = tmp_path / "theta.npz"
    _payload_npz(theta, marker)
    enjoy = _load("enjoy")
    with pytest.raises(SystemExit):
        enjoy.main(
            ["--env", "spil/KukaWritingVariedDense-v0", "--model", str(theta), "--no-render"]
        )
    assert "pickled objects" in capsys.readouterr().err
    assert not marker.exists()


def test_the_payload_does_run_when_unpickled(tmp_path):
    """The probe is live: unpickling it writes the marker (so its absence above means)."""
    marker = tmp_path / "MARKER"
    pickle.load(io.BytesIO(_payload(marker)))  # noqa: S301 - the point of the test
    assert marker.read_text() == "ran"
