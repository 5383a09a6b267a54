"""One column set for release and retreat outputs (cdpr_ws.plan_table), checked against
independent numbers: cable lengths from numpy geometry, drum angles from the winch's
stiffness law, velocities against finite differences of the written poses; the docs'
loader snippets run on a written plan; the CLI's exit codes and warnings."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws.drive import DEFAULT_DRUM_TO_EXIT, home_pose
from cdpr_ws.plan_table import plan_columns, tau_rise_again
from cdpr_ws.release import make_profile, release_trajectory
from cdpr_ws.retreat import RetreatLimits, plan_retreat
from cdpr_ws.robot import load_robot

from .geometry_reference import cable_lengths

DOCS = Path(__file__).resolve().parent.parent / "docs" / "release.md"
INSIDE = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])  # CRAFT, inside RSFW_1 (the paper's pose)
OUTSIDE = np.array([1.0, 1.0, 0.5, 0.0, 0.0, 0.0])  # CRAFT, outside RSFW_1


@pytest.fixture(scope="module")
def craft():
    return load_robot("craft")


@pytest.fixture(scope="module")
def release(craft):
    tr = release_trajectory(
        craft, INSIDE, 1, make_profile("trapezoid", 0.2, 0.2, 0.2), 0.001, uniform=True
    )
    assert tr.found_all
    return tr


@pytest.fixture(scope="module")
def retreat(craft):
    plan = plan_retreat(craft, OUTSIDE, 1, RetreatLimits(dt=0.001))
    assert plan.found and plan.moved
    return plan


def _column(obj, name: str) -> np.ndarray:
    return obj.table()[:, obj.columns().index(name)]


def test_release_and_retreat_have_one_column_set(craft, release, retreat):
    m = craft.m
    expected = ["t", "s", "t_max_k", *[f"tau_{i}" for i in range(1, m + 1)], "lam_1", "lam_2"]
    expected += ["found", "x", "y", "z", "roll", "pitch", "yaw"]
    expected += ["x_dot", "y_dot", "z_dot", "roll_dot", "pitch_dot", "yaw_dot"]
    expected += ["x_ddot", "y_ddot", "z_ddot", "roll_ddot", "pitch_ddot", "yaw_ddot"]
    expected += [f"l_{i}" for i in range(1, m + 1)]
    expected += [f"gamma_ff_{i}" for i in range(1, m + 1)] + [f"q_{i}" for i in range(1, m + 1)]
    assert release.columns() == expected == retreat.columns()
    assert plan_columns(m, has_drive=False) == expected[: -2 * m]
    for obj in (release, retreat):
        assert obj.table().shape == (obj.samples, len(expected))


def test_lengths_torques_and_drum_angles_against_independent_numbers(craft, release, retreat):
    r_d = np.asarray(craft.drive.drum_radius, dtype=float)
    es, l_d = craft.cable.es_axial, DEFAULT_DRUM_TO_EXIT
    length_zero = cable_lengths(craft, home_pose(craft)) + l_d  # q = 0: unloaded at home
    for obj in (release, retreat):
        table, cols = obj.table(), obj.columns()
        idx = np.linspace(0, obj.samples - 1, 7).astype(int)
        for j in idx:
            row = table[j]
            pose = row[[cols.index(n) for n in ("x", "y", "z", "roll", "pitch", "yaw")]]
            tau = row[[cols.index(f"tau_{i}") for i in range(1, 9)]]
            ell = row[[cols.index(f"l_{i}") for i in range(1, 9)]]
            q = row[[cols.index(f"q_{i}") for i in range(1, 9)]]
            gam = row[[cols.index(f"gamma_ff_{i}") for i in range(1, 9)]]
            np.testing.assert_allclose(ell, cable_lengths(craft, pose), rtol=0, atol=1e-12)
            np.testing.assert_allclose(gam, r_d * tau, rtol=1e-15, atol=0)
            # the unstretched length the drum leaves, stretched by tau, spans the path
            l0 = length_zero - r_d * q
            np.testing.assert_allclose(es * (ell + l_d - l0) / l0, tau, rtol=0, atol=1e-8)


def test_retreat_rates_match_the_written_poses(retreat):
    dt = retreat.limits.dt
    for coord in ("x", "y", "z"):
        p = _column(retreat, coord)
        v, a = _column(retreat, f"{coord}_dot"), _column(retreat, f"{coord}_ddot")
        np.testing.assert_allclose(np.gradient(p, dt)[1:-1], v[1:-1], atol=2e-4)
        np.testing.assert_allclose(np.gradient(v, dt)[1:-1], a[1:-1], atol=2e-2)
    for coord in ("roll", "pitch", "yaw"):
        assert np.all(_column(retreat, f"{coord}_dot") == 0.0)


def test_release_in_place_holds_the_pose(release):
    for j, coord in enumerate(("x", "y", "z", "roll", "pitch", "yaw")):
        assert np.all(_column(release, coord) == INSIDE[j])
        assert np.all(_column(release, f"{coord}_dot") == 0.0)


def _snippet(marker: str) -> str:
    text = DOCS.read_text()
    m = re.search(rf"<!-- {marker} -->\n```python\n(.*?)```", text, re.S)
    assert m, f"docs/release.md has no python block after <!-- {marker} -->"
    return m.group(1)


@pytest.mark.parametrize("which", ["release", "retreat"])
def test_the_docs_loaders_read_a_plan(tmp_path, monkeypatch, release, retreat, which):
    obj = release if which == "release" else retreat
    obj.to_csv(tmp_path / "release.csv")
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(_snippet("loader-numpy"), ns)
    plan = ns["plan"]
    assert list(plan.dtype.names) == obj.columns()
    np.testing.assert_array_equal(ns["tau_1"], obj.tau[:, 0])
    drum = obj.kinematics.drum_angle if which == "retreat" else obj.drum_angle
    np.testing.assert_array_equal(ns["q_1"], drum[:, 0])
    ns = {}
    exec(_snippet("loader-pandas"), ns)
    frame = ns["plan"]
    assert list(frame.columns) == obj.columns()
    np.testing.assert_array_equal(frame.to_numpy(dtype=float), obj.table())


def test_csv_header_gives_limits_target_and_sampling(tmp_path, release, retreat, craft):
    for obj, target, sampling in (
        (release, "target: in place", "samples: uniform"),
        (retreat, "target: retreat to", "samples: uniform"),
    ):
        lines = [
            ln[2:]
            for ln in obj.to_csv(tmp_path / "p.csv").read_text().splitlines()
            if ln.startswith("#")
        ]
        assert any(ln.startswith(target) for ln in lines)
        assert any(ln.startswith(sampling) for ln in lines)
        t_max_line = next(ln for ln in lines if ln.startswith("limits: t_max [N]:"))
        assert [float(v) for v in t_max_line.split(":")[-1].split()] == list(craft.t_max)
        for name in ("t:", "q_i:", "l_i:", "x_dot .. yaw_dot:", "gamma_ff_i:"):
            assert any(ln.startswith(name) for ln in lines), name
    retreat_lines = retreat.csv_comments()
    assert any("v_max 0.5 m/s" in ln for ln in retreat_lines)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0, 100, allow_nan=False), min_size=1, max_size=40))
def test_tau_rise_again_is_the_largest_climb(values):
    tau = np.array(values)
    t = np.arange(tau.size) * 0.001
    brute = max([tau[j] - tau[i] for j in range(tau.size) for i in range(j + 1)], default=0.0)
    rise, when = tau_rise_again(t, tau)
    assert rise == pytest.approx(max(brute, 0.0), abs=1e-12)
    assert (when is None) == (rise == 0.0)


def test_retreat_summary_max_step_change(retreat):
    d = np.abs(np.diff(retreat.tau, axis=0)).max()
    assert retreat.summary()["max_step_change"] == pytest.approx(d, rel=0, abs=1e-12)


# ------------------------------------------------------------------------------ CLI
def _cli(*argv: str):
    return subprocess.run(
        [sys.executable, "-m", "cdpr_ws", "release", *argv],
        capture_output=True,
        text=True,
        timeout=600,
    )


def _pose_args(pose) -> list[str]:
    return ["--pose", *[str(float(v)) for v in pose], "--cable", "1"]


def test_infeasible_release_writes_no_rows_and_names_retreat(tmp_path):
    out = tmp_path / "r.csv"
    res = _cli(*_pose_args(OUTSIDE), "--out", str(out))
    assert res.returncode == 1
    assert "--retreat" in res.stderr and "--partial" in res.stderr
    assert "nothing written" in res.stderr
    assert not out.exists()


def test_slow_retreat_warns_about_the_transient_limit(tmp_path, retreat):
    assert retreat.time_to_release > 0.5  # this start needs a long retreat
    res = _cli(*_pose_args(OUTSIDE), "--retreat", "--dt", "0.01")
    assert res.returncode == 0, res.stderr
    assert "warning" in res.stderr and "0.5 s ISO/TS 15066" in res.stderr
    assert "half the collision threshold" in res.stdout
