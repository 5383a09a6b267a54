"""Tests of ``cdpr-ws simulate``: the JSON keys of the issue, files, and errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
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


def _least_inertial_tension_change(robot, period: float, radius: float = 0.5) -> float:
    """max over the paper circle's samples of min ||dtau||_inf with W dtau = the inertial
    wrench (m a, (R c) x m a) of the desired motion [N] (scipy HiGHS, per sample)."""
    from scipy.optimize import linprog

    from cdpr_ws.model import get_model
    from cdpr_ws.trajectory import paper_circle

    circle = paper_circle(robot, radius, period)
    t = np.linspace(0.0, 2 * circle.ramp + period, 300)
    x, _, a = circle.sample_many(t)
    w_mat = get_model(robot).wrench_matrix(x)
    m = robot.m
    a_ub = np.block([[np.eye(m), -np.ones((m, 1))], [-np.eye(m), -np.ones((m, 1))]])
    worst = 0.0
    for k in range(t.size):
        f = robot.mass * a[k, :3]
        wrench = np.r_[f, np.cross(np.asarray(robot.com), f)]  # level platform: R = I
        res = linprog(
            np.r_[np.zeros(m), 1.0],
            A_ub=a_ub,
            b_ub=np.zeros(2 * m),
            A_eq=np.c_[w_mat[k], np.zeros(6)],
            b_eq=wrench,
            bounds=[(None, None)] * m + [(0, None)],
            method="highs",
        )
        assert res.status == 0, res.message
        worst = max(worst, float(res.x[-1]))
    return worst


def test_nominal_json(capsys, craft):
    out = _json(capsys, ["simulate", "nominal", "--period", "6", "--json"])
    assert KEYS <= set(out)
    assert out["experiment"] == "nominal" and out["runs"] == 1
    assert out["false_alarms"] == 0 and out["missed"] == 0
    assert out["reaction_times"] == [] and out["reaction_time_mean"] is None
    assert out["max_pose_error"] < 0.005
    # predicted (static tau_ff) vs true tension in motion: the cables must carry m a,
    # which tau_ff neglects. No distribution does it with a smaller largest change than
    # the LP below (min max_i |dtau_i| s.t. W dtau = (m a, c x m a)) at the worst sampled
    # instant of the desired circle: the physics' lower bound (5 % for the tracking
    # error, 1.3 mm here). The elastic plant stays within 25 % of that least change (the
    # noise does not enter: tau is the plant's true tension).
    least = _least_inertial_tension_change(craft, period=6.0)
    assert 1.5 < least < 3.0  # m |a| = 10 kg x 0.67 m/s^2 shared by 8 cables
    assert 0.95 * least <= out["max_tension_error"] <= 1.25 * least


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
    # reaction times: one per detected above-f_adm contact on the pressed cable (here the
    # first run), each the fast detector's delay: a 2nd-order Butterworth at 30 Hz has DC
    # group delay (sin(pi/4) + sin(3 pi/4)) / (2 pi 30) = 7.5 ms, its 3-sample
    # persistence adds 2 samples (2 ms at 1 kHz); +-3 ms for the sampling, the filter's
    # transient on the impact's rise and the noise (sigma_out ~ 0.17 N on a steep rise)
    timed = [
        o["reaction_time"]
        for o in out["outcomes"]
        if o["category"] == "above" and o["detected"] and not o["wrong_cable"]
    ]
    assert len(timed) >= 1 and out["reaction_times"] == timed
    delay = (np.sin(np.pi / 4) + np.sin(3 * np.pi / 4)) / (2 * np.pi * 30.0) + 2 * 1e-3
    for rt in out["reaction_times"]:
        assert delay - 0.003 <= rt <= delay + 0.003


def test_release_json_and_plot(capsys, tmp_path):
    out = _json(
        capsys,
        ["simulate", "release", "--contact", "mid", "--out", str(tmp_path), "--plot", "--json"],
    )
    assert KEYS <= set(out)
    assert out["final_tension_released"] is not None and out["final_tension_released"] < 1.0
    assert (tmp_path / "release.json").is_file() and (tmp_path / "release.png").is_file()
    mask = os.umask(0)
    os.umask(mask)
    for name in ("release.json", "release.png"):  # like a plain open(), not mkstemp's 0600
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~mask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["release.json", "release.png"]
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


# ------------------------------------------------ bad input through the real entry point
def _cli(*argv, cwd=None):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "cdpr_ws", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


def _bad_out(kind, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    if kind == "file":
        return str(afile)
    if kind == "file_sub":
        return str(afile / "sub")
    if kind == "json_is_dir":
        (tmp_path / "d" / "nominal.json").mkdir(parents=True)
        return str(tmp_path / "d")
    return kind  # /proc/x, /sys/x


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--period", "1e9"], "--period must be in (0, 3600]"),
        (["--period", "0"], "--period must be in (0, 3600]"),
        (["--radius", "100"], "the circle leaves the frame"),
        (["--radius", "-1"], "--radius must be > 0"),
        (["--noise", "1e300"], "--noise must be in [0, 100]"),
        (["--noise", "-1"], "--noise must be in [0, 100]"),
        (["--es", "1e-300"], "--es: must be in [1, 1e+09]"),
    ],
)
def test_bad_arguments_subprocess(tmp_path, argv, message):
    out = tmp_path / "new"
    proc = _cli("simulate", "nominal", *argv, "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()  # arguments are checked before the folder is made


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("file", "not a directory"),
        ("file_sub", "cannot create the directory"),
        ("/proc/x", "cannot create the directory"),
        ("/sys/x", "cannot create the directory"),
        ("json_is_dir", "nominal.json is a directory"),
    ],
)
def test_bad_out_subprocess(tmp_path, kind, message):
    if kind.startswith("/") and not Path(kind).parent.is_dir():
        pytest.skip(f"{Path(kind).parent} does not exist here")
    out = _bad_out(kind, tmp_path)
    proc = _cli("simulate", "nominal", "--out", out)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and out in lines[0], proc.stderr
    assert not list(tmp_path.rglob("*.tmp"))


def test_reaction_times_only_pressed_cable(craft):
    from cdpr_ws.experiments import Bench, RunOutcome, summarise

    bench = Bench(craft)

    def above(rt, flagged, cable=2):
        return RunOutcome(
            experiment="crushing",
            seed=0,
            cable=cable,
            category="above",
            detected=True,
            flagged=flagged,
            reaction_time=rt,
            reaction_time_force=rt - 0.1,
            wrong_cable=cable not in flagged,
            max_pose_error=0.001,
        )

    outcomes = [above(0.04, [2]), above(0.30, [5]), above(0.06, [2, 3])]
    s = summarise(bench, "crushing", outcomes, 0)
    assert s["reaction_times"] == [0.04, 0.06]
    assert s["reaction_times_force"] == pytest.approx([-0.06, -0.04])
    assert s["reaction_time_mean"] == pytest.approx(0.05)
    assert s["reaction_time_std"] == pytest.approx(np.std([0.04, 0.06], ddof=1))
    assert s["wrong_cable_detections"] == 1 and s["wrong_cable"] == 1
    assert s["detections"] == 3


def test_out_help_names_the_file_it_writes(capsys):
    """--out's help names the file that test_release_json_and_plot sees written
    (<experiment>.json, <experiment>.png), not a summary.json that never appears."""
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "summary.json" not in text
    assert "DIR/<experiment>.json" in text and "DIR/<experiment>.png" in text


def test_mismatch_preset_and_options(capsys):
    """--mismatch realistic sets the preset's PlantConfig fields (in the JSON), an option
    overrides one of them, and the run goes through."""
    out = _json(
        capsys,
        [
            "simulate",
            "nominal",
            "--period",
            "4",
            "--mismatch",
            "realistic",
            "--friction-scale",
            "1.5",
            "--com-offset",
            "0.01,0,0",
            "--json",
        ],
    )
    plant = out["plant"]
    assert plant["mass_scale"] == 1.2 and plant["sensor_delay"] == 2
    assert plant["es_spread"] == 0.3 and plant["sensor_bias_spread"] == 1.0
    assert plant["sensor_quantum"] == 0.05 and plant["friction_scale"] == 1.5
    assert list(plant["com_offset"]) == [0.01, 0.0, 0.0]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--delay", "-1"], "--delay: plant sensor_delay"),
        (["--es-spread", "1.5"], "--es-spread: plant es_spread"),
        (["--com-offset", "1,2"], "--com-offset: plant com_offset"),
        (["--com-offset", "a,b,c"], "--com-offset: expected X,Y,Z"),
        (["--payload", "nan"], "--payload: must be finite"),
    ],
)
def test_mismatch_option_errors_are_one_line(capsys, argv, message):
    assert main(["simulate", "nominal", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_every_statistic_carries_its_n_and_the_excluded_runs(craft):
    """summarise() on synthetic outcomes: the reaction times are over the contacts above
    f_adm detected on the pressed cable and timed from a threshold crossing; every other
    contact above f_adm is counted by why it was left out, and each worst case names the
    number of runs behind it."""
    from cdpr_ws.experiments import Bench, RunOutcome, summarise

    bench = Bench(craft)
    f_adm = bench.f_adm

    def run(category="above", detected=True, flagged=(2,), rt=0.05, **kw):
        return RunOutcome(
            experiment="crushing",
            seed=0,
            cable=2,
            category=category,
            detected=detected,
            flagged=list(flagged) if detected else [],
            reaction_time=rt if detected else float("nan"),
            reaction_time_force=rt - 0.1 if detected else float("nan"),
            wrong_cable=detected and 2 not in flagged,
            missed=category == "above" and not detected,
            max_pose_error=0.001,
            **kw,
        )

    outcomes = [
        run(rt=0.04, max_hand_force=25.0, time_above_f_adm=0.2),
        run(rt=0.08, final_hand_force=2.0 * f_adm, time_above_f_adm=0.7),
        run(rt=float("nan")),  # flagged before the true tension crossed tau_adm
        run(flagged=(6,)),  # another cable flagged first
        run(detected=False),  # missed
        run(category="below"),  # not a dangerous contact: not timed
        RunOutcome(experiment="nominal", seed=1, max_pose_error=float("nan")),
    ]
    s = summarise(bench, "crushing", outcomes, 0)
    assert s["runs"] == 7 and s["n_contacts"] == 6 and s["n_above"] == 5
    assert s["reaction_times"] == [0.04, 0.08] and s["reaction_time_n"] == 2
    assert s["reaction_time_mean"] == pytest.approx(0.06)
    assert s["reaction_time_excluded"] == {
        "missed": 1,
        "wrong_cable": 1,
        "no_threshold_crossing": 1,
    }
    assert s["n_detected"] == 4 and s["n_wrong_cable"] == 1 and s["n_missed"] == 1
    assert s["reaction_time_force_n"] == 2
    assert s["max_hand_force"] == 25.0 and s["n"]["max_hand_force"] == 6
    assert s["time_above_f_adm"] == 0.7 and s["n"]["time_above_f_adm"] == 6
    assert s["above_f_adm_runs"] == 2 and s["over_500ms_runs"] == 1
    assert s["trapped"] == 1  # the hand still crushed at the end of its run
    assert s["n"]["max_pose_error"] == 6  # the NaN of the nominal run is not counted
    assert s["n"]["release_time_max"] == 0 and s["release_time_max"] is None


def test_the_stops_are_summarised_with_their_n(craft):
    """Issue 13 §4: within t_max and the SFW during every stop of a campaign. summarise()
    counts the runs that stopped, the ones above t_max or outside the SFW, and the worst
    of each, over the stopped runs only; and an impact run that stops measures them from
    its own trajectory (the true tensions and the platform's pose from the stop on)."""
    from cdpr_ws.experiments import Bench, BenchConfig, RunOutcome, run_one, summarise

    bench = Bench(craft, BenchConfig(detector="fast"))

    def run(excess=float("nan"), margin=float("nan"), overshoot=float("nan")):
        return RunOutcome(
            experiment="impacts",
            seed=0,
            max_pose_error=0.001,
            stop_tension_excess=excess,
            stop_sfw_margin=margin,
            stop_overshoot=overshoot,
        )

    outcomes = [run(-3.0, 5.0, 0.01), run(2.0, -1.0, 0.03), run(-1.0, 0.5, 0.02), run()]
    outcomes[1].stop_free_tension_excess = -0.5  # above t_max only while the hand pushed
    outcomes[1].stop_free_sfw_margin = 0.2
    s = summarise(bench, "impacts", outcomes, 0)
    assert s["stops"] == 3 and s["n"]["stops"] == 3
    assert s["stop_tension_excess"] == 2.0 and s["stops_over_t_max"] == 1
    assert s["stop_sfw_margin"] == -1.0 and s["stops_outside_sfw"] == 1
    assert s["stop_overshoot"] == 0.03
    assert s["stop_free_tension_excess"] == -0.5 and s["stops_free_over_t_max"] == 0
    assert s["stop_free_sfw_margin"] == 0.2 and s["n"]["stop_free"] == 1
    out = run_one(bench, "impacts", 0, keep=True)
    res = out.sim
    assert res.stop_time is not None
    during = res.t >= res.stop_time
    assert out.stop_tension_excess == pytest.approx(np.max(res.tau[during] - craft.t_max))
    assert out.stop_overshoot == pytest.approx(np.max(res.pose_error()[during]))
    assert out.stop_tension_excess <= 0.0 and out.stop_sfw_margin >= 0.0
    free = during & ~np.any(res.hand_force > 0.0, axis=1)
    assert free.any() and not free.all()  # the impact is still on at the stop, then ends
    assert out.stop_free_tension_excess == pytest.approx(np.max(res.tau[free] - craft.t_max))
    assert out.stop_free_sfw_margin >= out.stop_sfw_margin
