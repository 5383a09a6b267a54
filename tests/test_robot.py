"""Robot files: the embedded CRAFT data, and validation errors that name file, field, value."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from cdpr_ws.errors import RobotFileError, UnknownNameError
from cdpr_ws.robot import Robot, available_robots, load_robot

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
            f"b = [{0.2 * np.cos(ang):.3f}, {0.2 * np.sin(ang):.3f}, "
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
        (GOOD + _cables(6), "cables", "at least 7"),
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


def test_duplicate_exit_points(tmp_path):
    text = GOOD + _cables(8)
    text = text.replace("a = [-2.000, 0.000, 3.0]", "a = [2.000, 0.000, 3.0]")
    with pytest.raises(RobotFileError, match=r"cables 1 and 5 have the same exit point"):
        load_robot(_write(tmp_path, text))


def test_bad_toml_and_missing_file(tmp_path):
    with pytest.raises(RobotFileError, match="invalid TOML"):
        load_robot(_write(tmp_path, "name = "))
    with pytest.raises(RobotFileError, match="no such robot file"):
        load_robot(tmp_path / "absent.toml")
    with pytest.raises(UnknownNameError, match="available: craft"):
        load_robot("nonexistent")


def test_unreadable_file(tmp_path, monkeypatch):
    path = _write(tmp_path, GOOD + _cables(8))

    def refuse(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", refuse)
    with pytest.raises(RobotFileError, match="cannot read the file: Permission denied"):
        load_robot(path)


def test_dataclass_validates_directly():
    with pytest.raises(RobotFileError, match="at least 7"):
        Robot(name="x", a=np.zeros((3, 3)), b=np.zeros((3, 3)), mass=1.0)
