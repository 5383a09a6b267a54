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


def test_readme_robocrane_rsfw_counts_match_the_cli():
    readme = " ".join(ROOT.joinpath("README.md").read_text().split())
    claim = re.search(
        r"RoboCrane at ([\d.]+) m over its exit points' box, (\d+) points each for "
        r"RSFW_(\d) and RSFW_(\d) and none for the others",
        readme,
    )
    assert claim, "the README's RoboCrane RSFW_k sentence changed: update this test"
    step, count = claim.group(1), int(claim.group(2))
    cables = {claim.group(3), claim.group(4)}
    box = ["-3", "3", "-1.7321", "3.4642", "0", "3"]  # the exit points' box
    out = _workspace_json("--robot", "robocrane", "--step", step, "--box", *box, "--kinds", "rsfw")
    counts = out["counts"]["rsfw"]
    for k, n in counts.items():
        assert n == (count if k in cables else 0), (k, n)
    # and docs/workspace.md says the same
    docs = " ".join(ROOT.joinpath("docs", "workspace.md").read_text().split())
    assert f"RSFW_5 and RSFW_6 hold {count} points each" in docs


def test_readme_lists_the_shipped_robots():
    from cdpr_ws.robot import available_robots

    readme = ROOT.joinpath("README.md").read_text()
    for name in available_robots():
        if name != "craft":
            assert f"--robot {name}" in readme, name
