"""README and docs claims about the shipped robots, checked against the CLI's own output
(``cdpr-ws workspace --json``), so a claim that the code contradicts fails here."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

from cdpr_ws.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _workspace_json(*args: str) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        assert main(["workspace", *args, "--json"]) == 0
    return json.loads(out.getvalue())


def test_docs_robocrane_rsfw_counts_match_the_cli():
    """docs/workspace.md's RoboCrane sentence (the README's short list links there)."""
    docs = " ".join(ROOT.joinpath("docs", "workspace.md").read_text().split())
    claim = re.search(
        r"On RoboCrane, on a ([\d.]+) m grid over its exit points' box "
        r"\(`--box ([^`]+)`\), RSFW_(\d) and RSFW_(\d) hold (\d+) points each and the "
        r"others none",
        docs,
    )
    assert claim, "docs/workspace.md's RoboCrane RSFW_k sentence changed: update this test"
    step, box, count = claim.group(1), claim.group(2).split(), int(claim.group(5))
    cables = {claim.group(3), claim.group(4)}
    out = _workspace_json("--robot", "robocrane", "--step", step, "--box", *box, "--kinds", "rsfw")
    counts = out["counts"]["rsfw"]
    assert set(counts) == {str(k) for k in range(1, 7)}
    for k, n in counts.items():
        assert n == (count if k in cables else 0), (k, n)


def test_readme_and_robot_file_docs_list_the_shipped_robots():
    from cdpr_ws.robot import available_robots

    readme = ROOT.joinpath("README.md").read_text()
    docs = ROOT.joinpath("docs", "robot-file.md").read_text()
    shown = {"craft": "CRAFT", "cogiro": "CoGiRo", "ipanema2": "IPAnema 2"}
    shown["robocrane"] = "RoboCrane"
    for name in available_robots():
        assert shown[name] in readme, name
        if name != "craft":  # (CRAFT, the default, has its own section)
            assert f"| `{name}` |" in docs, name  # its row in the other robots' table
