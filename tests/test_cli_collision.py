"""``cdpr-ws threshold`` and ``cdpr-ws calibrate``: numbers against the numeric cubic root
(Fig. 10: ES = 1e4 N, Fig. 18: ES = 625 N), JSON keys, plots, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from cdpr_ws.cli import main

DATA = Path(__file__).parent / "data" / "calibration_craft.csv"


def run_cli(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def numeric_delta_tau(tau: float, f_c: float, es: float) -> float:
    """Eq. 9 solved by numpy.roots, then Eq. 7 and Eq. 4 (independent of cdpr_ws)."""
    if f_c == 0:
        return 0.0
    r = np.roots([1.0, 0.0, tau / es / 2, -f_c / es / 8])
    d = float(r[np.argmin(np.abs(r.imag))].real)
    return es * (np.sqrt(1 + 4 * d * d) - 1)


def numeric_exact(tau: float, f_c: float, es: float, x: float) -> float:
    """Exact model from the vector equilibrium of the contact point, by brentq."""

    def force(d):
        i = np.array([x, d])
        la, lb = np.linalg.norm(i), np.linalg.norm(np.array([1.0, 0.0]) - i)
        t = tau / es + la + lb - 1
        return t * np.linalg.norm(-i / la + (np.array([1.0, 0.0]) - i) / lb), la + lb - 1

    d = brentq(lambda z: force(z)[0] - f_c / es, 1e-15, 5, xtol=1e-16, rtol=1e-14)
    return es * force(d)[1]


@pytest.mark.parametrize("es", [1e4, 625.0])  # Fig. 10 and Fig. 18
def test_threshold_json_matches_numeric_root(capsys, es):
    tensions = [0, 5, 10, 20, 30, 50, 80, 120]
    code, out, _ = run_cli(
        capsys, "threshold", "--es", str(es), "--force", "20",
        "--tensions", *map(str, tensions), "--json",
    )  # fmt: skip
    assert code == 0
    got = json.loads(out)
    assert set(got) == {"tension", "delta_tau", "threshold", "f_adm"}
    assert got["f_adm"] == 20.0
    assert got["tension"] == tensions
    ref = [numeric_delta_tau(t, 20.0, es) for t in tensions]
    np.testing.assert_allclose(got["delta_tau"], ref, rtol=1e-9)
    np.testing.assert_allclose(got["threshold"], np.add(tensions, ref), rtol=1e-9)


def test_threshold_fig10_reference_points(capsys):
    # ES = 1e4 N, f = 20 N: tau = 50 N gives delta_C / l = 0.05 exactly (hand check)
    code, out, _ = run_cli(
        capsys, "threshold", "--es", "1e4", "--force", "20", "--tensions", "50", "--json"
    )
    assert code == 0
    assert json.loads(out)["delta_tau"][0] == pytest.approx(1e4 * (np.sqrt(1.01) - 1), rel=1e-12)


def test_threshold_defaults_table(capsys):
    code, out, _ = run_cli(capsys, "threshold")
    assert code == 0
    lines = out.strip().splitlines()
    assert "ES = 625 N" in lines[0] and "f_adm = 19.95 N" in lines[0]
    rows = [list(map(float, line.split())) for line in lines[2:]]
    assert [r[0] for r in rows] == [0, 10, 20, 30, 40, 50, 60, 70, 80]  # up to CRAFT t_max
    for t, d, h in rows:
        assert d == pytest.approx(numeric_delta_tau(t, 19.95, 625.0), abs=6e-5)
        assert h == pytest.approx(t + d, abs=1e-4)


def test_threshold_contact_range(capsys, tmp_path):
    png = tmp_path / "thr.png"
    code, out, _ = run_cli(
        capsys, "threshold", "--es", "625", "--force", "20", "--tensions", "0", "30", "70",
        "--contact", "0.1", "0.6", "--json", "--plot", str(png),
    )  # fmt: skip
    assert code == 0
    got = json.loads(out)
    # the worst point of [0.1, 0.6] is x = 0.1 (farther from the mid-point)
    ref = [numeric_exact(t, 20.0, 625.0, 0.1) for t in (0.0, 30.0, 70.0)]
    np.testing.assert_allclose(got["delta_tau"], ref, rtol=1e-8)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".thr.*"))  # no temporary file left behind


@pytest.mark.parametrize(
    ("argv", "pattern"),
    [
        (["--contact", "0.6", "0.2"], "X0 <= X1"),
        (["--contact", "middle"], "'mid' or two fractions"),
        (["--contact", "0", "0.5"], "0 < X0"),
        (["--es", "-5"], "--es must be > 0"),
        (["--es", "abc"], "not a number"),
        (["--tensions", "10", "-1"], "--tensions must be >= 0"),
        (["--plot", "/nonexistent-dir/x.png"], "cannot write"),
    ],
)
def test_threshold_errors(capsys, argv, pattern):
    code, _, err = run_cli(capsys, "threshold", *argv)
    assert code == 2
    assert pattern in err and len(err.strip().splitlines()) == 1


def test_calibrate_fixture(capsys, tmp_path):
    png = tmp_path / "cal.png"
    code, out, _ = run_cli(capsys, "calibrate", str(DATA), "--json", "--plot", str(png))
    assert code == 0
    got = json.loads(out)
    lo, hi = got["es_ci"]
    assert lo < 625.0 < hi  # the fixture's generating ES
    assert got["outlier_rows"] == [11, 33]  # the two samples with +9 N (fixture header)
    assert got["n_points"] == 40 and got["n_used"] == 38
    assert 0 < got["mean_rel_error"] < got["max_rel_error"]
    assert len(got["residuals"]) == 40
    assert png.stat().st_size > 1000


def _offset_fit(rows: np.ndarray, excluded: set[int]) -> tuple[float, float, np.ndarray]:
    """Independent least-squares fit of dtau = dtau_paper(tau, f_c, ES) + offset (Eq. 9 by
    numpy.roots) on the rows whose file line is not in ``excluded``; returns ES [N],
    offset [N] and the modified z-scores of all rows' residuals (Iglewicz-Hoaglin)."""
    from scipy.optimize import least_squares

    tau, f_c, total, line = rows.T
    keep = ~np.isin(line, sorted(excluded))

    def model(es: float, idx: np.ndarray) -> np.ndarray:
        return np.array([numeric_delta_tau(tau[i], f_c[i], es) for i in np.flatnonzero(idx)])

    fit = least_squares(
        lambda p: model(p[0], keep) + p[1] - (total - tau)[keep], [600.0, 0.0], x_scale=[100, 1]
    )
    es, offset = fit.x
    r = model(es, np.ones_like(keep)) + offset - (total - tau)
    med = np.median(r)
    return float(es), float(offset), 0.6745 * (r - med) / np.median(np.abs(r - med))


def test_calibrate_text_and_offset(capsys):
    code, out, _ = run_cli(capsys, "calibrate", str(DATA), "--offset")
    assert code == 0
    text = dict(line.split(None, 1) for line in out.strip().splitlines())
    listed = text["samples"].split("outliers (file lines): ")[1]
    outliers = {int(v) for v in listed.split(", ")}
    # the two +9 N samples of the fixture are rejected ...
    assert {11, 33} <= outliers
    # ... and the set is exactly the z > 3.5 rule's at the printed fit (with an offset the
    # residuals shrink, so two 2.6-sigma samples go too; an extra or a missing line fails)
    lines = DATA.read_text().splitlines()
    rows = np.array(
        [
            [*map(float, ln.split(",")), i + 1]
            for i, ln in enumerate(lines)
            if ln and ln[0].isdigit()
        ]
    )
    es, offset, z = _offset_fit(rows, outliers)
    assert outliers == {int(v) for v in rows[np.abs(z) > 3.5, 3]}
    assert text["ES"].startswith(f"{es:.6g} N") and text["offset"].startswith(f"{offset:.4g} N")
    assert len(outliers) == int(text["samples"].split()[0]) - int(text["samples"].split()[2])


def test_calibrate_errors(capsys, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("tau,f_c,tau_total\n10,5,abc\n")
    code, _, err = run_cli(capsys, "calibrate", str(bad))
    assert code == 2
    assert str(bad) in err and "column 'tau_total'" in err and "'abc'" in err
    code, _, err = run_cli(capsys, "calibrate", str(tmp_path / "missing.csv"))
    assert code == 2 and "missing.csv" in err
    few = tmp_path / "few.csv"
    few.write_text("tau,f_c,tau_total\n10,5,16\n")
    code, _, err = run_cli(capsys, "calibrate", str(few))
    assert code == 2 and "needs at least 2" in err


# ------------------------------------------------ bad input through the real entry point
def _cli(*argv):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "cdpr_ws", *argv], capture_output=True, text=True, timeout=120
    )


CSV = {
    "neg_dtau": "tau,f_c,tau_total\n10,20,5\n20,20,10\n30,20,20\n",
    "huge_total": "tau,f_c,tau_total\n10,20,1e300\n20,20,1e300\n30,20,1e300\n",
    "huge_tau": "tau,f_c,tau_total\n1e300,20,1e300\n1e300,20,1e300\n1e300,20,1e300\n",
    "zero_dtau": "tau,f_c,tau_total\n10,20,10\n20,20,20\n30,20,30\n",
    "x_tiny": "tau,f_c,tau_total,x\n10,20,15,0.5\n20,20,24,1e-300\n30,20,33,0.5\n",
}


def _robot_tmax_huge(tmp_path):
    text = (Path(__file__).parents[1] / "cdpr_ws" / "robots" / "craft.toml").read_text()
    assert "t_max = 80.0" in text
    path = tmp_path / "tmax_huge.toml"
    path.write_text(text.replace("t_max = 80.0", "t_max = 1e308", 1))
    return path


@pytest.mark.parametrize(
    ("argv", "pattern"),
    [
        (["threshold", "--plot", "x.xyz"], "unsupported plot format 'xyz' (supported: "),
        (["calibrate", str(DATA), "--plot", "x.xyz"], "unsupported plot format 'xyz'"),
        (["threshold", "--contact", "1e-300", "0.5"], "fractions must be in [1e-05"),
        (["threshold", "--contact", "0.5", "0.9999999"], "fractions must be in [1e-05"),
        (["threshold", "--es", "1e-300"], "--es must be in [1, 1e+09]"),
        (["threshold", "--es", "1e300"], "--es must be in [1, 1e+09]"),
        (["threshold", "--tensions", "1e300"], "--tensions must be <= 1e+06"),
        (["threshold", "--force", "1e300"], "--force must be <= 1e+06"),
        (["calibrate", str(DATA), "--z-max", "inf"], "z_max must be a finite number"),
        (["calibrate", str(DATA), "--confidence", "1e-300"], "confidence must be in [0.5"),
        (["calibrate", str(DATA), "--confidence", "1"], "confidence must be in [0.5"),
        (["calibrate", "neg_dtau"], "the data do not determine ES"),
        (["calibrate", "zero_dtau"], "the data do not determine ES"),
        (["calibrate", "huge_total"], "numeric overflow while fitting ES"),
        (["calibrate", "huge_tau"], "numeric overflow while fitting ES"),
        (["calibrate", "x_tiny"], "contact fraction must be in [1e-05"),
    ],
)
def test_bad_input_subprocess(tmp_path, argv, pattern):
    argv = [str(tmp_path / f"{a}.csv") if a in CSV else a for a in argv]
    for name, text in CSV.items():
        (tmp_path / f"{name}.csv").write_text(text)
    proc = _cli(*argv)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and pattern in lines[0], proc.stderr
    if argv[0] == "calibrate" and argv[1].startswith(str(tmp_path)):
        assert argv[1] in lines[0]  # the message names the file
    assert not list(Path.cwd().glob("x.xyz"))


def test_threshold_huge_t_max_caps_rows(tmp_path):
    proc = _cli("threshold", "--robot", str(_robot_tmax_huge(tmp_path)), "--json")
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    got = json.loads(proc.stdout)
    t = np.array(got["tension"])
    assert t.size == 101 and t[0] == 0.0 and t[-1] == 1e6  # capped at the --tensions limit
    ref = [numeric_delta_tau(v, 19.95, 625.0) for v in t[[0, 50, 100]]]
    # atol: the reference's sqrt(1 + 4 d^2) - 1 cancels for d ~ 1e-5 (abs. error ~1e-13 N)
    np.testing.assert_allclose(np.array(got["delta_tau"])[[0, 50, 100]], ref, rtol=1e-9, atol=1e-12)


def test_calibrate_at_bound_library():
    from cdpr_ws.collision import CalibrationData, calibrate_es
    from cdpr_ws.errors import DataFileError

    data = CalibrationData(
        tau=np.array([10.0, 20.0, 30.0]),
        f_c=np.full(3, 20.0),
        tau_total=np.array([5.0, 10.0, 20.0]),
        source="neg.csv",
    )
    with pytest.raises(DataFileError, match=r"neg.csv: the data do not determine ES"):
        calibrate_es(data)


def test_limits_accepted(capsys):
    # the edges of the documented ranges still give finite numbers and no warning
    code, out, err = run_cli(
        capsys, "threshold", "--es", "1", "--force", "1e6", "--tensions", "0", "1e6",
        "--contact", "1e-5", "0.99999", "--json",
    )  # fmt: skip
    assert code == 0 and err == ""
    assert np.all(np.isfinite(json.loads(out)["delta_tau"]))
