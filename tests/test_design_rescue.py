"""The rescue-time design metric (issue 22 §7): ``rescue_volume``, the volume of a
design's SFW points where a hand caught on any cable is freed within ``rescue_within``,
against the rescue-time map computed on the design's standalone robot file."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cdpr_ws import load_robot
from cdpr_ws.cli import main
from cdpr_ws.collision import admissible_force, tension_threshold
from cdpr_ws.design import (
    DesignFileError,
    RescueMetric,
    evaluate_design,
    evaluate_robot,
    load_spec,
    objective_names,
    objective_value,
)
from cdpr_ws.design_optimize import optimize
from cdpr_ws.executor import LocalExecutor
from cdpr_ws.rescue import RescueSettings, compute_rescue_workspace
from cdpr_ws.tension import clamp_to_bounds, solve_tensions
from cdpr_ws.workspace import volume_bounds

from .design_helpers import write_spec

T_MIN = """
[[parameters]]
name = "t_min"
target = "t_min"
mode = "set"
lower = 0.0
upper = 50.0
"""

HEAVY = {"z_top": 2.3, "along_x": 0.5, "mass": 14.0, "t_min": 0.0}
"""A design with no pose where every cable is already under f_adm / 2 at the flag."""
LIGHT = {"z_top": 2.3, "along_x": 0.5, "mass": 4.0, "t_min": 0.0}
"""A design where most poses are."""
STUCK = {"z_top": 2.3, "along_x": 0.5, "mass": 9.0, "t_min": 45.0}
"""t_min = 45 N: the SFW is not empty and some cables can be freed in place at some
poses, but at no pose can every cable be."""


def _spec(folder, metrics: str = 'kinds = ["sfw", "rescue_time"]', step: float = 0.3):
    path = write_spec(folder, extra=T_MIN, step=step)
    path.write_text(path.read_text().replace("[metrics]\n", f"[metrics]\n{metrics}\n"))
    return path


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return load_spec(_spec(tmp_path_factory.mktemp("rescue_spec")))


@pytest.fixture(scope="module")
def heavy_map(spec, tmp_path_factory):
    """The rescue-time map (in place) of HEAVY's standalone robot file on the spec's
    grid: the reference the metric is checked against."""
    path = tmp_path_factory.mktemp("robot") / "heavy.toml"
    path.write_text(spec.robot(HEAVY).to_toml())
    robot = load_robot(str(path))
    return compute_rescue_workspace(robot, spec.grid, settings=RescueSettings(retreat="none"))


def _at(spec, within: float, retreat: str = "none"):
    return replace(spec, rescue=RescueMetric(within, retreat))


@pytest.mark.parametrize("within", [0.0, 0.12, 0.15, 0.18, 0.5, 3.0])
def test_the_metric_is_the_count_of_the_rescue_map(spec, heavy_map, within) -> None:
    """rescue_volume = step^3 x the SFW points whose worst rescue time (the map of the
    robot file, its own model and its own classification) is <= T, and its error bar
    the half-width of that mask's volume bracket."""
    row = evaluate_design(_at(spec, within), HEAVY)
    assert row["status"] == "ok", row["error"]
    worst = heavy_map.rescue_worst().astype(float)
    mask = np.isfinite(worst) & (worst <= within)
    step = spec.grid.step
    assert row["rescue_volume"] == pytest.approx(np.count_nonzero(mask) * step**3, rel=1e-12)
    lo, hi = volume_bounds(mask, step)
    v = row["rescue_volume"]
    assert row["rescue_volume_err"] == pytest.approx(max(v - lo, hi - v), rel=1e-12)
    assert row["rescue_volume"] <= row["sfw"]


def test_the_map_checked_above_is_not_trivial(spec, heavy_map) -> None:
    """Between 0 and the SFW, and growing over the times checked: a metric equal to 0
    or to the SFW would pass the comparison above without meaning anything."""
    values = [evaluate_design(_at(spec, t), HEAVY)["rescue_volume"] for t in (0.0, 0.15, 0.5)]
    sfw = heavy_map.volume("sfw")
    assert values[0] == 0.0 < values[1] < values[2] < sfw
    assert heavy_map.rescue_volume(0.5) == pytest.approx(values[2])


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.floats(0.0, 0.6, allow_nan=False),
    st.floats(0.0, 0.6, allow_nan=False),
    st.sampled_from([HEAVY, LIGHT]),
)
def test_the_metric_grows_with_the_time_allowed(spec, a, b, design) -> None:
    low, high = sorted((a, b))
    rows = [evaluate_design(_at(spec, t), design) for t in (low, high)]
    assert rows[0]["rescue_volume"] <= rows[1]["rescue_volume"] <= rows[1]["sfw"]


def test_at_t_0_only_the_poses_with_nothing_to_release_count(spec) -> None:
    """T = 0: the heavy design gives 0 (no pose has every cable under the threshold at
    the flag); the light one gives the volume of the poses where every cable's flag
    tension (minimum-norm, clamped) is already under half the detection threshold,
    counted here from the tension solver and the threshold formula."""
    assert evaluate_design(_at(spec, 0.0), HEAVY)["rescue_volume"] == 0.0
    assert evaluate_design(_at(spec, 0.2), HEAVY)["rescue_volume"] > 0.0
    row = evaluate_design(_at(spec, 0.0), LIGHT)
    robot = spec.robot(LIGHT)
    res = compute_rescue_workspace(robot, spec.grid, settings=RescueSettings(retreat="none"))
    sfw = res.mask("sfw").reshape(-1)
    poses = spec.grid.poses()[sfw]
    lo, hi = np.asarray(robot.t_min, float), np.asarray(robot.t_max, float)
    sol = solve_tensions(robot, poses, None, lo, hi, method="polygon")
    assert sol.found.all()
    tau = clamp_to_bounds(sol.tau, lo, hi)
    f_adm = admissible_force(cable_diameter=robot.cable.diameter)
    thr = 0.5 * tension_threshold(tau, f_adm, float(robot.cable.es_calibrated))
    free = (tau <= thr).all(axis=1)
    assert free.sum() > 0
    assert row["rescue_volume"] == pytest.approx(free.sum() * spec.grid.step**3)


def test_a_design_that_cannot_free_every_cable_anywhere_scores_0(spec) -> None:
    """The metric asks for every cable: STUCK frees single cables (checked on its
    rescue times) but never all at one pose, so it scores 0 for any T."""
    robot = spec.robot(STUCK)
    res = compute_rescue_workspace(robot, spec.grid, settings=RescueSettings(retreat="none"))
    times = res.rescue_time[:, res.mask("sfw")].astype(float)
    assert np.isfinite(times).any() and not np.isfinite(times).all(axis=0).any()
    for within in (0.5, 1e6):
        row = evaluate_design(_at(spec, within), STUCK)
        assert row["status"] == "ok" and row["sfw"] > 0
        assert row["rescue_volume"] == 0.0 and row["rescue_volume_err"] >= 0.0


def test_only_computed_when_the_spec_asks(tmp_path, monkeypatch) -> None:
    """A spec without rescue_time has no rescue column or objective and never computes
    rescue times (a design sweep's cost is unchanged)."""
    from cdpr_ws import design

    plain = load_spec(_spec(tmp_path, metrics='kinds = "all"'))
    assert plain.rescue is None
    assert not [c for c in plain.columns() if c.startswith("rescue")]
    assert "rescue_volume" not in objective_names(plain)

    def boom(*args, **kwargs):
        raise AssertionError("rescue times computed for a spec that did not ask")

    monkeypatch.setattr(design, "rescue_times", boom)
    assert evaluate_design(plain, HEAVY)["status"] == "ok"
    (tmp_path / "b").mkdir()
    asked = load_spec(_spec(tmp_path / "b"))
    assert "rescue_volume" in objective_names(asked)
    assert {"rescue_volume", "rescue_volume_err"} <= set(asked.columns())
    assert "rescue_time" not in asked.kinds  # not a workspace volume column
    row = evaluate_design(asked, HEAVY)
    assert row["status"] == "error" and "rescue times computed" in row["error"]


def test_the_spec_s_defaults_and_fields(tmp_path) -> None:
    spec = load_spec(_spec(tmp_path))
    assert spec.rescue == RescueMetric(0.5, "none")  # the ISO/TS 15066 transient, in place
    (tmp_path / "b").mkdir()
    metrics = 'kinds = ["sfw", "rescue_time"]\nrescue_within = 1\nrescue_retreat = "needed"'
    other = load_spec(_spec(tmp_path / "b", metrics=metrics))
    assert other.rescue == RescueMetric(1.0, "needed")
    assert other.rescue.settings().retreat == "needed"


@pytest.mark.parametrize(
    ("metrics", "field", "said"),
    [
        ("rescue_within = -0.1", "metrics.rescue_within", "(got -0.1)"),
        ("rescue_within = nan", "metrics.rescue_within", "(got nan)"),
        ('rescue_within = "0.5"', "metrics.rescue_within", "(got '0.5')"),
        ("rescue_within = true", "metrics.rescue_within", "(got True)"),
        ('rescue_retreat = "always"', "metrics.rescue_retreat", "(got 'always')"),
    ],
)
def test_a_bad_rescue_field_names_file_field_and_value(tmp_path, metrics, field, said) -> None:
    path = _spec(tmp_path, metrics=f'kinds = ["sfw", "rescue_time"]\n{metrics}')
    with pytest.raises(DesignFileError) as err:
        load_spec(path)
    text = str(err.value)
    assert str(path) in text and f"field '{field}'" in text and said in text


@pytest.mark.parametrize(
    ("metrics", "grid", "said"),
    [
        ("rescue_within = 0.5", "", "needs 'rescue_time' in metrics.kinds"),
        ('kinds = ["sfw", "rescue_time"]', "adaptive = 2", "uniform grid"),
        ('kinds = ["sfw", "rescue_time"]', "orientation_box = [0, 0, 0, 0, 0, 0.1]", "one"),
        ('kinds = ["sfw", "rescue_time"]', "loads = { payload = [0.0, 2.0] }", "gravity"),
    ],
)
def test_what_the_rescue_metric_cannot_take_is_refused(tmp_path, metrics, grid, said) -> None:
    path = _spec(tmp_path, metrics=metrics)
    path.write_text(path.read_text().replace("[grid]\n", f"[grid]\n{grid}\n"))
    with pytest.raises(DesignFileError, match=said) as err:
        load_spec(path)
    assert str(path) in str(err.value) and "field 'metrics." in str(err.value)


def test_the_cli_refuses_a_bad_rescue_within_in_one_line(tmp_path, capsys) -> None:
    path = _spec(tmp_path, metrics='kinds = ["sfw", "rescue_time"]\nrescue_within = -1')
    code = main(["design", "sweep", str(path), "-n", "2", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "metrics.rescue_within" in err[0] and "(got -1)" in err[0]


def test_optuna_optimises_the_rescue_volume(spec, tmp_path) -> None:
    """A 3-trial study: each trial's objective is its row's rescue_volume, the best is
    the largest, and its best.toml re-evaluated gives it exactly."""
    res = optimize(spec, "rescue_volume", 3, tmp_path / "o", executor=LocalExecutor(1), seed=1)
    assert len(res.history) == 3
    values = [h["rescue_volume"] for h in res.history]
    assert all(np.isfinite(values)) and res.best_value == max(values)
    again = evaluate_robot(spec, load_robot(tmp_path / "o" / "best.toml"))
    assert objective_value(spec, "rescue_volume", again) == res.best_value


def test_the_retreat_can_be_opted_into(spec, tmp_path) -> None:
    """rescue_retreat = "needed": the retreat planner where the in-place release does not
    free the hand (a 3 x 3 grid, to keep the plans few): the metric is the count of the
    map computed the same way, and at least the in-place one."""
    box = [1.5, 2.1, 1.8, 2.4, 1.0, 1.0]
    small = replace(spec, grid=type(spec.grid).from_box(box, 0.3))
    robot = spec.robot(HEAVY)
    ref = compute_rescue_workspace(robot, small.grid, settings=RescueSettings(retreat="needed"))
    assert ref.rescue["retreat_plans"] > 0
    worst = ref.rescue_worst().astype(float)
    for within in (0.5, 3.0):
        row = evaluate_robot(_at(small, within, "needed"), robot)
        count = np.count_nonzero(np.isfinite(worst) & (worst <= within))
        assert row["rescue_volume"] == pytest.approx(count * 0.3**3)
        in_place = evaluate_robot(_at(small, within), robot)["rescue_volume"]
        assert row["rescue_volume"] >= in_place
    assert row["rescue_volume"] > in_place  # within 3 s the retreat frees a pose more


def test_the_cli_optimises_it_and_the_report_draws_it(spec, tmp_path) -> None:
    """design optimize --objective rescue_volume: history.csv's objective column is each
    design's rescue_volume, and the report's volumes (volumes.png) hold it for the base
    robot and the best design."""
    import json

    from cdpr_ws.design import read_results

    out = tmp_path / "o"
    args = ["design", "optimize", spec.source, "--objective", "rescue_volume"]
    assert main([*args, "--budget", "3", "--out", str(out), "--workers", "1"]) == 0
    history = read_results(out / "history.csv")
    assert len(history) == 3
    report = json.loads((out / "report.json").read_text())
    best = max(history, key=lambda h: h["rescue_volume"])
    assert report["volumes"]["best"]["rescue_volume"] == best["rescue_volume"]
    base = evaluate_robot(spec, spec.base)["rescue_volume"]
    assert report["volumes"]["base"]["rescue_volume"] == pytest.approx(base)
