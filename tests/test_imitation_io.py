"""Atomic writers of spil.imitation.io: text reports and matplotlib figures."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

import spil.imitation.io  # noqa: E402
from spil.imitation.io import save_figure, save_text  # noqa: E402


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

        monkeypatch.setattr(spil.imitation.io.os, "replace", crash)
        with pytest.raises(OSError, match="simulated"):
            save_figure(fig, path, dpi=30)
        with pytest.raises(OSError, match="simulated"):
            save_text(tmp_path / "r.md", "new")
    finally:
        plt.close(fig)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]
