"""The rescue-time map (cdpr_ws.rescue, issue 22 §7): its times against the planners'
sampled tensions, its invariants, its files, its plot and its command line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cdpr_ws import load_robot
from cdpr_ws.cli import main
from cdpr_ws.collision import admissible_force, tension_threshold
from cdpr_ws.errors import DataFileError, InputError, UnknownNameError
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.palette import RESCUE_BINS, rescue_class, rescue_labels
from cdpr_ws.plotting import plot_rescue_slices, rescue_slice
from cdpr_ws.release import make_profile, release_trajectory
from cdpr_ws.rescue import (
    RescueSettings,
    compute_rescue_workspace,
    in_place_times,
    rescue_times,
)
from cdpr_ws.retreat import plan_retreat
from cdpr_ws.workspace import Grid, compute_workspace, load_workspace

# CRAFT poses: inside RSFW_1 with cable 1 loaded (in place frees it), and outside RSFW_1
INSIDE = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])
OUTSIDE = np.array([1.0, 1.0, 0.5, 0.0, 0.0, 0.0])
OUTSIDE_2 = np.array([0.8, 1.2, 1.0, 0.0, 0.0, 0.0])
BOX = (0.4, 3.4, 0.4, 3.9, 0.2, 2.6)  # CRAFT's SFW and some of its outside


def _map_of(robot, poses):
    """The release map (n, m) [N] at poses, NaN outside the SFW (as a workspace keeps)."""
    feas = classify_poses(robot, poses, release_map=True)
    low = feas.min_tension.astype(float).copy()
    low[~feas.sfw] = np.nan
    return low, feas


def _first_at_or_under(t, tau_k, thr):
    """First sample time [s] with tau_k <= thr (None if never), by scanning the samples."""
    for ti, v in zip(t, tau_k, strict=True):
        if np.isfinite(v) and v <= thr:
            return float(ti)
    return None


@pytest.mark.parametrize("criterion", ["half_f_adm", "release"])
@pytest.mark.parametrize(
    ("pose", "cable"), [(INSIDE, 1), (INSIDE, 5), (INSIDE, 6), (OUTSIDE, 1), (OUTSIDE_2, 4)]
)
def test_in_place_time_is_when_the_sampled_release_frees_the_hand(craft, criterion, pose, cable):
    """The closed form against release_trajectory sampled at 0.5 ms: its tau_k crosses the
    threshold (computed here from the trajectory's own flag tension) within one sample
    after the map's time, never before it by more than rounding."""
    s = RescueSettings(criterion=criterion, retreat="none")
    low, _ = _map_of(craft, pose[None])
    t_map, tau0, thr = in_place_times(craft, pose[None], low, s)
    dt = 5e-4
    traj = release_trajectory(craft, pose, cable, s.profile, dt, partial=True, uniform=True)
    k = cable - 1
    tau_k = traj.tau[:, k]
    assert tau0[0, k] == pytest.approx(tau_k[0], abs=1e-9)
    if criterion == "half_f_adm":
        f_adm = admissible_force(cable_diameter=craft.cable.diameter)
        ref_thr = 0.5 * float(tension_threshold(tau_k[0], f_adm, craft.cable.es_calibrated))
    else:
        ref_thr = craft.t_min[k] + s.limits.release_tol
    assert thr[0, k] == pytest.approx(ref_thr, rel=1e-12)
    keep = traj.t <= s.profile.rise + s.profile.hold + 1e-12
    sampled = _first_at_or_under(traj.t[keep], tau_k[keep], ref_thr)
    got = float(t_map[0, k])
    if sampled is None:
        assert math.isinf(got)
    else:
        assert math.isfinite(got)
        assert sampled - dt - 1e-9 <= got <= sampled + 1e-9


def test_the_in_place_cases_above_cover_every_outcome(craft) -> None:
    """The pairs of the test above: freed in place after the bound comes down (cable 1
    inside RSFW_1, slack), by a partial release (cable 5 there, and cable 4 outside its
    RSFW: tau_k cannot reach 0 but does reach tau_adm / 2), at once (cable 1 inside:
    tau_1(0) already under tau_adm / 2), and never (cable 6 there, cable 1 outside)."""
    poses = np.stack([INSIDE, OUTSIDE, OUTSIDE_2])
    low, feas = _map_of(craft, poses)
    assert feas.rsfw[0, 0] and not feas.rsfw[1, 0] and not feas.rsfw[2, 3]
    half, _, _ = in_place_times(craft, poses, low, RescueSettings(retreat="none"))
    rise = RescueSettings().profile.rise
    assert half[0, 0] == 0.0 and math.isinf(half[0, 5]) and math.isinf(half[1, 0])
    assert 0.05 < half[0, 4] < rise and 0.05 < half[2, 3] < rise
    rel, _, _ = in_place_times(craft, poses, low, RescueSettings(criterion="release"))
    assert 0.9 * rise < rel[0, 0] <= rise and math.isinf(rel[1, 0]) and math.isinf(rel[2, 3])


def test_retreat_time_is_when_the_plan_frees_the_hand(craft) -> None:
    """Outside RSFW_1 the map takes the retreat: its time is the first sample of the
    planned tau_1 from which it stays at or under tau_adm / 2, with tau_adm computed here
    from the plan's flag tension; just before it, tau_1 is above."""
    s = RescueSettings(criterion="half_f_adm")
    pose = np.array([0.8, 1.2, 1.0, 0.0, 0.0, 0.0])
    low, _ = _map_of(craft, pose[None])
    res = rescue_times(craft, pose[None], low, s)
    assert res.method[0, 0] == 2 and np.isinf(res.in_place[0, 0])
    plan = plan_retreat(craft, pose, 1, s.limits, profile=s.profile)
    f_adm = admissible_force(cable_diameter=craft.cable.diameter)
    thr = 0.5 * float(tension_threshold(plan.tau[0, 0], f_adm, craft.cable.es_calibrated))
    t = float(res.time[0, 0])
    after = plan.t >= t - 1e-12
    assert np.all(plan.tau[after, 0] <= thr + 1e-9)
    before = np.nonzero(~after)[0]
    assert before.size and plan.tau[before[-1], 0] > thr
    # and the slack criterion: the plan's tau_1 at t_min,1 from its time on
    rel = rescue_times(craft, pose[None], low, RescueSettings(criterion="release"))
    t_rel = float(rel.time[0, 0])
    assert t_rel > t
    assert np.all(plan.tau[plan.t >= t_rel - 1e-12, 0] <= craft.t_min[0] + 1e-6)


def test_fastest_takes_the_relief_in_place_where_it_beats_the_profile(craft) -> None:
    """Inside RSFW_1 the retreat planner releases cable 1 in place with its relief ramp,
    faster than the paper's 0.2 s profile: the map holds the smaller time, and 'needed'
    keeps the profile's (never below the fastest)."""
    low, _ = _map_of(craft, INSIDE[None])
    fast = rescue_times(craft, INSIDE[None], low, RescueSettings("release", "fastest"))
    need = rescue_times(craft, INSIDE[None], low, RescueSettings("release", "needed"))
    assert fast.method[0, 0] == 2 and need.method[0, 0] == 1
    assert fast.time[0, 0] < need.time[0, 0] == fast.in_place[0, 0]
    assert np.all(fast.time <= need.time)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    pts=st.lists(
        st.tuples(st.floats(BOX[0], BOX[1]), st.floats(BOX[2], BOX[3]), st.floats(BOX[4], BOX[5])),
        min_size=1,
        max_size=6,
    ),
    criterion=st.sampled_from(["half_f_adm", "release"]),
)
def test_invariants_of_the_in_place_map(craft, pts, criterion) -> None:
    """Worst >= every cable; inf and method 0 outside the SFW; the time is the in-place
    one (retreat none); 0 exactly where tau_k(0) is already under the threshold; never
    above the profile's rise where finite."""
    s = RescueSettings(criterion=criterion, retreat="none")
    poses = np.hstack([np.array(pts), np.zeros((len(pts), 3))])
    low, feas = _map_of(craft, poses)
    r = rescue_times(craft, poses, low, s)
    assert np.all(r.worst[:, None] >= r.time)
    assert np.all(np.isinf(r.time[~feas.sfw])) and np.all(r.method[~feas.sfw] == 0)
    assert np.array_equal(r.time[feas.sfw], r.in_place[feas.sfw])
    fin = np.isfinite(r.time)
    assert np.all(r.time[fin] <= s.profile.rise + 1e-12)
    with np.errstate(invalid="ignore"):
        zero = feas.sfw[:, None] & (r.tau_0 <= r.threshold)
    assert np.array_equal(r.time == 0.0, zero)
    assert np.array_equal(r.method == 1, fin)


def test_the_trapezoid_s_times_are_its_time_at_per_pair(craft) -> None:
    """The trapezoid's in-place times (computed in one array operation) are, bit for
    bit, ``time_at`` of each pair's bound fraction (0 where tau_k(0) is already under
    the threshold); a smooth profile's (per pair, by bisection) are its own time_at."""
    grid = Grid.from_box(list(BOX), 0.5)
    poses = grid.poses()
    low, _ = _map_of(craft, poses)
    lo, hi = np.asarray(craft.t_min, float), np.asarray(craft.t_max, float)
    for profile in (
        make_profile("trapezoid", 0.2, 0.2, 0.2),
        make_profile("smooth", 0.3, 0.1, 0.3),
    ):
        s = RescueSettings(retreat="none", profile=profile)
        out, tau0, thr = in_place_times(craft, poses, low, s)
        pairs = np.argwhere(np.isfinite(out))
        assert 0 < len(pairs) < out.size
        for i, k in pairs:
            frac = min(max((hi[k] - thr[i, k]) / (hi[k] - lo[k]), 0.0), 1.0)
            want = 0.0 if tau0[i, k] <= thr[i, k] else profile.time_at(frac)
            assert out[i, k] == want
        assert (out[np.isfinite(out)] > 0).any()


def test_fastest_never_exceeds_in_place_and_is_inf_outside_the_sfw(craft) -> None:
    """On a small grid with the retreat planner: the time is at most the in-place time
    and at most the retreat time, inf outside the SFW, worst >= every cable."""
    grid = Grid.from_box([0.5, 3.5, 2.0, 2.0, 0.0, 2.5], 0.5)
    res = compute_rescue_workspace(craft, grid)
    sfw = res.mask("sfw")
    rt = res.rescue_time
    assert np.all(np.isinf(rt[:, ~sfw]))
    assert np.all(res.rescue_method[:, ~sfw] == 0)
    assert np.all(res.rescue_worst() >= rt)
    inner = compute_rescue_workspace(craft, grid, settings=RescueSettings(retreat="none"))
    assert np.all(rt <= inner.rescue_time)
    assert np.array_equal(res.mask("rescue_time"), sfw & np.isfinite(rt).all(axis=0))
    assert res.rescue["retreat_plans"] > 0
    assert res.rescue_volume(0.5) <= res.rescue_volume(1.0) <= res.volume("rescue_time")
    assert res.rescue_volume(math.inf) == pytest.approx(res.volume("rescue_time"))


def test_saved_and_loaded_with_the_workspace(craft, tmp_path) -> None:
    grid = Grid.default(craft, 0.5)
    res = compute_rescue_workspace(
        craft, grid, ["all", "rescue_time"], settings=RescueSettings(retreat="none")
    )
    assert res.kinds[-1] == "rescue_time" and res.min_tension is not None
    res.save(tmp_path / "ws", meshes=False)
    back = load_workspace(tmp_path / "ws")
    assert back.kinds == res.kinds
    assert np.array_equal(back.rescue_time, res.rescue_time)
    assert np.array_equal(back.rescue_method, res.rescue_method)
    assert back.rescue["criterion"] == "half_f_adm" and back.rescue["retreat"] == "none"
    summary = json.loads((tmp_path / "ws" / "summary.json").read_text())
    worst = summary["rescue_summary"]["worst"]
    assert worst["n"] == res.count("sfw")
    assert worst["never"] == res.count("sfw") - res.count("rescue_time")
    # the kind without its entry is a damaged file
    with np.load(tmp_path / "ws" / "workspace.npz") as z:
        data = {k: z[k] for k in z.files if k != "rescue_time"}
    np.savez(tmp_path / "ws" / "workspace.npz", **data)
    with pytest.raises(DataFileError, match="rescue_time"):
        load_workspace(tmp_path / "ws")


def test_bad_input_is_refused_with_a_message(craft) -> None:
    robocrane = load_robot("robocrane")
    grid = Grid.default(craft, 0.5)
    with pytest.raises(InputError, match="compute_rescue_workspace"):
        compute_workspace(craft, grid, ["sfw", "rescue_time"])
    with pytest.raises(UnknownNameError, match="rescue criterion"):
        RescueSettings(criterion="fast")
    with pytest.raises(UnknownNameError, match="retreat mode"):
        RescueSettings(retreat="always")
    with pytest.raises(InputError, match="f_adm"):
        RescueSettings(f_adm=-1.0)
    with pytest.raises(InputError, match="m = 8"):
        compute_rescue_workspace(robocrane, Grid.default(robocrane, 2.0))
    with pytest.raises(InputError, match="within"):
        compute_rescue_workspace(
            craft, grid, settings=RescueSettings(retreat="none")
        ).rescue_volume(-1)
    with pytest.raises(InputError, match="no rescue-time map"):
        compute_workspace(craft, grid, ["sfw"]).rescue_worst()


def test_the_plot_draws_the_map_s_numbers(craft) -> None:
    grid = Grid.default(craft, 0.25)
    res = compute_rescue_workspace(craft, grid, settings=RescueSettings(retreat="none"))
    sl = rescue_slice(res, 1.0)
    iz = int(np.argmin(np.abs(grid.axes()[2] - 1.0)))
    sfw = res.mask("sfw")[:, :, iz]
    assert sl["n"] == int(sfw.sum())
    assert np.all(sl["classes"][~sfw] == -1)
    worst = res.rescue_time[:, :, :, iz].max(axis=0)
    assert np.array_equal(sl["classes"][sfw], rescue_class(worst[sfw]))
    one = rescue_slice(res, 1.0, cable=3)
    assert np.array_equal(one["times"][sfw], res.rescue_time[2, :, :, iz][sfw])
    fig = plot_rescue_slices(res, zs=[0.5, 1.0])
    axes = [ax for ax in fig.axes if ax.get_xlabel()]
    assert [ax.get_xlabel() for ax in axes] == ["x [m]", "x [m]"]
    assert "n = " in axes[1].get_title() and f"{sl['n']}" in axes[1].get_title()
    bar = fig.axes[-1]
    assert [t.get_text() for t in bar.get_yticklabels()] == rescue_labels()
    assert "[s]" in bar.get_ylabel()


def test_rescue_classes_follow_the_bins() -> None:
    t = np.array([0.0, 0.049, 0.05, 0.5, 4.99, 5.0, 100.0, np.inf, np.nan])
    cls = rescue_class(t)
    assert cls.tolist() == [0, 0, 1, 4, 6, 7, 7, len(RESCUE_BINS) + 1, -1]
    assert len(rescue_labels()) == len(RESCUE_BINS) + 2


def test_cli_kinds_rescue_time(capsys) -> None:
    args = ["workspace", "--step", "0.5", "--kinds", "sfw", "rescue_time"]
    assert main([*args, "--rescue-retreat", "none", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["counts"]["rescue_time"] <= out["counts"]["sfw"]
    rs = out["rescue_summary"]
    assert rs["n"] == out["counts"]["sfw"] and rs["settings"]["retreat"] == "none"
    assert set(rs["cables"]) == {str(k) for k in range(1, 9)}
    assert main([*args, "--rescue-retreat", "none", "--rescue-criterion", "release"]) == 0
    text = capsys.readouterr().out
    assert "rescue time [s] (release, retreat none)" in text
    for bad, needle in (
        (["--orientation-box", "0", "0.1", "0", "0.1", "0", "0.1"], "--orientation-box"),
        (["--wrench", "0", "0", "-10", "0", "0", "0"], "gravity alone"),
        (["--adaptive", "2"], "--adaptive"),
    ):
        assert main([*args, *bad]) == 2
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main(["workspace", "--robot", "robocrane", "--step", "2", "--kinds", "rescue_time"]) == 2
    assert "8 cables" in capsys.readouterr().err
