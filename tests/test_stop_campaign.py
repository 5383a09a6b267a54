"""The stop campaign's measuring pieces (cdpr_ws.experiments: stop_contact_run,
first_flag, DetectorShadows, the (b) figures) and simulate's record_every."""

from __future__ import annotations

import json
import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from cdpr_ws.cli import build_parser
from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.detection import CollisionDetector
from cdpr_ws.drive import home_pose
from cdpr_ws.errors import InputError
from cdpr_ws.experiments import (
    DEFAULT_DETECTOR,
    Bench,
    BenchConfig,
    DetectorShadows,
    _hand_on_stop,
    detector_of,
    first_flag,
    stop_contact_run,
)
from cdpr_ws.sim import Contact, HalfSine, simulate
from cdpr_ws.trajectory import Hold

from .study_loader import load_study


def test_the_default_detector_is_the_controllers_the_benchs_and_the_clis():
    """One default (issue 21 §2): ControllerConfig's, the experiments' and the CLI's,
    the campaign's choice (docs/detection.md#default: tolerant)."""
    assert DEFAULT_DETECTOR == "tolerant"
    assert ControllerConfig().detector == DEFAULT_DETECTOR
    assert BenchConfig().detector == DEFAULT_DETECTOR != "paper"
    args = build_parser().parse_args(["simulate", "nominal"])
    assert args.detector == DEFAULT_DETECTOR
    args = build_parser().parse_args(["simulate", "nominal", "--detector", "paper"])
    assert args.detector == "paper"


def test_record_every_keeps_every_nth_row_and_the_largest_hand_force(craft):
    """The same seeded run recorded every period and every 7th: the kept rows are the
    full run's rows 0, 7, 14, ..., the hand force of a kept row is the largest of its 7
    periods, and the stop/detection times are the same."""
    pose = home_pose(craft)
    ctrl = Controller(craft, Hold(pose), ControllerConfig(detector="fast"))
    contact = [Contact(1, 0.5, HalfSine(30.0, 0.1, t0=0.05))]
    full = simulate(craft, ctrl, 0.2, contacts=contact, seed=3)
    every = simulate(craft, ctrl, 0.2, contacts=contact, seed=3, record_every=7)
    n = full.t.size
    assert every.t.size == -(-n // 7)
    np.testing.assert_array_equal(every.t, full.t[::7])
    np.testing.assert_array_equal(every.tau, full.tau[::7])
    np.testing.assert_array_equal(every.q_measured, full.q_measured[::7])
    blocks = [full.hand_force[i : i + 7].max(axis=0) for i in range(0, n, 7)]
    np.testing.assert_array_equal(every.hand_force, np.array(blocks))
    assert every.hand_force.max() > 0.0
    assert every.detection_time == full.detection_time is not None
    assert every.stop_time == full.stop_time
    with pytest.raises(InputError, match="record_every"):
        simulate(craft, ctrl, 0.01, record_every=0)


def _record(tau_m, tau_ff):
    n, m = tau_m.shape
    return SimpleNamespace(
        t=np.arange(n) * 1e-3,
        tau_measured=tau_m,
        tau_ff=tau_ff,
        x_d=np.zeros((n, 6)),
        q_measured=np.zeros((n, m)),
    )


def test_first_flag_replays_the_streaming_detector_as_its_batch_run():
    """first_flag (update() sample by sample, stopped at the first flag) against the
    detector's own vectorised run() (scipy's sosfilt): the same first flag."""
    rng = np.random.default_rng(5)
    m, n = 8, 400
    tau_ff = 40.0 + 5.0 * np.sin(np.linspace(0, 3, n))[:, None] * np.ones(m)
    tau_m = tau_ff + rng.normal(0.0, 0.5, (n, m))
    tau_m[250:, 3] += np.linspace(0.0, 30.0, n - 250)  # a contact on cable 4
    det = CollisionDetector(m, f_adm=20.0, es=625.0, filter="fast", contact="mid")
    trace = det.run(tau_m, tau_ff, np.arange(n) * 1e-3)
    i, flagged = first_flag(det, _record(tau_m, tau_ff), n)
    assert i == int(np.argmax(trace.fire.any(axis=1))) and i > 250
    assert flagged == [int(k) + 1 for k in np.flatnonzero(trace.fire[i])] == [4]
    assert first_flag(det, _record(tau_m, tau_ff), 250) is None


class _Flags:
    """A detector that flags cable 2 at the given sample indices."""

    def __init__(self, at):
        self.at = set(at)
        self.i = 0
        self.resets = 0

    def update(self, tau_m, tau_ff, t):
        flags = np.zeros(3, dtype=bool)
        flags[1] = self.i in self.at
        self.i += 1
        return flags

    def reset(self):
        self.resets += 1


def test_shadows_count_one_alarm_per_hold_off_and_never_flag():
    """A detector flagging at samples 10, 11, 500 and 2000 (1 ms apart), with a 1 s
    hold-off: the alarms at 10 and 2000 count (11 and 500 fall in the hold-off), the
    detector is reset once after each hold-off, and the controller sees no flag."""
    det = _Flags([10, 11, 500, 2000])
    shadows = DetectorShadows(3, {"d": det}, hold_off=1.0)
    seen = []
    for k in range(2500):
        det.i = k
        seen.append(shadows.update(np.zeros(3), np.zeros(3), k * 1e-3).any())
    assert not any(seen)
    assert [t for t, _ in shadows.events["d"]] == [pytest.approx(0.010), pytest.approx(2.0)]
    assert shadows.events["d"][0][1] == [2]
    assert det.resets == 1  # at 1.010 s; the second hold-off has not ended
    shadows.reset()
    assert shadows.events["d"] == [] and det.resets == 2


def test_hand_on_stop_compares_with_the_run_without_reaction():
    """(b) on hand-made records: the reaction run's cable 2 goes 3 N above what the run
    without reaction reaches while the hand is on, and cable 1 is above t_max - headroom
    at two stop periods, paid out at one of them."""
    n, m = 6, 2
    hand = np.zeros((n, m))
    hand[1:5, 0] = 5.0  # a hand on cable 1 at periods 1..4
    t = np.arange(n) * 1e-3
    cf_tau = np.array([[10, 20], [12, 21], [14, 22], [15, 22], [15, 21], [10, 20]], float)
    tau = cf_tau.copy()
    tau[3:5] = [[95.0, 25.0], [96.0, 24.0]]  # stop from period 3 on
    res = SimpleNamespace(t=t, tau=tau, tau_measured=tau.copy(), hand_force=hand, stop_time=t[3])
    cf = SimpleNamespace(t=t, tau=cf_tau)
    pay = np.zeros((n, m))
    pay[3:, 0] = [0.1, 0.1, 0.1]  # paid out at period 3, not at 4
    b = _hand_on_stop(res, cf, pay, np.array([92.0, 92.0]))
    assert b["hand_periods"] == 2
    assert b["b_excess"] == pytest.approx(96.0 - 15.0) and b["b_cable"] == 1
    assert b["unpaid"] == 1 and b["unpaid_true"] == 1
    assert b["unpaid_first"] == [pytest.approx(t[4]), 1]


def test_stop_contact_run_counterfactual_is_the_same_run_up_to_the_stop(craft):
    """One 2.5 f_adm contact on the model's plant: it stops; the run without reaction is
    the reaction run up to the stop, tension for tension; the in-loop detector replayed
    on it flags at the loop's detection time; every figure of (a), (b), (c) is there."""
    quick = {"stop_brake_timeout": 0.3}  # brakes soon after rest: a shorter run
    bench = Bench(craft, BenchConfig(detector="fast", controller=quick))
    cf = Bench(craft, BenchConfig(detector="none", controller=quick))
    out = stop_contact_run(
        bench,
        cf,
        7,
        cable=1,
        peak_fraction=2.5,
        phase=0,
        detectors={"fast": detector_of(bench, "fast")},
    )
    assert out["stopped"] and out["stop_fault"] == "collision"
    assert out["counterfactual"]["same_before_stop"] == 0.0
    assert not out["counterfactual"]["stopped"]
    assert out["replays"]["fast"]["t_flag"] == pytest.approx(out["t_detect"], abs=1e-12)
    assert out["hand_periods"] > 0 and math.isfinite(out["b_excess"])
    assert math.isfinite(out["free_excess"]) and math.isfinite(out["flag_excess"])
    assert out["end"] >= out["t_gone"] + 0.3


# ------------------------------------------------------- the campaign's ablation option
def _campaign_script():
    return load_study("stop_campaign")


def test_the_campaign_s_controller_override_reaches_the_reaction_run_only():
    """--controller KEY=VALUE sets a ControllerConfig field of the reaction run's bench
    (an ablation); the run without reaction keeps its own configuration."""
    sc = _campaign_script()
    bench, cf, _ = sc._benches("none", "tolerant", (), (("yield_confirm_samples", 7),))
    assert bench.config.controller == {"yield_confirm_samples": 7}
    assert cf.config.controller == {"disagreement_samples": 0}
    plain, _, _ = sc._benches("none", "tolerant", ())
    assert plain.config.controller is None and plain is not bench


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["--controller", "nosuch=1"], "expected KEY=VALUE with a ControllerConfig field"),
        (["--controller", "yield_confirm_samples"], "expected KEY=VALUE"),
        (["--controller", "yield_confirm_samples=5", "--docs"], "do not go into the docs"),
    ],
)
def test_a_bad_campaign_override_is_one_line_and_exit_2(argv, said, capsys):
    sc = _campaign_script()
    with pytest.raises(SystemExit) as e:
        sc.main(argv)
    assert e.value.code == 2 and said in capsys.readouterr().err


def test_the_report_s_wall_time_is_the_campaign_s_recorded_one(tmp_path, monkeypatch):
    """--report rebuilds the tables without running: its wall time is the sum of the
    sessions the campaign recorded (an interrupted one included), and with none recorded
    the report says nothing of a wall time (it printed "wall time 0.0 min")."""
    sc = _campaign_script()
    out = tmp_path / "c"
    argv = ["--out", str(out), "--contacts", "1", "--plants", "none", "--hours", "0"]
    assert sc.main([*argv, "--report"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["wall_time"] is None
    text = (out / "report.md").read_text()
    assert "wall time" not in text and "0.0 min" not in text

    calls = iter([KeyboardInterrupt(), 3])

    def fake_run(args, folder):
        time.sleep(0.05)
        step = next(calls)
        if isinstance(step, BaseException):
            raise step
        return step

    monkeypatch.setattr(sc, "run", fake_run)
    assert sc.main(argv) == 130  # interrupted: its session is recorded, no report
    assert sc.main([*argv, "--jobs", "1"]) == 0
    sessions = json.loads((out / "sessions.json").read_text())
    assert [s["jobs"] for s in sessions] == [2, 1]
    assert all(s["wall_time"] >= 0.05 for s in sessions)
    sc.record_session(out, 754.0, 2, 10)  # a long session: 12.6 min more
    assert sc.main([*argv, "--report"]) == 0
    meta = json.loads((out / "summary.json").read_text())["meta"]
    total = sum(s["wall_time"] for s in sessions) + 754.0
    assert meta["wall_time"] == pytest.approx(total)
    assert meta["jobs"] == "1/2"
    assert f"wall time {total / 60:.1f} min on 1/2 processes" in (out / "report.md").read_text()
    monkeypatch.setattr(sc, "run", lambda args, folder: 0)  # nothing left to run
    assert sc.main(argv) == 0
    assert len(json.loads((out / "sessions.json").read_text())) == 3
