"""The ``cdpr-ws workspace`` command: JSON keys, table, files, errors, progress bar, Ctrl-C."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cdpr_ws.cli import main
from cdpr_ws.workspace import Grid, compute_workspace, load_workspace


def _json(capsys, *args: str) -> dict:
    assert main(["workspace", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_has_the_issue_keys_and_consistent_values(capsys, craft) -> None:
    out = _json(capsys, "--step", "0.25")
    for key in ("step", "poses", "volumes", "counts", "releasable_histogram"):
        assert key in out
    grid = Grid.default(craft, 0.25)
    assert out["step"] == 0.25 and out["poses"] == grid.n_points
    for table in (out["volumes"], out["counts"]):
        assert set(table) == {"sfw", "pinv", "rsfw", "release_safe"}
        assert list(table["rsfw"]) == [str(k) for k in range(1, 9)]
    c, v = out["counts"], out["volumes"]
    assert v["sfw"] == pytest.approx(c["sfw"] * 0.25**3)
    assert v["rsfw"]["8"] == pytest.approx(c["rsfw"]["8"] * 0.25**3)
    hist = out["releasable_histogram"]
    assert len(hist) == 9 and sum(hist) == c["sfw"] and hist[8] == c["release_safe"]
    ref = compute_workspace(craft, grid, workers=1)
    assert c["sfw"] == ref.count("sfw") and c["pinv"] == ref.count("pinv")
    assert [c["rsfw"][str(k)] for k in range(1, 9)] == [ref.count(f"rsfw_{k}") for k in range(1, 9)]
    assert 0 < c["pinv"] <= c["sfw"] < out["poses"]


def test_table_lists_every_kind(capsys) -> None:
    assert main(["workspace", "--step", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "kind" in out and "volume [m³]" in out and "fraction of SFW" in out
    rows = {line.split()[0] for line in out.splitlines() if line.strip()}
    assert {"sfw", "pinv", "release_safe", *[f"rsfw_{k}" for k in range(1, 9)]} <= rows
    assert "releasable cables" in out


def test_box_orientation_and_kinds(capsys) -> None:
    out = _json(
        capsys,
        "--step",
        "0.2",
        "--box",
        "1",
        "3",
        "1",
        "3.1",
        "0.5",
        "2",
        "--orientation",
        "0",
        "0",
        "0.1",
        "--kinds",
        "sfw",
        "rsfw_1",
    )
    assert out["poses"] == 11 * 11 * 8
    assert out["orientation"] == [0.0, 0.0, 0.1]
    assert out["volumes"]["rsfw"]["2"] is None and out["volumes"]["pinv"] is None
    assert out["volumes"]["rsfw"]["1"] is not None
    assert out["releasable_histogram"] is None  # needs every cable


def test_out_writes_loadable_files(capsys, tmp_path) -> None:
    folder = tmp_path / "ws"
    out = _json(capsys, "--step", "0.3", "--out", str(folder))
    res = load_workspace(folder)
    assert res.count("sfw") == out["counts"]["sfw"]
    assert (folder / "mesh_sfw.stl").is_file() and "npz" in out["out"]
    assert res.margins and res.min_tension is not None
    np.testing.assert_array_equal(res.releasable_histogram(), out["releasable_histogram"])
    assert main(["workspace", "--step", "0.3", "--out", str(tmp_path / "b"), "--no-meshes"]) == 0
    assert not list((tmp_path / "b").glob("*.stl"))


@pytest.mark.parametrize(
    "args",
    [
        ["--step", "-0.1"],
        ["--step", "abc"],
        ["--step", "nan"],
        ["--box", "2", "1", "0", "1", "0", "1"],
        ["--box", "0", "1", "0", "1", "0", "x"],
        ["--orientation", "a", "0", "0"],
        ["--kinds", "volume"],
        ["--kinds", "rsfw_9"],
        ["--robot", "no-such-robot"],
        ["--workers", "0"],
        ["--adaptive", "11"],
        ["--adaptive", "2", "--adaptive-finest", "3"],
        ["--adaptive", "2", "--adaptive-finest", "1", "--adaptive-band", "-0.1"],
        ["--adaptive", "2", "--adaptive-finest", "1", "--adaptive-band", "nan"],
        ["--adaptive", "2", "--adaptive-finest", "1", "--adaptive-band", "wide"],
        ["--adaptive", "2", "--adaptive-band", "0.1"],  # finest 0 has no band
        ["--adaptive-band", "0.1"],  # no --adaptive
        ["--step", "1e-4"],  # 1.5e14 points
        ["--box", "0", "1e308", "0", "1", "0", "1"],
        ["--box", "-1e308", "1e308", "0", "1", "0", "1"],  # the span overflows to inf
        # absurd values (issue 24 section 6): one line, no numpy warning
        ["--wrench", "1e308", "0", "0", "0", "0", "0"],
        ["--wrench", "0", "0", "0", "0", "0", "-2e12"],
        ["--payload", "0", "1e10"],
        # degrees typed for radians
        ["--orientation-box", "-10", "10", "0", "0", "0", "0"],
        ["--orientation-box", "0", "0", "-3.2", "0", "0", "0"],
        ["--orientation-box", "0", "0", "0", "0", "0", "7"],
        ["--orientation", "0", "0", "1e308"],
        # a payload point without a payload
        ["--payload-point", "0", "0", "0.1"],
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, args) -> None:
    assert main(["workspace", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cdpr-ws workspace: error:") and err.count("\n") == 1
    assert "Traceback" not in err


def test_angle_errors_hint_at_radians_and_payload_point_needs_a_payload(capsys) -> None:
    assert main(["workspace", "--orientation-box", "-10", "10", "0", "0", "0", "0"]) == 2
    err = capsys.readouterr().err
    assert "roll -10 rad is beyond pi" in err and "radians" in err and "-0.1745 rad" in err
    assert main(["workspace", "--payload-point", "0", "0", "0.1", "--kinds", "sfw"]) == 2
    assert "--payload" in capsys.readouterr().err
    # a full turn of yaw and +-pi of roll and pitch stay accepted
    box = ["--orientation-box", "-3.14159", "3.14159", "0", "0", "0", "6.28318"]
    assert (
        main(["workspace", "--step", "1", "--kinds", "sfw", *box, "--orientation-samples", "2"])
        == 0
    )
    capsys.readouterr()
    # with a payload, the point is taken
    out = _json(
        capsys,
        "--step",
        "1",
        "--kinds",
        "sfw",
        "--payload",
        "0",
        "1",
        "--payload-point",
        "0",
        "0",
        "0.1",
    )
    assert out["loads"]["payload_point"] == [0.0, 0.0, 0.1]


def test_a_kind_that_is_not_inside_the_sfw_prints_its_fraction_of_the_grid(capsys, craft) -> None:
    assert main(["workspace", "--step", "0.5", "--kinds", "sfw", "interference_free"]) == 0
    out = capsys.readouterr().out
    res = compute_workspace(craft, Grid.default(craft, 0.5), ["sfw", "interference_free"])
    free = res.count("interference_free")
    assert free > res.count("sfw")  # not a subset: a fraction of the SFW would exceed 1
    line = next(row for row in out.splitlines() if row.startswith("interference_free"))
    assert line.endswith(f"{free / res.grid.n_points:.4f} of grid")
    assert res.fraction("interference_free") == free / res.grid.n_points
    sfw_line = next(row for row in out.splitlines() if row.startswith("sfw "))
    assert sfw_line.endswith("1.0000")


def test_wrong_number_of_values_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["workspace", "--box", "0", "1", "0", "1", "0"])
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_on_a_terminal_and_not_with_json(capsys, monkeypatch) -> None:
    from cdpr_ws.cli import workspace as cli_workspace

    monkeypatch.setattr(cli_workspace, "BAR_DELAY", 0.0)  # show it even on a short run
    fake = _Tty()
    monkeypatch.setattr(sys, "stderr", fake)
    assert main(["workspace", "--step", "0.1", "--kinds", "sfw"]) == 0
    text = fake.getvalue()
    assert "workspace" in text and "pose" in text and "/44.5k" in text
    assert text.endswith("\r")  # the bar is cleared when done (leave=False)
    fake2 = _Tty()
    monkeypatch.setattr(sys, "stderr", fake2)
    assert main(["workspace", "--step", "0.1", "--kinds", "sfw", "--json"]) == 0
    assert fake2.getvalue() == ""
    capsys.readouterr()


def _as_at_a_terminal() -> None:
    """A terminal's foreground job has SIGINT's default action; a suite started in the
    background of a non-interactive shell (``pytest &``) passes SIG_IGN on, and a
    Python started with SIGINT ignored never raises KeyboardInterrupt (the job then ran
    to the end: exit 0)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_exits_130_cleanly_without_files(tmp_path) -> None:
    folder = tmp_path / "ws"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cdpr_ws", "workspace", "--step", "0.02", "--out", str(folder)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_as_at_a_terminal,
    )
    time.sleep(3.0)  # inside the computation (about 5.4 million points)
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert err.strip() == "cdpr-ws workspace: interrupted"
    assert not folder.exists() or not any(folder.iterdir())


def test_too_many_points_names_the_step_box_and_count(capsys) -> None:
    assert main(["workspace", "--step", "1e-4"]) == 2
    err = capsys.readouterr().err
    assert "step 0.0001 m" in err and "box [" in err and "points" in err and "5e+07" in err


@pytest.mark.parametrize("where", ["file", "file/sub", "/proc/cdpr-ws-no-such-dir"])
def test_unwritable_out_is_one_line_and_exit_2(capsys, tmp_path, where) -> None:
    (tmp_path / "file").write_text("not a folder")
    target = where if where.startswith("/") else str(tmp_path / where)
    assert main(["workspace", "--step", "0.5", "--kinds", "sfw", "--out", target]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cdpr-ws workspace: error:") and err.count("\n") == 1
    assert target in err and "Traceback" not in err


def test_an_empty_default_box_gets_a_warning_that_says_what_to_try(capsys, tmp_path) -> None:
    from cdpr_ws.robot import load_robot

    # CRAFT with a 1,000 kg platform: no pose holds it within 80 N per cable.
    text = load_robot("craft").to_toml().replace("mass = 10.0", "mass = 1000.0")
    path = tmp_path / "heavy.toml"
    path.write_text(text)
    assert main(["workspace", "--robot", str(path), "--step", "0.5", "--kinds", "sfw"]) == 0
    err = capsys.readouterr().err
    assert "warning: no pose of the default box" in err and "--box" in err
    # the real CRAFT gets no warning
    assert main(["workspace", "--step", "0.5", "--kinds", "sfw"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_adaptive_out_writes_loadable_masks(capsys, tmp_path) -> None:
    args = ["workspace", "--step", "0.25", "--adaptive", "1", "--kinds", "sfw"]
    assert main([*args, "--out", str(tmp_path / "ws"), "--no-meshes"]) == 0
    back = load_workspace(tmp_path / "ws")
    assert back.kinds == ("sfw",) and back.margins == {} and back.min_tension is None
    assert back.count("sfw") > 0


def test_adaptive_json_and_table(capsys, craft) -> None:
    out = _json(capsys, "--step", "0.2", "--adaptive", "2", "--kinds", "sfw", "rsfw_1")
    grid = Grid.default(craft, 0.2)
    uni = compute_workspace(craft, grid, ["sfw", "rsfw_1"], margins=False, release_map=False)
    ad = out["adaptive"]
    assert ad["levels"] == 2 and 0 < ad["evaluated_points"] < grid.n_points
    assert out["poses"] == grid.n_points and out["releasable_histogram"] is None
    assert out["counts"]["sfw"] == pytest.approx(uni.count("sfw"), rel=0.01)
    assert out["counts"]["rsfw"]["1"] == pytest.approx(uni.count("rsfw_1"), rel=0.01)
    assert out["counts"]["pinv"] is None
    assert main(["workspace", "--step", "0.2", "--adaptive", "2", "--kinds", "sfw"]) == 0
    text = capsys.readouterr().out
    assert "adaptive: levels 2" in text and "points classified" in text


def test_adaptive_band_reaches_the_refinement(capsys, craft) -> None:
    # the band classifies more points than the interpolation alone, and the JSON
    # records the finest level and the band it ran with
    args = ["--step", "0.15", "--adaptive", "2", "--adaptive-finest", "1", "--kinds", "sfw"]
    plain = _json(capsys, *args, "--adaptive-band", "0")
    default = _json(capsys, *args)
    wide = _json(capsys, *args, "--adaptive-band", "0.4")
    assert plain["adaptive"]["band"] == 0 and wide["adaptive"]["band"] == 0.4
    assert default["adaptive"]["band"] == 0.1 and default["adaptive"]["finest"] == 1
    n = [r["adaptive"]["evaluated_points"] for r in (plain, default, wide)]
    assert n[0] < n[1] < n[2]
    assert plain["adaptive"]["per_level"][-1]["band_points"] == 0
    assert main(["workspace", *args, "--adaptive-band", "0.2"]) == 0
    assert "adaptive: levels 2, finest 1, band 0.2:" in capsys.readouterr().out


def test_adaptive_takes_the_load_and_orientation_sets(capsys, craft) -> None:
    sets = ["--payload", "0", "4", "--orientation-box", "-0.05", "0.05", "0", "0", "0", "0"]
    sets += ["--orientation-samples", "2"]
    out = _json(capsys, "--step", "0.25", "--adaptive", "1", "--kinds", "sfw", *sets)
    plain = _json(capsys, "--step", "0.25", "--adaptive", "1", "--kinds", "sfw")
    assert out["loads"]["payload"] == [0.0, 4.0]
    assert out["orientation_set"]["count"] == 2
    assert 0 < out["counts"]["sfw"] < plain["counts"]["sfw"]
