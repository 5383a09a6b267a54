"""The feasibility polygon (paper section 6.3, Fig. 24) against independent references.

References: an exact rational-arithmetic brute force (every pairwise line intersection
in fractions.Fraction, exact feasibility, exact convex hull and area), scipy's
HalfspaceIntersection / ConvexHull and linprog, and solve_tensions(method="polygon").
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from cdpr_ws.errors import InputError
from cdpr_ws.lambda_space import polygon_from_decomposition, polygon_from_halfplanes
from cdpr_ws.model import get_model
from cdpr_ws.polygon import feasibility_polygon
from cdpr_ws.robot import Robot
from cdpr_ws.tension import solve_tensions

from .conftest import random_poses

PAPER_POSE = [2.5, 3.0, 0.5, 0.0, 0.0, 0.0]


# ----------------------------------------------------------------- exact reference
def exact_polygon(a, c, box=None):
    """Exact vertex set of {lam : a lam <= c} in rationals (rows with c = inf dropped;
    ``box`` adds |lam_1|, |lam_2| <= box). Returns (dimension, vertices, area) with
    vertices CCW (dimension 2), the two end points (1), one point (0) or none (-1)."""
    rows = [
        (Fraction(float(x)), Fraction(float(y)), Fraction(float(z)))
        for (x, y), z in zip(a, c, strict=True)
        if np.isfinite(z)
    ]
    if box is not None:
        b = Fraction(float(box))
        rows += [(Fraction(1), Fraction(0), b), (Fraction(-1), Fraction(0), b)]
        rows += [(Fraction(0), Fraction(1), b), (Fraction(0), Fraction(-1), b)]
    for x, y, z in rows:
        if x == 0 and y == 0 and z < 0:
            return -1, [], Fraction(0)
    live = [r for r in rows if r[0] != 0 or r[1] != 0]
    pts = set()
    for i in range(len(live)):
        for j in range(i + 1, len(live)):
            a1, b1, c1 = live[i]
            a2, b2, c2 = live[j]
            det = a1 * b2 - b1 * a2
            if det == 0:
                continue
            p = ((c1 * b2 - c2 * b1) / det, (a1 * c2 - a2 * c1) / det)
            if all(x * p[0] + y * p[1] <= z for x, y, z in live):
                pts.add(p)
    pts = sorted(pts)
    if not pts:
        return -1, [], Fraction(0)
    if len(pts) == 1:
        return 0, pts, Fraction(0)

    def cross(o, p, q):
        return (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])

    def chain(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    hull = chain(pts)[:-1] + chain(pts[::-1])[:-1]
    if len(hull) <= 2:
        return 1, [pts[0], pts[-1]], Fraction(0)
    area = sum(
        hull[i][0] * hull[(i + 1) % len(hull)][1] - hull[(i + 1) % len(hull)][0] * hull[i][1]
        for i in range(len(hull))
    ) / Fraction(2)
    return 2, hull, area


def assert_matches_exact(poly, box=None, atol=1e-9):
    dim, verts, area = exact_polygon(poly.A, poly.c, box)
    assert poly.dimension == dim
    assert poly.empty == (dim < 0)
    ref = np.array([[float(x), float(y)] for x, y in verts]).reshape(-1, 2)
    got = poly.vertices
    assert got.shape == ref.shape
    if dim == 2:
        # same cyclic sequence, both counter-clockwise
        start = int(np.argmin(np.linalg.norm(got - ref[0], axis=1)))
        np.testing.assert_allclose(np.roll(got, -start, axis=0), ref, atol=atol, rtol=1e-9)
        area_ref = float(area)
        assert poly.clipped_area == pytest.approx(area_ref, rel=1e-9, abs=atol)
    elif dim >= 0:
        np.testing.assert_allclose(got, ref, atol=atol, rtol=1e-9)
        assert poly.clipped_area == 0.0


def halfplane_rows(normals, c_max, c_min):
    """(2m, 2) rows and (2m,) offsets in the halfplanes() layout from per-cable data."""
    normals = np.asarray(normals, dtype=float)
    m = normals.shape[0]
    a = np.empty((2 * m, 2))
    a[0::2], a[1::2] = normals, -normals
    c = np.empty(2 * m)
    c[0::2], c[1::2] = c_max, c_min
    return a, c


# ------------------------------------------------------------------ robot polygons
def random_bounds(robot, n, seed, full_release=True):
    rng = np.random.default_rng(seed)
    hi = np.tile(robot.t_max, (n, 1))
    lo = np.tile(robot.t_min, (n, 1))
    # lower some upper bounds, sometimes all the way down to t_min (fully released)
    k = rng.integers(0, robot.m, n)
    frac = rng.choice([0.0, 0.02, 0.1, 0.5, 1.0], n)
    if full_release:
        frac[::3] = 0.0  # a third fully released: segments (inside RSFW_k) or empty
    hi[np.arange(n), k] = lo[np.arange(n), k] + frac * (hi[np.arange(n), k] - lo[np.arange(n), k])
    return lo, hi


@pytest.mark.parametrize("name", ["craft", "asym"])
def test_agrees_with_solve_tensions_and_exact_reference(name, request):
    robot = request.getfixturevalue(name)
    n = 70
    poses = random_poses(robot, n, seed=11)
    lo, hi = random_bounds(robot, n, seed=12)
    res = solve_tensions(robot, poses, t_min=lo, t_max=hi, method="polygon")
    kinds = set()
    for i in range(n):
        poly = feasibility_polygon(robot, poses[i], lo[i], hi[i])
        kinds.add(poly.dimension)
        assert poly.empty == (not res.found[i])
        if res.found[i]:
            # lambda* against the projection of the origin onto the exact (rational)
            # vertex set: independent of min_norm_point, which both poly and res use
            _, verts, _ = exact_polygon(poly.A, poly.c)
            ref = nearest_point_of_hull(np.array([[float(x), float(y)] for x, y in verts]))
            np.testing.assert_allclose(poly.lam, ref, atol=1e-8)
            np.testing.assert_allclose(res.lam[i], ref, atol=1e-8)
            np.testing.assert_allclose(poly.tau, res.tau[i], atol=1e-10)
        assert_matches_exact(poly, atol=1e-8)
    # the sample covers empty, segment (t_max = t_min) and 2-D polygons
    assert {-1, 1, 2} <= kinds


def nearest_point_of_hull(vertices):
    """Projection of the origin onto a convex polygon given by its CCW vertices."""
    v = vertices
    if v.shape[0] >= 3:
        e = np.roll(v, -1, axis=0) - v
        inside = np.all(e[:, 0] * (-v[:, 1]) - e[:, 1] * (-v[:, 0]) >= 0)
        if inside:
            return np.zeros(2)
    best, dist = None, np.inf
    n = v.shape[0]
    for i in range(n):
        p, q = v[i], v[(i + 1) % n]
        d = q - p
        t = 0.0 if not np.any(d) else np.clip(-(p @ d) / (d @ d), 0.0, 1.0)
        x = p + t * d
        if np.linalg.norm(x) < dist:
            best, dist = x, np.linalg.norm(x)
    return best


@pytest.mark.parametrize("name", ["craft", "asym"])
def test_lambda_star_is_nearest_point_and_vertices_match_scipy(name, request):
    robot = request.getfixturevalue(name)
    poses = random_poses(robot, 200, seed=21)
    lo, hi = random_bounds(robot, 200, seed=22, full_release=False)
    checked = 0
    for i in range(200):
        poly = feasibility_polygon(robot, poses[i], lo[i], hi[i])
        if poly.empty:
            continue
        np.testing.assert_allclose(poly.lam, nearest_point_of_hull(poly.vertices), atol=1e-7)
        if poly.dimension != 2:
            continue
        # scipy reference: interior point by the Chebyshev-centre LP, then the
        # half-space intersection and its hull area
        nrm = np.linalg.norm(poly.A, axis=1)
        lp = linprog(
            [0, 0, -1],
            A_ub=np.hstack([poly.A, nrm[:, None]]),
            b_ub=poly.c,
            bounds=[(None, None), (None, None), (0, None)],
        )
        assert lp.status == 0
        if lp.x[2] < 1e-6:
            continue
        hs = HalfspaceIntersection(np.hstack([poly.A, -poly.c[:, None]]), lp.x[:2])
        ref = hs.intersections
        hull = ConvexHull(ref)
        assert poly.area == pytest.approx(hull.volume, rel=1e-8)
        ref_v = ref[hull.vertices]
        assert ref_v.shape[0] == poly.vertices.shape[0]
        for p in ref_v:
            assert np.min(np.linalg.norm(poly.vertices - p, axis=1)) < 1e-7
        checked += 1
    assert checked >= 10


def test_vertices_counter_clockwise_and_strictly_convex(craft):
    poses = random_poses(craft, 40, seed=5)
    for x in poses:
        poly = feasibility_polygon(craft, x)
        if poly.dimension != 2:
            continue
        v = poly.vertices
        e = np.roll(v, -1, axis=0) - v
        turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
        assert np.all(turn > 0)
        assert poly.area > 0
        assert poly.contains(v, tol=1e-8).all()


def test_lines_are_tagged_with_cable_and_bound(asym):
    x = random_poses(asym, 1, seed=3)[0]
    poly = feasibility_polygon(asym, x)
    lines = poly.lines
    assert len(lines) == 2 * asym.m
    assert sorted((ln.cable, ln.bound) for ln in lines) == sorted(
        (i, b) for i in range(1, asym.m + 1) for b in ("max", "min")
    )
    for ln in lines:
        # a point on the line has tau_cable exactly at the tagged bound
        p = ln.normal * ln.offset / (ln.normal @ ln.normal)
        tau = poly.tension(p)
        want = asym.t_max if ln.bound == "max" else asym.t_min
        assert tau[ln.cable - 1] == pytest.approx(want[ln.cable - 1], abs=1e-9)
        # and the feasible side is the one inside the bound
        inward = p - 1e-3 * ln.normal
        t_in = poly.tension(inward)[ln.cable - 1]
        if ln.bound == "max":
            assert t_in < asym.t_max[ln.cable - 1]
        else:
            assert t_in > asym.t_min[ln.cable - 1]


def test_active_constraints_of_released_cable(craft):
    hi = craft.t_max.copy()
    hi[0] = 3.0
    poly = feasibility_polygon(craft, PAPER_POSE, t_max=hi)
    assert poly.active_constraints() == [(1, "max")]
    assert poly.tau[0] == pytest.approx(3.0, abs=1e-9)


def test_fully_released_cable_gives_exact_segment_on_its_line(craft):
    """Paper, end of section 6.3: with t_max,1 = t_min,1 the solutions lie on a segment."""
    hi = craft.t_max.copy()
    hi[0] = craft.t_min[0]
    poly = feasibility_polygon(craft, PAPER_POSE, t_max=hi)
    assert poly.dimension == 1 and poly.area == 0.0 and poly.bounded
    assert poly.vertices.shape == (2, 2)
    assert np.linalg.norm(poly.vertices[1] - poly.vertices[0]) > 1.0
    np.testing.assert_allclose(poly.tension(poly.vertices)[:, 0], 0.0, atol=1e-9)
    assert poly.active_constraints() == [(1, "max"), (1, "min")]
    assert_matches_exact(poly)


def test_min_tension_is_the_lp_optimum(asym):
    poses = random_poses(asym, 30, seed=8)
    rng = np.random.default_rng(9)
    for x in poses:
        poly = feasibility_polygon(asym, x)
        k = int(rng.integers(1, asym.m + 1))
        value, lam = poly.min_tension(k)
        lp = linprog(poly.N[k - 1], A_ub=poly.A, b_ub=poly.c, bounds=[(None, None)] * 2)
        if poly.empty:
            assert lp.status == 2 and np.isnan(value)
            continue
        assert lp.status == 0
        assert value == pytest.approx(lp.fun + poly.tau_p[k - 1], abs=1e-7)
        assert poly.tension(lam)[k - 1] == pytest.approx(value, abs=1e-12)


# --------------------------------------------------------------- degenerate cases
def test_point_polygon():
    # x <= 0, y <= 0, x + y >= 0: only the origin
    a, c = halfplane_rows([[1, 0], [0, 1], [1, 1]], [0, 0, 10], [5, 5, 0])
    poly = polygon_from_halfplanes(a, c)
    assert poly.dimension == 0 and poly.area == 0.0
    np.testing.assert_array_equal(poly.vertices, [[0.0, 0.0]])
    np.testing.assert_array_equal(poly.lam, [0.0, 0.0])
    assert_matches_exact(poly)


def test_coincident_and_parallel_lines():
    # cables 1 and 2 identical (coincident lines), cable 3 parallel to them and tighter
    a, c = halfplane_rows([[1, 0], [1, 0], [2, 0], [0, 1]], [1, 1, 1, 1], [1, 1, 4, 1])
    poly = polygon_from_halfplanes(a, c)
    assert poly.dimension == 2
    np.testing.assert_allclose(poly.vertices, [[-1, -1], [0.5, -1], [0.5, 1], [-1, 1]])
    assert poly.area == pytest.approx(3.0)
    assert_matches_exact(poly)


def test_empty_polygon_is_reported_and_agrees_with_lp():
    a, c = halfplane_rows([[1, 0], [0, 1], [1, 1]], [0, 0, 10], [5, 5, -1])
    poly = polygon_from_halfplanes(a, c)
    assert poly.empty and poly.dimension == -1 and not poly.found
    assert np.all(np.isnan(poly.lam)) and poly.vertices.shape == (0, 2)
    assert linprog([0, 0], A_ub=a, b_ub=c, bounds=[(None, None)] * 2).status == 2


def test_zero_normal_rows():
    a, c = halfplane_rows([[0, 0], [1, 0], [0, 1]], [1, 1, 1], [1, 1, 1])
    assert polygon_from_halfplanes(a, c).area == pytest.approx(4.0)
    c[1] = -1e-3  # 0 <= -1e-3: infeasible whatever lam
    assert polygon_from_halfplanes(a, c).empty


def test_unbounded_quadrant_is_flagged_and_clipped():
    a, c = halfplane_rows([[1, 0], [0, 1]], [np.inf, np.inf], [0, 0])  # x >= 0, y >= 0
    poly = polygon_from_halfplanes(a, c, clip=10.0)
    assert not poly.bounded and poly.area == np.inf and poly.clip == 10.0
    assert poly.dimension == 2 and poly.clipped_area == pytest.approx(100.0)
    np.testing.assert_allclose(poly.vertices, [[0, 0], [10, 0], [10, 10], [0, 10]])
    np.testing.assert_array_equal(poly.vertex_on_clip, [False, True, True, True])
    rays = sorted(map(tuple, np.round(poly.recession, 12)))
    assert rays == [(0.0, 1.0), (1.0, 0.0)]
    assert not any(ln.finite for ln in poly.lines if ln.bound == "max")
    assert_matches_exact(poly, box=10.0)


def test_unbounded_strip_and_default_clip():
    a, c = halfplane_rows([[1, 0], [0, 1]], [1, np.inf], [1, np.inf])  # |x| <= 1 only
    poly = polygon_from_halfplanes(a, c)
    assert not poly.bounded and poly.dimension == 2 and poly.clip >= 2.0
    assert poly.clipped_area == pytest.approx(2 * 2 * poly.clip)
    assert_matches_exact(poly, box=poly.clip)


def fully_constrained_robot() -> Robot:
    """8 cables from the corners of a 4 m cube to the corners of a 0.4 m platform
    (upper frame corners to lower platform corners, twisted), so that strictly positive
    internal tensions exist (W tau = 0, tau > 0): only t_max bounds the polygon."""
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    a = corners * 4.0
    b = (corners[[4, 7, 6, 5, 0, 1, 2, 3]] - 0.5) * 0.4
    return Robot(name="cube8", a=a, b=b, mass=5.0, t_min=1.0, t_max=200.0)


def test_fully_constrained_robot_unbounded_with_infinite_t_max():
    robot = fully_constrained_robot()
    pose = [2.0, 2.0, 2.0, 0.05, -0.03, 0.02]
    finite = feasibility_polygon(robot, pose)
    assert finite.bounded and np.isfinite(finite.area) and finite.dimension == 2
    open_ = feasibility_polygon(robot, pose, t_max=np.inf)
    assert not open_.bounded and open_.area == np.inf and open_.recession.shape[0] >= 1
    # along a recession ray every tension grows or stays: N d >= 0
    assert np.all(open_.recession @ open_.N.T >= -1e-9)
    # the default clip box holds every true vertex (and lambda*)
    true_v = open_.vertices[~open_.vertex_on_clip]
    assert true_v.shape[0] >= 1 and np.all(np.abs(true_v) < open_.clip)
    # with a box wider than the bounded polygon, the clipped region contains it
    wide = feasibility_polygon(robot, pose, t_max=np.inf, clip=1e4)
    assert wide.clip == 1e4 and wide.clipped_area > finite.area
    assert wide.contains(finite.vertices, tol=1e-7).all()
    # lambda* is the same point with or without the (here inactive) upper bounds
    np.testing.assert_allclose(open_.lam, finite.lam, atol=1e-9)
    res = solve_tensions(robot, pose, t_max=np.inf, method="polygon")
    np.testing.assert_allclose(open_.lam, res.lam[0], atol=1e-12)
    assert_matches_exact(open_, box=open_.clip, atol=1e-7)


def test_suspended_robot_stays_bounded_with_infinite_t_max(craft):
    # every cable pulls upwards, so N d >= 0 forces d = 0: bounded even without t_max
    poly = feasibility_polygon(craft, PAPER_POSE, t_max=np.inf)
    assert poly.bounded and np.isfinite(poly.area) and poly.dimension == 2


@settings(max_examples=150, deadline=None)
@given(
    normals=st.lists(st.tuples(st.integers(-3, 3), st.integers(-3, 3)), min_size=2, max_size=6).map(
        np.array
    ),
    data=st.data(),
)
def test_matches_exact_reference_on_integer_data(normals, data):
    """Small integers make coincident, parallel and concurrent lines, points and
    segments common, and keep the float computation on exact-rational ground."""
    m = normals.shape[0]
    c_max = np.array(data.draw(st.lists(st.integers(-4, 6), min_size=m, max_size=m)), float)
    width = np.array(data.draw(st.lists(st.integers(-1, 6), min_size=m, max_size=m)), float)
    c_min = width - c_max  # c_max + c_min = t_max - t_min: 0 is a fully released cable
    inf = data.draw(st.lists(st.booleans(), min_size=m, max_size=m))
    c_max[np.array(inf)] = np.inf
    a, c = halfplane_rows(normals, c_max, c_min)
    poly = polygon_from_halfplanes(a, c)
    assert_matches_exact(poly, box=poly.clip)
    if not poly.empty:
        assert poly.contains(poly.lam)
        if poly.bounded:
            np.testing.assert_allclose(poly.lam, nearest_point_of_hull(poly.vertices), atol=1e-9)


def test_polygon_from_decomposition_matches_robot_call(craft):
    model = get_model(craft)
    _, _, tau_p, nb, _ = model.tda(np.array([PAPER_POSE]))
    hi = craft.t_max.copy()
    hi[0] = 9.0
    a = polygon_from_decomposition(tau_p[0], nb[0], craft.t_min, hi)
    b = feasibility_polygon(craft, PAPER_POSE, t_max=hi)
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-10)
    assert a.area == pytest.approx(b.area, rel=1e-12)


def test_bad_inputs(craft):
    seven = Robot(name="seven", a=craft.a[:7], b=craft.b[:7], mass=craft.mass)
    with pytest.raises(InputError, match="redundancy 2"):
        feasibility_polygon(seven, PAPER_POSE)
    with pytest.raises(InputError, match="one pose"):
        feasibility_polygon(craft, [PAPER_POSE, PAPER_POSE])
    poly = feasibility_polygon(craft, PAPER_POSE)
    for bad in (0, 9, 1.0, True):
        with pytest.raises(InputError, match="cable"):
            poly.min_tension(bad)


def test_plot_polygon_draws_fig24_elements(craft):
    from matplotlib.colors import to_rgba

    from cdpr_ws.plotting import plot_polygon

    hi = craft.t_max.copy()
    hi[0] = 9.0
    poly = feasibility_polygon(craft, PAPER_POSE, t_max=hi)
    ax = plot_polygon(poly, released=1)
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 2]
    assert len(lines) == 2 * craft.m
    by_colour: dict = {}
    for ln in lines:
        by_colour.setdefault(to_rgba(ln.get_color()), []).append(ln.get_linestyle())
    # paired by colour, one solid (max) and one dotted (min) per cable
    assert len(by_colour) == craft.m
    assert all(sorted(v) == ["-", ":"] for v in by_colour.values())
    # each drawn line is the constraint line: both end points satisfy a . p = c
    for ln, cl in zip(lines, [c for c in poly.lines if c.finite], strict=True):
        pts = np.column_stack([ln.get_xdata(), ln.get_ydata()])
        np.testing.assert_allclose(pts @ cl.normal, cl.offset, atol=1e-8)
    fill = [p for p in ax.patches]
    assert len(fill) == 1
    np.testing.assert_allclose(fill[0].get_xy()[: len(poly.vertices)], poly.vertices)
    dots = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
    np.testing.assert_allclose([dots[0].get_xdata()[0], dots[0].get_ydata()[0]], poly.lam)


def test_external_wrench_is_passed_through(craft):
    from cdpr_ws.release import release_trajectory, trapezoid

    w = get_model(craft).gravity_wrench(PAPER_POSE)[0] + [5.0, -3.0, -20.0, 0.5, 0.2, -0.1]
    poly = feasibility_polygon(craft, PAPER_POSE, w_ext=w)
    res = solve_tensions(craft, PAPER_POSE, w_ext=w, method="polygon")
    assert poly.found and res.found[0]
    np.testing.assert_allclose(poly.lam, res.lam[0], atol=1e-12)
    st_ = get_model(craft).statics(PAPER_POSE)
    np.testing.assert_allclose(st_.W[0] @ poly.tau, -w, atol=1e-9)
    default = feasibility_polygon(craft, PAPER_POSE)
    assert not np.allclose(default.tau, poly.tau)
    tr = release_trajectory(craft, PAPER_POSE, 1, trapezoid(0.1, 0.1, 0.1), 0.01, w_ext=w)
    np.testing.assert_allclose(tr.w_ext, w)
    np.testing.assert_allclose(tr.tau[0], poly.tau, atol=1e-9)
    assert np.all(np.abs(tr.tau[tr.found] @ st_.W[0].T + w) <= 1e-8)


# ----------------------------------------------------------------- layering
def _imports(path):
    import ast

    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(0, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.level, node.module or ""))
    return out


def test_lambda_space_imports_only_numpy_and_errors():
    """The core sits below robot/model/tension: numpy, the stdlib basics, its own
    modules and cdpr_ws.errors, nothing else (any import statement, also in functions)."""
    from pathlib import Path

    import cdpr_ws.lambda_space as core

    allowed_abs = {"__future__", "dataclasses", "numpy"}
    files = sorted(Path(core.__file__).parent.glob("*.py"))
    assert len(files) >= 4
    for f in files:
        for level, mod in _imports(f):
            if level == 0:
                assert mod.split(".")[0] in allowed_abs, (f.name, mod)
            elif level == 1:
                assert mod in ("decomposition", "min_norm", "region"), (f.name, mod)
            else:
                assert level == 2 and mod == "errors", (f.name, level, mod)


def test_no_polygon_tension_cycle():
    """tension/ never imports cdpr_ws.polygon (which is above it), and polygon.py
    imports at module top only; no two modules are named polygon."""
    from pathlib import Path

    import cdpr_ws

    root = Path(cdpr_ws.__file__).parent
    for f in sorted((root / "tension").glob("*.py")):
        for level, mod in _imports(f):
            assert not (level == 2 and mod == "polygon"), f.name
            assert mod != "cdpr_ws.polygon", f.name
    import ast

    tree = ast.parse((root / "polygon.py").read_text())
    top = {id(n) for n in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            assert id(node) in top, f"polygon.py: import inside a function at line {node.lineno}"
    names = [p.stem for p in root.rglob("*.py")]
    assert names.count("polygon") == 1


def test_core_raises_cdpr_errors_on_malformed_arrays():
    """The core's public functions raise InputError (a CdprError), not ValueError, and
    name the offending argument."""
    from cdpr_ws.errors import Cancelled, CdprError
    from cdpr_ws.lambda_space import decompose, min_norm_point

    with pytest.raises(InputError, match=r"W: expected shape \(N, 6, m\)"):
        decompose(np.zeros((2, 5, 8)), np.zeros((2, 5)))
    with pytest.raises(InputError, match="a: min_norm_point is for a 2-D lambda-space"):
        min_norm_point(np.zeros((1, 16, 3)), np.zeros((1, 16)))
    with pytest.raises(InputError, match="c: expected shape"):
        min_norm_point(np.zeros((1, 16, 2)), np.zeros((1, 15)))
    with pytest.raises(InputError, match="a, c: expected a"):
        polygon_from_halfplanes(np.zeros((3, 2)), np.zeros(3))
    for err in (InputError("x"), Cancelled("x")):
        assert isinstance(err, CdprError) and not isinstance(err, ValueError)
