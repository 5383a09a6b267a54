"""The cdpr-ws command: info and tensions, JSON output, and one-line errors with exit 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cdpr_ws.cli import main
from cdpr_ws.tension import solve_tensions


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cdpr_ws", *args], capture_output=True, text=True, timeout=120
    )


def test_info_json(capsys, craft):
    assert main(["info", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["name"] == "craft" and out["cables"] == 8
    np.testing.assert_array_equal(out["exit_points"], craft.a)


def test_info_table(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "m = 8" in out and "\n    8 " in out  # cables numbered 1..8


def test_tensions_json_keys_and_values(capsys, craft):
    assert main(["tensions", "--pose", "2.5", "3", "0.5", "0", "0", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("tensions", "lambda", "found", "residual", "method"):
        assert key in out
    ref = solve_tensions(craft, [2.5, 3, 0.5, 0, 0, 0], method="qp")
    np.testing.assert_allclose(out["tensions"], ref.tau[0], atol=1e-6)
    assert out["found"] is True and out["method"] == "polygon" and out["residual"] < 1e-8


@pytest.mark.parametrize("method", ["qp", "pinv", "polygon"])
def test_tensions_methods(capsys, method):
    assert (
        main(
            ["tensions", "--pose", "1.9", "2.1", "1.3", "0", "0", "0", "--method", method, "--json"]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["method"] == method


def test_tensions_infeasible_is_a_result(capsys):
    # far outside the frame: no tensions can hold the platform there
    assert main(["tensions", "--pose", "10", "10", "0.1", "0", "0", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["found"] is False and all(t is None for t in out["tensions"])


def test_tensions_table_numbers_cables_from_one(capsys):
    assert main(["tensions", "--pose", "2.5", "3", "0.5", "0", "0", "0"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line[:5].strip().isdigit()]
    assert [int(r[0]) for r in rows] == list(range(1, 9))
    assert "feasible: yes" in out


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["tensions", "--pose", "1", "2", "3"], "takes 6 numbers"),
        (["tensions", "--pose", "1", "2", "x", "0", "0", "0"], "not a number: 'x'"),
        (
            ["tensions", "--pose", "1", "2", "3", "0", "0", "0", "--robot", "nope"],
            "unknown robot 'nope'",
        ),
        (["info", "--robot", "missing/robot.toml"], "no such robot file"),
        (
            ["tensions", "--pose", "1", "2", "3", "0", "0", "0", "--method", "magic"],
            "invalid choice",
        ),
    ],
)
def test_bad_input_one_line_exit_2(args, words):
    proc = run_cli(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0]
    assert "Traceback" not in proc.stderr


def test_malformed_robot_file(tmp_path, craft):
    path = tmp_path / "bad.toml"
    cables = "".join(
        f"[[cables]]\na = {list(a)}\nb = {list(b)}\n"
        for a, b in zip(craft.a.tolist(), craft.b.tolist(), strict=True)
    )
    path.write_text('name = "x"\n[platform]\nmass = -1\n' + cables)
    proc = run_cli("info", "--robot", str(path))
    assert proc.returncode == 2
    assert str(path) in proc.stderr and "platform.mass" in proc.stderr


def test_console_script_is_installed():
    proc = subprocess.run(["cdpr-ws", "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "cdpr-ws" in proc.stdout


def test_negative_numbers_with_exponents_are_values(capsys, craft):
    assert main(["tensions", "--pose", "2.5", "3", "0.5", "-1e-3", "-2E-2", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pose"] == [2.5, 3.0, 0.5, -1e-3, -2e-2, 0.0]
    ref = solve_tensions(craft, [2.5, 3, 0.5, -1e-3, -2e-2, 0])
    np.testing.assert_allclose(out["tensions"], ref.tau[0], atol=1e-9)
