"""Robot files: the embedded CRAFT data, and validation errors that name file, field, value."""

from __future__ import annotations

import csv
import subprocess
import sys
import warnings
from pathlib import Path

import hypothesis.extra.numpy as hnp
import numpy as np
import pytest
import tomllib
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws.errors import CdprWarning, RobotFileError, UnknownNameError
from cdpr_ws.robot import MAX_CABLES, Robot, available_robots, load_robot, robot_from_dict

DATA = Path(__file__).parent / "data" / "craft_geometry.csv"


def test_craft_matches_measured_geometry(craft):
    rows = [r for r in csv.DictReader(line for line in DATA.open() if not line.startswith("#"))]
    assert len(rows) == craft.m == 8
    for row in rows:
        i = int(row["i"]) - 1
        np.testing.assert_array_equal(craft.a[i], [float(row[k]) for k in ("Ax", "Ay", "Az")])
        np.testing.assert_array_equal(craft.b[i], [float(row[k]) for k in ("Bx", "By", "Bz")])


def test_craft_published_parameters(craft):
    assert craft.mass == 10.0
    np.testing.assert_array_equal(craft.com, 0.0)
    np.testing.assert_array_equal(craft.t_min, 0.0)
    np.testing.assert_array_equal(craft.t_max, 80.0)
    assert craft.cable.diameter == pytest.approx(0.7e-3)
    assert craft.cable.es_bench == 1.0e4
    assert craft.cable.es_calibrated == 625.0
    assert craft.gravity == 9.81
    assert craft.drive is not None and craft.drive.drum_radius.shape == (8,)
    assert "craft" in available_robots()


def test_arrays_are_read_only(craft):
    with pytest.raises(ValueError):
        craft.a[0, 0] = 1.0


GOOD = """
name = "t"
[platform]
mass = 5.0
[tension]
t_min = 0.0
t_max = 50.0
"""


def _cables(m: int, extra: str = "") -> str:
    out = []
    for i in range(m):
        ang = 2 * np.pi * i / m
        out.append(
            f"[[cables]]\na = [{2 * np.cos(ang):.3f}, {2 * np.sin(ang):.3f}, 3.0]\n"
            # anchors stretched along x: a platform similar to the base would be
            # architecturally singular (W of rank 5 at every level pose)
            f"b = [{0.3 * np.cos(ang):.3f}, {0.2 * np.sin(ang):.3f}, "
            f"{0.05 * (-1) ** i:.3f}]\n{extra if i == 2 else ''}"
        )
    return "\n".join(out)


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return p


def test_good_file_loads(tmp_path):
    r = load_robot(_write(tmp_path, GOOD + _cables(8)))
    assert r.m == 8 and r.t_max[3] == 50.0 and r.drive is None


def test_per_cable_bounds(tmp_path):
    r = load_robot(_write(tmp_path, GOOD + _cables(8, "t_max = 20.0\n")))
    assert r.t_max[2] == 20.0 and r.t_max[1] == 50.0


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        (GOOD + _cables(5), "cables", "at least 6"),
        (GOOD.replace("mass = 5.0", "mass = 0.0") + _cables(8), "platform.mass", "> 0"),
        (GOOD.replace("mass = 5.0", "mass = -2") + _cables(8), "platform.mass", "> 0"),
        (GOOD.replace("mass = 5.0", "mass = nan") + _cables(8), "platform.mass", "non-finite"),
        (GOOD.replace("t_max = 50.0", "t_max = 0.0") + _cables(8), "t_min", "t_min must be"),
        (
            GOOD.replace("mass = 5.0", "mass = 5.0\nmas = 3") + _cables(8),
            "platform.mas",
            "unknown key",
        ),
        (GOOD + "colour = 1\n" + _cables(8), "colour", "unknown key"),
        (GOOD + _cables(8, "c = [1, 2, 3]\n"), "cables[3].c", "unknown key"),
        (
            GOOD + _cables(8).replace("a = [2.000, 0.000, 3.0]", "a = [2.0, 0.0]"),
            "cables[1].a",
            "shape",
        ),
        (
            GOOD + _cables(8).replace("a = [2.000, 0.000, 3.0]", "a = [2.0, 0.0, inf]"),
            "cables[1].a",
            "non-finite",
        ),
        (
            GOOD + _cables(8).replace("a = [2.000, 0.000, 3.0]", 'a = [2.0, "x", 3.0]'),
            "cables[1].a",
            "numbers",
        ),
        (GOOD + _cables(8, "t_max = -1.0\n"), "cables[3].t_max", "t_min must be"),
        (
            GOOD.replace("t_max = 50.0", "t_max = -2.0") + _cables(8),
            "tension.t_max",
            "t_min must be",
        ),
        (GOOD.replace("mass = 5.0", "mass = true") + _cables(8), "platform.mass", "number"),
        (
            GOOD.replace("mass = 5.0", "mass = 1" + "0" * 400) + _cables(8),
            "platform.mass",
            "too large",
        ),
        (
            GOOD + "[drive]\ndrum_radius = [[0.03], [0.03, 0.02]]\nmotor_inertia = 1e-3\n"
            "coulomb_friction = 0.0\nviscous_friction = 0.0\n" + _cables(8),
            "drive.drum_radius",
            "numbers",
        ),
        (
            GOOD + "[drive]\ndrum_radius = true\nmotor_inertia = 1e-3\n"
            "coulomb_friction = 0.0\nviscous_friction = 0.0\n" + _cables(8),
            "drive.drum_radius",
            "number",
        ),
        (
            GOOD
            + _cables(8).replace("a = [2.000, 0.000, 3.0]", "a = [2.0, 0.0, 1" + "0" * 400 + "]"),
            "cables[1].a",
            "numbers",
        ),
    ],
)
def test_validation_names_file_field_value(tmp_path, text, field, words):
    path = _write(tmp_path, text)
    with pytest.raises(RobotFileError) as info:
        load_robot(path)
    msg = str(info.value)
    assert str(path) in msg
    assert field in msg
    assert words in msg


def test_shared_exit_points_are_allowed_and_noted(tmp_path):
    # Cable 5's exit point moved onto cable 1's (as NIST RoboCrane pairs its cables).
    text = GOOD + _cables(8)
    text = text.replace("a = [-2.000, 0.000, 3.0]", "a = [2.000, 0.000, 3.0]")
    robot = load_robot(_write(tmp_path, text))
    np.testing.assert_array_equal(robot.a[0], robot.a[4])
    assert robot.shared_exit_points() == [[0, 4]]
    out = subprocess.run(
        [sys.executable, "-m", "cdpr_ws", "info", "--robot", str(tmp_path / "robot.toml")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "cables 1, 5 leave from the same exit point" in out


def test_the_same_cable_twice_is_rejected(tmp_path):
    text = GOOD + _cables(8)
    # Cable 5 gets cable 1's exit point AND anchor point.
    text = text.replace("a = [-2.000, 0.000, 3.0]\nb = [-0.300, 0.000, 0.050]", "XX")
    assert "XX" in text
    text = text.replace("XX", "a = [2.000, 0.000, 3.0]\nb = [0.300, 0.000, 0.050]")
    with pytest.raises(RobotFileError, match=r"cables 1 and 5 have the same exit point and"):
        load_robot(_write(tmp_path, text))


@pytest.mark.parametrize("value", ['["0", 0.0, 3.1]', '[2.0, "0.0", 3.0]', '[2.0, 0.0, "3"]'])
def test_strings_in_arrays_are_rejected(tmp_path, value):
    text = GOOD + _cables(8).replace("a = [2.000, 0.000, 3.0]", f"a = {value}")
    with pytest.raises(RobotFileError) as info:
        load_robot(_write(tmp_path, text))
    msg = str(info.value)
    assert "cables[1].a" in msg and "not the string" in msg


def test_strings_in_arrays_are_rejected_by_the_dataclass():
    a = np.array([[2.0, 0.0, 3.0]] * 8, dtype=object)
    a[0, 0] = "0"
    with pytest.raises(RobotFileError, match="expected numbers"):
        Robot(name="x", a=a, b=np.zeros((8, 3)), mass=1.0)
    with pytest.raises(RobotFileError, match="expected numbers"):
        Robot(name="x", a=np.full((8, 3), "1.0"), b=np.zeros((8, 3)), mass=1.0)


@pytest.mark.parametrize(
    ("tension", "override", "field", "value"),
    [
        # global t_min >= global t_max: the message names t_max's field and value
        ("t_min = 60.0\nt_max = 50.0", "", "tension.t_max", "50.0"),
        # a cable's t_max override below the global t_min
        ("t_min = 10.0\nt_max = 50.0", "t_max = 5.0\n", "cables[3].t_max", "5.0"),
        # a cable's t_min override above the global t_max
        ("t_min = 0.0\nt_max = 50.0", "t_min = 70.0\n", "cables[3].t_min", "70.0"),
    ],
)
def test_bound_conflict_names_the_field_it_comes_from(tmp_path, tension, override, field, value):
    text = GOOD.replace("t_min = 0.0\nt_max = 50.0", tension) + _cables(8, override)
    with pytest.raises(RobotFileError) as info:
        load_robot(_write(tmp_path, text))
    msg = str(info.value)
    assert f"field '{field}'" in msg
    assert msg.endswith(f"(got {value})")
    assert "cable 3" in msg if "cables[3]" in field else "cable 1" in msg


def test_too_many_cables_is_one_clear_error(tmp_path):
    rows = "\n".join("[[cables]]\na = [1, 2, 3]\nb = [0, 0, 0]" for _ in range(MAX_CABLES + 1))
    with pytest.raises(RobotFileError, match=f"more than the {MAX_CABLES}"):
        load_robot(_write(tmp_path, GOOD + rows))


def test_many_cables_validate_without_a_quadratic_loop():
    # 3,000 distinct cables on a helix: the duplicate check must still find the one pair
    # that coincides (a k-d tree; the old pairwise loop took 83 s here).
    t = np.linspace(0.0, 60.0, 3000)
    a = np.column_stack([3 * np.cos(t), 3 * np.sin(t), 3 + 0.001 * t])
    b = np.column_stack([0.2 * np.cos(t), 0.2 * np.sin(t), 0.01 * np.sin(7 * t)])
    a[2999], b[2999] = a[17], b[17]
    with pytest.raises(RobotFileError, match="cables 18 and 3000 have the same exit point and"):
        Robot(name="helix", a=a, b=b, mass=1.0)
    a[2999] += 1e-6  # just beyond the 1e-9 m coincidence tolerance
    assert Robot(name="helix", a=a, b=b, mass=1.0).m == 3000


def test_rank_deficient_robots_warn_and_say_why(tmp_path):
    # Every anchor at the platform origin: a point-mass platform, W has rank 3.
    text = GOOD + "\n".join(
        f"[[cables]]\na = [{2 * np.cos(k):.3f}, {2 * np.sin(k):.3f}, 3.0]\nb = [0, 0, 0]"
        for k in range(8)
    )
    with pytest.warns(CdprWarning, match=r"rank 3 < 6.*cables 1, 2, 3, 4, 5, 6, 7, 8 share one"):
        robot = load_robot(_write(tmp_path, text))
    assert "rank 3" in robot.rank_deficiency()
    # Collinear exit points, distinct anchors
    text = GOOD + "\n".join(
        f"[[cables]]\na = [{k:.1f}, 0.0, 3.0]\nb = [{0.1 * np.cos(k):.3f}, "
        f"{0.1 * np.sin(k):.3f}, {0.05 * (-1) ** k:.3f}]"
        for k in range(8)
    )
    with pytest.warns(CdprWarning, match=r"all exit points lie on one line"):
        load_robot(_write(tmp_path, text))


def test_a_platform_similar_to_the_base_is_architecturally_singular(tmp_path):
    # Exit points and anchors on similar, aligned octagons: every level pose is singular
    # (rank 5; checked independently at random level poses in the next lines).
    ang = 2 * np.pi * np.arange(8) / 8
    a = np.column_stack([2 * np.cos(ang), 2 * np.sin(ang), np.full(8, 3.0)])
    b = np.column_stack([0.2 * np.cos(ang), 0.2 * np.sin(ang), 0.05 * (-1) ** np.arange(8)])
    for p in np.random.default_rng(5).uniform([-1, -1, 0.5], [1, 1, 2.5], size=(5, 3)):
        u = a - (p + b)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        assert np.linalg.matrix_rank(np.vstack([u.T, np.cross(b, u).T]), tol=1e-9) == 5
    msg = Robot(name="similar", a=a, b=b, mass=1.0).rank_deficiency()
    assert "rank 5" in msg and "architectural singularity" in msg


def test_full_rank_robots_do_not_warn(craft, tmp_path):
    assert craft.rank_deficiency() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_robot(_write(tmp_path, GOOD + _cables(8)))


def test_to_toml_round_trips_craft_exactly(craft):
    again = robot_from_dict(tomllib.loads(craft.to_toml()))
    _assert_same_robot(craft, again)


def _assert_same_robot(one: Robot, two: Robot) -> None:
    for name in ("a", "b", "com", "inertia", "t_min", "t_max", "platform_size"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    assert (one.name, one.mass, one.gravity) == (two.name, two.mass, two.gravity)
    assert vars(one.cable) == vars(two.cable) or (
        one.cable.diameter,
        one.cable.es_bench,
        one.cable.es_calibrated,
        one.cable.es_axial,
    ) == (two.cable.diameter, two.cable.es_bench, two.cable.es_calibrated, two.cable.es_axial)
    assert (one.drive is None) == (two.drive is None)
    if one.drive is not None:
        for key in ("drum_radius", "motor_inertia", "coulomb_friction", "viscous_friction"):
            np.testing.assert_array_equal(getattr(one.drive, key), getattr(two.drive, key))


@settings(max_examples=60, deadline=None)
@given(
    a=hnp.arrays(int, (8, 3), elements=st.integers(-(10**6), 10**6), unique=True).map(
        lambda k: k / 1000.0
    ),
    b=hnp.arrays(float, (8, 3), elements=st.floats(-1.0, 1.0)),
    mass=st.floats(1e-3, 1e4),
    t_min=st.floats(0.0, 1e3),
    span=st.floats(1e-3, 1e6),
    name=st.text(min_size=1, max_size=12),
)
def test_to_toml_round_trips_any_robot_exactly(a, b, mass, t_min, span, name):
    # Entries at least 1 mm apart make every exit point distinct: no two cables coincide.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CdprWarning)  # random robots may be rank-deficient
        robot = Robot(name=name, a=a, b=b, mass=mass, t_min=t_min, t_max=t_min + span)
        again = robot_from_dict(tomllib.loads(robot.to_toml()))
    _assert_same_robot(robot, again)


def test_bad_toml_and_missing_file(tmp_path):
    with pytest.raises(RobotFileError, match="invalid TOML"):
        load_robot(_write(tmp_path, "name = "))
    with pytest.raises(RobotFileError, match="no such robot file"):
        load_robot(tmp_path / "absent.toml")
    with pytest.raises(UnknownNameError, match="available: cogiro, craft, ipanema2"):
        load_robot("nonexistent")


def test_unreadable_file(tmp_path, monkeypatch):
    path = _write(tmp_path, GOOD + _cables(8))

    def refuse(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", refuse)
    with pytest.raises(RobotFileError, match="cannot read the file: Permission denied"):
        load_robot(path)


def test_dataclass_validates_directly():
    with pytest.raises(RobotFileError, match="at least 6"):
        Robot(name="x", a=np.zeros((3, 3)), b=np.zeros((3, 3)), mass=1.0)


@pytest.mark.parametrize(
    ("name", "pose", "bounds", "mass"),
    [
        # CoGiRo, suspended, at the CASPR model's initial pose
        ("cogiro", [0.0, 0.0, 2.0, 0.0, 0.0, 0.0], (100.0, 5000.0), 91.058),
        # IPAnema 2, fully constrained (4 exit points high, 4 low)
        ("ipanema2", [0.0, 0.0, 3.0, 0.0, 0.0, 0.0], (0.0, 200.0), 10.0),
        ("ipanema2", [1.0, -0.5, 2.5, 0.05, -0.05, 0.1], (0.0, 200.0), 10.0),
        # NIST RoboCrane, 6 cables (unique tensions) at CASPR's initial pose
        ("robocrane", [0.0, 0.0, 1.5, 0.0, 0.0, 0.0], (0.0, 5000.0), 1.0),
        ("robocrane", [0.3, 0.2, 1.0, 0.02, -0.03, 0.05], (0.0, 5000.0), 1.0),
    ],
)
def test_published_robots_hold_their_platform(name, pose, bounds, mass):
    """The embedded published robots: their tensions at a reference pose balance the
    platform's weight, checked with a W and a gravity wrench built here from the file's
    numbers (numpy, not cdpr_ws.model), and an independent LP says tensions exist."""
    from scipy.optimize import linprog
    from scipy.spatial.transform import Rotation

    from cdpr_ws import solve_tensions

    robot = load_robot(name)
    assert name in available_robots()
    assert robot.mass == mass and (robot.t_min.min(), robot.t_max.max()) == bounds
    rot = Rotation.from_euler("xyz", pose[3:]).as_matrix()  # docs/conventions.md: roll-pitch-yaw
    arm = robot.b @ rot.T
    u = robot.a - (np.asarray(pose[:3]) + arm)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w_mat = np.vstack([u.T, np.cross(arm, u).T])
    weight = np.array([0.0, 0.0, -robot.mass * robot.gravity])
    w_g = np.concatenate([weight, np.cross(rot @ robot.com, weight)])
    lp = linprog(
        np.zeros(robot.m),
        A_eq=w_mat,
        b_eq=-w_g,
        bounds=list(zip(robot.t_min, robot.t_max, strict=True)),
    )
    assert lp.status == 0
    res = solve_tensions(robot, [pose])
    assert res.found[0]
    tau = res.tau[0]
    assert np.all(tau >= robot.t_min - 1e-9) and np.all(tau <= robot.t_max + 1e-9)
    np.testing.assert_allclose(w_mat @ tau + w_g, 0.0, atol=1e-6 * robot.mass * robot.gravity)
