"""Workspaces for any real frame (issue 11): huge tension bounds, released cables with
t_min > 0, load sets, orientation sets, 6-cable robots, results that carry the robot.

Every reference is independent of cdpr_ws's kernels: W and the gravity wrench are
rebuilt with numpy (tests/test_workspace.py's ``_statics``) and scipy HiGHS solves the
per-pose LPs.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from cdpr_ws.feasibility import classify_poses, decomposed_statics, vertex_statics
from cdpr_ws.lambda_space import DECOMP_TOL
from cdpr_ws.robot import Robot
from cdpr_ws.workspace import Grid, compute_workspace

from .conftest import asymmetric_robot
from .test_workspace import MARGIN_TOL, _block_lp, _grid_sample, _released, _statics

CAP = 1e3
"""[N] Cap on the margin in the lower-bounds-only LP (a t_max too large to ever bind)."""


def _lower_only_margin(W: np.ndarray, w: np.ndarray, lo: np.ndarray, cap: float = CAP):
    """Per pose: max t <= cap s.t. W tau = -w, tau >= lo + t (no upper bound); -inf when
    infeasible. One scipy HiGHS LP per pose."""
    n, _, m = W.shape
    out = np.empty(n)
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    a_ub = np.hstack([-np.eye(m), np.ones((m, 1))])
    for p in range(n):
        res = linprog(
            cost,
            A_ub=a_ub,
            b_ub=-lo,
            A_eq=np.hstack([W[p], np.zeros((6, 1))]),
            b_eq=-w[p],
            bounds=[(None, None)] * m + [(None, cap)],
            method="highs",
        )
        assert res.status in (0, 2), res.message
        out[p] = -res.fun if res.status == 0 else -np.inf
    return out


def _robot(which: str, craft: Robot) -> Robot:
    from cdpr_ws.robot import load_robot

    if which == "craft":
        return craft
    return asymmetric_robot() if which == "asym" else load_robot(which)


@pytest.mark.parametrize("t_max", [1e20, 1e300])
@pytest.mark.parametrize("which", ["craft", "asym", "ipanema2", "robocrane"])
def test_huge_t_max_keeps_the_closed_forms_exact(which: str, t_max: float, craft) -> None:
    """t_max = 1e20 or 1e300 N never binds: the margins must equal the LP with lower
    bounds only (where that LP's margin is below the cap), and the SFW must be the LP's,
    not every pose (the box reaches 1 m beyond the exit points, where cables cannot hold
    the platform)."""
    robot = _robot(which, craft).with_bounds(t_max=t_max)
    a = robot.a
    box = (a[:, 0].min() - 1, a[:, 0].max() + 1, a[:, 1].min() - 1, a[:, 1].max() + 1, 0.1, 2.5)
    poses = _grid_sample(Grid.from_box(box, 0.1), 300, seed=5)
    W, w = _statics(robot, poses)
    ref = _lower_only_margin(W, w, robot.t_min)
    ours = classify_poses(robot, poses)
    assert ours.method in ("polygon", "unique", "mixed")
    clear = np.abs(ref) > MARGIN_TOL
    np.testing.assert_array_equal(ours.sfw[clear], ref[clear] > 0)
    assert 0 < np.count_nonzero(ours.sfw) < len(poses) - 20
    below = ref < CAP - 1.0
    assert np.count_nonzero(below & (ref > -np.inf)) > 50
    finite = below & np.isfinite(ref)
    np.testing.assert_allclose(ours.margin_sfw[finite], ref[finite], rtol=1e-9, atol=1e-7)
    assert np.all(ours.margin_sfw[~below] > CAP - 1.0)


# ------------------------------------------------------------------ released cable, t_min > 0
def test_rsfw_is_inside_the_sfw_with_positive_t_min() -> None:
    """The asymmetric robot (t_min up to 2 N) has poses where the released polygon alone
    is non-empty outside the SFW; RSFW_k must exclude them, so fractions stay <= 1 and
    the release histogram sums to the SFW count."""
    robot = asymmetric_robot()
    grid = Grid.from_box((0.6, 4.6, 0.4, 4.0, 0.2, 2.6), 0.2, (0.05, -0.08, 0.1))
    poses = grid.poses()
    n, m = poses.shape[0], robot.m
    W, w = _statics(robot, poses)
    full = (np.tile(robot.t_min, (n, 1)), np.tile(robot.t_max, (n, 1)), np.ones((n, m)))
    sfw = _block_lp(W, w, *full)
    ours = classify_poses(robot, poses)
    outside = 0
    for k in range(m):
        released = _block_lp(W, w, *_released(robot, n, k))
        outside += int(np.count_nonzero((released > MARGIN_TOL) & (sfw < -MARGIN_TOL)))
        want = np.minimum(released, sfw)
        clear = np.abs(want) > MARGIN_TOL
        np.testing.assert_array_equal(ours.rsfw[clear, k], want[clear] > 0)
        assert not np.any(ours.rsfw[:, k] & ~ours.sfw)
    assert outside > 0  # the robot shows the difference
    res = compute_workspace(robot, grid, workers=1)
    assert max(res.fraction(f"rsfw_{k}") for k in range(1, m + 1)) <= 1.0
    hist = res.releasable_histogram()
    assert hist.sum() == res.count("sfw")
    assert hist[0] == res.count("sfw") - np.count_nonzero(res.releasable[res.mask("sfw")])


# ------------------------------------------------------------------ load sets
WRENCHES = [
    [6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [-6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 5.0, -10.0, 0.5, 0.0, 0.0],
    [0.0, -5.0, 4.0, 0.0, -0.5, 0.3],
]
"""[N, N m] Four wrench vertices (with a 2-vertex payload: 8 vertices)."""


def _load_set():
    from cdpr_ws.sets import LoadSet

    return LoadSet(wrenches=WRENCHES, payload=(0.5, 3.0), payload_point=[0.05, -0.04, -0.1])


def _vertex_wrenches(robot: Robot, poses: np.ndarray, w_g: np.ndarray) -> list[np.ndarray]:
    """Total wrench per vertex (N, 6), written out here: gravity + wrench + payload
    weight p g at R q (R from test_workspace's independent rotation)."""
    from .test_workspace import _rotation

    q = np.array([0.05, -0.04, -0.1])
    out = []
    for wr in WRENCHES:
        for p in (0.5, 3.0):
            force = np.array([0.0, 0.0, -p * robot.gravity])
            pay = np.array(
                [np.concatenate([force, np.cross(_rotation(*x[3:]) @ q, force)]) for x in poses]
            )
            out.append(w_g + np.asarray(wr) + pay)
    return out


def _margin_lp(W, w, lo, hi, shrink) -> np.ndarray:
    """test_workspace's block LP, or, when a block is infeasible (a released cable of a
    6-cable robot), one HiGHS LP per pose: max t s.t. W tau = -w, lo + shrink t <= tau
    <= hi - shrink t (-inf when infeasible)."""
    try:
        return _block_lp(W, w, lo, hi, shrink)
    except AssertionError:
        pass
    n, _, m = W.shape
    out = np.empty(n)
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    for p in range(n):
        a_ub = np.block([[np.eye(m), shrink[p][:, None]], [-np.eye(m), shrink[p][:, None]]])
        res = linprog(
            cost,
            A_ub=a_ub,
            b_ub=np.concatenate([hi[p], -lo[p]]),
            A_eq=np.hstack([W[p], np.zeros((6, 1))]),
            b_eq=-w[p],
            bounds=[(None, None)] * m + [(None, float(np.max(hi[p] - lo[p])) + 1.0)],
            method="highs",
        )
        assert res.status in (0, 2), res.message
        out[p] = -res.fun if res.status == 0 else -np.inf
    return out


def _lp_sets(robot: Robot, W: np.ndarray, wrenches: list[np.ndarray]):
    """(sfw margin (N,), rsfw margins (N, m)), least over the vertex wrenches, RSFW_k
    inside the SFW; independent HiGHS LPs."""
    n, m = W.shape[0], robot.m
    full = (np.tile(robot.t_min, (n, 1)), np.tile(robot.t_max, (n, 1)), np.ones((n, m)))
    sfw = np.min([_margin_lp(W, w, *full) for w in wrenches], axis=0)
    rsfw = np.stack(
        [
            np.min([_margin_lp(W, w, *_released(robot, n, k)) for w in wrenches], axis=0)
            for k in range(m)
        ],
        axis=1,
    )
    return sfw, np.minimum(rsfw, sfw[:, None])


@pytest.fixture(scope="module", params=["craft", "asym"])
def loaded(request, craft):
    robot = craft if request.param == "craft" else asymmetric_robot()
    grid = Grid.from_box((0.6, 3.2, 0.5, 3.8, 0.2, 2.4), 0.1, (0.04, -0.05, 0.08))
    poses = _grid_sample(grid, 400, seed=21)
    W, w_g = _statics(robot, poses)
    wrenches = _vertex_wrenches(robot, poses, w_g)
    return robot, poses, W, wrenches, _lp_sets(robot, W, wrenches)


def test_load_set_has_eight_vertices_and_matches_the_lp(loaded) -> None:
    robot, poses, _, wrenches, (sfw, rsfw) = loaded
    loads = _load_set()
    assert loads.n_vertices == 8 == len(wrenches)
    ours = classify_poses(robot, poses, loads=loads)
    clear = np.abs(sfw) > MARGIN_TOL
    np.testing.assert_array_equal(ours.sfw[clear], sfw[clear] > 0)
    np.testing.assert_allclose(ours.margin_sfw, sfw, rtol=1e-6, atol=1e-6)
    for k in range(robot.m):
        c = np.abs(rsfw[:, k]) > MARGIN_TOL
        np.testing.assert_array_equal(ours.rsfw[c, k], rsfw[c, k] > 0)
    # the set matters: some SFW poses of gravity alone are lost under it
    plain = classify_poses(robot, poses)
    assert np.count_nonzero(plain.sfw & ~ours.sfw) > 5
    assert np.count_nonzero(ours.sfw) > 20


def test_an_interior_wrench_is_feasible_where_every_vertex_is(loaded) -> None:
    """Convexity: a random convex combination of the vertex wrenches is feasible (LP)
    at every pose our load-set SFW contains."""
    robot, poses, W, wrenches, _ = loaded
    ours = classify_poses(robot, poses, loads=_load_set())
    inside = ours.margin_sfw > MARGIN_TOL
    rng = np.random.default_rng(3)
    weights = rng.dirichlet(np.ones(len(wrenches)), size=len(poses))
    w_mix = np.einsum("nv,vnj->nj", weights, np.stack(wrenches))
    n, m = len(poses), robot.m
    full = (np.tile(robot.t_min, (n, 1)), np.tile(robot.t_max, (n, 1)), np.ones((n, m)))
    mix = _block_lp(W, w_mix, *full)
    assert np.count_nonzero(inside) > 20
    assert np.all(mix[inside] >= ours.margin_sfw[inside] - 1e-6)  # margin is concave


def test_vertex_statics_equals_the_model_run_at_every_vertex(loaded) -> None:
    """The model runs once and the other vertices' tau_p come from linearity: they
    equal a model run per vertex, balance the independent numpy W, and are the
    minimum-norm solutions (orthogonal to ker W)."""
    robot, poses, W_ref, wrenches, _ = loaded
    x = np.asarray(poses, dtype=float)
    verts = _load_set().vertices(robot, x[:, 3:])
    _, w, tau_p, nb, ok = vertex_statics(robot, x, verts)
    assert tau_p.shape == (8, len(x), robot.m) and ok.all()
    for v in range(8):
        _, w_v, t_v, _, _ = decomposed_statics(robot, x, w_ext=verts[v])
        np.testing.assert_allclose(w[v], w_v, rtol=0, atol=0)
        np.testing.assert_allclose(tau_p[v], t_v, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(
            np.einsum("nij,nj->ni", W_ref, tau_p[v]), -wrenches[v], atol=1e-8
        )
        # orthogonal to ker W to the model's own a-posteriori check (relative, DECOMP_TOL)
        par = np.abs(np.einsum("nji,nj->ni", nb, tau_p[v])).max(axis=1)
        assert np.all(par <= DECOMP_TOL * (1.0 + np.abs(tau_p[v]).max(axis=1)))


LOADS_TOML = """
[loads]
wrenches = [[6.0, 0.0, 0.0, 0.0, 0.0, 0.0], [-6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 5.0, -10.0, 0.5, 0.0, 0.0], [0.0, -5.0, 4.0, 0.0, -0.5, 0.3]]
payload = [0.5, 3.0]
payload_point = [0.05, -0.04, -0.1]
"""


def test_loads_table_in_the_robot_file(tmp_path, craft) -> None:
    from cdpr_ws.robot import load_robot, robot_from_toml

    path = tmp_path / "loaded.toml"
    path.write_text(craft.to_toml() + LOADS_TOML)
    robot = load_robot(path)
    np.testing.assert_array_equal(robot.loads.wrenches, WRENCHES)
    assert robot.loads.payload == (0.5, 3.0) and robot.loads.n_vertices == 8
    again = robot_from_toml(robot.to_toml())
    np.testing.assert_array_equal(again.loads.wrenches, robot.loads.wrenches)
    assert again.loads.payload == robot.loads.payload
    # the file's set is the default of every classification
    x = _grid_sample(Grid.default(craft, 0.2), 200, seed=2)
    np.testing.assert_array_equal(
        classify_poses(robot, x).margin_sfw, classify_poses(craft, x, loads=_load_set()).margin_sfw
    )


@pytest.mark.parametrize(
    ("table", "field", "needle"),
    [
        ("wrenches = [[1, 2, 3]]", "loads.wrenches[1]", "shape"),
        ('wrenches = [[1, 2, 3, 4, 5, "6"]]', "loads.wrenches[1]", "string"),
        ("wrenches = 5", "loads.wrenches", "array"),
        ("payload = [3.0, 1.0]", "loads.payload", "MIN <= MAX"),
        ("payload = [-1.0, 1.0]", "loads.payload", "MIN <= MAX"),
        ("payload = [1.0, 2.0]\npayload_point = [0, 0]", "loads.payload_point", "shape"),
        ("mass = 3", "loads.mass", "unknown key"),
    ],
)
def test_malformed_loads_name_file_field_and_value(tmp_path, craft, table, field, needle) -> None:
    from cdpr_ws.errors import RobotFileError
    from cdpr_ws.robot import load_robot

    path = tmp_path / "bad.toml"
    path.write_text(craft.to_toml() + "\n[loads]\n" + table + "\n")
    with pytest.raises(RobotFileError) as err:
        load_robot(path)
    text = str(err.value)
    assert "bad.toml" in text and field in text and needle in text


# ------------------------------------------------------------------ orientation sets
def test_orientation_set_samples_the_corners() -> None:
    from cdpr_ws.errors import InputError
    from cdpr_ws.sets import OrientationSet

    o = OrientationSet((-0.1, 0.1, -0.2, 0.2, 0.0, 0.0), 3)
    rpy = o.orientations()
    assert rpy.shape == (9, 3)  # yaw has zero width: one sample
    for corner in [(-0.1, -0.2, 0.0), (0.1, 0.2, 0.0), (0.1, -0.2, 0.0), (0.0, 0.0, 0.0)]:
        assert np.any(np.all(np.isclose(rpy, corner), axis=1)), corner
    assert o.to_dict()["count"] == 9
    for bad in [((0.1, -0.1, 0, 0, 0, 0), 3), ((0, 0, 0, 0, 0, 0), 1), ((0,) * 5, 3)]:
        with pytest.raises(InputError):
            OrientationSet(*bad)


ORIENTATION_BOXES = {
    "craft": (0.6, 3.2, 0.5, 3.8, 0.2, 2.4),
    "asym": (1.5, 4.0, 1.2, 3.5, 0.5, 2.4),
    "ipanema2": (-3.0, 3.0, -2.0, 2.0, 1.5, 4.5),
    "robocrane": (-1.5, 1.5, -1.0, 2.0, 0.2, 2.6),
}


@pytest.mark.parametrize("which", list(ORIENTATION_BOXES))
def test_orientation_set_is_the_intersection_over_samples_by_lp(which: str, craft) -> None:
    from cdpr_ws.feasibility import classify_set
    from cdpr_ws.sets import OrientationSet

    robot = _robot(which, craft)
    o = OrientationSet((-0.1, 0.1, -0.08, 0.08, -0.05, 0.05), 2)
    box = ORIENTATION_BOXES[which]
    pos = _grid_sample(Grid.from_box(box, 0.1), 250, seed=8)[:, :3]
    n, m = len(pos), robot.m
    full = (np.tile(robot.t_min, (n, 1)), np.tile(robot.t_max, (n, 1)), np.ones((n, m)))
    ref = np.full(n, np.inf)
    for rpy in o.orientations():
        W, w = _statics(robot, np.hstack([pos, np.tile(rpy, (n, 1))]))
        ref = np.minimum(ref, _margin_lp(W, w, *full))
    ours = classify_set(robot, pos, orientations=o.orientations())
    clear = np.abs(ref) > MARGIN_TOL
    np.testing.assert_array_equal(ours.sfw[clear], ref[clear] > 0)
    ok = np.isfinite(ref)
    np.testing.assert_allclose(ours.margin_sfw[ok], ref[ok], rtol=1e-6, atol=1e-6)
    single = classify_set(robot, pos)
    assert np.count_nonzero(single.sfw & ~ours.sfw) > 0 and np.count_nonzero(ours.sfw) > 20


# ------------------------------------------------------------------ results carry the robot
def test_two_saved_results_are_compared_and_reloaded_without_the_robot_file(
    tmp_path, craft
) -> None:
    from cdpr_ws.robot import load_robot
    from cdpr_ws.workspace import load_workspace

    path = tmp_path / "design_b.toml"
    path.write_text(craft.with_bounds(t_max=60.0).to_toml() + LOADS_TOML)
    design_b = load_robot(path)
    grid = Grid.default(craft, 0.3)
    compute_workspace(craft, grid).save(tmp_path / "a", meshes=False)
    compute_workspace(design_b, grid).save(tmp_path / "b", meshes=False)
    path.unlink()  # the results alone must suffice
    a, b = load_workspace(tmp_path / "a"), load_workspace(tmp_path / "b")
    ra, rb = a.robot(), b.robot()
    assert ra.to_toml() == craft.to_toml() and rb.to_toml() == design_b.to_toml()
    np.testing.assert_array_equal(rb.t_max, 60.0)
    assert rb.loads.n_vertices == 8 and b.loads["vertices"] == 8 and a.loads is None
    assert b.count("sfw") < a.count("sfw")  # lower t_max and a load set: smaller
    again = compute_workspace(rb, b.grid)
    np.testing.assert_array_equal(again.mask("sfw"), b.mask("sfw"))
    import json

    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["robot_toml"] == design_b.to_toml()
    ms = summary["margin_summary"]
    assert ms["n"] == b.count("sfw") and 0 <= ms["min"] <= ms["q1"] <= ms["median"] <= ms["q3"]
    assert ms["min"] == pytest.approx(float(b.margin("sfw")[b.mask("sfw")].min()))


# ------------------------------------------------------------------ CLI
def _cli_json(capsys, *args: str) -> dict:
    import json

    from cdpr_ws.cli import main

    assert main([*args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _wrench_args() -> list[str]:
    out: list[str] = []
    for w in WRENCHES:
        out += ["--wrench", *map(str, w)]
    return [*out, "--payload", "0.5", "3", "--payload-point", "0.05", "-0.04", "-0.1"]


def test_cli_workspace_takes_the_load_and_orientation_sets(capsys, craft) -> None:
    from cdpr_ws.sets import OrientationSet

    out = _cli_json(capsys, "workspace", "--step", "0.3", *_wrench_args(), "--tol", "1e-6")
    grid = Grid.default(craft, 0.3)
    ref = compute_workspace(craft, grid, loads=_load_set(), tol=1e-6)
    assert out["counts"]["sfw"] == ref.count("sfw") > 0
    assert out["counts"]["rsfw"]["3"] == ref.count("rsfw_3")
    assert out["loads"]["vertices"] == 8 and out["tol"] == 1e-6
    assert out["margin_summary"]["n"] == ref.count("sfw")
    box = ["-0.1", "0.1", "-0.1", "0.1", "0", "0"]
    out = _cli_json(
        capsys,
        "workspace",
        "--step",
        "0.3",
        "--kinds",
        "sfw",
        "--orientation-box",
        *box,
        "--orientation-samples",
        "2",
    )
    o = OrientationSet([float(v) for v in box], 2)
    ref = compute_workspace(craft, grid, "sfw", orientations=o)
    assert out["orientation_set"] == {"box": o.box.tolist(), "samples": 2, "count": 4}
    assert out["counts"]["sfw"] == ref.count("sfw")


@pytest.mark.parametrize(
    "args",
    [
        ["--no-meshes"],
        ["--orientation-samples", "3"],
        ["--orientation", "0", "0", "0", "--orientation-box", "0", "0", "0", "0", "0", "1"],
        ["--tol", "-1"],
        ["--payload", "2", "1"],
        ["--wrench", "1", "2", "x", "4", "5", "6"],
    ],
)
def test_cli_workspace_rejects_bad_set_options(capsys, args) -> None:
    from cdpr_ws.cli import main

    assert main(["workspace", "--step", "0.5", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err


def test_a_payload_alone_is_a_load_set(capsys, tmp_path, craft) -> None:
    """No wrench, a payload range: 2 vertices; a heavy payload empties the SFW, with the
    warning naming the load set."""
    from cdpr_ws.cli import main
    from cdpr_ws.robot import load_robot
    from cdpr_ws.sets import LoadSet

    out = _cli_json(capsys, "workspace", "--step", "0.4", "--kinds", "sfw", "--payload", "0", "4")
    ref = compute_workspace(craft, Grid.default(craft, 0.4), "sfw", loads=LoadSet(payload=(0, 4)))
    assert out["loads"]["vertices"] == 2 and out["counts"]["sfw"] == ref.count("sfw") > 0
    path = tmp_path / "payload.toml"
    path.write_text(craft.to_toml() + "\n[loads]\npayload = [1.0, 1.0]\n")
    robot = load_robot(path)
    assert robot.loads.n_vertices == 1 and robot.loads.wrenches.shape == (0, 6)
    assert main(["workspace", "--step", "0.5", "--kinds", "sfw", "--payload", "200", "200"]) == 0
    err = capsys.readouterr().err
    assert "no pose" in err and "1-vertex load set" in err


def test_cli_tensions_solves_every_vertex(capsys, craft) -> None:
    pose = ["1.8", "2.1", "1.0", "0", "0", "0"]
    out = _cli_json(capsys, "tensions", "--pose", *pose, *_wrench_args())
    x = np.array([[1.8, 2.1, 1.0, 0, 0, 0]])
    _, w_g = _statics(craft, x)
    want = _vertex_wrenches(craft, x, w_g)
    assert len(out["vertices"]) == 8
    for row, w in zip(out["vertices"], want, strict=True):
        np.testing.assert_allclose(row["w_ext"], w[0], atol=1e-9)
        W, _ = _statics(craft, x)
        tau = np.array(row["tensions"])
        np.testing.assert_allclose(W[0] @ tau + w[0], 0.0, atol=1e-6)
        assert np.all(tau >= craft.t_min - 1e-6) and np.all(tau <= craft.t_max + 1e-6)
    assert out["found"] is True


# ------------------------------------------------------------------ 6 cables, fully constrained
def _box_sample(robot: Robot, n: int, seed: int, rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    g = Grid.default(robot, 0.1)
    poses = _grid_sample(g, n, seed)
    poses[:, 3:] = rpy
    return poses


@pytest.mark.parametrize("loads_on", [False, True])
@pytest.mark.parametrize("name", ["robocrane", "ipanema2"])
def test_published_frames_agree_with_the_lp(name: str, loads_on: bool) -> None:
    """NIST RoboCrane (m = 6, unique tensions) and IPAnema 2 (fully constrained, m = 8)
    on their default boxes, with and without the 8-vertex load set."""
    from cdpr_ws.robot import load_robot
    from cdpr_ws.sets import LoadSet

    robot = load_robot(name)
    poses = _box_sample(robot, 160 if loads_on else 300, seed=31, rpy=(0.03, -0.02, 0.05))
    W, w_g = _statics(robot, poses)
    wrenches = _vertex_wrenches(robot, poses, w_g) if loads_on else [w_g]
    sfw, rsfw = _lp_sets(robot, W, wrenches)
    ours = classify_poses(robot, poses, loads=_load_set() if loads_on else LoadSet())
    assert ours.method == ("unique" if robot.m == 6 else "polygon")
    clear = np.abs(sfw) > MARGIN_TOL
    np.testing.assert_array_equal(ours.sfw[clear], sfw[clear] > 0)
    ok = np.isfinite(sfw)
    np.testing.assert_allclose(ours.margin_sfw[ok], sfw[ok], rtol=1e-6, atol=1e-6)
    assert np.all(ours.margin_sfw[~ok] < -1.0)
    for k in range(robot.m):
        c = np.abs(rsfw[:, k]) > MARGIN_TOL
        np.testing.assert_array_equal(ours.rsfw[c, k], rsfw[c, k] > 0)
    assert 5 < np.count_nonzero(ours.sfw) < len(poses)
    if robot.m == 6:  # no redundancy: releasing a cable loses equilibrium
        assert not ours.rsfw.any() and not np.any(rsfw > MARGIN_TOL)
    # the LP path gives the same classification
    if not loads_on:
        lp = classify_poses(robot, poses[:100], release_map=False, method="lp")
        np.testing.assert_array_equal(lp.sfw[clear[:100]], ours.sfw[:100][clear[:100]])


def test_six_cable_min_tension_is_the_unique_tension() -> None:
    from cdpr_ws.robot import load_robot

    robot = load_robot("robocrane")
    poses = _box_sample(robot, 200, seed=4)
    W, w_g = _statics(robot, poses)
    ours = classify_poses(robot, poses)
    inside = ours.sfw
    assert inside.sum() > 20
    tau = -np.linalg.solve(W[inside], w_g[inside][..., None])[..., 0]  # W^-1, unique
    np.testing.assert_allclose(ours.min_tension[inside], tau, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ours.margin_pinv, ours.margin_sfw, rtol=1e-12, atol=1e-12)


def test_robocrane_workspace_has_an_empty_release_map() -> None:
    from cdpr_ws.robot import load_robot

    robot = load_robot("robocrane")
    assert [g for g in robot.shared_exit_points()] == [[0, 1], [2, 3], [4, 5]]
    res = compute_workspace(robot, Grid.from_box((-1.0, 1.0, -0.8, 1.5, 0.3, 2.5), 0.1))
    assert res.count("sfw") > 100 and res.method == "unique"
    for k in range(1, 7):
        assert res.count(f"rsfw_{k}") == 0
    assert res.count("release_safe") == 0
    hist = res.releasable_histogram()
    assert hist[0] == res.count("sfw") and hist[1:].sum() == 0


def test_cli_prints_an_lp_time_estimate_before_an_lp_run(capsys, craft) -> None:
    from cdpr_ws.cli import main

    seven = Robot(name="craft7", a=craft.a[:7], b=craft.b[:7], mass=craft.mass)
    assert main(["workspace", "--robot", "craft", "--step", "0.9", "--kinds", "sfw"]) == 0
    assert "LP path" not in capsys.readouterr().err  # the closed forms: no estimate
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "seven.toml"
        path.write_text(seven.to_toml())
        assert main(["workspace", "--robot", str(path), "--step", "0.9", "--kinds", "sfw"]) == 0
    err = capsys.readouterr().err
    assert "LP path (7 cables" in err and "about" in err and "points" in err


# ------------------------------------------------------------------ invariants
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=8, deadline=None)
@given(
    wrenches=st.lists(
        st.lists(st.floats(-8.0, 8.0), min_size=6, max_size=6), min_size=1, max_size=3
    ),
    payload=st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 2.0)).map(sorted),
    seed=st.integers(0, 2**16),
)
def test_a_load_set_is_the_intersection_of_its_vertices(craft, wrenches, payload, seed) -> None:
    """The set's margins are the least over single-vertex runs, and adding a wrench
    never adds a pose."""
    from cdpr_ws.sets import LoadSet

    poses = _grid_sample(Grid.default(craft, 0.2), 150, seed)
    loads = LoadSet(wrenches=wrenches, payload=tuple(payload))
    whole = classify_poses(craft, poses, loads=loads, codegen=False)
    singles = [
        classify_poses(craft, poses, loads=LoadSet(wrenches=[w], payload=(p, p)), codegen=False)
        for w in wrenches
        for p in loads.payload_masses()
    ]
    np.testing.assert_allclose(whole.margin_sfw, np.min([s.margin_sfw for s in singles], axis=0))
    np.testing.assert_allclose(whole.margin_rsfw, np.min([s.margin_rsfw for s in singles], axis=0))
    fewer = classify_poses(craft, poses, loads=LoadSet(wrenches=wrenches[:1]), codegen=False)
    more = classify_poses(
        craft, poses, loads=LoadSet(wrenches=[*wrenches[:1], [0, 0, -5, 0, 0, 0]]), codegen=False
    )
    assert not np.any(more.sfw & ~fewer.sfw)


def test_a_result_saved_before_robot_toml_still_loads(tmp_path, craft) -> None:
    from cdpr_ws.errors import InputError
    from cdpr_ws.workspace import load_workspace

    from .test_workspace import _rewrite_npz

    compute_workspace(craft, Grid.default(craft, 0.5), "sfw").save(tmp_path, meshes=False)
    assert load_workspace(tmp_path).robot().to_toml() == craft.to_toml()
    _rewrite_npz(tmp_path, robot_toml=None, loads_json=None, orientation_set_json=None)
    old = load_workspace(tmp_path)
    assert old.robot_toml == "" and old.loads is None and old.count("sfw") > 0
    with pytest.raises(InputError, match="carries no robot"):
        old.robot()


def test_an_infinite_t_max_is_exactly_no_upper_bound(craft) -> None:
    from cdpr_ws.feasibility import classify_decomposed, decomposed_statics

    poses = _grid_sample(Grid.from_box((-1, 4.7, -1, 5.3, 0.1, 2.5), 0.1), 300, seed=6)
    W, w, tau_p, nb, ok = decomposed_statics(craft, poses)
    inf = classify_decomposed(W, w, tau_p, nb, ok, craft.t_min, np.full(8, np.inf))
    big = classify_decomposed(W, w, tau_p, nb, ok, craft.t_min, np.full(8, 1e300))
    np.testing.assert_array_equal(inf.margin_sfw, big.margin_sfw)
    np.testing.assert_array_equal(inf.margin_rsfw, big.margin_rsfw)
    W2, w2 = _statics(craft, poses)
    ref = _lower_only_margin(W2, w2, craft.t_min)
    clear = np.abs(ref) > MARGIN_TOL
    np.testing.assert_array_equal(inf.sfw[clear], ref[clear] > 0)
    assert 0 < np.count_nonzero(inf.sfw) < len(poses)
    lp = classify_decomposed(
        W,
        w,
        tau_p,
        nb,
        ok,
        craft.t_min,
        np.full(8, np.inf),
        method="lp",
        release_map=False,
        rsfw=False,
    )
    np.testing.assert_array_equal(lp.sfw[clear], ref[clear] > 0)
