"""The documentation's contracts: every public name has a docstring, the parameters a
docstring documents exist, CHANGELOG.md has a section for the current version, and the
version has one source. The tutorials' code is run by tests/test_tutorials.py; the
site itself is built by .ci/run (mkdocs build --strict)."""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import inspect
import re
import subprocess
from pathlib import Path

import pytest

import cdpr_ws

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent


def _hooks():
    """mkdocs_hooks.py: its module list is the API reference's (one page per module)."""
    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "mkdocs_hooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


PUBLIC_MODULES = [name for name, _ in _hooks().public_modules()]


def _public_names(mod) -> list[str]:
    names = getattr(mod, "__all__", None)
    if names is not None:
        return list(names)
    return [
        n
        for n, o in vars(mod).items()
        if not n.startswith("_")
        and getattr(o, "__module__", None) == mod.__name__
        and (inspect.isfunction(o) or inspect.isclass(o))
    ]


def _own_doc(obj) -> str:
    doc = inspect.getdoc(obj) or ""
    if inspect.isclass(obj):
        # a dataclass without a docstring gets its signature as __doc__; object's own
        # docstring is inherited by any class without one
        if doc.startswith(f"{obj.__name__}(") or doc == inspect.getdoc(object):
            return ""
    return doc.strip()


def _members(cls) -> list[tuple[str, object]]:
    """Public methods, properties, class and static methods defined by ``cls``."""
    out = []
    for name, value in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(value, property | classmethod | staticmethod) or inspect.isfunction(value):
            out.append((name, getattr(cls, name) if not isinstance(value, property) else value))
    return out


def public_objects():
    """(dotted name, object) of every public module, function, class and method: the
    names each public module exports (``__all__``, or what it defines without a leading
    underscore), and the public members of the classes among them."""
    for modname in PUBLIC_MODULES:
        mod = importlib.import_module(modname)
        yield modname, mod
        for name in _public_names(mod):
            obj = getattr(mod, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue  # constants: attribute docstrings, checked by the site build
            yield f"{modname}.{name}", obj
            if inspect.isclass(obj) and obj.__module__.startswith("cdpr_ws"):
                for mname, member in _members(obj):
                    yield f"{modname}.{name}.{mname}", member


def test_the_api_reference_covers_the_package_names():
    assert "cdpr_ws" in PUBLIC_MODULES
    assert {"cdpr_ws.workspace", "cdpr_ws.tension", "cdpr_ws.control", "cdpr_ws.release"} <= set(
        PUBLIC_MODULES
    )
    assert not any(m.startswith("cdpr_ws.cli") or "._" in m for m in PUBLIC_MODULES)
    for name in cdpr_ws.__all__:
        assert hasattr(cdpr_ws, name), name


def test_every_public_name_has_a_docstring():
    missing = [name for name, obj in public_objects() if not _own_doc(obj)]
    assert missing == [], "public names without a docstring:\n" + "\n".join(missing)


# ------------------------------------------------------------ documented parameters
_SECTION = re.compile(r"^(\s*)(Args|Arguments|Parameters):\s*$")
_ENTRY = re.compile(r"\s*([\w*, ]+?)\s*(\([^)]*\))?:\s")


def documented_parameters(doc: str) -> list[str]:
    """The parameter names of a Google-style ``Args:`` section; entries may document
    several parameters at once (``t_min, t_max: ...``). An entry line that names no
    parameter is returned as ``"?<line>"``."""
    lines = doc.splitlines()
    out: list[str] = []
    for i, line in enumerate(lines):
        head = _SECTION.match(line)
        if not head:
            continue
        base = None
        for entry in lines[i + 1 :]:
            if not entry.strip():
                continue
            indent = len(entry) - len(entry.lstrip())
            if indent <= len(head.group(1)):
                break
            base = indent if base is None else base
            if indent == base:
                m = _ENTRY.match(entry + " ")
                names = m.group(1).split(",") if m else ["?" + entry.strip()]
                out += [n.strip().lstrip("*") for n in names]
    return out


def test_documented_parameters_parser():
    doc = """Summary.

    Args:
        a: one [m].
        t_min, t_max: bounds [N], continued
            on a second line: not an entry.
        *rest: more.
    Returns:
        b: not a parameter.
    """
    assert documented_parameters(doc) == ["a", "t_min", "t_max", "rest"]
    assert documented_parameters("x\n\nArgs:\n    just prose here\n") == ["?just prose here"]


def test_documented_parameters_are_in_the_signature():
    """A renamed or removed parameter must leave the docstring too (griffe's own check
    is off in mkdocs.yml because it does not split ``a, b:`` entries)."""
    wrong = []
    for name, obj in public_objects():
        func = obj.__init__ if inspect.isclass(obj) else obj
        func = getattr(func, "__func__", func)
        if isinstance(func, property) or not callable(func):
            continue
        try:
            params = set(inspect.signature(func).parameters)
        except (TypeError, ValueError):
            continue
        for p in documented_parameters(inspect.getdoc(obj) or ""):
            if p not in params:
                wrong.append(f"{name}: {p}")
    assert wrong == [], "documented parameters not in the signature:\n" + "\n".join(wrong)


# ------------------------------------------------------------------ version, changelog
def test_the_version_has_one_source():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert importlib.metadata.version("cdpr-ws") == cdpr_ws.__version__
    proc = subprocess.run(
        ["cdpr-ws", "--version"], capture_output=True, text=True, timeout=60, check=True
    )
    assert proc.stdout.split() == ["cdpr-ws", cdpr_ws.__version__]


def changelog_versions(text: str) -> list[str]:
    """The versions of a Keep a Changelog file's release headings, newest first."""
    return re.findall(r"^## \[(\d+\.\d+\.\d+[^\]]*)\] - \d{4}-\d{2}-\d{2}\s*$", text, re.M)


def test_changelog_has_a_section_for_the_current_version():
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert text.startswith("# Changelog")
    assert re.search(r"^## \[Unreleased\]\s*$", text, re.M)
    versions = changelog_versions(text)
    assert cdpr_ws.__version__ in versions, f"no '## [{cdpr_ws.__version__}] - DATE' section"
    assert versions[0] == cdpr_ws.__version__, "the current version is the newest release"
    # every section's entries sit under Keep a Changelog's change types
    kinds = set(re.findall(r"^### (\w+)", text, re.M))
    assert kinds and kinds <= {"Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"}


@pytest.mark.parametrize(
    "text, ok",
    [
        ("## [0.1.0] - 2026-12-24\n", True),
        ("## [0.1.0]\n", False),
        ("## 0.1.0 - 2026-12-24", False),
    ],
)
def test_changelog_heading_form(text, ok):
    assert (changelog_versions(text) == ["0.1.0"]) is ok


OPENERS = ["tension.md", "collision.md", "detection.md", "model.md"]
"""Feature pages whose opening example ("what and how") is run here: each Python block
with an ``<!-- expect: TEXT -->`` directive must print TEXT, and the text block after it
(the output the page shows) must be what it prints."""


@pytest.mark.parametrize("page", OPENERS)
def test_a_feature_page_s_opening_example_prints_what_the_page_shows(page, tmp_path, monkeypatch):
    import contextlib
    import io

    from .test_tutorials import blocks

    text = (ROOT / "docs" / page).read_text()
    found = blocks(text)
    runs = [i for i, b in enumerate(found) if b.lang == "python" and "expect" in b.directives]
    assert runs, f"{page}: no opening example with an expect directive"
    monkeypatch.chdir(tmp_path)
    for i in runs:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(found[i].code, f"{page}:{found[i].line}", "exec"), {})
        printed = out.getvalue().strip()
        for want in found[i].directives["expect"]:
            assert want in printed, (page, want, printed)
        shown = found[i + 1]
        assert shown.lang == "text" and shown.code.strip() == printed, (page, printed)
