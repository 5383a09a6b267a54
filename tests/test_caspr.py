"""``cdpr-ws import caspr``: CASPR models that cdpr_ws does not ship, imported and
checked against an LP on W built from the XML's own numbers (read here with
ElementTree, not through the importer), and bad XML as one line naming file and element.

The fixtures in tests/data/caspr/ are our own minimal files holding the numbers of two
models of CASPR's library (github darwinlau/CASPR, data/model_config/models/SCDM/
spatial_manipulators/: CAROCA, cable set "original", and IPAnema_1, cable set
"original"; commits cited in docs/robot-file.md#importing-caspr-models).
"""

from __future__ import annotations

import contextlib
import io
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

from cdpr_ws.caspr import robot_from_caspr
from cdpr_ws.cli import main
from cdpr_ws.errors import DataFileError
from cdpr_ws.robot import load_robot
from cdpr_ws.workspace import Grid, compute_workspace

DATA = Path(__file__).parent / "data" / "caspr"
MODELS = {
    "CAROCA": 0.75,  # grid step [m]
    "IPAnema_1": 1.0,
}


def _run(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def _xml_numbers(name: str) -> dict:
    """Exit points, anchors, bounds, mass and com of a fixture, read here."""
    cab = ET.parse(DATA / f"{name}_cables.xml").getroot()
    rows = cab.find(f"cable_set[@id='{cab.attrib['default_cable_set']}']")
    a, b, lo, hi = [], [], [], []
    for c in rows.findall("cable_ideal"):
        ends = {int(t.find("link").text): t.find("location").text for t in c.iter("attachment")}
        a.append([float(v) for v in ends[0].split()])
        b.append([float(v) for v in ends[1].split()])
        lo.append(float(c.find("properties/force_min").text))
        hi.append(float(c.find("properties/force_max").text))
    body = ET.parse(DATA / f"{name}_bodies.xml").getroot().find("links/link_rigid/physical")
    return {
        "a": np.array(a),
        "b": np.array(b),
        "t_min": np.array(lo),
        "t_max": np.array(hi),
        "mass": float(body.find("mass").text),
        "com": np.array([float(v) for v in body.find("com_location").text.split()]),
    }


def _lp_margin(ref: dict, p: np.ndarray) -> float:
    """max t: W tau = -w_g, t_min + t <= tau <= t_max - t at level pose p (-inf if none)."""
    rel = ref["a"] - (p + ref["b"])
    u = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    W = np.vstack([u.T, np.cross(ref["b"], u).T])
    f = np.array([0.0, 0.0, -ref["mass"] * 9.81])
    w = np.concatenate([f, np.cross(ref["com"], f)])
    m = W.shape[1]
    res = linprog(
        np.r_[np.zeros(m), -1.0],
        A_ub=np.block([[np.eye(m), np.ones((m, 1))], [-np.eye(m), np.ones((m, 1))]]),
        b_ub=np.r_[ref["t_max"], -ref["t_min"]],
        A_eq=np.hstack([W, np.zeros((6, 1))]),
        b_eq=-w,
        bounds=[(None, None)] * m + [(None, float(ref["t_max"].max()))],
        method="highs",
    )
    return -res.fun if res.status == 0 else -np.inf


@pytest.mark.parametrize("name", sorted(MODELS))
def test_imported_model_sfw_matches_an_lp(tmp_path, name):
    out = tmp_path / f"{name}.toml"
    code, stdout, err = _run(
        "import",
        "caspr",
        str(DATA / f"{name}_bodies.xml"),
        str(DATA / f"{name}_cables.xml"),
        "--out",
        str(out),
    )
    assert code == 0, err
    assert "8 cables" in stdout
    text = out.read_text()
    assert f"bodies: {name}_bodies.xml" in text and "cable set 'original'" in text
    robot = load_robot(out)
    ref = _xml_numbers(name)
    np.testing.assert_array_equal(robot.a, ref["a"])
    np.testing.assert_array_equal(robot.b, ref["b"])
    np.testing.assert_array_equal(robot.t_max, ref["t_max"])
    assert robot.mass == ref["mass"]
    grid = Grid.default(robot, MODELS[name])
    res = compute_workspace(robot, grid, "sfw", release_map=False)
    pts = grid.positions()
    margins = res.margins["sfw"].reshape(-1)
    feasible = 0
    for k, p in enumerate(pts):
        lp = _lp_margin(ref, p)
        if abs(lp) > 1e-3:  # (float32 margins; ties at the boundary are skipped)
            assert (margins[k] >= 0) == (lp > 0), (p, margins[k], lp)
            feasible += lp > 0
        if np.isfinite(lp) and lp > 0:
            assert abs(margins[k] - lp) <= 1e-4 * max(1.0, lp)
    assert 10 <= feasible < len(pts)  # both answers occur


def test_ipanema_1_joint_range_becomes_the_workspace_box():
    robot, info = robot_from_caspr(DATA / "IPAnema_1_bodies.xml", DATA / "IPAnema_1_cables.xml")
    np.testing.assert_array_equal(robot.workspace_box, [-4.5, 4.5, -3.5, 3.5, 0.0, 3.5])
    assert info["cable_set"] == "original" and info["link"] == "IPAnema 1 (Fraunhofer IPA)"
    np.testing.assert_array_equal(robot.inertia, 14.0 * np.eye(3))


def _nth_replace(text: str, old: str, new: str, n: int) -> str:
    """``text`` with the n-th (1-based) occurrence of ``old`` replaced."""
    at = -1
    for _ in range(n):
        at = text.index(old, at + 1)
    return text[:at] + new + text[at + len(old) :]


def _bad(tmp_path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_bad_xml_is_one_line_naming_file_and_element(tmp_path):
    bodies = DATA / "CAROCA_bodies.xml"
    cables_text = (DATA / "CAROCA_cables.xml").read_text()
    cases = [
        # truncated: a parse error with its line
        (bodies, _bad(tmp_path, "cut_cables.xml", cables_text[:400]), "line"),
        # a missing bound
        (
            bodies,
            _bad(
                tmp_path,
                "nomax_cables.xml",
                cables_text.replace("<force_max>1000</force_max>", "", 1),
            ),
            '<cable_ideal name="1">/<properties>/<force_max>: missing',
        ),
        # a bound that is not a number
        (
            bodies,
            _bad(tmp_path, "nan_cables.xml", _nth_replace(cables_text, "1000", "lots", 3)),
            '<cable_ideal name="3">/<properties>/<force_max>',
        ),
        # a rotating pulley (not imported)
        (
            bodies,
            _bad(
                tmp_path,
                "pulley_cables.xml",
                cables_text.replace(
                    "<attachment><link>0</link><location>1.659 -2.850 3.221</location>"
                    "</attachment>",
                    "<base_rotating_pulley><fixed_location>1.659 -2.850 3.221</fixed_location>"
                    "</base_rotating_pulley>",
                    1,
                ),
            ),
            "<base_rotating_pulley>: not imported",
        ),
        # another joint type
        (
            _bad(
                tmp_path,
                "planar_bodies.xml",
                bodies.read_text().replace("SPATIAL_EULER_XYZ", "PLANAR_XY"),
            ),
            DATA / "CAROCA_cables.xml",
            "<joint>: joint type 'PLANAR_XY' is not imported",
        ),
    ]
    for b, c, expected in cases:
        out = tmp_path / "r.toml"
        code, _, err = _run("import", "caspr", str(b), str(c), "--out", str(out))
        assert code == 2, err
        assert err.count("\n") == 1 and "Traceback" not in err, err
        assert expected in err and (b.name in err or c.name in err), err
        assert not out.exists()
    code, _, err = _run(
        "import",
        "caspr",
        str(bodies),
        str(DATA / "CAROCA_cables.xml"),
        "--cable-set",
        "nope",
        "--out",
        str(tmp_path / "r.toml"),
    )
    assert code == 2 and "no cable set 'nope'; available: original" in err


def test_a_cables_file_for_the_bodies_is_refused():
    with pytest.raises(
        DataFileError, match=r"CAROCA_cables\.xml: <cables>: expected <bodies_system>"
    ):
        robot_from_caspr(DATA / "CAROCA_cables.xml", DATA / "CAROCA_cables.xml")
