"""MkDocs hook: the API reference pages, generated at build time from the package.

One page per public module of ``cdpr_ws`` (``api/<module>.md``, rendered by mkdocstrings
from the docstrings) and an index ``api/index.md`` with each module's first docstring
line. The module list is read from the source tree (no import), so a new module gets
its page without anyone editing the docs. A module is public when no part of its
dotted name starts with an underscore; the ``cli`` package is documented as commands
(the usage blocks of the feature pages), not as an API.
"""

from __future__ import annotations

import ast
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent
PACKAGE = "cdpr_ws"
EXCLUDED = ("cdpr_ws.cli",)


def public_modules() -> list[tuple[str, Path]]:
    """(dotted name, source file) of every public module of the package, sorted."""
    found = []
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        name = ".".join(parts)
        if any(p.startswith("_") for p in parts):
            continue
        if any(name == e or name.startswith(e + ".") for e in EXCLUDED):
            continue
        found.append((name, path))
    return sorted(found)


def _summary(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    first = doc.strip().split("\n\n")[0]
    return " ".join(first.split()).replace("|", "\\|")


def _index(modules: list[tuple[str, Path]]) -> str:
    lines = [
        "# API reference",
        "",
        "Generated from the docstrings of every public module (`mkdocs_hooks.py` lists",
        "them from the source tree). The package's own names, `cdpr_ws.__all__`, are on",
        "[cdpr_ws](cdpr_ws.md). Units are in brackets, SI throughout; cables are",
        "numbered 1..m for users and 0-based inside arrays",
        "([conventions](../conventions.md)).",
        "",
        "| module | what |",
        "|---|---|",
    ]
    for name, path in modules:
        lines.append(f"| [`{name}`]({name}.md) | {_summary(path)} |")
    return "\n".join(lines) + "\n"


def on_files(files, config):
    """Add the generated API pages to the site's files."""
    modules = public_modules()
    files.append(File.generated(config, "api/index.md", content=_index(modules)))
    for name, _ in modules:
        page = f"# `{name}`\n\n::: {name}\n"
        files.append(File.generated(config, f"api/{name}.md", content=page))
    return files
