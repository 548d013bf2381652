"""Atomic writers of spil.io: text reports and matplotlib figures."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

import spil.io  # noqa: E402
from spil.io import save_figure, save_text  # noqa: E402


def _figure():
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 1], [1, 0])
    return fig


def test_save_text_round_trip_and_type_check(tmp_path):
    path = save_text(tmp_path / "sub" / "report.md", "| a | b |\nµ\n")
    assert path.read_text(encoding="utf-8") == "| a | b |\nµ\n"
    with pytest.raises(TypeError, match="str"):
        save_text(tmp_path / "x.md", b"bytes")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sub"]


def test_save_figure_format_from_suffix_or_keyword(tmp_path):
    fig = _figure()
    try:
        assert save_figure(fig, tmp_path / "f.png", dpi=50).read_bytes().startswith(b"\x89PNG")
        assert save_figure(fig, tmp_path / "f.pdf").read_bytes().startswith(b"%PDF")
        assert save_figure(fig, tmp_path / "f.out", format="svg").read_text().find("<svg") >= 0
        with pytest.raises(ValueError, match="format"):
            save_figure(fig, tmp_path / "no_suffix")
    finally:
        plt.close(fig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.out", "f.pdf", "f.png"]


def test_a_failed_write_leaves_the_previous_file(tmp_path, monkeypatch):
    fig = _figure()
    path = tmp_path / "f.png"
    try:
        save_figure(fig, path)
        before = path.read_bytes()
        with pytest.raises(TypeError):  # savefig itself fails half-way
            save_figure(fig, path, not_a_savefig_option=1)
        assert path.read_bytes() == before

        def crash(src, dst):
            raise OSError("simulated crash before the rename")

        monkeypatch.setattr(spil.io.os, "replace", crash)
        with pytest.raises(OSError, match="simulated"):
            save_figure(fig, path, dpi=30)
        with pytest.raises(OSError, match="simulated"):
            save_text(tmp_path / "r.md", "new")
    finally:
        plt.close(fig)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]


# ------------------------------------------------------------------ loaders fail clearly
def _probe_files(tmp_path):
    """Bad files of every kind a user hands a loader by mistake."""
    import numpy as np

    from spil.imitation.reference import ReferenceTrajectory
    from spil.io import save_json

    t = np.linspace(0, 1, 10)
    good = tmp_path / "good.npz"
    ReferenceTrajectory(t, np.c_[t, t], np.tile(np.eye(2), (10, 1, 1))).save(good)
    raw = good.read_bytes()
    rng = np.random.default_rng(0)
    files = {
        "empty": b"",
        "text": b"hello world\n",
        "random": rng.bytes(4096),
        "truncated": raw[: len(raw) // 2],
        "truncated_tail": raw[:-10],
    }
    for i in range(6):
        flipped = bytearray(raw)
        flipped[int(rng.integers(0, len(raw)))] ^= 0xFF
        files[f"bitflip{i}"] = bytes(flipped)
    out = {}
    for name, data in files.items():
        (tmp_path / f"{name}.npz").write_bytes(data)
        out[name] = tmp_path / f"{name}.npz"
    save_json(tmp_path / "report.json", {"a": 1})
    (tmp_path / "report.npz").write_bytes((tmp_path / "report.json").read_bytes())
    out["json_as_npz"] = tmp_path / "report.npz"
    np.savez(tmp_path / "pickled.npz", a=np.array([{"x": 1}], dtype=object))
    out["pickled"] = tmp_path / "pickled.npz"
    np.savez(tmp_path / "other.npz", something=np.ones(3))
    out["other_arrays"] = tmp_path / "other.npz"
    out["missing"] = tmp_path / "does_not_exist.npz"
    out["directory"] = tmp_path
    return good, out


def test_every_bad_file_raises_the_project_error_naming_it(tmp_path):
    from spil.imitation import GaussianMixture, ReferenceTrajectory
    from spil.io import FileFormatError, load_json, load_npz

    good, probes = _probe_files(tmp_path)
    assert issubclass(FileFormatError, ValueError)
    ReferenceTrajectory.load(good)
    for name, path in probes.items():
        for loader in (ReferenceTrajectory.load, GaussianMixture.load):
            try:
                loader(path)
            except FileFormatError as exc:
                assert str(path) in str(exc), name
                assert "allow_pickle" not in str(exc), name
            else:  # a bit flip may hit padding; then the data must still be the good data
                assert name.startswith("bitflip") and loader is ReferenceTrajectory.load
    for name in ("empty", "text", "random", "truncated"):
        with pytest.raises(FileFormatError, match=name):
            load_json(probes[name])
    with pytest.raises(FileFormatError, match="pickled objects"):
        load_npz(probes["pickled"])
    with pytest.raises(FileFormatError, match="lacks the array"):
        ReferenceTrajectory.load(probes["other_arrays"])


def test_zip_bomb_and_oversized_files_are_refused_before_decompressing(tmp_path):
    import zipfile

    import numpy as np

    from spil.io import MAX_LOAD_BYTES, FileFormatError, load_json, load_npz

    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open("a.npy", "w", force_zip64=True) as fh:
            block = bytes(2**20)
            for _ in range(64):  # 64 MiB of zeros, about 64 kB compressed
                fh.write(block)
    assert bomb.stat().st_size < 2**18
    with pytest.raises(FileFormatError, match="decompress to"):
        load_npz(bomb, max_bytes=2**25)
    assert MAX_LOAD_BYTES == 2**30  # the documented default
    np.save(tmp_path / "x.npy", np.zeros(3))  # an .npy is not an .npz
    with pytest.raises(FileFormatError, match="not an .npz"):
        load_npz(tmp_path / "x.npy")
    (tmp_path / "big.json").write_text("[" + "0," * 1000 + "0]")
    with pytest.raises(FileFormatError, match="load limit"):
        load_json(tmp_path / "big.json", max_bytes=100)


def test_format_version_written_and_checked(tmp_path):
    import json

    import numpy as np

    from spil.io import (
        FORMAT_VERSION,
        FileFormatError,
        load_json,
        load_npz,
        save_json,
        save_npz,
    )

    save_npz(tmp_path / "a.npz", x=np.arange(3))
    assert int(np.load(tmp_path / "a.npz")["__spil_format__"]) == FORMAT_VERSION
    assert list(load_npz(tmp_path / "a.npz")) == ["x"]
    np.savez(tmp_path / "new.npz", x=np.arange(3), __spil_format__=np.int64(FORMAT_VERSION + 1))
    with pytest.raises(FileFormatError, match="format version"):
        load_npz(tmp_path / "new.npz")
    save_json(tmp_path / "a.json", {"x": 1})
    assert json.loads((tmp_path / "a.json").read_text())["format_version"] == FORMAT_VERSION
    assert load_json(tmp_path / "a.json") == {"x": 1}
    (tmp_path / "b.json").write_text(json.dumps({"format_version": 99}))
    with pytest.raises(FileFormatError, match="format version 99"):
        load_json(tmp_path / "b.json")


def test_save_json_writes_null_for_non_finite_and_refuses_special_files(tmp_path):
    import json
    import os

    import numpy as np

    from spil.io import load_json, save_json

    path = save_json(tmp_path / "r.json", {"a": float("nan"), "b": [np.inf, np.float32(1.5)]})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text)["a"] is None and load_json(path)["b"] == [None, 1.5]
    with pytest.raises(ValueError, match="not a regular file"):
        save_json(tmp_path, {"a": 1})
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        save_json(fifo, {"a": 1})
    assert fifo.exists() and not fifo.is_file()
    if os.path.exists("/dev/null"):
        with pytest.raises(ValueError, match="not a regular file"):
            save_json("/dev/null", {"a": 1})


@pytest.mark.parametrize("text", ['{"a": 1e999}', "[-1e999]", '{"a": NaN}', "Infinity"])
def test_load_json_refuses_numbers_a_float_cannot_hold(tmp_path, text):
    (tmp_path / "x.json").write_text(text)
    with pytest.raises(spil.io.FileFormatError, match="x.json"):
        spil.io.load_json(tmp_path / "x.json")
    (tmp_path / "ok.json").write_text('{"a": 1e308, "b": 123456789012345678901234567890}')
    assert spil.io.load_json(tmp_path / "ok.json")["a"] == 1e308
