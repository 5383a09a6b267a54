"""The tutorials in docs/tutorials/ run top to bottom, as a new user would run them.

Each tutorial is run in a fresh temporary folder: its fenced code blocks in order,
``bash`` blocks with ``bash -e`` (the installed ``cdpr-ws`` first on PATH) and
``python`` blocks in one namespace per tutorial. An HTML comment right above a block
changes what happens to it:

* ``<!-- file: NAME -->``: the block is written to NAME (a robot file, a CSV) instead;
* ``<!-- skip: REASON -->``: the block is not run (it serves until Ctrl-C, say); the
  reason is required, and each tutorial may skip at most two blocks;
* ``<!-- expect: TEXT -->``: the block's output (bash) must contain TEXT.

Blocks of any other language (``text``: output shown) are not run.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TUTORIALS = sorted((ROOT / "docs" / "tutorials").glob("*.md"))
_FENCE = re.compile(r"^```(\w*)\s*$")
_DIRECTIVE = re.compile(r"^<!--\s*(file|skip|expect):\s*(.*?)\s*-->\s*$")


@dataclass
class Block:
    lang: str
    code: str
    line: int
    directives: dict[str, list[str]]


def blocks(text: str) -> list[Block]:
    """The fenced code blocks of a Markdown text, with the directives above each."""
    out: list[Block] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        directives: dict[str, list[str]] = {}
        j = i - 1
        while j >= 0 and (d := _DIRECTIVE.match(lines[j])):
            directives.setdefault(d.group(1), []).insert(0, d.group(2))
            j -= 1
        end = next(k for k in range(i + 1, len(lines)) if lines[k].startswith("```"))
        out.append(Block(m.group(1), "\n".join(lines[i + 1 : end]) + "\n", i + 1, directives))
        i = end + 1
    return out


def test_block_parser():
    text = "x\n<!-- file: a.toml -->\n```toml\nk = 1\n```\n```text\nout\n```\n"
    text += "<!-- skip: serves -->\n<!-- expect: ok -->\n```bash\necho ok\n```\n"
    got = blocks(text)
    assert [(b.lang, b.code, b.line) for b in got] == [
        ("toml", "k = 1\n", 3),
        ("text", "out\n", 6),
        ("bash", "echo ok\n", 11),
    ]
    assert got[0].directives == {"file": ["a.toml"]}
    assert got[2].directives == {"skip": ["serves"], "expect": ["ok"]}


def test_there_are_four_tutorials():
    names = {p.stem for p in TUTORIALS}
    assert names == {
        "own-robot",
        "polygons-in-the-browser",
        "release-for-the-controller",
        "safety-chain",
    }


@pytest.mark.parametrize("path", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_runs_top_to_bottom(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["MPLBACKEND"] = "Agg"
    namespace: dict[str, object] = {"__name__": f"tutorial_{path.stem}"}
    ran = skipped = 0
    for b in blocks(path.read_text(encoding="utf-8")):
        where = f"{path.name}:{b.line}"
        if "skip" in b.directives:
            assert all(r.strip() for r in b.directives["skip"]), f"{where}: skip needs a reason"
            skipped += 1
            continue
        if "file" in b.directives:
            (tmp_path / b.directives["file"][0]).write_text(b.code, encoding="utf-8")
            continue
        if b.lang == "bash":
            proc = subprocess.run(
                ["bash", "-e", "-o", "pipefail", "-c", b.code],
                cwd=tmp_path,
                env=env,
                capture_output=True,
                text=True,
                timeout=600,
            )
            output = proc.stdout + proc.stderr
            assert proc.returncode == 0, f"{where} failed ({proc.returncode}):\n{b.code}\n{output}"
        elif b.lang == "python":
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                exec(compile(b.code, where, "exec"), namespace)
            output = buf.getvalue()
        else:
            continue
        ran += 1
        for text in b.directives.get("expect", []):
            assert text in output, f"{where}: {text!r} not in the output:\n{output}"
    assert ran >= 1 and skipped <= 2, (ran, skipped)
