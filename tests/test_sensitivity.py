"""Sobol indices of a saltelli sweep (SALib): first-order and total indices of
functions whose indices are known in closed form, the blocks a failed design excludes,
and the CLI's sensitivity.csv and plot."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from cdpr_ws.cli import main
from cdpr_ws.design import load_spec, sample_designs
from cdpr_ws.errors import InputError
from cdpr_ws.sensitivity import sobol_indices

from .design_helpers import write_spec

BOX3 = """
[design]
name = "ishigami"
base = "craft"

[grid]
step = 0.5

[[parameters]]
name = "x1"
target = "com"
axis = "x"
lower = -3.141592653589793
upper = 3.141592653589793

[[parameters]]
name = "x2"
target = "com"
axis = "y"
lower = -3.141592653589793
upper = 3.141592653589793

[[parameters]]
name = "x3"
target = "com"
axis = "z"
lower = -3.141592653589793
upper = 3.141592653589793
"""


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    path = tmp_path_factory.mktemp("ishigami") / "design.toml"
    path.write_text(BOX3, encoding="utf-8")
    return load_spec(path)


def _rows(spec, n: int, f) -> list[dict]:
    designs = sample_designs(spec, "saltelli", n, seed=0)
    assert len(designs) == n * (len(spec.parameters) + 2)
    return [
        {"index": i, "status": "ok", **v, "y": f(v["x1"], v["x2"], v["x3"])}
        for i, v in enumerate(designs)
    ]


def _ishigami_indices(a: float = 7.0, b: float = 0.1) -> tuple[list[float], list[float]]:
    """Closed-form indices of Ishigami's function sin x1 + a sin^2 x2 + b x3^4 sin x1
    on [-pi, pi]^3 (Sobol' & Levitan 1999; derived from its variance terms)."""
    pi = math.pi
    v1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    var = v1 + v2 + v13
    return [v1 / var, v2 / var, 0.0], [(v1 + v13) / var, v2 / var, v13 / var]


def test_ishigami_indices_match_their_closed_form(spec) -> None:
    def f(x1, x2, x3):
        return math.sin(x1) + 7.0 * math.sin(x2) ** 2 + 0.1 * x3**4 * math.sin(x1)

    res = sobol_indices(spec, _rows(spec, 2048, f), ["y"])
    s1, st = _ishigami_indices()
    assert s1[0] == pytest.approx(0.3139, abs=1e-4) and st[2] == pytest.approx(0.2437, abs=1e-4)
    for j, name in enumerate(("x1", "x2", "x3")):
        row = res.index("y", name)
        assert row["n"] == 2048 and row["excluded"] == 0
        for key, want in (("S1", s1[j]), ("ST", st[j])):
            assert abs(row[key] - want) < 0.04, (name, key, row[key], want)
            assert 0.0 < row[f"{key}_conf"] < 0.1
            # the interval holds the true value (at 95 %: a wide margin for 6 checks)
            assert abs(row[key] - want) <= 2.0 * row[f"{key}_conf"] + 0.01


def test_an_additive_function_has_equal_first_order_and_total_indices(spec) -> None:
    """y = x1 + 2 x2 (x3 unused), uniform inputs of one variance: S_i = c_i^2 / sum c^2."""
    res = sobol_indices(spec, _rows(spec, 1024, lambda x1, x2, x3: x1 + 2.0 * x2), ["y"])
    for name, want in (("x1", 0.2), ("x2", 0.8), ("x3", 0.0)):
        row = res.index("y", name)
        assert row["S1"] == pytest.approx(want, abs=0.03)
        assert row["ST"] == pytest.approx(want, abs=0.03)


def test_a_failed_design_excludes_its_block_and_the_count_says_so(spec) -> None:
    rows = _rows(spec, 64, lambda x1, x2, x3: x1)
    rows[7]["status"] = "error"  # block 1 (indices 5..9)
    rows[12]["y"] = math.nan  # block 2
    row = sobol_indices(spec, rows, ["y"]).index("y", "x1")
    assert (row["n"], row["excluded"]) == (62, 2)
    with pytest.raises(InputError, match="whole saltelli sweep"):
        sobol_indices(spec, rows[:-1], ["y"])
    flat = sobol_indices(spec, _rows(spec, 8, lambda *x: 1.0), ["y"]).index("y", "x1")
    assert flat["variance"] == 0.0 and math.isnan(flat["S1"])


def test_a_saltelli_sweep_writes_sensitivity_csv_and_its_plot(tmp_path, capsys) -> None:
    path = write_spec(tmp_path)
    out = tmp_path / "o"
    args = ["design", "sweep", str(path), "--out", str(out), "--sampler", "saltelli", "-n", "4"]
    assert main([*args, "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "20 designs over the parameters' whole box" in err
    with open(out / "sensitivity.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    metrics = {r["metric"] for r in rows}
    assert {"sfw", "min_rsfw", "releasable_ge_6"} <= metrics
    assert len(rows) == 3 * len(metrics) and all(r["n"] == "4" for r in rows)
    assert (out / "sensitivity.png").stat().st_size > 1000
    s1 = np.array([float(r["S1"]) for r in rows if r["metric"] == "sfw"])
    assert np.all(np.isfinite(s1))
