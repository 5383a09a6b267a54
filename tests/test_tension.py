"""Tension distribution: the exact polygon method against the cvxpy/Clarabel QP reference,
and both against the equations (residual, bounds, optimality)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from cdpr_ws.errors import InputError, UnknownNameError
from cdpr_ws.lambda_space import halfplanes
from cdpr_ws.robot import Robot
from cdpr_ws.tension import build_problem, solve_problem, solve_tensions
from cdpr_ws.tension.realtime import RealtimeSolver

from .conftest import random_poses


def _check_solution(res, problem, tol_res=1e-8, tol_bound=1e-9):
    f = res.found
    assert np.all(res.residual[f] <= tol_res)
    assert np.all(res.tau[f] >= problem.t_min[f] - tol_bound)
    assert np.all(res.tau[f] <= problem.t_max[f] + tol_bound)


def _boundary_poses(robot, n, seed):
    """Poses within 1e-4 m of the SFW boundary, on both sides, found by bisection."""
    rng = np.random.default_rng(seed)
    cand = random_poses(robot, 4000, seed=seed, angle=0.2, margin=-0.3)
    found = solve_tensions(robot, cand).found
    inside, outside = cand[found], cand[~found]
    i = rng.integers(0, len(inside), n)
    j = rng.integers(0, len(outside), n)
    lo, hi = inside[i].copy(), outside[j].copy()
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        f = solve_tensions(robot, mid).found
        lo[f], hi[~f] = mid[f], mid[~f]
    d = hi - lo
    d /= np.linalg.norm(d[:, :3], axis=1, keepdims=True)
    side = np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
    return lo + side * 1e-4 * d


@pytest.fixture(scope="module")
def comparison_set(craft, asym):
    """>= 1,000 (robot, poses, bounds) problems: random, random bounds, near-boundary."""
    rng = np.random.default_rng(11)
    sets = []
    p = random_poses(craft, 400, seed=1, angle=0.3, margin=-0.2)
    sets.append((craft, p, None, None))
    lo = rng.uniform(0, 15, (300, 8))
    hi = lo + rng.uniform(2, 70, (300, 8))
    sets.append((craft, random_poses(craft, 300, seed=2, angle=0.2), lo, hi))
    sets.append((craft, _boundary_poses(craft, 200, seed=3), None, None))
    # the whole exit-point box, where many optima sit at vertices with two slack cables
    sets.append((craft, random_poses(craft, 300, seed=21, angle=0.15, margin=0.0), None, None))
    sets.append((asym, random_poses(asym, 200, seed=4, angle=0.2), None, None))
    sets.append((asym, _boundary_poses(asym, 100, seed=5), None, None))
    return sets


def test_polygon_equals_qp_on_1000_poses(comparison_set):
    total = feasible = infeasible = 0
    for robot, poses, lo, hi in comparison_set:
        prob = build_problem(robot, poses, t_min=lo, t_max=hi)
        a = solve_problem(prob, "polygon")
        b = solve_problem(prob, "qp")
        np.testing.assert_array_equal(a.found, b.found)
        f = a.found
        assert np.abs(a.tau[f] - b.tau[f]).max() <= 1e-6
        _check_solution(a, prob)
        _check_solution(b, prob)
        assert np.all(np.isnan(a.tau[~f])) and np.all(np.isnan(b.tau[~f]))
        total += len(poses)
        feasible += int(f.sum())
        infeasible += int((~f).sum())
    assert total >= 1000
    assert feasible > 300 and infeasible > 100  # both outcomes are exercised


def test_near_boundary_set_really_is_near_the_boundary(craft):
    poses = _boundary_poses(craft, 50, seed=9)
    found = solve_tensions(craft, poses).found
    assert 0.2 < found.mean() < 0.8


def test_pinv_solution_and_flag(craft):
    poses = random_poses(craft, 300, seed=6, angle=0.2)
    res = solve_tensions(craft, poses, method="pinv")
    W = build_problem(craft, poses).W
    w = build_problem(craft, poses).w_ext
    ref = -np.einsum("nij,nj->ni", np.linalg.pinv(W), w)
    np.testing.assert_allclose(res.tau, ref, atol=1e-9)
    within = np.all((ref >= -1e-9) & (ref <= 80 + 1e-9), axis=1)
    np.testing.assert_array_equal(res.found, within)
    # where lam = 0 is feasible it is also the polygon optimum
    pol = solve_tensions(craft, poses[within], method="polygon")
    np.testing.assert_allclose(pol.tau, res.tau[within], atol=1e-9)


def test_release_bound_sequence_at_paper_pose(craft):
    """Paper section 6.2: lowering t_max,1 to 0 at p = [2.5, 3, 0.5, 0, 0, 0] stays feasible,
    tau_1 follows the bound once it is below the lambda = 0 tension, and ends at 0."""
    pose = np.array([2.5, 3.0, 0.5, 0, 0, 0])
    tau0 = solve_tensions(craft, pose, method="pinv").tau[0, 0]
    bounds = np.linspace(80, 0, 81)
    hi = np.tile(craft.t_max, (81, 1))
    hi[:, 0] = bounds
    res = solve_tensions(craft, np.tile(pose, (81, 1)), t_max=hi)
    assert res.found.all()
    below = bounds < tau0
    np.testing.assert_allclose(res.tau[below, 0], bounds[below], atol=1e-9)
    np.testing.assert_allclose(res.tau[~below, 0], tau0, atol=1e-9)
    assert res.tau[-1, 0] == pytest.approx(0.0, abs=1e-9)
    assert res.active_constraints(80)[:2] == [(1, "lower"), (1, "upper")]


def test_infinite_upper_bounds(craft):
    poses = random_poses(craft, 100, seed=8)
    prob = build_problem(craft, poses, t_max=np.inf)
    a, b = solve_problem(prob, "polygon"), solve_problem(prob, "qp")
    np.testing.assert_array_equal(a.found, b.found)
    assert np.abs(a.tau[a.found] - b.tau[a.found]).max() < 1e-6


def test_explicit_external_wrench(craft):
    pose = np.array([1.8, 2.1, 1.2, 0, 0, 0])
    g = solve_tensions(craft, pose)
    same = solve_tensions(craft, pose, w_ext=[0, 0, -craft.mass * craft.gravity, 0, 0, 0])
    np.testing.assert_allclose(same.tau, g.tau, atol=1e-12)
    pushed = solve_tensions(craft, pose, w_ext=[5.0, 0, -98.1, 0, 0, 1.0])
    _check_solution(pushed, build_problem(craft, pose, w_ext=[5.0, 0, -98.1, 0, 0, 1.0]))
    assert not np.allclose(pushed.tau, g.tau)


def test_qp_for_other_redundancy_against_scipy(craft):
    """A 9-cable robot (r = 3): only the QP applies; compare it with SLSQP."""
    a = np.vstack([craft.a, [1.9, 0.0, 2.78]])
    b = np.vstack([craft.b, [0.0, -0.17, 0.09]])
    robot = Robot(name="nine", a=a, b=b, mass=10.0, t_min=0.0, t_max=80.0)
    poses = np.array(
        [[2.5, 3.0, 0.5, 0.05, 0, 0.1], [1.9, 2.1, 1.5, 0, 0, 0], [0.8, 0.7, 0.8, 0, 0.1, -0.2]]
    )
    res = solve_tensions(robot, poses)
    assert res.method == "qp" and res.found.all()
    prob = build_problem(robot, poses)
    for k in range(3):
        W, w = prob.W[k], prob.w_ext[k]
        ref = minimize(
            lambda t: t @ t,
            np.full(9, 20.0),
            jac=lambda t: 2 * t,
            method="SLSQP",
            bounds=[(0, 80)] * 9,
            constraints={
                "type": "eq",
                "fun": lambda t, W=W, w=w: W @ t + w,
                "jac": lambda t, W=W: W,
            },
            options={"ftol": 1e-14, "maxiter": 500},
        )
        assert ref.success
        np.testing.assert_allclose(res.tau[k], ref.x, atol=1e-4)
    with pytest.raises(InputError, match="redundancy"):
        solve_tensions(robot, poses, method="polygon")


def test_realtime_solver_matches_batch(craft):
    rng = np.random.default_rng(12)
    poses = random_poses(craft, 400, seed=13, angle=0.2)
    lo = rng.uniform(0, 10, (400, 8))
    hi = lo + rng.uniform(3, 70, (400, 8))
    ref = solve_tensions(craft, poses, t_min=lo, t_max=hi)
    solver = RealtimeSolver(craft)
    for k in range(400):
        out = solver.solve(poses[k], lo[k], hi[k])
        assert out.found == ref.found[k]
        if out.found:
            np.testing.assert_allclose(out.tau, ref.tau[k], atol=1e-9)
            np.testing.assert_allclose(out.W @ out.tau + out.w_ext, 0, atol=1e-9)
    assert 0.05 < ref.found.mean() < 0.95


_LEAN: dict = {}


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    gravity=st.booleans(),
    path=st.sampled_from(["fast", "robust", "slow"]),
)
def test_realtime_solve_tau_is_solve(craft, seed, gravity, path):
    """solve_tau (the controller's lean call) gives solve()'s tau and found, bit for
    bit, with gravity or a given wrench, on the fast, the robust (Householder) and the
    numpy path (forced by an err output at or above DECOMP_TOL), NaN inputs included."""
    solver = _LEAN.setdefault("solver", RealtimeSolver(craft))
    rng = np.random.default_rng(seed)
    pose = random_poses(craft, 1, seed=seed % 1000, angle=0.2)[0]
    lo = rng.uniform(0, 10, 8)
    hi = lo + rng.uniform(3, 70, 8)
    if rng.random() < 0.1:
        pose[rng.integers(6)] = np.nan
    w = None if gravity else rng.normal(0.0, 30.0, 6) + np.array([0, 0, -150.0, 0, 0, 0])
    triggers = (solver._trigger, solver._robust_trigger)

    def bad_err(out):
        def trigger(out=out, inner=triggers[out is solver._robust_out]):
            inner()
            out[7][0] = 1.0  # the decomposition called inaccurate

        return trigger

    try:
        if path in ("robust", "slow"):
            solver._trigger = bad_err(solver._out)
        if path == "slow":
            solver._robust_trigger = bad_err(solver._robust_out)
        res = solver.solve(pose, lo, hi, w)
        tau, found = solver.solve_tau(pose, lo, hi, w)
    finally:
        solver._trigger, solver._robust_trigger = triggers
    assert found == res.found
    np.testing.assert_array_equal(tau, res.tau)


def test_realtime_interpreted_fallback_agrees(craft):
    """The interpreted (not compiled) real-time function gives the same tensions."""
    poses = random_poses(craft, 30, seed=14, angle=0.2)
    hi = np.tile(craft.t_max, (30, 1))
    hi[:, 0] = np.linspace(0, 80, 30)
    ref = solve_tensions(craft, poses, t_max=hi)
    solver = RealtimeSolver(craft, codegen=False)
    assert not solver.codegen_used
    for k in range(30):
        out = solver.solve(poses[k], t_max=hi[k])
        assert out.found == ref.found[k]
        if out.found:
            np.testing.assert_allclose(out.tau, ref.tau[k], atol=1e-9)


def test_result_diagnostics(craft):
    pose = np.array([2.5, 3.0, 0.5, 0, 0, 0])
    hi = craft.t_max.copy()
    hi[0] = 3.0
    res = solve_tensions(craft, pose, t_max=hi)
    assert res.active_constraints(0) == [(1, "upper")]
    assert res.method == "polygon" and res.solve_time > 0 and len(res) == 1
    np.testing.assert_allclose(res.primal_residual(), res.residual)


def test_bad_inputs(craft):
    with pytest.raises(UnknownNameError, match="available: auto, pinv, polygon, qp"):
        solve_tensions(craft, [2, 2, 1, 0, 0, 0], method="simplex")
    with pytest.raises(InputError, match="t_min > t_max for cable 3"):
        solve_tensions(craft, [2, 2, 1, 0, 0, 0], t_min=[0, 0, 50, 0, 0, 0, 0, 0], t_max=40.0)
    with pytest.raises(InputError, match="broadcast"):
        solve_tensions(craft, [2, 2, 1, 0, 0, 0], t_max=[1, 2, 3])
    with pytest.raises(InputError, match="w_ext"):
        solve_tensions(craft, [2, 2, 1, 0, 0, 0], w_ext=[0, 0, np.nan, 0, 0, 0])


def _reference_min_norm(a, c, tol):
    """Least-norm point of {lam : a lam <= c} by brute force over a complete candidate
    set: the origin, the foot of the perpendicular on every line and every pairwise
    intersection (the projection of the origin onto a polygon is one of these, also
    when the polygon is a segment or a point). Returns (|lam|^2, lam) or (inf, None)."""
    cand = [np.zeros(2)]
    for i in range(a.shape[0]):
        n2 = a[i] @ a[i]
        if n2 > 0:
            cand.append(a[i] * c[i] / n2)
        for j in range(i + 1, a.shape[0]):
            mat = np.array([a[i], a[j]])
            if abs(np.linalg.det(mat)) > 1e-12 * np.sqrt(n2 * (a[j] @ a[j])):
                cand.append(np.linalg.solve(mat, [c[i], c[j]]))
    cand = np.array(cand)
    feas = np.all(cand @ a.T - c <= tol, axis=1)
    if not feas.any():
        return np.inf, None
    norms = np.einsum("ij,ij->i", cand[feas], cand[feas])
    return float(norms.min()), cand[feas][np.argmin(norms)]


@settings(max_examples=120, deadline=None)
@given(
    x=st.floats(1.4, 2.4),
    y=st.floats(1.6, 2.8),
    z=st.floats(0.4, 1.6),
    ang=st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3),
    lo=st.lists(st.floats(0.0, 5.0), min_size=8, max_size=8),
    width=st.lists(st.floats(30.0, 80.0), min_size=8, max_size=8),
    flat=st.lists(st.integers(0, 7), max_size=2, unique=True),
    pick=st.integers(0, 2**31),
)
def test_property_polygon_is_feasible_and_optimal(craft, x, y, z, ang, lo, width, flat, pick):
    """Any returned tau balances the platform within bounds and is the least-norm point
    of the polygon, checked against a brute-force candidate reference; where the polygon
    has an interior, also against a dense sample of it. Up to two cables get zero width
    (``flat``): a segment or a point, where the sample holds no feasible point, so the
    brute-force reference is what checks those cases. The ``event`` lines count the
    examples per branch (``pytest --hypothesis-show-statistics``)."""
    pose = np.array([x, y, z, *ang])
    t_min = np.array(lo)
    t_max = t_min + np.array(width)
    rng = np.random.default_rng(0)
    lam = rng.uniform(-150, 150, (20000, 2))

    def sample(prob):
        dec = prob.decomposition()
        tau = dec.tau_p[0] + lam @ dec.N[0].T
        return tau, np.all((tau >= t_min - 1e-12) & (tau <= t_max + 1e-12), axis=1)

    if flat:
        # zero width, a segment (one cable) or a point (two): held at the tensions of
        # a sampled feasible point of the full polygon, when there is one, so that the
        # degenerate polygon is not empty
        tau, feas = sample(build_problem(craft, pose, t_min=t_min, t_max=t_max))
        hits = np.nonzero(feas)[0]
        value = tau[hits[pick % hits.size], flat] if hits.size else t_min[flat]
        t_min[flat] = t_max[flat] = value
    prob = build_problem(craft, pose, t_min=t_min, t_max=t_max)
    res = solve_problem(prob, "polygon")
    _check_solution(res, prob)
    dec = prob.decomposition()
    assert dec.ok[0]
    a, c = halfplanes(dec.tau_p, dec.N, t_min[None], t_max[None])
    ref_n2, ref_lam = _reference_min_norm(a[0], c[0], tol=1e-10)
    tau, feas = sample(prob)
    if res.found[0]:
        got = res.lam[0] @ res.lam[0]
        # the reference (feasible to 1e-10 N) bounds the optimum from below, and is
        # itself feasible: got must equal it
        assert ref_lam is not None
        assert got == pytest.approx(ref_n2, rel=1e-7, abs=1e-6)
        np.testing.assert_allclose(res.lam[0], ref_lam, atol=1e-5)
        norms = np.einsum("ij,ij->i", tau[feas], tau[feas])
        assert norms.size == 0 or norms.min() >= res.tau[0] @ res.tau[0] - 1e-7
        if flat:
            event(f"found, zero area ({len(flat)} cable(s) with t_max = t_min)")
        else:
            event("found, positive area")
    else:
        event(f"not found, {len(flat)} zero-width cable(s)")
        assert not feas.any()
        assert ref_lam is None, f"reference found lam = {ref_lam} feasible to 1e-10 N"


@settings(max_examples=40, deadline=None)
@given(scale=st.floats(0.0, 1.0), k=st.integers(0, 7))
def test_property_lowering_one_bound_never_lowers_the_norm(craft, scale, k):
    """Shrinking the feasible set can only increase the optimal |tau|."""
    pose = np.array([1.9, 2.2, 1.0, 0, 0, 0])
    full = solve_tensions(craft, pose)
    hi = craft.t_max.copy()
    hi[k] = scale * 80.0
    part = solve_tensions(craft, pose, t_max=hi)
    if part.found[0]:
        assert part.tau[0] @ part.tau[0] >= full.tau[0] @ full.tau[0] - 1e-9


def test_rank_deficient_platform_methods_agree():
    """A rod platform (all anchors on one line): W has rank 5 at every pose, so there is
    no 2-D lambda-space. The polygon method must still agree with the QP."""
    a = [
        [0, 0, 3],
        [4, 0, 3],
        [4, 4, 3],
        [0, 4, 3],
        [2, -0.5, 3.2],
        [4.5, 2, 3.1],
        [2, 4.5, 2.9],
        [-0.5, 2, 3.0],
    ]
    b = [
        [-0.2, 0, 0],
        [0.2, 0, 0],
        [0.25, 0, 0],
        [-0.25, 0, 0],
        [0.1, 0, 0],
        [0.3, 0, 0],
        [-0.1, 0, 0],
        [-0.3, 0, 0],
    ]
    robot = Robot(name="rod", a=a, b=b, mass=5.0, t_max=200.0)
    poses = np.array([[2.0, 2.0, 1.0, 0, 0, 0], [1.5, 2.5, 1.5, 0, 0, 0], [2.2, 1.8, 0.8, 0, 0, 0]])
    prob = build_problem(robot, poses)
    assert not prob.decomposition().ok.any()
    a_, b_ = solve_problem(prob, "polygon"), solve_problem(prob, "qp")
    np.testing.assert_array_equal(a_.found, b_.found)
    assert np.abs(a_.tau[a_.found] - b_.tau[a_.found]).max() < 1e-6
    _check_solution(a_, prob)
    p = solve_problem(prob, "pinv")
    _check_solution(p, prob)


def test_realtime_solver_non_finite_inputs_are_infeasible(craft):
    solver = RealtimeSolver(craft)
    pose = np.array([2.5, 3.0, 0.5, 0, 0, 0])
    hi = craft.t_max.copy()
    hi[0] = np.nan
    assert not solver.solve(pose, t_max=hi).found
    assert not solver.solve(pose, t_min=np.full(8, np.nan)).found
    out = solver.solve(np.array([2.5, np.nan, 0.5, 0, 0, 0]))
    assert not out.found and np.isnan(out.tau).all()
    assert solver.solve(pose).found  # and it recovers on the next good input


def test_zero_length_cable_is_infeasible_not_an_error(craft):
    pose = np.concatenate([craft.a[0] - craft.b[0], [0, 0, 0]])  # B_1 on A_1
    res = solve_tensions(craft, pose)
    assert not res.found[0]


def test_problem_validation_errors():
    from cdpr_ws.tension import TensionProblem

    with pytest.raises(InputError, match="array of numbers"):
        TensionProblem(W="abc", w_ext=np.zeros(6), t_min=0, t_max=1)
    with pytest.raises(InputError, match="m >= 6"):
        TensionProblem(W=np.zeros((1, 6, 4)), w_ext=np.zeros(6), t_min=0, t_max=1)
    with pytest.raises(InputError, match=r"shape \(N, 6, m\)"):
        TensionProblem(W=np.zeros((6, 8)), w_ext=np.zeros(6), t_min=0, t_max=1)


def test_realtime_solver_on_release_segments_and_unbounded_sets(craft):
    """The release sequence (down to a segment at t_max,1 = 0) and infinite upper bounds:
    the compiled real-time solver equals the batched polygon method."""
    pose = np.array([2.5, 3.0, 0.5, 0, 0, 0])
    hi = np.tile(craft.t_max, (42, 1))
    hi[:41, 0] = np.linspace(80, 0, 41)
    hi[41] = np.inf
    ref = solve_tensions(craft, np.tile(pose, (42, 1)), t_max=hi)
    assert ref.found.all()
    solver = RealtimeSolver(craft)
    for k in range(42):
        out = solver.solve(pose, t_max=hi[k])
        assert out.found
        np.testing.assert_allclose(out.tau, ref.tau[k], atol=1e-9)
    assert solver.solve(pose, t_max=hi[40]).tau[0] == pytest.approx(0.0, abs=1e-9)


# ---------------------------------------------------------------- statuses
FEASIBLE_POSE = [2.5, 3.0, 0.5, 0.0, 0.0, 0.0]
FAR_POSE = [10.0, 10.0, 0.1, 0.0, 0.0, 0.0]  # far outside the frame: nothing holds it


def test_qp_iteration_limit_is_solver_stopped_not_infeasible(craft, monkeypatch):
    from cdpr_ws.tension import qp

    ok = solve_tensions(craft, FEASIBLE_POSE, method="qp")
    assert ok.found[0] and ok.status[0] == "optimal" and ok.solver_status[0] == "optimal"
    monkeypatch.setitem(qp.CLARABEL_SETTINGS, "max_iter", 1)
    res = solve_tensions(craft, [FEASIBLE_POSE, FEASIBLE_POSE], method="qp")
    assert not res.found.any()
    assert list(res.status) == ["solver_stopped", "solver_stopped"]
    assert list(res.solver_status) == ["user_limit", "user_limit"]
    assert np.isnan(res.tau).all()


def test_qp_certified_infeasible_is_infeasible(craft):
    res = solve_tensions(craft, FAR_POSE, method="qp")
    assert not res.found[0]
    assert res.status[0] == "infeasible" and res.solver_status[0] == "infeasible"


def test_qp_status_mapping_of_other_solver_statuses(craft, monkeypatch):
    """Every cvxpy status other than optimal/optimal_inaccurate/infeasible is a give-up;
    a cvxpy SolverError too (it is raised for Clarabel's NumericalError)."""
    import cvxpy as cp

    def fake_solve(status):
        def solve(self, *args, **kwargs):
            self._status = status
            return None

        return solve

    for status in ("infeasible_inaccurate", "user_limit", "unbounded_inaccurate"):
        monkeypatch.setattr(cp.Problem, "solve", fake_solve(status))
        monkeypatch.setattr(cp.Problem, "status", property(lambda self: self._status))
        res = solve_tensions(craft, FEASIBLE_POSE, method="qp")
        assert not res.found[0]
        assert (res.status[0], res.solver_status[0]) == ("solver_stopped", status)

    def raising(self, *args, **kwargs):
        raise cp.error.SolverError("Solver 'CLARABEL' failed.")

    monkeypatch.setattr(cp.Problem, "solve", raising)
    res = solve_tensions(craft, FEASIBLE_POSE, method="qp")
    assert (res.status[0], res.solver_status[0]) == ("solver_stopped", "solver_error")


def test_polygon_and_pinv_statuses(craft):
    poly = solve_tensions(craft, [FEASIBLE_POSE, FAR_POSE], method="polygon")
    assert list(poly.found) == [True, False]
    assert list(poly.status) == ["optimal", "infeasible"]
    assert list(poly.solver_status) == ["", ""]
    pinv = solve_tensions(craft, [FEASIBLE_POSE, FAR_POSE], method="pinv")
    assert list(pinv.found) == [True, False]
    assert list(pinv.status) == ["feasible", "infeasible"]


def test_cli_tensions_reports_a_solver_stop(craft, monkeypatch, capsys):
    import json

    from cdpr_ws.cli import main
    from cdpr_ws.cli.tensions import EXIT_SOLVER_STOPPED
    from cdpr_ws.tension import qp

    pose = [str(v) for v in FEASIBLE_POSE]
    assert main(["tensions", "--pose", *pose, "--method", "qp", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["found"], out["status"], out["solver_status"]) == (True, "optimal", "optimal")
    monkeypatch.setitem(qp.CLARABEL_SETTINGS, "max_iter", 1)
    code = main(["tensions", "--pose", *pose, "--method", "qp", "--json"])
    assert code == EXIT_SOLVER_STOPPED and code not in (0, 2)
    out = json.loads(capsys.readouterr().out)
    assert (out["found"], out["status"], out["solver_status"]) == (
        False,
        "solver_stopped",
        "user_limit",
    )
    assert main(["tensions", "--pose", *pose, "--method", "qp"]) == EXIT_SOLVER_STOPPED
    text = capsys.readouterr().out
    assert "solver stopped: iteration limit" in text
    assert "feasible: no" not in text


def test_realtime_solver_compiles_its_robust_path_too(craft, monkeypatch):
    """At poses where the fast symbolic decomposition is inaccurate (err >= DECOMP_TOL:
    W_a near-singular), the real-time solver takes its compiled Householder-QR
    function, not the numpy path, and agrees with the batched solver (which redoes
    such poses with numpy's QR)."""
    from cdpr_ws.lambda_space import DECOMP_TOL
    from cdpr_ws.model import get_model

    poses = random_poses(craft, 20000, seed=1, angle=0.5)
    err = get_model(craft).tda(poses)[-1]
    hard = poses[~(err < DECOMP_TOL)]
    assert hard.shape[0] >= 3  # there are such poses
    solver = RealtimeSolver(craft)
    assert solver.codegen_used

    def numpy_path(*a):
        raise AssertionError("the numpy path was taken")

    monkeypatch.setattr(solver, "_slow", numpy_path)
    ref = solve_tensions(craft, hard)
    hi = np.tile(craft.t_max, (hard.shape[0], 1))
    hi[:, 0] = 20.0  # and with a lowered bound
    ref_hi = solve_tensions(craft, hard, t_max=hi)
    for k in range(hard.shape[0]):
        for bound, r in ((craft.t_max, ref), (hi[k], ref_hi)):
            out = solver.solve(hard[k], t_max=bound)
            assert out.found == r.found[k]
            if out.found:
                np.testing.assert_allclose(out.tau, r.tau[k], atol=1e-9)
            W = get_model(craft).wrench_matrix(hard[k])[0]
            np.testing.assert_allclose(W @ out.N, 0, atol=1e-12)
            np.testing.assert_allclose(out.N.T @ out.N, np.eye(2), atol=1e-12)
