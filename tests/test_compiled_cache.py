"""The numba on-disk cache's place (spil._util.compiled.ensure_cache_dir) and the fallback
to the numpy twin when a compiled module cannot load."""

from __future__ import annotations

import os

import pytest

from spil._util import compiled


@pytest.fixture
def no_numba_cache_env(monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    yield
    os.environ.pop("NUMBA_CACHE_DIR", None)


def test_an_explicit_numba_cache_dir_stands(monkeypatch, tmp_path):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert compiled.ensure_cache_dir("spil.envs.core.backend") is None
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path)


def test_a_writable_source_folder_keeps_numba_default(no_numba_cache_env):
    # spil's own folder is writable here (an editable checkout): numba's in-tree cache
    assert compiled.ensure_cache_dir("spil.envs.core.backend") is None
    assert "NUMBA_CACHE_DIR" not in os.environ


def test_read_only_places_get_a_temporary_cache_dir(no_numba_cache_env, monkeypatch, tmp_path):
    # the source folder and the user-wide folder are read-only (os.access is true for
    # root whatever the mode, so the check itself is replaced): only the temporary one is
    # writable
    writable = compiled._writable
    monkeypatch.setattr(
        compiled, "_writable", lambda folder: folder.parent == tmp_path and writable(folder)
    )
    monkeypatch.setattr(compiled.tempfile, "gettempdir", lambda: str(tmp_path))
    folder = compiled.ensure_cache_dir("spil.envs.core.backend")
    assert folder is not None and folder.parent == tmp_path
    assert folder.name.startswith("spil-numba-")
    assert os.environ["NUMBA_CACHE_DIR"] == str(folder) and os.access(folder, os.W_OK)


def test_nowhere_writable_leaves_numba_to_refuse(no_numba_cache_env, monkeypatch):
    monkeypatch.setattr(compiled, "_writable", lambda folder: False)
    assert compiled.ensure_cache_dir("spil.envs.core.backend") is None
    assert "NUMBA_CACHE_DIR" not in os.environ


def test_unwritable_checks_say_so(tmp_path):
    target = tmp_path / "file"
    target.write_text("")
    assert not compiled._writable(target / "sub")  # a folder cannot be made under a file
    assert compiled._writable(tmp_path / "new")


@pytest.mark.skipif(not compiled.numba_installed(), reason="needs numba installed")
@pytest.mark.parametrize(
    ("error", "match"),
    [
        (
            RuntimeError("cannot cache function 'f': no locator available for file 'x'"),
            "cannot cache the kernels of spil.envs.core.backend",
        ),
        (ImportError("numba too old"), "failed to import"),
    ],
    ids=["no-cache-place", "import-error"],
)
def test_a_module_that_cannot_load_warns_and_falls_back(monkeypatch, error, match):
    def failing(name):
        raise error

    monkeypatch.setattr(compiled.importlib, "import_module", failing)
    with pytest.warns(RuntimeWarning, match=match):
        assert compiled.load_compiled("spil.envs.core.backend", "the numpy twin") is None
