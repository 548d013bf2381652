"""MkDocs hooks: the numbers of every page come from ``results/*.json``, and the figures in
``results/`` are part of the site.

* ``on_files`` adds every PNG under ``results/`` to the site at ``results/...``, so a page
  links a figure as ``../results/NAME.png`` (relative to the page) and the strict build
  checks that the file exists;
* ``on_page_markdown`` fills the ``{{ ... }}`` placeholders (``scripts/build_docs_tables.py``);
  an unknown file, key or table fails the build;
* ``on_page_content`` drops the Sphinx roles of the docstrings (``:func:`x```, rendered as
  ``:func:<code>x</code>``), which mkdocstrings leaves as text, keeping the code; a leading
  ``~`` (Sphinx's "last component only") is shortened the same way.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

import build_docs_tables  # noqa: E402

RESULTS = build_docs_tables.Results(ROOT / "results")
SPHINX_ROLE = re.compile(
    r":(?:py:)?(?:func|class|meth|mod|data|attr|exc|obj|const):<code>~?([^<]*)</code>"
)


def on_files(files: Files, config) -> Files:
    for path in sorted((ROOT / "results").rglob("*.png")):
        uri = path.relative_to(ROOT).as_posix()
        files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    try:
        return build_docs_tables.expand(markdown, RESULTS)
    except build_docs_tables.ResultsError as error:
        raise PluginError(f"{page.file.src_uri}: {error}") from None


def _short(match: re.Match) -> str:
    name = match[1]
    shown = name.rsplit(".", 1)[-1] if "~" in match[0] else name
    return f"<code>{shown}</code>"


def on_page_content(html: str, page, config, files) -> str:
    return SPHINX_ROLE.sub(_short, html)
