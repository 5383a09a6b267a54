"""``cdpr-ws release``: JSON summary, outputs, plots, exit codes and error messages."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from cdpr_ws.cli import main
from cdpr_ws.robot import load_robot

PAPER = ["--pose", "2.5", "3", "0.5", "0", "0", "0"]
OUTSIDE = ["--pose", "1", "1", "0.5", "0", "0", "0"]


def run(capsys, *argv):
    try:
        code = main(["release", *argv])
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_json_summary_at_the_paper_pose(capsys):
    code, out, err = run(capsys, *PAPER, "--cable", "1", "--json", "--dt", "0.002")
    assert code == 0 and err == ""
    s = json.loads(out)
    for key in ("found_all", "first_infeasible_t", "min_tau_k", "max_step_change", "samples"):
        assert key in s
    assert s["found_all"] is True and s["first_infeasible_t"] is None
    assert s["min_tau_k"] == 0.0
    assert s["samples"] == math.ceil(0.6 / 0.002 - 1e-9) + 1
    # trapezoid rise of 80 N over 0.2 s at dt = 2 ms: the bound moves 0.8 N per step and
    # tau_1 follows it once active, so the largest per-step change is at least that
    assert s["max_step_change"] >= 0.8 - 1e-9


def test_outside_rsfw_fails_and_partial_succeeds(capsys):
    code, out, err = run(capsys, *OUTSIDE, "--cable", "1", "--json")
    s = json.loads(out)
    assert code == 1 and s["found_all"] is False
    assert s["first_infeasible_t"] > 0 and s["min_tau_k"] > 1.0
    assert "--partial" in err and "cable 1" in err
    code, out, err = run(capsys, *OUTSIDE, "--cable", "1", "--json", "--partial")
    p = json.loads(out)
    # a partial release is not a success: its own exit code, found_all false
    assert code == 3 and p["found_all"] is False and p["partial"] is True
    assert p["outcome"] == "partial" and p["samples_feasible"] is True
    assert "partial release only" in err
    assert p["min_tau_k"] == pytest.approx(s["min_tau_k"], rel=1e-12)
    assert p["lowest_t_max_k"] == pytest.approx(s["min_tau_k"], rel=1e-12)


@pytest.mark.parametrize("bad", ["0", "9", "-1", "one", "1.5"])
def test_bad_cable_number(capsys, bad):
    code, out, err = run(capsys, *PAPER, "--cable", bad)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "--cable" in err and "1..8" in err


def test_bad_numbers_and_output_name(capsys, tmp_path):
    for argv, word in (
        (["--rise", "0"], "rise"),
        (["--dt", "-1"], "dt"),
        (["--hold", "x"], "--hold"),
        (["--out", str(tmp_path / "r.txt")], ".csv"),
        (["--profile", "sigmoid"], "invalid choice"),
    ):
        code, _, err = run(capsys, *PAPER, "--cable", "1", *argv)
        assert code == 2 and word in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
    code, _, err = run(capsys, "--pose", "1", "2", "--cable", "1")
    assert code == 2 and "--pose" in err


def test_iso_warning_on_stderr(capsys):
    code, out, err = run(capsys, *PAPER, "--cable", "2", "--rise", "0.4", "--hold", "0.2", "--json")
    assert code == 0 and "warning" in err and "ISO/TS 15066" in err
    json.loads(out)  # stdout stays one JSON object


def test_csv_output_and_plots(capsys, tmp_path, monkeypatch):
    from cdpr_ws import plotting

    drawn = {}
    real_tensions, real_polygons = plotting.plot_release_tensions, plotting.plot_polygons

    def spy_tensions(traj, *a, **kw):
        drawn["ax"] = real_tensions(traj, *a, **kw)
        return drawn["ax"]

    def spy_polygons(polys, *a, **kw):
        drawn["polys"] = list(polys)
        return real_polygons(polys, *a, **kw)

    monkeypatch.setattr(plotting, "plot_release_tensions", spy_tensions)
    monkeypatch.setattr(plotting, "plot_polygons", spy_polygons)
    csv_path = tmp_path / "release.csv"
    plots = tmp_path / "plots"
    code, out, err = run(
        capsys,
        *PAPER,
        "--cable",
        "1",
        "--profile",
        "smooth",
        "--dt",
        "0.005",
        "--out",
        str(csv_path),
        "--plot",
        str(plots),
    )
    assert code == 0, err
    assert f"wrote {csv_path}" in out
    with csv_path.open() as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    assert len(rows) == math.ceil(0.6 / 0.005 - 1e-9) + 1
    assert set(rows[0]) >= {"t", "s", "t_max_k", "tau_1", "tau_8", "lam_1", "lam_2", "found"}
    assert "gamma_ff_1" in rows[0]
    t = np.array([float(r["t"]) for r in rows])
    np.testing.assert_allclose(np.diff(t), 0.005, atol=1e-12)
    tau1 = np.array([float(r["tau_1"]) for r in rows])
    g1 = np.array([float(r["gamma_ff_1"]) for r in rows])
    r_d = load_robot("craft").drive.drum_radius[0]
    np.testing.assert_allclose(g1, r_d * tau1, rtol=1e-12)
    for name in ("tensions.png", "polygons.png"):
        data = (plots / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    # the plotted curves are the CSV's numbers: tau_1..tau_8 and the dashed t_max,1(t)
    curves = [ln for ln in drawn["ax"].get_lines() if len(ln.get_xdata()) == len(rows)]
    assert len(curves) == 9
    for i in range(8):
        np.testing.assert_array_equal(curves[i].get_xdata(), t)
        np.testing.assert_array_equal(
            curves[i].get_ydata(), [float(r[f"tau_{i + 1}"]) for r in rows]
        )
    np.testing.assert_array_equal(curves[8].get_ydata(), [float(r["t_max_k"]) for r in rows])
    # the Fig. 24 panels: the first at the nominal bounds (a 2-D region), the last at the
    # end of the rise with t_max,1 = 0, where the polygon is a segment (paper, end of 6.3)
    polys = drawn["polys"]
    assert len(polys) >= 2 and polys[0].dimension == 2 and polys[0].area > 0
    assert polys[-1].dimension == 1 and polys[-1].area == 0.0
    # rows 0 and 1 (cable 1's max and min lines) coincide there: t_max,1 = t_min,1 = 0
    assert polys[-1].c[0] + polys[-1].c[1] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(polys[-1].A[0], -polys[-1].A[1])


def test_npz_and_json_outputs(capsys, tmp_path):
    for suffix in ("npz", "json"):
        path = tmp_path / f"r.{suffix}"
        code, _, err = run(capsys, *PAPER, "--cable", "2", "--dt", "0.01", "--out", str(path))
        assert code == 0, err
        assert path.stat().st_size > 0
    with np.load(tmp_path / "r.npz") as z:
        assert z["tau"].shape == (61, 8) and int(z["cable"]) == 2
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["summary"]["cable"] == 2 and len(data["data"]["t"]) == 61


def test_text_output(capsys):
    code, out, _ = run(capsys, *PAPER, "--cable", "1", "--dt", "0.01")
    assert code == 0
    assert "all feasible: yes" in out and "inside RSFW_1" in out
    assert "full release to t_min,1 = 0 N feasible" in out
    assert "tau_8" in out


def test_console_script_entry_point():
    proc = subprocess.run(
        [sys.executable, "-m", "cdpr_ws", "release", *PAPER, "--cable", "1", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["found_all"] is True


COARSE = ["--pose", "1", "1", "1", "0", "0", "0", "--cable", "1"]  # outside RSFW_1


def test_a_coarse_dt_cannot_skip_the_release(capsys):
    """dt = 10 s once sampled only t = 0 and 10 s: the release looked feasible."""
    code, out, err = run(capsys, *COARSE, "--dt", "10", "--json")
    s = json.loads(out)
    assert code == 1 and s["found_all"] is False
    assert s["min_tau_k"] > 20 and s["release_limit_t"] < 0.2
    assert s["lowest_t_max_k"] == 0.0 and s["first_infeasible_t"] is not None
    assert "--partial" in err
    code, out, _ = run(capsys, *COARSE, "--dt", "10", "--json", "--partial")
    p = json.loads(out)
    assert code == 3 and p["found_all"] is False and p["outcome"] == "partial"
    assert p["lowest_t_max_k"] == pytest.approx(s["min_tau_k"], rel=1e-12)


def test_zero_hold_keeps_the_end_of_the_rise(capsys, tmp_path):
    """--hold 0 --dt 0.003: t = rise is a sample, so t_max,1 reaches 0 (not 0.4 N)."""
    code, out, _ = run(capsys, *COARSE, "--hold", "0", "--dt", "0.003", "--json")
    assert code == 1 and json.loads(out)["lowest_t_max_k"] == 0.0
    path = tmp_path / "r.csv"
    code, out, err = run(
        capsys, *PAPER, "--cable", "1", "--hold", "0", "--dt", "0.003", "--out", str(path)
    )
    assert code == 0, err
    with path.open() as fh:
        rows = [
            r
            for r in csv.DictReader(line for line in fh if not line.startswith("#"))
            if float(r["t"]) == 0.2
        ]
    assert len(rows) == 1 and float(rows[0]["t_max_k"]) == 0.0
    assert abs(float(rows[0]["tau_1"])) <= 1e-9


def _one_line_error(code, out, err):
    assert code == 2 and out == "", (code, out, err)
    assert err.count("\n") == 1 and "Traceback" not in err and "error" in err, err


def test_unwritable_outputs_are_one_line_errors(capsys, tmp_path):
    a_file = tmp_path / "afile"
    a_file.write_text("x")
    a_dir = tmp_path / "adir.csv"
    a_dir.mkdir()
    cases = [
        (["--plot", str(a_file)], "afile"),
        (["--plot", str(a_file / "sub")], "afile"),
        (["--out", str(a_dir)], "adir.csv"),
    ]
    if os.path.isdir("/proc"):  # no file can be created there, not even by root
        cases.append((["--out", "/proc/x.csv"], "/proc/x.csv"))
    for argv, word in cases:
        code, out, err = run(capsys, *PAPER, "--cable", "1", "--dt", "0.05", *argv)
        _one_line_error(code, out, err)
        assert word in err
    assert a_file.read_text() == "x" and list(a_dir.iterdir()) == []


@pytest.mark.parametrize(
    "argv,word",
    [
        (["--rise", "1e308", "--hold", "1e308"], "overflows"),
        (["--rise", "0.2", "--hold", "0", "--fall", "1e307"], "samples"),
        (["--dt", "1e-300"], "samples"),
    ],
)
def test_huge_durations_are_one_line_errors(capsys, argv, word):
    code, out, err = run(capsys, *PAPER, "--cable", "1", *argv)
    _one_line_error(code, out, err)
    assert word in err


@pytest.mark.filterwarnings("error")
def test_a_tiny_rise_is_warning_free(capsys):
    code, out, err = run(
        capsys, *PAPER, "--cable", "1", "--rise", "1e-320", "--fall", "1e-320", "--json"
    )
    # no Python warning (filterwarnings error); the one line on stderr is the plan's own
    # word that a 1e-320 s drop of the bound cannot keep the 2000 N/s tension rate
    assert code == 0
    assert err.count("\n") == 1 and "cannot keep 2000 N/s from t = 1e-320 s" in err
    s = json.loads(out)
    assert s["found_all"] is True and s["lowest_t_max_k"] == 0.0
    assert s["rate_violation_t"] == 1e-320


def test_partial_release_reports_the_relieved_fraction(capsys, craft):
    """At [1, 1, 0.5] cable 1 can go from its start tension down to min tau_1 only:
    released_fraction = (tau_1(0) - min tau_1) / (tau_1(0) - t_min,1), both ends checked
    by an independent LP (scipy HiGHS) on W from the model."""
    from scipy.optimize import linprog

    from cdpr_ws.model import get_model
    from cdpr_ws.tension import solve_tensions

    pose = [1.0, 1.0, 0.5, 0.0, 0.0, 0.0]
    code, out, _ = run(capsys, "--pose", *map(str, pose), "--cable", "1", "--json", "--partial")
    p = json.loads(out)
    assert code == 3 and p["outcome"] == "partial"
    st = get_model(craft).statics(pose)
    c = np.zeros(8)
    c[0] = 1.0
    bounds = list(zip(craft.t_min, craft.t_max, strict=True))
    lp = linprog(c, A_eq=st.W[0], b_eq=-st.w_g[0], bounds=bounds)
    start = solve_tensions(craft, [pose]).tau[0, 0]  # the minimum-norm tensions at t = 0
    expected = (start - lp.fun) / (start - craft.t_min[0])
    assert 0.0 < p["released_fraction"] < 1.0
    assert p["released_fraction"] == pytest.approx(expected, abs=1e-6)
    # the full release inside RSFW_1 relieves everything
    code, out, _ = run(capsys, "--pose", "2.5", "3", "0.5", "0", "0", "0", "--cable", "1", "--json")
    full = json.loads(out)
    assert code == 0 and full["outcome"] == "full" and full["released_fraction"] == 1.0


def test_csv_says_what_it_is_and_its_units(capsys, tmp_path):
    path = tmp_path / "r.csv"
    code, _, _ = run(capsys, *PAPER, "--cable", "1", "--dt", "0.01", "--out", str(path))
    assert code == 0
    lines = path.read_text().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    assert lines[: len(comments)] == comments  # all comments come first
    text = "\n".join(comments)
    assert "robot: craft" in text and "released cable: 1" in text
    assert "2.5 3.0 0.5 0.0 0.0 0.0" in text  # the pose, shortest round-trip floats
    for unit in ("t: time since the collision (release start) [s]", "[N]", "[-]"):
        assert unit in text
    assert lines[len(comments)].startswith("t,s,t_max_k,tau_1")


def test_uniform_grid_has_one_row_per_period(capsys, tmp_path):
    """The default grid adds the breakpoints and the exact release limit; --uniform gives
    t_i = i dt only, so a controller reading one row per period does not drift."""
    path = tmp_path / "u.csv"
    args = [*COARSE[:-2], "--cable", "1", "--dt", "0.007", "--partial", "--json"]
    _, out, _ = run(capsys, *args, "--out", str(path))
    default = json.loads(out)
    _, out, _ = run(capsys, *args, "--uniform", "--out", str(path))
    uniform = json.loads(out)
    with path.open() as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    t = np.array([float(r["t"]) for r in rows])
    np.testing.assert_array_equal(t, np.arange(t.size) * 0.007)
    assert t.size == math.ceil(0.6 / 0.007 - 1e-9) + 1 == uniform["samples"]
    assert default["samples"] > uniform["samples"]  # breakpoints and the limit added
    assert uniform["release_limit_t"] == pytest.approx(default["release_limit_t"], rel=1e-12)


def test_written_tensions_sit_on_their_bounds_not_beyond(craft, tmp_path):
    """A solver's -1e-15 N is written as 0 N: within FEAS_TOL of a bound, a tension is
    put on it (the released cable reaches exactly t_min = 0 inside RSFW_1)."""
    from cdpr_ws.release import release_trajectory, trapezoid

    tr = release_trajectory(craft, [2.5, 3, 0.5, 0, 0, 0], 1, trapezoid(0.2, 0.2, 0.2), 0.001)
    tau = tr.tau[tr.found]
    assert np.all(tau >= craft.t_min) and np.all(tau <= craft.t_max)
    assert np.all(tau[:, 0] <= tr.t_max_k[tr.found])
    held = tr.found & (tr.s == 1.0)  # the bound at t_min,1 = 0: the cable released
    assert held.any() and np.all(tr.tau[held, 0] == 0.0)  # exactly, not -1e-15


def test_polygon_row_legend_sits_below_the_panels(capsys, tmp_path):
    """A partial release's last panel is a point or segment: the legend must not sit on
    top of it. The row gets one figure legend, outside every axes (checked in pixels)."""
    from cdpr_ws import plotting
    from cdpr_ws.release import release_trajectory, trapezoid

    tr = release_trajectory(
        load_robot("craft"), [1, 1, 0.5, 0, 0, 0], 1, trapezoid(0.2, 0.1, 0.2), 0.01, partial=True
    )
    polys = [tr.polygon(0), tr.polygon(tr.sample_at(0.2))]
    assert polys[-1].dimension < 2  # collapsed at the floor
    fig = plotting.plot_polygons(polys, ["start", "floor"], released=1)
    fig.canvas.draw()
    assert all(ax.get_legend() is None for ax in fig.axes)
    (legend,) = fig.legends
    box = legend.get_window_extent()
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent())
    labels = [t.get_text() for t in legend.get_texts()]
    assert any("cable 1" in lab for lab in labels)
    plotting.save_figure(fig, tmp_path / "p.png")
