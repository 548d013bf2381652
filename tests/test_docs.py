"""The documentation site (``mkdocs.yml``, ``docs/``): every Python block of its pages runs,
every number placeholder resolves from ``results/``, and the API reference holds every
public module, class and function of ``spil``."""

from __future__ import annotations

import importlib
import inspect
import re
import subprocess
import sys
import zlib
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(p for p in DOCS.rglob("*.md") if "hooks" not in p.parts)


def _tables():
    import build_docs_tables  # scripts/ is on the path (pyproject: pythonpath)

    return build_docs_tables


def _blocks() -> list[tuple[str, int, str]]:
    out = []
    for page in PAGES:
        blocks = re.findall(r"^```python\n(.*?)^```", page.read_text(), flags=re.S | re.M)
        out += [(page.relative_to(DOCS).as_posix(), i, b) for i, b in enumerate(blocks)]
    return out


BLOCKS = _blocks()


def test_the_pages_hold_python_examples():
    assert len(BLOCKS) >= 10


@pytest.mark.parametrize(("page", "index", "block"), BLOCKS, ids=[f"{p}:{i}" for p, i, _ in BLOCKS])
def test_every_python_block_of_the_docs_runs_on_its_own(page, index, block):
    namespace: dict = {"__name__": f"docs_block_{index}"}
    exec(compile(block, f"docs/{page} block {index}", "exec"), namespace)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_every_placeholder_resolves_from_the_committed_results(page):
    tables = _tables()
    text = tables.expand(page.read_text(), tables.Results(ROOT / "results"))
    if page.name != "contributing.md":  # the one page that shows the syntax
        assert "{{" not in text, "a placeholder inside `code` is not filled"


def test_placeholders_format_scale_and_fail_loudly(tmp_path):
    tables = _tables()
    (tmp_path / "r.json").write_text('{"a": {"s": 0.00123, "n": 7, "l": [0.5, 2.0]}}')
    results = tables.Results(tmp_path)
    assert tables.expand("{{ r > a > s | 1e3*.2f }} ms", results) == "1.23 ms"
    assert tables.expand("{{ r > a > n }} of {{ r > a > l > 0 | .0% }}", results) == "7 of 50%"
    assert tables.expand("{{ r > a > l > 1 / r > a > l > 0 | .1f }}x", results) == "4.0x"
    assert tables.expand("`{{ r > no }}` stays", results) == "`{{ r > no }}` stays"
    with pytest.raises(tables.ResultsError, match=r"r.json has no r > a > nope"):
        tables.expand("{{ r > a > nope }}", results)
    with pytest.raises(tables.ResultsError, match="missing.json does not exist"):
        tables.expand("{{ missing > a }}", results)
    with pytest.raises(tables.ResultsError, match="no generated table 'nope'"):
        tables.expand("{{ table:nope }}", results)


def test_a_table_inside_an_indented_block_keeps_its_indentation(tmp_path):
    tables = _tables()
    (tmp_path / "bad_input_battery.json").write_text(
        '{"by_group": {"g": {"clear": 1, "valid": 2, "unclear": 0, "wrong": 0, "hang": 0}},'
        ' "totals": {"clear": 1, "valid": 2, "unclear": 0, "wrong": 0, "hang": 0}}'
    )
    text = tables.expand("??? note\n\n    {{ table:bad_input }}\n", tables.Results(tmp_path))
    body = text.splitlines()[2:]
    assert len(body) == 4 and all(line.startswith("    |") for line in body)


# --- the API reference ------------------------------------------------------------------


def public_modules() -> list[str]:
    """Every module of ``spil`` none of whose dotted parts starts with ``_``."""
    names = []
    for path in sorted((ROOT / "spil").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if not any(part.startswith("_") for part in parts):
            names.append(".".join(parts))
    return names


def public_objects(module_name: str) -> list[str]:
    """The module's public classes and functions, by the dotted path where they are defined:
    its ``__all__`` if it has one, else its public names defined in it."""
    module = importlib.import_module(module_name)
    names = getattr(module, "__all__", None)
    if names is None:
        names = [
            n
            for n, obj in vars(module).items()
            if not n.startswith("_") and getattr(obj, "__module__", None) == module_name
        ]
    out = []
    for name in names:
        obj = getattr(module, name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            out.append(f"{obj.__module__}.{obj.__qualname__}")
    return out


def test_every_public_module_is_on_a_reference_page():
    listed = set()
    for page in (DOCS / "reference").glob("*.md"):
        listed |= set(re.findall(r"^::: ([\w.]+)$", page.read_text(), flags=re.M))
    missing = sorted(set(public_modules()) - listed)
    assert missing == [], f"add these modules to a page of docs/reference/: {missing}"


def _inventory(path: Path) -> set[str]:
    """The object names of a Sphinx inventory (``objects.inv``, version 2)."""
    raw = path.read_bytes()
    body = raw.split(b"\n", 4)[4]
    lines = zlib.decompress(body).decode().splitlines()
    return {line.split(" ", 1)[0] for line in lines if line}


@cache
def _built_site(tmp: Path) -> Path:
    site = tmp / "site"
    subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--site-dir", str(site)],
        cwd=ROOT,
        check=True,
        env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    return site


def test_the_site_builds_strict_and_its_reference_has_every_public_object(tmp_path_factory):
    pytest.importorskip("mkdocs")
    site = _built_site(tmp_path_factory.mktemp("docs"))
    rendered = _inventory(site / "objects.inv")
    expected = {obj for module in public_modules() for obj in public_objects(module)}
    assert len(expected) > 200
    missing = sorted(expected - rendered)
    assert missing == [], f"public objects missing from the API reference: {missing}"
    for image in (site / "results").rglob("*.png"):
        assert image.stat().st_size > 0
    assert (site / "results" / "figure_9_1.png").is_file()


def test_the_hook_keeps_the_code_of_sphinx_roles_and_drops_the_role():
    pytest.importorskip("mkdocs")
    import runpy

    hook = runpy.run_path(str(DOCS / "hooks" / "results.py"))
    html = "see :func:<code>save_text</code> and :class:<code>~spil.io.FileFormatError</code>"
    out = hook["on_page_content"](html, None, None, None)
    assert out == "see <code>save_text</code> and <code>FileFormatError</code>"
