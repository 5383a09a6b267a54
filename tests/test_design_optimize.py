"""`cdpr-ws design optimize` on Optuna: the Pareto front against an independent dominance
check, seeded studies, a SIGKILLed run that resumes without a design twice, the budget,
refused resumes, the floor warning, the report by the numbers it plots."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cdpr_ws import load_robot
from cdpr_ws.cli import main
from cdpr_ws.design import evaluate_robot, load_spec, objective_value, read_results
from cdpr_ws.design_optimize import optimize
from cdpr_ws.executor import LocalExecutor

from .design_helpers import write_spec

TASK_BOX = "\n[constraints]\ntask_box = [1.0, 2.5, 1.0, 3.0, 0.5, 1.5]\n"
LINEAR = """
[[constraints]]
kind = "linear"
terms = { z_top = 1.0, along_x = 1.0 }
max = 2.6
"""


def _csv(path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _front_by_sweep(points: list[tuple[float, float]]) -> set[int]:
    """Indices of the non-dominated points, both coordinates maximised: sort by the
    first coordinate (descending, ties by the second) and keep each point whose second
    coordinate beats every one before it; equal points are kept together. (A sweep, not
    the pairwise test of cdpr_ws.design_optimize.non_dominated.)"""
    order = sorted(range(len(points)), key=lambda i: (-points[i][0], -points[i][1]))
    keep: set[int] = set()
    best_y = -math.inf
    last: tuple[float, float] | None = None
    for i in order:
        p = points[i]
        if p[1] > best_y or p == last:
            keep.add(i)
            best_y = max(best_y, p[1])
            last = p
    return keep


def test_pareto_csv_holds_exactly_the_non_dominated_feasible_rows(tmp_path) -> None:
    """Two objectives in opposite senses, a task box that rules some designs out:
    pareto.csv is the set of history.csv's feasible rows that no other feasible row
    dominates, found by an independent sweep; feasibility is the task box's count."""
    path = write_spec(tmp_path, TASK_BOX)
    out = tmp_path / "o"
    args = ["design", "optimize", str(path), "--objective", "sfw", "--objective", "mass:min"]
    assert main([*args, "--budget", "2", "--out", str(out)]) == 2  # a parameter, not a metric
    assert not (out / "study.db").exists()
    args = ["design", "optimize", str(path), "--objective", "sfw"]
    args += ["--objective", "min_rsfw:min", "--budget", "14", "--out", str(out)]
    assert main([*args, "--workers", "1", "--no-report", "--json"]) == 0
    history = _csv(out / "history.csv")
    pareto = _csv(out / "pareto.csv")
    assert len(history) == 14
    for r in history:
        feasible = r["status"] == "ok" and int(float(r["task_box_outside"])) == 0
        assert int(r["feasible"]) == feasible
    feas = [r for r in history if int(r["feasible"])]
    assert 0 < len(feas) < len(history)  # the task box rules some out, not all
    pts = [(float(r["sfw"]), -float(r["min_rsfw"])) for r in feas]
    want = {feas[i]["trial"] for i in _front_by_sweep(pts)}
    assert {r["trial"] for r in pareto} == want
    assert [r for r in history if int(r["pareto"])] == pareto
    for r in pareto:  # a robot file per Pareto design, equal to its evaluated row
        robot = load_robot(out / "pareto" / f"{r['id']}.toml")
        assert robot.name.endswith(r["id"])
    res = json.loads((out / "optimize.json").read_text())
    assert sorted(res["pareto"]) == sorted(r["id"] for r in pareto)


def test_the_same_seed_gives_the_same_study(tmp_path) -> None:
    spec = load_spec(write_spec(tmp_path))
    runs = [
        optimize(
            spec,
            ["sfw", "releasable_ge_6"],
            8,
            tmp_path / name,
            seed=seed,
            batch=2,
            sampler="nsga2",
            executor=LocalExecutor(1),
        )
        for name, seed in (("a", 3), ("b", 3), ("c", 4))
    ]
    trials = [[(h["trial"], h["id"]) for h in r.history] for r in runs]
    assert trials[0] == trials[1] and len(trials[0]) == 8
    assert trials[0] != trials[2]
    assert [r["id"] for r in runs[0].pareto] == [r["id"] for r in runs[1].pareto]


def test_one_objective_best_toml_gives_the_reported_objective(tmp_path) -> None:
    spec = load_spec(write_spec(tmp_path))
    start = {"z_top": 2.5, "along_x": 0.3, "mass": 9.0}
    res = optimize(spec, "min_rsfw", 6, tmp_path / "o", x0=start, executor=LocalExecutor(1))
    assert res.history[0]["z_top"] == 2.5 and res.history[0]["mass"] == 9.0  # x0 first
    again = evaluate_robot(spec, load_robot(tmp_path / "o" / "best.toml"))
    assert objective_value(spec, "min_rsfw", again) == res.best_value
    assert res.best_value == max(h["min_rsfw"] for h in res.history)
    running = np.maximum.accumulate([h["min_rsfw"] for h in res.history])
    np.testing.assert_array_equal([h["best_so_far"] for h in res.history], running)


def test_the_budget_is_the_designs_evaluated(tmp_path) -> None:
    """A constraint rejects some proposals: they are pruned, not evaluated, not counted;
    exactly the budget is evaluated (docs/design.md), and a resumed study with a larger
    budget evaluates only the difference."""
    spec = load_spec(write_spec(tmp_path, LINEAR))
    res = optimize(spec, "sfw", 9, tmp_path / "o", seed=1, executor=LocalExecutor(1))
    rows = read_results(tmp_path / "o" / "evaluations" / "results.csv")
    assert res.evaluations == len(res.history) == len(rows) == 9
    assert all(v["z_top"] + v["along_x"] <= 2.6 + 1e-12 for v in res.history)
    more = optimize(spec, "sfw", 12, tmp_path / "o", seed=1, executor=LocalExecutor(1))
    assert more.evaluations == 12
    assert len(read_results(tmp_path / "o" / "evaluations" / "results.csv")) == 12
    assert [h["id"] for h in more.history[:9]] == [h["id"] for h in res.history]


def test_a_killed_run_resumes_without_a_design_twice(tmp_path) -> None:
    """SIGKILL a real `cdpr-ws design optimize` mid-study, run the same command again:
    the study ends with the budget's designs, each once, and no trial left running."""
    import optuna

    path = write_spec(tmp_path, step=0.25)  # designs long enough to be killed in flight
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "cdpr_ws", "design", "optimize", str(path)]
    cmd += ["--objective", "sfw", "--objective", "releasable_ge_6", "--budget", "10"]
    cmd += ["--out", str(out), "--workers", "1", "--no-report", "--seed", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    history = out / "history.csv"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if history.is_file() and len(history.read_text().splitlines()) >= 1 + 3:
            break
        time.sleep(0.02)
    assert proc.poll() is None, proc.stderr.read()  # still running: killed mid-study
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    storage = f"sqlite:///{out / 'study.db'}"
    study = optuna.load_study(study_name="tiny", storage=storage)
    done = [t for t in study.trials if t.state.name in ("COMPLETE", "FAIL")]
    assert 3 <= len(done) < 10
    again = subprocess.run([*cmd, "--json"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    study = optuna.load_study(study_name="tiny", storage=storage)
    states = [t.state.name for t in study.trials]
    assert "RUNNING" not in states and states.count("COMPLETE") == 10
    rows = read_results(out / "evaluations" / "results.csv")
    ids = [r["id"] for r in rows]
    assert len(ids) == len(set(ids)) == 10
    hist = _csv(history)
    assert len(hist) == 10 and len({r["id"] for r in hist}) == 10
    # every trial number is in the history or a pruned trial (one killed while drawing
    # its parameters, or proposed against a constraint): none lost, none twice
    pruned = [t.number for t in study.trials if t.state.name == "PRUNED"]
    numbers = sorted(int(r["trial"]) for r in hist)
    assert sorted(numbers + pruned) == list(range(len(study.trials)))


def test_a_trial_left_running_by_a_dead_process_is_finished_not_repeated(tmp_path) -> None:
    """A trial whose owner (host:pid) is a dead process of this host is evaluated and
    told on resume, keeping its number and design."""
    import socket

    import optuna

    spec = load_spec(write_spec(tmp_path))
    optimize(spec, "sfw", 2, tmp_path / "o", executor=LocalExecutor(1))
    study = optuna.load_study(study_name="tiny", storage=f"sqlite:///{tmp_path / 'o/study.db'}")
    study.enqueue_trial({"z_top": 2.4, "along_x": 0.5, "mass": 6.0})
    stale = study.ask()  # its values come from the queue
    stale.suggest_float("z_top", 1.8, 2.78)
    stale.suggest_float("along_x", 0.0, 1.0)
    stale.suggest_float("mass", 4.0, 14.0)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    stale.set_user_attr("owner", f"{socket.gethostname()}:{int(dead.stdout)}")
    res = optimize(spec, "sfw", 4, tmp_path / "o", executor=LocalExecutor(1))
    assert [h["trial"] for h in res.history] == [0, 1, 2, 3]
    assert res.history[2]["z_top"] == 2.4 and res.history[2]["mass"] == 6.0
    states = [t.state.name for t in study.get_trials()]
    assert states.count("COMPLETE") == 4 and "RUNNING" not in states


def _ownerless_trial(tmp_path, params):
    """A study of 2 trials and a third left running with no owner, as by a process killed
    between Optuna's ``ask`` and recording its owner."""
    import optuna

    spec = load_spec(write_spec(tmp_path))
    optimize(spec, "sfw", 2, tmp_path / "o", executor=LocalExecutor(1))
    study = optuna.load_study(study_name="tiny", storage=f"sqlite:///{tmp_path / 'o/study.db'}")
    study.enqueue_trial(params)
    orphan = study.ask()
    orphan.suggest_float("z_top", 1.8, 2.78)
    orphan.suggest_float("along_x", 0.0, 1.0)
    orphan.suggest_float("mass", 4.0, 14.0)
    return spec, study


def test_a_young_ownerless_trial_is_waited_for_not_taken(tmp_path) -> None:
    """A trial with no owner may be another host's, just asked: the resume waits until it
    is ORPHAN_AGE old and looks again; still young (the wait skipped here), it is left
    to its owner."""
    import cdpr_ws.design_optimize as dopt

    spec, study = _ownerless_trial(tmp_path, {"z_top": 2.4, "along_x": 0.5, "mass": 6.0})
    waits = []
    real_sleep = dopt.time.sleep
    dopt.time.sleep = waits.append  # the resume waits for the young orphan, not longer
    try:
        res = optimize(spec, "sfw", 4, tmp_path / "o", executor=LocalExecutor(1))
    finally:
        dopt.time.sleep = real_sleep
    assert len(waits) == 1 and 0.0 < waits[0] <= dopt.ORPHAN_AGE
    # (the sleep was skipped, so the orphan was still young at the second look: not
    # adopted; it must then stay out of the evaluations, and the budget says so)
    states = [t.state.name for t in study.get_trials()]
    assert states.count("RUNNING") == 1 and states.count("COMPLETE") == 3
    assert 2 not in [h["trial"] for h in res.history]


def test_an_old_ownerless_trial_is_finished_with_its_number_and_design(
    tmp_path, monkeypatch
) -> None:
    """Killed between ask and recording its owner, a trial has none: once ORPHAN_AGE old
    the resume finishes it with its own number and design (before, it stayed RUNNING
    for ever and held a place of the budget: the full suite's SIGKILL test ended with 9
    of 10 designs)."""
    import cdpr_ws.design_optimize as dopt

    spec, study = _ownerless_trial(tmp_path, {"z_top": 2.4, "along_x": 0.5, "mass": 6.0})
    monkeypatch.setattr(dopt, "ORPHAN_AGE", 0.0)
    res = optimize(spec, "sfw", 4, tmp_path / "o", executor=LocalExecutor(1))
    assert [h["trial"] for h in res.history] == [0, 1, 2, 3]
    assert res.history[2]["z_top"] == 2.4 and res.history[2]["mass"] == 6.0
    states = [t.state.name for t in study.get_trials()]
    assert states.count("COMPLETE") == 4 and "RUNNING" not in states


def test_an_ownerless_trial_killed_while_drawing_its_parameters_is_pruned(
    tmp_path, monkeypatch
) -> None:
    """Killed between two of a trial's suggestions (the full suite's SIGKILL test once
    was: KeyError 'mass' on resume), the trial has no design: pruned, and the budget's
    designs are still all evaluated."""
    import optuna

    import cdpr_ws.design_optimize as dopt

    spec = load_spec(write_spec(tmp_path))
    optimize(spec, "sfw", 2, tmp_path / "o", executor=LocalExecutor(1))
    study = optuna.load_study(study_name="tiny", storage=f"sqlite:///{tmp_path / 'o/study.db'}")
    half = study.ask()
    half.suggest_float("z_top", 1.8, 2.78)  # 'along_x' and 'mass' never drawn
    monkeypatch.setattr(dopt, "ORPHAN_AGE", 0.0)
    res = optimize(spec, "sfw", 4, tmp_path / "o", executor=LocalExecutor(1))
    states = [t.state.name for t in study.get_trials()]
    assert states[2] == "PRUNED" and states.count("COMPLETE") == 4 and "RUNNING" not in states
    assert study.get_trials()[2].user_attrs["violates"].startswith("killed before")
    assert len(res.history) == 4


def test_an_ownerless_trial_that_breaks_a_constraint_is_pruned_not_evaluated(
    tmp_path, monkeypatch
) -> None:
    import cdpr_ws.design_optimize as dopt

    spec, study = _ownerless_trial(tmp_path, {"z_top": 2.4, "along_x": 0.5, "mass": 6.0})
    monkeypatch.setattr(dopt, "_violated", lambda spec, values: "the test's constraint")
    monkeypatch.setattr(dopt, "ORPHAN_AGE", 0.0)
    optimize(spec, "sfw", 2, tmp_path / "o", executor=LocalExecutor(1))
    orphan = study.get_trials()[2]
    assert orphan.state.name == "PRUNED"
    assert orphan.user_attrs["violates"] == "the test's constraint"


@pytest.mark.parametrize(
    ("change", "named"),
    [
        (["--sampler", "nsga2"], "sampler"),
        (["--seed", "5"], "seed"),
        (["--objective", "min_rsfw"], "objectives"),
    ],
)
def test_resuming_with_other_settings_is_one_line(tmp_path, capsys, change, named) -> None:
    path = write_spec(tmp_path)
    base = ["design", "optimize", str(path), "--budget", "2", "--out", str(tmp_path / "o")]
    base += ["--workers", "1", "--no-report"]
    assert main([*base, "--objective", "sfw"]) == 0
    capsys.readouterr()
    objective = [] if "--objective" in change else ["--objective", "sfw"]
    assert main([*base, *objective, *change]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err and "another --out" in err


def test_another_spec_is_refused_naming_the_spec(tmp_path, capsys) -> None:
    out = ["--budget", "2", "--out", str(tmp_path / "o"), "--workers", "1", "--no-report"]
    a = write_spec(tmp_path, name="a.toml")
    b = write_spec(tmp_path, LINEAR, name="b.toml")
    assert main(["design", "optimize", str(a), "--objective", "sfw", *out]) == 0
    capsys.readouterr()
    assert main(["design", "optimize", str(b), "--objective", "sfw", *out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "spec (digest)" in err


def test_a_floor_no_design_meets_is_a_warning(tmp_path, capsys) -> None:
    path = write_spec(tmp_path)

    def run(floor: str, out: str) -> str:
        args = ["design", "optimize", str(path), "--objective", "sfw_rsfw_floor"]
        args += ["--floor", floor, "--budget", "3", "--out", str(tmp_path / out)]
        assert main([*args, "--workers", "1", "--no-report"]) == 0
        return capsys.readouterr().err

    lines = [x for x in run("0.99", "o").splitlines() if "warning" in x]
    assert len(lines) == 1 and "no design of the 3 evaluated meets the floor" in lines[0]
    assert "0.99" in lines[0]
    assert "warning" not in run("0.1", "p")


def test_samplers_that_cannot_take_the_problem_are_one_line(tmp_path, capsys, monkeypatch):
    path = write_spec(tmp_path, TASK_BOX)
    base = ["design", "optimize", str(path), "--budget", "2", "--out", str(tmp_path / "o")]
    base += ["--no-report", "--workers", "1"]
    cases = [
        (["--sampler", "cmaes", "--objective", "sfw", "--objective", "min_rsfw"], "one objective"),
        (["--sampler", "cmaes", "--objective", "sfw"], "task_box"),
    ]
    monkeypatch.setitem(sys.modules, "torch", None)  # gp needs torch: not installed here
    cases.append((["--sampler", "gp", "--objective", "sfw"], "cdpr-ws[gp]"))
    for extra, named in cases:
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and named in err, err


def test_cmaes_runs_one_objective(tmp_path) -> None:
    spec = load_spec(write_spec(tmp_path))
    res = optimize(
        spec, "sfw", 6, tmp_path / "o", sampler="cmaes", population=4, executor=LocalExecutor(1)
    )
    assert res.evaluations == 6 and len(res.pareto) >= 1
    assert res.best_value == max(h["sfw"] for h in res.history)


def test_the_report_plots_the_study_s_numbers(tmp_path) -> None:
    """report.json holds what the figures draw: the Pareto panel's points are
    pareto.csv's objectives; every axis names its metric and unit; the release map's
    categories count the slice's points, outside-SFW ones apart from 0 releasable,
    equal to an independent classification of that slice."""
    from cdpr_ws.workspace import compute_workspace

    path = write_spec(tmp_path)
    out = tmp_path / "o"
    args = ["design", "optimize", str(path), "--objective", "sfw", "--objective"]
    args += ["releasable_ge_6", "--budget", "6", "--out", str(out), "--workers", "1"]
    assert main(args) == 0
    report = json.loads((out / "report.json").read_text())
    pareto = _csv(out / "pareto.csv")
    got = sorted(tuple(p) for p in report["html"]["pareto"]["points"])
    want = sorted((float(r["sfw"]), float(r["releasable_ge_6"])) for r in pareto)
    assert got == want
    axes = report["html"]["axes"]
    assert axes["sfw"] == "sfw [m³]" and axes["mass"] == "mass [kg]"
    assert axes["z_top"] == "z_top [m]"
    assert report["history"]["sfw"] == [float(r["sfw"]) for r in _csv(out / "history.csv")]
    spec = load_spec(path)
    base = compute_workspace(spec.base, spec.grid, "all", margins=False)
    iz = report["slices"]["iz"]
    sfw = base.mask("sfw")[:, :, iz]
    rel = base.releasable[:, :, iz]
    cats = report["slices"]["base"]["release_categories"]
    assert cats["-1"] == int(np.count_nonzero(~sfw))
    assert cats["0"] == int(np.count_nonzero(sfw & (rel == 0)))
    for k in range(1, 9):
        assert cats[str(k)] == int(np.count_nonzero(sfw & (rel == k)))
    for name in ("volumes.png", "slices.png", "history.png", "pareto.png", "report.html"):
        assert (out / name).stat().st_size > 1000, name
    html = (out / "report.html").read_text()
    assert "parcoords" in html and "sfw [m³]" in html


def test_without_the_design_extra_the_commands_say_which_to_install(
    tmp_path, capsys, monkeypatch
) -> None:
    path = write_spec(tmp_path)
    for name in [m for m in sys.modules if m == "optuna" or m.startswith("optuna.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "optuna", None)
    args = ["design", "optimize", str(path), "--objective", "sfw", "--budget", "2"]
    assert main([*args, "--out", str(tmp_path / "o"), "--no-report"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "install cdpr-ws[design]" in err and "optuna" in err
    monkeypatch.setitem(sys.modules, "plotly", None)
    sweep = ["design", "sweep", str(path), "--out", str(tmp_path / "s"), "-n", "1"]
    assert main([*sweep, "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--no-report" in err and "cdpr-ws[design]" in err
    assert main([*sweep, "--workers", "1", "--no-report"]) == 0
