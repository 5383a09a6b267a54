"""Retreat planning (cdpr_ws.retreat), checked with code independent of cdpr_ws.model.

W is rebuilt here from the robot file with numpy, the inertial wrench from Newton's law,
the smallest reachable tension and RSFW_k membership from scipy's linprog, and the
limits from finite differences of the sampled trajectory.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from cdpr_ws.errors import CdprError, InputError
from cdpr_ws.retreat import NoRetreatError, RetreatLimits, double_s, plan_retreat

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

CRAFT_FILE = Path(__file__).resolve().parents[1] / "cdpr_ws" / "robots" / "craft.toml"

# (pose, cable) pairs outside RSFW_k on CRAFT (min tau_k > 0 at rest)
OUTSIDE = [
    ([1.0, 1.0, 0.5, 0, 0, 0], 1),
    ([2.5, 3.0, 0.5, 0, 0, 0], 5),
    ([0.6, 0.6, 1.5, 0, 0, 0], 1),
]
COARSE = RetreatLimits(dt=0.005)


def _craft_file() -> dict:
    with open(CRAFT_FILE, "rb") as fh:
        data = tomllib.load(fh)
    return {
        "a": np.array([c["a"] for c in data["cables"]], dtype=float),
        "b": np.array([c["b"] for c in data["cables"]], dtype=float),
        "mass": float(data["platform"]["mass"]),
        "com": np.array(data["platform"]["com"], dtype=float),
        "g": float(data["gravity"]),
        "t_min": float(data["tension"]["t_min"]),
        "t_max": float(data["tension"]["t_max"]),
    }


def _rot(roll: float, pitch: float, yaw: float) -> np.ndarray:
    def rx(a):
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    def ry(a):
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    return rz(yaw) @ ry(pitch) @ rx(roll)


def _wrench_matrix(geo: dict, pose: np.ndarray) -> np.ndarray:
    """W (6, m): column i = [u_i; (R b_i) x u_i], u_i from B_i towards A_i."""
    r = _rot(*pose[3:])
    rb = geo["b"] @ r.T
    l_vec = geo["a"] - pose[:3] - rb
    u = l_vec / np.linalg.norm(l_vec, axis=1, keepdims=True)
    return np.vstack([u.T, np.cross(rb, u).T])


def _newton_residual(geo: dict, pose: np.ndarray, acc: np.ndarray, tau: np.ndarray) -> float:
    """|sum of forces - m a| and |sum of moments about P - (R c) x m a| for a translating
    platform (no angular velocity), i.e. |W tau + w| with the inertial wrench."""
    W = _wrench_matrix(geo, pose)
    m = geo["mass"]
    grav = np.array([0.0, 0.0, -m * geo["g"]])
    rc = _rot(*pose[3:]) @ geo["com"]
    force = W[:3] @ tau + grav - m * acc
    moment = W[3:] @ tau + np.cross(rc, grav) - np.cross(rc, m * acc)
    return float(np.linalg.norm(np.concatenate([force, moment])))


def _lp_min_tau_k(W, w, lo, hi, k):
    """min tau_k s.t. W tau + w = 0, lo <= tau <= hi (cable k: 0 <= tau_k <= hi_k)."""
    bounds = [(lo[i], hi[i]) for i in range(W.shape[1])]
    bounds[k] = (0.0, hi[k])
    c = np.zeros(W.shape[1])
    c[k] = 1.0
    res = linprog(c, A_eq=W, b_eq=-w, bounds=bounds, method="highs")
    return res.fun if res.status == 0 else math.nan


def _inertial(geo, pose, acc):
    m = geo["mass"]
    f = m * (np.array([0.0, 0.0, -geo["g"]]) - acc)
    rc = _rot(*pose[3:]) @ geo["com"]
    return np.concatenate([f, np.cross(rc, f)])


def _check_plan(plan, geo, lim: RetreatLimits) -> None:
    """Every invariant of a found plan, with independent code."""
    assert plan.found, plan.reason
    k = plan.index
    m = plan.m
    lo = np.broadcast_to(geo["t_min"], (m,)).astype(float)
    hi = np.broadcast_to(geo["t_max"], (m,)).astype(float)
    # uniform grid from 0, at rest at both ends
    assert np.allclose(np.diff(plan.t), lim.dt, rtol=0, atol=1e-12)
    assert plan.t[0] == 0.0
    # tensions within bounds, tau_k under the applied bound, Newton to 1e-6 N
    assert plan.found_samples.all()
    assert np.all(plan.tau >= lo - 1e-9)
    assert np.all(plan.tau <= hi + 1e-9)
    assert np.all(plan.tau[:, k] <= plan.t_max_k + 1e-9)
    for i in range(plan.samples):
        r = _newton_residual(geo, plan.pose[i], plan.acceleration[i], plan.tau[i])
        assert r <= 1e-6, (i, r)
    _check_relief(plan, geo, lim, stride=max(1, plan.samples // 500))
    # released at the end, at rest at the target
    assert plan.tau[-1, k] <= lo[k] + lim.release_tol
    assert plan.time_to_release is not None and plan.time_to_release <= plan.duration
    j = round(plan.time_to_release / lim.dt)
    assert np.all(plan.tau[j:, k] <= lo[k] + lim.release_tol)
    assert j == 0 or plan.tau[j - 1, k] > lo[k] + lim.release_tol
    assert np.allclose(plan.pose[-1], plan.target_pose, atol=1e-12)
    # the limits, by finite differences of the sampled positions
    p = plan.pose[:, :3]
    dt = lim.dt
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    a = np.linalg.norm(np.diff(p, 2, axis=0), axis=1) / dt**2
    jerk = np.linalg.norm(np.diff(p, 3, axis=0), axis=1) / dt**3
    assert v.max() <= lim.v_max * (1 + 1e-9) + 1e-9
    assert a.max() <= lim.a_max * (1 + 1e-9) + 1e-6
    assert jerk.max() <= lim.j_max * (1 + 1e-6) + 1e-3
    # orientation fixed: a pure translation
    assert np.all(plan.pose[:, 3:] == plan.start_pose[3:])


def _lp_min_tau_k_margin(W, w, lo, hi, k, margin):
    """min tau_k with every other cable within [lo + margin, hi - margin]."""
    lo_m, hi_m = lo + margin, hi - margin
    lo_m[k], hi_m[k] = lo[k], hi[k]
    return _lp_min_tau_k(W, w, lo_m, hi_m, k)


def _check_relief(plan, geo, lim: RetreatLimits, *, stride: int | None = None) -> None:
    """Issue 22 §3-4 with independent code: tau_k never rises above its running minimum
    (or the plan names the first sample where it does), it is at most the relief ramp or
    the lowest value a non-increasing tau_k can have (the largest LP min tau_k over the
    samples from here on), every other cable keeps the margin until the plan says it
    cannot, and every step is within the rate or the plan says where it is not."""
    k, m = plan.index, plan.m
    lo = np.broadcast_to(geo["t_min"], (m,)).astype(float)
    hi = np.broadcast_to(geo["t_max"], (m,)).astype(float)
    tau_k = plan.tau[:, k]
    above = tau_k - np.minimum.accumulate(tau_k)
    rises = np.nonzero(above > 1e-6)[0]
    if rises.size:
        assert not plan.relief_monotone
        assert plan.tau_k_rise_t == pytest.approx(plan.t[rises[0]], abs=1e-12)
    else:
        assert plan.relief_monotone and plan.tau_k_rise_t is None
    steps = np.max(np.abs(np.diff(plan.tau, axis=0)), axis=1)
    if plan.rate_violation_t is None:
        assert steps.max() <= lim.tau_rate * lim.dt + 1e-6
    others = np.arange(m) != k
    short = plan.margin_short_t
    keep = plan.t < (math.inf if short is None else short)
    assert np.all(plan.tau[keep][:, others] >= lo[others] + lim.margin - 1e-9)
    assert np.all(plan.tau[keep][:, others] <= hi[others] - lim.margin + 1e-9)
    if short is not None:  # really short there: the LP with the margin is infeasible
        i = int(np.nonzero(~keep)[0][0])
        W = _wrench_matrix(geo, plan.pose[i])
        w = _inertial(geo, plan.pose[i], plan.acceleration[i])
        assert math.isnan(_lp_min_tau_k_margin(W, w, lo.copy(), hi.copy(), k, lim.margin))
    # relief at once: tau_k <= max(ramp from the flag at relief_rate, the suffix max of
    # the LP's min tau_k (with the margin where kept)); every sample, or every stride-th
    step = stride or 1
    idx = np.arange(0, plan.samples, step)
    mu = np.empty(idx.size)
    for n, i in enumerate(idx):
        W = _wrench_matrix(geo, plan.pose[i])
        w = _inertial(geo, plan.pose[i], plan.acceleration[i])
        v = _lp_min_tau_k_margin(W, w, lo.copy(), hi.copy(), k, lim.margin if keep[i] else 0.0)
        mu[n] = max(v, lo[k])
    need = np.maximum.accumulate(mu[::-1])[::-1]
    ramp = tau_k[0] - plan.relief_rate * plan.t[idx]
    slack = 1e-5 if step == 1 else 0.05 * step  # between strided samples mu moves
    if plan.relief_monotone:
        assert np.all(tau_k[idx] <= np.maximum(ramp, need) + slack), np.max(
            tau_k[idx] - np.maximum(ramp, need)
        )


def _in_rsfw_lp(geo, pose, k) -> bool:
    """Feasible with tau_k = 0 and the other cables within their bounds (static)."""
    W = _wrench_matrix(geo, np.asarray(pose, dtype=float))
    w = _inertial(geo, np.asarray(pose, dtype=float), np.zeros(3))
    m = W.shape[1]
    lo = np.broadcast_to(geo["t_min"], (m,))
    hi = np.broadcast_to(geo["t_max"], (m,))
    bounds = [(float(lo[i]), float(hi[i])) for i in range(m)]
    bounds[k] = (0.0, 0.0)
    res = linprog(np.zeros(m), A_eq=W, b_eq=-w, bounds=bounds, method="highs")
    return res.status == 0


@pytest.fixture(scope="module")
def geo() -> dict:
    return _craft_file()


@pytest.mark.parametrize(("pose", "cable"), OUTSIDE)
def test_plan_outside_rsfw_satisfies_every_constraint(craft, geo, pose, cable):
    assert not _in_rsfw_lp(geo, pose, cable - 1)  # the case the planner is for
    plan = plan_retreat(craft, pose, cable, COARSE)
    assert plan.moved and plan.path_length > 0
    _check_plan(plan, geo, COARSE)
    assert _in_rsfw_lp(geo, plan.target_pose, cable - 1)
    # the motion really needs the inertial wrench: the check is not vacuous
    assert np.abs(plan.acceleration).max() > 0.1


def test_asymmetric_tilted_robot_with_an_offset_centre_of_mass(asym):
    # the geometry as data (not through cdpr_ws.model): the moment of the inertial
    # force about P, (R c) x m (g - a), is non-zero here
    geo = {
        "a": np.array(asym.a),
        "b": np.array(asym.b),
        "mass": asym.mass,
        "com": np.array(asym.com),
        "g": asym.gravity,
        "t_min": np.array(asym.t_min),
        "t_max": np.array(asym.t_max),
    }
    lim = RetreatLimits(dt=0.01, target_step=0.1)
    pose = [1.935, 1.942, 0.982, 0.05, -0.03, 0.08]
    assert not _in_rsfw_lp(geo, pose, 1)
    plan = plan_retreat(asym, pose, 2, lim)
    assert plan.moved
    _check_plan(plan, geo, lim)
    assert _in_rsfw_lp(geo, plan.target_pose, 1)


def test_a_grid_path_where_no_straight_line_is_feasible(craft, geo):
    # near the top of the SFW, above cable 7's corner: every straight line to the 64
    # nearest RSFW_7 targets leaves the SFW (found in the study), the grid path does not
    pose, cable = [3.253163, 0.308684, 2.5, 0, 0, 0], 7
    lim = RetreatLimits(dt=0.01)
    plan = plan_retreat(craft, pose, cable, lim)
    assert plan.waypoints.shape[0] > 2  # more than one segment
    _check_plan(plan, geo, lim)
    assert _in_rsfw_lp(geo, plan.target_pose, cable - 1)
    # each corner is passed at rest (rest-to-rest segments): the nearest sample, within
    # dt / 2 of the stop, is within j dt^3 / 48 of it and moves at most j dt^2 / 8
    j = lim.j_max
    for corner in plan.waypoints[1:-1]:
        i = int(np.argmin(np.linalg.norm(plan.pose[:, :3] - corner[:3], axis=1)))
        assert np.linalg.norm(plan.pose[i, :3] - corner[:3]) <= j * lim.dt**3 / 48 + 1e-12
        assert np.linalg.norm(plan.velocity[i]) <= j * lim.dt**2 / 8 + 1e-12


def test_plan_at_the_default_period_is_released_and_consistent(craft, geo):
    lim = RetreatLimits()
    plan = plan_retreat(craft, OUTSIDE[0][0], OUTSIDE[0][1], lim)
    _check_plan(plan, geo, lim)
    assert lim.dt == 0.001


def test_inside_rsfw_is_a_plain_release_without_motion(craft, geo):
    pose = [2.5, 3.0, 0.5, 0, 0, 0]  # the paper's pose: cable 1 can be released there
    assert _in_rsfw_lp(geo, pose, 0)
    plan = plan_retreat(craft, pose, 1, COARSE)
    assert plan.found and not plan.moved and plan.path_length == 0.0
    assert np.all(plan.pose == np.asarray(pose, dtype=float))
    assert np.all(plan.acceleration == 0) and np.all(plan.velocity == 0)
    # relief at once: the bound falls from the flag tension at the relief rate, 0.9
    # tau_rate / C with C = max_i |N_i . N_k| / |N_k|^2 from numpy's null space of W
    W = _wrench_matrix(geo, np.asarray(pose, dtype=float))
    nb = np.linalg.svd(W)[2][6:].T  # (8, 2) orthonormal null-space basis
    c = max(1.0, np.max(np.abs(nb @ nb[0])) / (nb[0] @ nb[0]))
    assert plan.relief_rate == pytest.approx(0.9 * COARSE.tau_rate / c, rel=1e-9)
    tau0 = plan.tau[0, 0]
    expected = np.maximum(tau0 - plan.relief_rate * plan.t, 0.0)
    assert np.allclose(plan.t_max_k[1:], expected[1:], atol=1e-9)
    assert plan.duration == pytest.approx(0.2)
    assert plan.time_to_release <= tau0 / plan.relief_rate + COARSE.dt + 1e-12
    assert plan.time_to_release < 0.05  # the trapezoid's rise took 0.2 s
    _check_plan(plan, geo, COARSE)


def test_time_law_is_the_double_s_closed_form():
    # a long move reaches v, a and j: T = L / v + v / a + a / j (zero boundary speeds)
    L, v, a, j = 3.0, 0.5, 2.0, 20.0
    durations, _, states = double_s(L, v, a, j)
    assert durations.sum() == pytest.approx(L / v + v / a + a / j, rel=1e-12)
    assert states[-1] == pytest.approx([L, 0.0, 0.0], abs=1e-12)
    # a short move reaches neither v nor a: four jerk phases of (L / 2j)^(1/3)
    L = 1e-3
    durations, _, states = double_s(L, v, a, j)
    assert durations.sum() == pytest.approx(4 * (L / (2 * j)) ** (1 / 3), rel=1e-12)
    assert states[-1] == pytest.approx([L, 0.0, 0.0], abs=1e-15)


def test_retreat_is_faster_with_larger_limits(craft):
    pose, cable = OUTSIDE[0]
    slow = plan_retreat(craft, pose, cable, RetreatLimits(dt=0.01, v_max=0.25))
    fast = plan_retreat(craft, pose, cable, RetreatLimits(dt=0.01, v_max=1.0))
    assert slow.found and fast.found
    assert fast.time_to_release < slow.time_to_release


def test_half_f_adm_level_comes_from_the_detection_threshold(craft):
    from cdpr_ws.collision import delta_tau_paper

    plan = plan_retreat(craft, *OUTSIDE[0], COARSE)
    tau_ff = plan.tau[0, 0]
    # the mid-point model: tau_adm = tau_ff + dtau(tau_ff, 19.95 N, ES = 625 N)
    tau_adm = tau_ff + float(delta_tau_paper(tau_ff, 0.0007 * 0.015 * 190e4, 625.0))
    assert plan.tau_half == pytest.approx(tau_adm / 2, rel=1e-12)
    j = round(plan.time_to_half_f_adm / COARSE.dt)
    assert np.all(plan.tau[j:, 0] <= plan.tau_half)
    assert j == 0 or plan.tau[j - 1, 0] > plan.tau_half
    assert plan.time_to_half_f_adm <= plan.time_to_release


def test_no_target_within_reach_is_a_result_with_a_reason(craft):
    plan = plan_retreat(craft, *OUTSIDE[0], RetreatLimits(dt=0.01, max_distance=0.05))
    assert not plan.found
    assert "RSFW_1" in plan.reason and "0.05 m" in plan.reason and "\n" not in plan.reason
    assert plan.target_pose is None
    with pytest.raises(NoRetreatError, match="RSFW_1") as err:
        plan.require()
    assert isinstance(err.value, CdprError)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"v_max": -1.0}, "v_max"),
        ({"v_max": float("nan")}, "v_max"),
        ({"a_max": 1e6}, "a_max"),
        ({"j_max": 0.0}, "j_max"),
        ({"dt": 1.0}, "dt"),
        ({"target_step": 1e-4}, "target_step"),
        ({"candidates": 0}, "candidates"),
        ({"max_distance": -1.0}, "max_distance"),
    ],
)
def test_absurd_limits_are_input_errors(kwargs, match):
    with pytest.raises(InputError, match=match) as err:
        RetreatLimits(**kwargs)
    assert "\n" not in str(err.value)


def test_bad_pose_and_cable_are_input_errors(craft):
    with pytest.raises(InputError, match="outside the SFW"):
        plan_retreat(craft, [1.8, 2.1, 2.7, 0, 0, 0], 1)  # just under the frame
    with pytest.raises(InputError, match="cable"):
        plan_retreat(craft, [2.5, 3.0, 0.5, 0, 0, 0], 9)
    with pytest.raises(InputError, match="pose"):
        plan_retreat(craft, [2.5, 3.0, 0.5], 1)


def test_outputs_have_the_columns_and_round_trip(craft, tmp_path):
    import csv
    import json

    plan = plan_retreat(craft, *OUTSIDE[1], RetreatLimits(dt=0.02))
    path = plan.save(tmp_path / "r.csv")
    rows = list(csv.reader(line for line in path.open() if not line.startswith("#")))
    head = rows[0]
    for name in ("t", "x", "y", "z", "roll", "pitch", "yaw", "t_max_k", "tau_1", "tau_8"):
        assert name in head
    assert len(rows) == plan.samples + 1
    got = np.array([float(v) for v in rows[-1][head.index("x") : head.index("yaw") + 1]])
    assert np.array_equal(got, plan.pose[-1])
    data = json.loads(plan.save(tmp_path / "r.json").read_text())
    keys = {"found", "target_pose", "duration", "time_to_release", "time_to_half_f_adm"}
    keys |= {"path_length", "max_tension", "min_tau_k"}
    assert keys <= set(data["retreat"])
    assert data["retreat"]["min_tau_k"] >= 0.0  # clamped: no -1e-15 N
    with pytest.raises(InputError, match="format"):
        plan.save(tmp_path / "r.txt")


@settings(
    max_examples=6,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    x=st.floats(0.5, 3.2),
    y=st.floats(0.5, 3.8),
    z=st.floats(0.2, 2.0),
    cable=st.integers(1, 8),
)
def test_any_sfw_start_gives_a_consistent_plan(craft, geo, x, y, z, cable):
    pose = [x, y, z, 0.0, 0.0, 0.0]
    lim = RetreatLimits(dt=0.01)
    try:
        plan = plan_retreat(craft, pose, cable, lim)
    except InputError as err:
        assert "outside the SFW" in str(err)
        return
    if plan.found:
        _check_plan(plan, geo, lim)
        assert _in_rsfw_lp(geo, plan.target_pose, cable - 1)
    else:
        assert plan.reason


# ------------------------------------------------------------- cdpr-ws release --retreat
def _cli(*argv: str, cwd: Path | None = None):
    """The real command in a subprocess (exit code, stdout, stderr as a user sees them)."""
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "cdpr_ws", "release", *argv],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
    )


def _cli_here(capsys, *argv: str) -> tuple[int, str, str]:
    """The same command in this process (cheaper: no interpreter start, warm caches)."""
    from cdpr_ws.cli import main

    try:
        code = main(["release", *argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


POSE_ARGS = ["--pose", "1", "1", "0.5", "0", "0", "0", "--cable", "1"]


def test_cli_retreat_writes_the_plan_and_its_json(tmp_path, geo):
    import csv
    import json

    out = tmp_path / "retreat.csv"
    res = _cli(*POSE_ARGS, "--retreat", "--dt", "0.01", "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    r = s["retreat"]
    assert r["found"] is True and s["found_all"] is True and s["inside_rsfw"] is False
    for key in ("target_pose", "duration", "time_to_release", "time_to_half_f_adm"):
        assert r[key] is not None
    assert r["path_length"] > 0 and r["max_tension"] <= 80.0 + 1e-9
    assert r["min_tau_k"] == 0.0
    assert _in_rsfw_lp(geo, r["target_pose"], 0)
    rows = list(csv.reader(line for line in out.open() if not line.startswith("#")))
    head = rows[0]
    # the release's column set (tests/test_plan_table.py): t, s, t_max_k, tau, ..., pose
    want = ["t", "t_max_k", *[f"tau_{i}" for i in range(1, 9)]]
    want += ["x", "y", "z", "roll", "pitch", "yaw"]
    assert want == [h for h in head if h in want]
    last = rows[-1]
    assert [float(last[head.index(c)]) for c in ("x", "y", "z")] == pytest.approx(
        r["target_pose"][:3], abs=1e-12
    )
    assert float(last[head.index("t")]) == pytest.approx(r["duration"], abs=1e-12)
    # the tensions of the file satisfy Newton with the inertial wrench (independent W)
    t = np.array([float(row[0]) for row in rows[1:]])
    xyz = np.array([[float(row[head.index(c)]) for c in ("x", "y", "z")] for row in rows[1:]])
    acc = np.gradient(np.gradient(xyz, t, axis=0), t, axis=0)
    i = len(rows) // 3
    tau = np.array([float(rows[i + 1][head.index(f"tau_{c}")]) for c in range(1, 9)])
    pose = np.concatenate([xyz[i], [0.0, 0.0, 0.0]])
    # central differences of a 10 ms grid: the acceleration is approximate, the force
    # balance holds to m |a error|, well under a newton
    assert _newton_residual(geo, pose, acc[i], tau) < 0.5


def test_cli_retreat_inside_rsfw_is_a_plain_release(capsys):
    import json

    code, out, err = _cli_here(
        capsys, "--pose", "2.5", "3", "0.5", "0", "0", "0", "--cable", "1", "--retreat", "--json"
    )
    assert code == 0, err
    r = json.loads(out)["retreat"]
    assert r["moved"] is False and r["path_length"] == 0.0
    assert r["target_pose"] == [2.5, 3.0, 0.5, 0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--vmax", "-1"], "v_max"),
        (["--amax", "1e9"], "a_max"),
        (["--jmax", "nan"], "jmax"),
        (["--partial"], "exclude"),
        (["--out", "x.npz"], ".csv or .json"),
    ],
)
def test_cli_retreat_bad_input_is_one_line_and_exit_2(capsys, tmp_path, monkeypatch, extra, match):
    monkeypatch.chdir(tmp_path)
    code, out, err = _cli_here(capsys, *POSE_ARGS, "--retreat", "--dt", "0.01", *extra)
    assert code == 2 and out == ""
    assert match in err and err.count("\n") == 1
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []


def test_cli_retreat_pose_outside_the_sfw_is_exit_2(tmp_path):
    out = tmp_path / "r.csv"
    res = _cli(
        "--pose", "1.8", "2.1", "2.7", "0", "0", "0", "--cable", "1", "--retreat", "--out", str(out)
    )
    assert res.returncode == 2 and "outside the SFW" in res.stderr
    assert res.stderr.count("\n") == 1 and not out.exists()


def test_cli_limits_need_retreat(capsys):
    code, _, err = _cli_here(capsys, *POSE_ARGS, "--vmax", "1")
    assert code == 2 and "--vmax needs --retreat" in err


def _heavy_craft_file(tmp_path: Path) -> Path:
    """CRAFT with a 35 kg platform: its SFW is not empty, but no pose of it lets cable 1
    go slack (RSFW_1 is empty), so no retreat target exists."""
    text = CRAFT_FILE.read_text()
    assert "mass = 10.0" in text
    path = tmp_path / "heavy.toml"
    path.write_text(text.replace("mass = 10.0", "mass = 35.0", 1))
    return path


def test_no_target_anywhere_is_found_false(tmp_path):
    from cdpr_ws.robot import load_robot

    heavy = load_robot(_heavy_craft_file(tmp_path))
    plan = plan_retreat(heavy, [1.85, 2.13, 0.5, 0, 0, 0], 1, RetreatLimits(dt=0.01))
    assert not plan.found and "no pose of RSFW_1" in plan.reason
    assert plan.min_tau_k_start > 0  # a partial release in place is all that is left


def test_cli_no_reachable_target_is_exit_1_with_its_json_and_writes_nothing(tmp_path):
    heavy = _heavy_craft_file(tmp_path)
    out = tmp_path / "r.json"
    res = _cli(
        "--pose",
        "1.85",
        "2.13",
        "0.5",
        "0",
        "0",
        "0",
        "--cable",
        "1",
        "--retreat",
        "--robot",
        str(heavy),
        "--out",
        str(out),
        "--json",
    )
    # "no retreat exists" is a result, like an infeasible in-place release (exit 1),
    # not bad input (exit 2): a supervisor reads the reason from the JSON
    assert res.returncode == 1, res.stderr
    data = json.loads(res.stdout)
    assert data["found_all"] is False and data["retreat"]["found"] is False
    assert "no pose of RSFW_1" in data["retreat"]["reason"]
    assert data["outputs"] == [] and data["min_tau_k"] > 0
    assert "no pose of RSFW_1" in res.stderr and res.stderr.count("\n") == 1
    assert not out.exists()
