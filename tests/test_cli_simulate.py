"""Tests of ``cdpr-ws simulate``: the JSON keys of the issue, files, and errors."""

from __future__ import annotations

import json

import pytest

from cdpr_ws.cli import main

KEYS = {
    "reaction_times",
    "reaction_time_mean",
    "reaction_time_std",
    "missed",
    "false_alarms",
    "max_hand_force",
    "time_above_f_adm",
    "max_pose_error",
    "final_tension_released",
}


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_nominal_json(capsys):
    out = _json(capsys, ["simulate", "nominal", "--period", "6", "--json"])
    assert KEYS <= set(out)
    assert out["experiment"] == "nominal" and out["runs"] == 1
    assert out["false_alarms"] == 0 and out["missed"] == 0
    assert out["reaction_times"] == [] and out["reaction_time_mean"] is None
    assert out["max_pose_error"] < 0.005
    # predicted vs true tension in motion: below m r w^2 = 5.5 N, the neglected dynamics
    assert out["max_tension_error"] < 5.5


def test_impacts_json_two_runs(capsys):
    out = _json(
        capsys,
        ["simulate", "impacts", "--runs", "2", "--seed", "3", "--detector", "fast", "--json"],
    )
    assert KEYS <= set(out)
    assert out["runs"] == 2 and len(out["outcomes"]) == 2
    assert [o["seed"] for o in out["outcomes"]] == [3, 4]
    cats = [o["category"] for o in out["outcomes"]]
    assert cats[0] == "above"  # the campaign alternates above / below f_adm
    assert out["missed"] == 0
    for rt in out["reaction_times"]:
        assert -0.5 < rt < 0.5


def test_release_json_and_plot(capsys, tmp_path):
    out = _json(
        capsys,
        ["simulate", "release", "--contact", "mid", "--out", str(tmp_path), "--plot", "--json"],
    )
    assert KEYS <= set(out)
    assert out["final_tension_released"] is not None and out["final_tension_released"] < 1.0
    assert (tmp_path / "release.json").is_file() and (tmp_path / "release.png").is_file()
    saved = json.loads((tmp_path / "release.json").read_text())
    assert saved["experiment"] == "release"


def test_table_output(capsys):
    assert main(["simulate", "crushing", "--seed", "1"]) == 0
    text = capsys.readouterr().out
    assert "crushing on craft" in text and "missed (above f_adm)" in text


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "nominal", "--es", "soft"], "--es"),
        (["simulate", "nominal", "--runs", "0"], "--runs"),
        (["simulate", "nominal", "--plot"], "--plot needs --out"),
        (["simulate", "nominal", "--robot", "nope"], "unknown robot"),
    ],
)
def test_errors_are_one_line(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
