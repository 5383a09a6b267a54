"""Design spaces (design.toml), design robots, sweeps: resumable, exact against
`cdpr-ws workspace` on the written robot files, failing designs as rows."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from cdpr_ws import load_robot
from cdpr_ws.cli import main
from cdpr_ws.design import (
    DesignFileError,
    design_id,
    evaluate_design,
    load_spec,
    read_results,
    run_sweep,
    sample_designs,
)
from cdpr_ws.errors import DataFileError
from cdpr_ws.executor import LocalExecutor

from .design_helpers import FAILING, table, write_spec

STEP = ("--step", "0.5", "--json")


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return load_spec(write_spec(tmp_path_factory.mktemp("spec")))


def test_a_design_robot_moves_exactly_the_points_named(spec) -> None:
    base = load_robot("craft")
    values = {"z_top": 2.0, "along_x": 0.25, "mass": 7.0}
    robot = spec.robot(values)
    want = np.array(base.a)
    want[[0, 2, 4, 6], 2] = 2.0
    want[[0, 3], 0] += 0.25
    want[[4, 7], 0] -= 0.25
    np.testing.assert_array_equal(robot.a, want)
    np.testing.assert_array_equal(robot.b, base.b)
    assert robot.mass == 7.0
    assert robot.name == f"tiny-{design_id(values)}"


def test_three_sweep_designs_equal_cdpr_ws_workspace_on_their_robot_files(spec, tmp_path):
    designs = sample_designs(spec, "sobol", 6, seed=3)
    res = run_sweep(spec, designs, tmp_path / "sw", executor=LocalExecutor(1))
    assert res.evaluated == 6 and res.failed == 0
    rng = np.random.default_rng(7)
    picked = list(rng.choice(res.rows, 3, replace=False))
    procs = [  # in parallel: each compiles its robot's own fixed model
        subprocess.Popen(
            [sys.executable, "-m", "cdpr_ws", "workspace", "--robot", str(path), *STEP],
            stdout=subprocess.PIPE,
            text=True,
        )
        for path in (tmp_path / "sw" / "robots" / f"{row['id']}.toml" for row in picked)
    ]
    for row, proc in zip(picked, procs, strict=True):
        stdout, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0
        summary = json.loads(stdout)
        vol = summary["volumes"]
        assert row["sfw"] == vol["sfw"] and row["pinv"] == vol["pinv"]
        assert row["release_safe"] == vol["release_safe"]
        for k in range(1, 9):
            assert row[f"rsfw_{k}"] == vol["rsfw"][str(k)]
        hist = summary["releasable_histogram"]
        assert [row[f"hist_{k}"] for k in range(9)] == hist
        assert row["releasable_ge_6"] == sum(hist[6:]) * 0.5**3
        assert row["min_rsfw"] == min(vol["rsfw"].values())
        assert row["sfw"] > 0.0


def test_sweep_resumes_and_skips_designs_done(spec, tmp_path) -> None:
    out = tmp_path / "sw"
    first = run_sweep(spec, sample_designs(spec, "sobol", 3), out, executor=LocalExecutor(1))
    assert (first.evaluated, first.skipped) == (3, 0)
    again = run_sweep(spec, sample_designs(spec, "sobol", 5), out, executor=LocalExecutor(1))
    assert (again.evaluated, again.skipped) == (2, 3)
    rows = read_results(out / "results.csv")
    assert [r["index"] for r in rows] == list(range(5))
    assert len({r["id"] for r in rows}) == 5
    summary = json.loads((out / "summary.json").read_text())
    assert summary["designs"] == 5 and len(summary["rows"]) == 5


def test_an_interrupted_sweep_keeps_the_designs_done(spec, tmp_path) -> None:
    out = tmp_path / "sw"
    designs = sample_designs(spec, "lhs", 5, seed=1)

    def stop(done: int, total: int) -> None:
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, designs, out, executor=LocalExecutor(1), progress=stop)
    assert len(read_results(out / "results.csv")) == 2
    rest = run_sweep(spec, designs, out, executor=LocalExecutor(1))
    assert (rest.evaluated, rest.skipped) == (3, 2)


def test_another_spec_does_not_resume_a_folder(spec, tmp_path) -> None:
    run_sweep(spec, sample_designs(spec, "sobol", 1), tmp_path / "sw", executor=LocalExecutor(1))
    other = load_spec(write_spec(tmp_path, extra=FAILING, name="other.toml"))
    with pytest.raises(DataFileError, match="another design space"):
        run_sweep(other, sample_designs(other, "sobol", 1), tmp_path / "sw")


def test_a_failing_design_is_a_row_with_its_error(tmp_path) -> None:
    spec = load_spec(write_spec(tmp_path, extra=FAILING))
    values = {**spec.midpoint(), "t_max": 10.0, "t_min": 30.0}
    row = evaluate_design(spec, values)
    assert row["status"] == "error"
    assert "t_min must be < t_max" in row["error"]
    assert math.isnan(row.get("sfw", math.nan))
    good = evaluate_design(spec, {**values, "t_max": 80.0, "t_min": 0.0})
    assert good["status"] == "ok" and good["sfw"] > 0


def test_two_local_processes_give_the_table_of_one(spec, tmp_path) -> None:
    designs = sample_designs(spec, "sobol", 4, seed=5)
    one = run_sweep(spec, designs, tmp_path / "one", executor=LocalExecutor(1))
    with LocalExecutor(2) as ex:
        two = run_sweep(spec, designs, tmp_path / "two", executor=ex)
    assert table(two.rows) == table(one.rows)


def test_grid_sampler_and_constraints(tmp_path) -> None:
    linear = """
[[constraints]]
kind = "linear"
terms = { z_top = 1.0, along_x = 1.0 }
max = 3.0
"""
    spec = load_spec(write_spec(tmp_path, extra=linear))
    grid = sample_designs(spec, "grid")
    # levels 2 x 3 x 2 = 12; z_top + along_x <= 3 removes (2.78, 0.5), (2.78, 1.0) x 2 masses
    assert len(grid) == 8
    assert all(v["z_top"] + v["along_x"] <= 3.0 + 1e-12 for v in grid)
    sob = sample_designs(spec, "sobol", 50, seed=2)
    assert len(sob) == 50 and all(v["z_top"] + v["along_x"] <= 3.0 + 1e-12 for v in sob)
    assert sample_designs(spec, "sobol", 50, seed=2) == sob  # seeded


def test_min_distance_and_within_constraints(tmp_path) -> None:
    extra = """
[[constraints]]
kind = "min_distance"
points = "a"
cables = [1, 2]
distance = 0.6
"""
    spec = load_spec(write_spec(tmp_path, extra=extra))
    for v in sample_designs(spec, "sobol", 20):
        a = spec.robot(v).a
        assert np.linalg.norm(a[0] - a[1]) >= 0.6 - 1e-12


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        (
            '[[constraints]]\nkind = "linear"\nterms = { nope = 1.0 }\nmax = 1.0\n',
            "constraints[1].terms.nope",
        ),
        (
            '[[constraints]]\nkind = "linear"\nterms = { mass = 1.0 }\nmax = 1.0\n',
            "constraints[1]",
        ),
        (
            '[[constraints]]\nkind = "within"\ncables = [1]\nbox = [5, 6, 5, 6, 0, 1]\n',
            "constraints[1]",
        ),
        ('[[parameters]]\nname = "q"\ntarget = "mass"\nlower = 3.0\nupper = 2.0\n', "upper"),
        ('[[parameters]]\nname = "q"\ntarget = "wings"\nlower = 0\nupper = 1\n', "target"),
        ('[[parameters]]\nname = "q"\ntarget = "a"\nlower = 0\nupper = 1\n', "cables"),
    ],
)
def test_spec_errors_name_the_file_and_field_with_exit_code_2(
    tmp_path, capsys, extra, field
) -> None:
    path = write_spec(tmp_path, extra=extra)
    with pytest.raises(DesignFileError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_spec(path)
    code = main(["design", "sweep", str(path), "--out", str(tmp_path / "o"), "-n", "1"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and str(path) in err and field in err
    assert not (tmp_path / "o").exists()


def test_cli_sweep_json_and_resume(tmp_path, capsys) -> None:
    path = write_spec(tmp_path)
    args = ["design", "sweep", str(path), "--out", str(tmp_path / "o"), "-n", "2"]
    assert main([*args, "--workers", "1", "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert (first["evaluated"], first["failed"]) == (2, 0)
    assert main([*args, "--workers", "1"]) == 0
    assert "0 designs evaluated, 2 already done" in capsys.readouterr().out


# ---------------------------------------------------------------------- optimize
def test_sfw_under_an_rsfw_floor(spec) -> None:
    from cdpr_ws.design import objective_value

    row = {"status": "ok", "sfw": 10.0, "min_rsfw": 4.0}
    assert objective_value(spec, "sfw_rsfw_floor", row, floor=0.3) == 10.0
    assert objective_value(spec, "sfw_rsfw_floor", row, floor=0.5) == pytest.approx(-0.1)
    assert math.isnan(objective_value(spec, "min_rsfw", {"status": "error"}))


def test_cli_optimize_unknown_objective_is_one_line(tmp_path, capsys) -> None:
    path = write_spec(tmp_path)
    args = ["--objective", "beauty", "--budget", "8", "--out", str(tmp_path / "o")]
    code = main(["design", "optimize", str(path), *args])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "releasable_ge_6" in err
    assert not (tmp_path / "o").exists()


def test_cli_design_without_an_action_is_one_line(capsys) -> None:
    assert main(["design"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sweep|optimize" in err


LOADS = """
[grid.loads]
wrenches = [[0.0, 0, 0, 0, 0, 0], [8.0, 0, 0, 0, 0, 0]]
payload = [0.0, 3.0]
"""


def test_a_load_set_in_the_grid_is_every_design_s_loads(tmp_path) -> None:
    """[grid.loads] is each design robot's [loads]: its file carries it, and
    `cdpr-ws workspace` on that file gives the sweep's volumes exactly; the load set
    (which holds gravity alone) can only shrink the SFW."""
    loaded = load_spec(write_spec(tmp_path, LOADS, name="loads.toml"))
    plain = load_spec(write_spec(tmp_path, "", name="plain.toml"))
    values = {"z_top": 2.5, "along_x": 0.5, "mass": 9.0}
    robot = loaded.robot(values)
    assert robot.loads is not None and robot.loads.n_vertices == 4
    row = evaluate_design(loaded, values)
    assert row["status"] == "ok"
    assert row["sfw"] < evaluate_design(plain, values)["sfw"]
    path = tmp_path / "r.toml"
    path.write_text(robot.to_toml())
    proc = subprocess.run(
        [sys.executable, "-m", "cdpr_ws", "workspace", "--robot", str(path), *STEP],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    vol = json.loads(proc.stdout)["volumes"]
    assert row["sfw"] == vol["sfw"] and row["rsfw_1"] == vol["rsfw"]["1"]


def test_an_orientation_set_in_the_grid(tmp_path) -> None:
    from cdpr_ws.sets import OrientationSet
    from cdpr_ws.workspace import compute_workspace

    text = (
        write_spec(tmp_path)
        .read_text()
        .replace(
            "step = 0.5",
            "step = 0.5\norientation_box = [-0.1, 0.1, 0.0, 0.0, 0.0, 0.0]\n"
            "orientation_samples = 2",
        )
    )
    path = tmp_path / "orient.toml"
    path.write_text(text)
    spec = load_spec(path)
    assert spec.orientations is not None and spec.orientations.orientations().shape == (2, 3)
    values = {"z_top": 2.5, "along_x": 0.5, "mass": 9.0}
    row = evaluate_design(spec, values)
    ref = compute_workspace(
        spec.robot(values), spec.grid, orientations=OrientationSet([-0.1, 0.1, 0, 0, 0, 0], 2)
    )
    assert row["sfw"] == ref.volume("sfw") and row["rsfw_2"] == ref.volume("rsfw_2")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("orientation_box = [-0.1, 0.1,", "orientation_box = [0.1, -0.1,"))
    with pytest.raises(DesignFileError, match=r"grid\.orientation_box"):
        load_spec(bad)


def test_geometry_kinds_are_columns_and_objectives(tmp_path) -> None:
    """With capacity and interference in [metrics] kinds, each design's row carries their
    volumes and the capacity margin's least and median value over the SFW, equal to a
    direct compute_workspace of the design robot; they are optimize objectives."""
    from cdpr_ws.design import objective_value
    from cdpr_ws.workspace import compute_workspace

    text = (
        write_spec(tmp_path)
        .read_text()
        .replace("[metrics]", '[metrics]\nkinds = ["all", "capacity", "sfw_interference_free"]')
    )
    path = tmp_path / "geo.toml"
    path.write_text(text)
    spec = load_spec(path)
    values = {"z_top": 2.5, "along_x": 0.5, "mass": 9.0}
    row = evaluate_design(spec, values)
    assert row["status"] == "ok"
    ref = compute_workspace(
        spec.robot(values), spec.grid, ["sfw", "capacity", "sfw_interference_free"]
    )
    cap = ref.margin_summary("capacity")
    for q in ("min", "q1", "median", "q3"):
        assert row[f"capacity_{q}"] == cap[q]
    assert row["sfw_interference_free"] == ref.volume("sfw_interference_free")
    assert objective_value(spec, "capacity_median", row) == cap["median"]
    assert objective_value(spec, "sfw_interference_free", row) == row["sfw_interference_free"]
    assert {"capacity_min", "capacity_median"} <= set(spec.columns())
    # without the kind in the spec, the objective is unknown and the message says so
    with pytest.raises(Exception, match="unknown design objective 'interference_free'"):
        objective_value(load_spec(write_spec(tmp_path)), "interference_free", row)


# ---------------------------------------------------------------------- issue 23 §7
@pytest.mark.parametrize(
    ("first", "then", "named"),
    [
        (["-n", "4", "--sampler", "sobol"], ["-n", "2", "--sampler", "lhs"], "sampler 'sobol'"),
        (["-n", "4"], ["-n", "4", "--seed", "1"], "seed 0"),
        (["-n", "4"], ["-n", "2"], "n = 4"),
        (["-n", "3", "--sampler", "lhs"], ["-n", "4", "--sampler", "lhs"], "does not extend"),
    ],
)
def test_resuming_a_sweep_with_another_sampler_seed_or_n_is_one_line(
    tmp_path, capsys, first, then, named
) -> None:
    path = write_spec(tmp_path)
    args = ["design", "sweep", str(path), "--out", str(tmp_path / "o"), "--workers", "1"]
    assert main([*args, *first, "--no-report"]) == 0
    before = (tmp_path / "o" / "results.csv").read_text()
    capsys.readouterr()
    assert main([*args, *then, "--no-report"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err and "another --out" in err
    assert (tmp_path / "o" / "results.csv").read_text() == before  # nothing mixed in


def test_a_larger_sobol_n_extends_the_sweep(tmp_path, capsys) -> None:
    path = write_spec(tmp_path)
    args = ["design", "sweep", str(path), "--out", str(tmp_path / "o"), "--workers", "1"]
    assert main([*args, "-n", "2", "--no-report"]) == 0
    capsys.readouterr()
    assert main([*args, "-n", "3", "--no-report", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert (res["evaluated"], res["skipped"]) == (1, 2)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["n"] == 3 and summary["designs"] == 3


def test_a_spec_without_base_says_it_runs_on_craft(tmp_path, capsys) -> None:
    text = write_spec(tmp_path).read_text().replace('base = "craft"\n', "")
    path = tmp_path / "nobase.toml"
    path.write_text(text)
    args = ["design", "sweep", str(path), "--out", str(tmp_path / "o"), "-n", "1"]
    assert main([*args, "--workers", "1", "--no-report"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "names no [design] base" in err and "'craft'" in err
    assert load_spec(path).base_given is False
    with_base = write_spec(tmp_path, name="with.toml")
    capsys.readouterr()
    assert (
        main(
            [
                "design",
                "sweep",
                str(with_base),
                "--out",
                str(tmp_path / "w"),
                "-n",
                "1",
                "--workers",
                "1",
                "--no-report",
            ]
        )
        == 0
    )
    assert "base" not in capsys.readouterr().err


def test_a_scheduler_address_dask_does_not_take_is_one_line(tmp_path, capsys) -> None:
    path = write_spec(tmp_path)
    args = ["design", "sweep", str(path), "--out", str(tmp_path / "o"), "-n", "1"]
    assert main([*args, "--scheduler", "http://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "http://" in err and "tcp://HOST:PORT" in err
    assert "Traceback" not in err


def test_the_sweep_report_names_every_axis_with_its_unit(tmp_path) -> None:
    path = write_spec(tmp_path)
    out = tmp_path / "o"
    assert main(["design", "sweep", str(path), "--out", str(out), "-n", "3", "--workers", "1"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["axes"]["sfw"] == "sfw [m³]" and report["axes"]["mass"] == "mass [kg]"
    assert report["axes"]["along_x"] == "along_x [m]"
    rows = read_results(out / "results.csv")
    assert report["parallel"]["sfw"] == [r["sfw"] for r in rows]
    assert report["n"] == 3 and report["failed"] == 0
    assert "parcoords" in (out / "report.html").read_text()


def test_a_large_table_is_rewritten_less_often(tmp_path, monkeypatch) -> None:
    # a rewrite that takes t seconds puts the next one t / FLUSH_SHARE later (the
    # parent's share of the cores stays small however many rows), never sooner than
    # FLUSH_PERIOD; rows added meanwhile wait for it, and the end of a sweep flushes
    from cdpr_ws import design

    spec = load_spec(write_spec(tmp_path, step=0.5))
    table_ = design._Table(spec, tmp_path, {})
    table_.flush()
    assert table_.period == design.FLUSH_PERIOD  # a small table: every second
    real = design.csv_text

    def slow(*args):
        time.sleep(0.05)
        return real(*args)

    monkeypatch.setattr(design, "csv_text", slow)
    table_.flush()
    assert table_.period >= 0.05 / design.FLUSH_SHARE >= 2.0
    row = evaluate_design(spec, spec.midpoint())
    table_.add(row)  # within the period: kept, not written
    assert table_.dirty and not read_results(tmp_path / "results.csv")
    table_.flush()
    assert [r["id"] for r in read_results(tmp_path / "results.csv")] == [row["id"]]
