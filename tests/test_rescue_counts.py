"""The rescue figure (issue 22 §1): each count against its definition on constructed
runs, the per-run figures on constructed records, and one CLI run."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from cdpr_ws.cli import main
from cdpr_ws.control import ControllerConfig
from cdpr_ws.errors import InputError
from cdpr_ws.experiments import (
    FREED_FORCE,
    RELEASE_POSE,
    RESCUE_KEYS,
    Bench,
    RunOutcome,
    _rescue_metrics,
    _stays_from,
    reaction_over_t_max,
    released_another,
    rescue_counts,
)


def _run(cable=1, **kw):
    o = {
        "cable": cable,
        "detected": True,
        "time_to_below_f_adm": None,
        "time_to_free": None,
        "released_cables": [],
        "left_sfw": False,
        "over_t_max_by_reaction": False,
    }
    o.update(kw)
    return o


def test_force_below_f_adm_within_0_5s_counts_the_runs_at_or_under_0_5s():
    runs = [
        _run(time_to_below_f_adm=0.0),  # below f_adm at the flag already
        _run(time_to_below_f_adm=0.5),  # inclusive
        _run(time_to_below_f_adm=0.5001),
        _run(time_to_below_f_adm=None),  # never below by the end of the run
        _run(time_to_below_f_adm=float("nan")),
        _run(time_to_below_f_adm=0.1, detected=False),  # (not flagged: NaN in a real run)
    ]
    c = rescue_counts(runs)
    assert c["n"] == 6 and c["force_below_f_adm_0_5s"] == 3 and c["not_flagged"] == 1


def test_freed_within_3s_counts_the_runs_at_or_under_3s():
    runs = [_run(time_to_free=v) for v in (0.2, 3.0, 3.001, None, math.inf)]
    assert rescue_counts(runs)["freed_3s"] == 2


def test_wrong_cable_is_any_release_of_another_cable():
    runs = [
        _run(cable=2, released_cables=[]),  # no release is not another cable
        _run(cable=2, released_cables=[2]),
        _run(cable=2, released_cables=[5]),
        _run(cable=2, released_cables=[2, 6]),  # a second release of another cable
        _run(cable=3, released_cables=[3, 3]),
    ]
    assert [released_another(o) for o in runs] == [False, False, True, True, False]
    assert rescue_counts(runs)["wrong_cable"] == 2


def test_left_sfw_and_over_t_max_count_true_only_and_say_what_was_not_checked():
    runs = [
        _run(left_sfw=True, over_t_max_by_reaction=True),
        _run(left_sfw=False, over_t_max_by_reaction=None),
        _run(left_sfw=None, over_t_max_by_reaction=True),
        _run(cable=0, left_sfw=True, over_t_max_by_reaction=True),  # no contact: left out
    ]
    c = rescue_counts(runs)
    assert (c["n"], c["left_sfw"], c["over_t_max_by_reaction"]) == (3, 1, 2)
    assert c["unchecked"] == {"left_sfw": 1, "over_t_max_by_reaction": 1}
    assert c["excluded"] == {"no contact": 1}
    assert tuple(k for k in c if k in RESCUE_KEYS) == RESCUE_KEYS


def test_stays_from_is_the_start_of_the_last_stretch_that_lasts_to_the_end():
    t = np.arange(10) * 0.1
    ok = np.array([1, 1, 0, 0, 1, 0, 1, 1, 1, 1], dtype=bool)
    assert _stays_from(ok, t, 0.0) == pytest.approx(0.6)
    assert _stays_from(ok, t, 0.7) == pytest.approx(0.0)  # true from t0 on
    assert math.isnan(_stays_from(~ok, t, 0.0))  # false at the end: never
    assert math.isnan(_stays_from(ok, t, 5.0))  # nothing after t0
    # held for less than `hold` before the run ends: not shown to stay so
    assert math.isnan(_stays_from(ok, t, 0.0, hold=t[-1] - 0.6 + 0.05))
    assert _stays_from(ok, t, 0.0, hold=t[-1] - 0.6 - 0.05) == pytest.approx(0.6)


def test_a_crushing_run_does_not_end_before_its_hand_counts_as_free():
    """The level under which a crushing run may end is at most the freed force, for any
    f_adm: with f_adm = 40 N, 5 % would be 2 N, and a hand at 1.5 N would end the run
    without ever counting as free."""
    from cdpr_ws.experiments import RELIEF_FRACTION, relief_level

    assert relief_level(40.0) == FREED_FORCE
    assert relief_level(10.0) == pytest.approx(RELIEF_FRACTION * 10.0)
    assert relief_level(10.0) < FREED_FORCE


def test_a_crushing_run_ended_by_its_quiet_hand_counts_the_hand_free():
    """The run ends once the hand has been quiet for RELIEF_TIME; the rows it recorded
    then show the hand free for RELIEF_TIME, so its time to free is where the force fell
    (one quiet row fewer spans RELIEF_TIME - dt, and the hand would never count as free:
    every freed hand of a braked run was lost so)."""
    from cdpr_ws.experiments import RELIEF_TIME, _ForceDecayed

    dt = 1e-3
    until = _ForceDecayed(FREED_FORCE, RELIEF_TIME, 3.0, dt)
    status = SimpleNamespace(t_col=0.1, mode="stop")
    t, f = [], []
    for i in range(5000):
        ti = i * dt
        fi = 30.0 if ti < 0.4 else 0.0  # the hand falls free at 0.4 s
        t.append(ti)
        f.append(fi)
        if until(ti, status, np.array([fi])):
            break
    t, f = np.array(t), np.array(f)
    assert t[-1] < 1.0  # ended by the quiet hand, not by the trap time
    assert _stays_from(f < FREED_FORCE, t, 0.1, RELIEF_TIME) == pytest.approx(0.3)


def test_reaction_over_t_max_needs_both_over_t_max_and_over_the_run_without_reaction():
    t = np.arange(5) * 1e-3
    t_max = np.array([80.0, 80.0])
    tau = np.array([[99, 10], [50, 10], [81, 70], [82, 79], [60, 20]], float)  # flag at row 1
    res = SimpleNamespace(t=t, tau=tau)
    higher = SimpleNamespace(t=t, tau=np.array([[0, 0], [0, 0], [85, 0], [0, 0], [0, 0]], float))
    lower = SimpleNamespace(t=t, tau=np.array([[0, 0], [0, 0], [70, 90], [0, 0], [0, 0]], float))
    # cable 1 reaches 82 N > t_max, but 85 N without reaction: not the reaction's doing
    # (-3 N); cable 2's 79 N is under t_max (-1 N): the largest is -1 N
    assert reaction_over_t_max(res, t_max, t[1], higher) == pytest.approx(-1.0)
    # without reaction cable 1 reaches 70 N only: 82 - 80 = 2 N over by the reaction
    # (cable 2 is above its run without reaction by nothing: 79 < 90)
    assert reaction_over_t_max(res, t_max, t[1], lower) == pytest.approx(2.0)
    # the 99 N row is before the flag: the two runs are the same there
    assert reaction_over_t_max(res, t_max, t[4], lower) == pytest.approx(-20.0)
    with pytest.raises(InputError, match="needs the run without reaction"):
        reaction_over_t_max(res, t_max, t[1], None)
    assert reaction_over_t_max(res, t_max, t[4], None) == pytest.approx(-20.0)


def test_rescue_metrics_time_the_force_the_release_and_the_sfw_from_the_flag(craft):
    """A touched cable 2: the hand force above f_adm up to 0.3 s after the flag, then
    5 N, then the cable slack from 1.0 s (the hand still at 5 N: free by the slack), and
    one sampled pose far outside the frame (outside the SFW)."""
    bench = Bench(craft)
    dt = 0.01
    t = np.arange(0.0, 2.0, dt)
    n = t.size
    f = np.zeros((n, craft.m))
    flag = 0.5
    f[(t >= 0.4) & (t < flag + 0.3), 1] = 30.0
    f[t >= flag + 0.3 - 1e-9, 1] = 5.0
    tau = np.full((n, craft.m), 30.0)
    tau[t >= flag + 1.0 - 1e-9, 1] = 0.5
    pose = np.tile(np.array(RELEASE_POSE), (n, 1))
    res = SimpleNamespace(t=t, hand_force=f, tau=tau, pose=pose, contacts=())
    ctrl = SimpleNamespace(config=ControllerConfig())
    out = RunOutcome(experiment="crushing", seed=0, cable=2, detected=True, t_detect=flag)
    _rescue_metrics(bench, out, res, ctrl)
    assert out.time_to_below_f_adm == pytest.approx(0.3)
    assert out.time_to_free == pytest.approx(1.0)
    assert out.left_sfw is False and out.sfw_margin_after_flag > 0
    # the force under FREED_FORCE at the end frees the hand whatever the tension
    f[t >= 1.2, 1] = 0.5 * FREED_FORCE
    tau[:, 1] = 30.0
    _rescue_metrics(bench, out, res, ctrl)
    assert out.time_to_free == pytest.approx(0.7)
    pose[int(np.searchsorted(t, 1.0))] = [20.0, 20.0, 0.5, 0.0, 0.0, 0.0]  # a sampled row
    _rescue_metrics(bench, out, res, ctrl)
    assert out.left_sfw is True and out.sfw_margin_after_flag < 0
    # the same pose before the flag is not the rescue's
    pose[:] = RELEASE_POSE
    pose[10] = [20.0, 20.0, 0.5, 0.0, 0.0, 0.0]
    _rescue_metrics(bench, out, res, ctrl)
    assert out.left_sfw is False


def test_simulate_crushing_json_reports_the_rescue_counts_of_its_runs(capsys):
    """One CLI run: ``rescue`` is the counts of its own outcomes, by their definition."""
    argv = ["simulate", "crushing", "--seed", "2", "--runs", "2", "--json"]
    assert main([*argv, "--mismatch", "realistic"]) == 0
    s = json.loads(capsys.readouterr().out)
    r, runs = s["rescue"], s["outcomes"]
    assert tuple(k for k in r if k in RESCUE_KEYS) == RESCUE_KEYS
    assert r["n"] == 2 == len(runs)
    assert r["force_below_f_adm_0_5s"] == sum(
        o["time_to_below_f_adm"] is not None and o["time_to_below_f_adm"] <= 0.5 for o in runs
    )
    assert r["freed_3s"] == sum(
        o["time_to_free"] is not None and o["time_to_free"] <= 3.0 for o in runs
    )
    assert r["wrong_cable"] == sum(o["wrong_release"] for o in runs)
    assert r["left_sfw"] == sum(o["left_sfw"] for o in runs)
    assert r["over_t_max_by_reaction"] == sum(o["over_t_max_by_reaction"] for o in runs)
    for o in runs:
        assert o["over_t_max_by_reaction"] == (o["reaction_excess"] > 1e-9)
        assert isinstance(o["left_sfw"], bool)
        # freed: the hand force at the end under 1 N, or the cable slack
        if o["time_to_free"] is not None:
            assert o["final_hand_force"] < FREED_FORCE or o["released_cables"]


def test_a_held_pinch_on_a_cable_the_distribution_leaves_slack_has_a_finite_depth(craft):
    """The pose of the rescue campaign's pinch 51 (seed 5051, a held hand on cable 4):
    the tension distribution gives cable 4 a round-off -2e-16 N. The depth of the hand's
    ramp is then the deflection of a slack cable under 2 f_adm, not an InputError that
    stops the whole campaign."""
    from cdpr_ws.collision import deflection_exact
    from cdpr_ws.experiments import Bench, BenchConfig, _depth_for_force
    from cdpr_ws.trajectory import Hold

    pose = (3.3168554351978727, 1.6308541640368512, 0.4406668417868779, 0.0, 0.0, 0.0)
    bench = Bench(craft, BenchConfig())
    ctrl = bench.controller(Hold(pose), "monitor", ("slack",), cache=False)
    tau = ctrl.solver.solve(np.array(pose), ctrl.t_min, ctrl.t_max).tau
    assert abs(tau[3]) < 1e-9  # the case: cable 4 at its lower bound 0 N
    depth = _depth_for_force(bench, ctrl, 4, 0.97, 2.0 * bench.f_adm)
    length = float(np.linalg.norm(np.array(pose[:3]) + craft.b[3] - craft.a[3]))
    es = bench.plant(ctrl.winch).winch.es
    es *= length / (length + float(bench.plant(ctrl.winch).winch.drum_to_exit[3]))
    expected = float(deflection_exact(0.0, 2.0 * bench.f_adm / es, 0.97)) * length
    assert depth == pytest.approx(expected, rel=1e-9)
    assert 0.0 < depth < 0.2


def test_the_run_without_reaction_is_as_long_whatever_the_reactions_did(craft):
    """A held pinch (the rescue campaign's draw, seed 16, cable 1): the release run ends
    once the hand is free, the stop run holds it to the end of its plan. The run without
    reaction, which decides whether the pinch is dangerous, lasts the longest planned run
    either way, so the same pinch is judged alike under {release} and {stop, release}
    (it lasted the longest actual run before: 5.1 s and 7.3 s here)."""
    from cdpr_ws.control import Controller
    from cdpr_ws.experiments import ISOLATION_WINDOW, BenchConfig, pinch_plan, pinch_run
    from cdpr_ws.trajectory import Hold

    bench = Bench(craft, BenchConfig())
    iso = Controller(craft, Hold(RELEASE_POSE), ControllerConfig(reaction="release"))
    plan = pinch_plan(craft, 16, cable=1, inside=True, kind="held")
    alone = pinch_run({"release": bench}, iso, 16, plan)
    both = pinch_run({"stop": bench, "release": bench}, iso, 16, plan)
    ends = {name: r["end"] for name, r in both["reactions"].items()}
    assert ends["release"] < ends["stop"] - 1.0  # the case: the release frees the hand early
    assert alone["cf_duration"] == pytest.approx(both["cf_duration"], abs=1e-9)
    assert both["cf_duration"] >= ends["stop"] + ISOLATION_WINDOW - 1e-9
    assert alone["dangerous"] == both["dangerous"]
    assert alone["cf_max_hand_force"] == pytest.approx(both["cf_max_hand_force"], abs=1e-9)
