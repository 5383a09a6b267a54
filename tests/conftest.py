"""Shared fixtures: the CRAFT robot, an asymmetric 8-cable robot, and random poses."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ws.robot import Robot, load_robot


@pytest.fixture(scope="session")
def craft() -> Robot:
    return load_robot("craft")


def asymmetric_robot() -> Robot:
    """An 8-cable suspended robot with an irregular frame, an offset centre of mass and
    per-cable bounds (defined here, independent of any file)."""
    a = [
        [0.2, -0.1, 3.1],
        [-0.3, 1.4, 2.9],
        [0.1, 4.6, 3.3],
        [1.9, 5.0, 3.0],
        [5.2, 4.4, 3.2],
        [5.6, 2.1, 2.8],
        [5.0, -0.4, 3.4],
        [2.6, -0.6, 3.0],
    ]
    b = [
        [0.15, -0.2, 0.1],
        [-0.2, 0.05, -0.1],
        [-0.18, 0.12, 0.12],
        [0.05, 0.22, -0.08],
        [0.2, 0.15, 0.1],
        [0.22, -0.05, -0.12],
        [0.1, -0.2, 0.08],
        [-0.1, -0.18, -0.1],
    ]
    return Robot(
        name="asym8",
        a=a,
        b=b,
        mass=14.0,
        com=[0.03, -0.02, -0.05],
        t_min=[1, 0, 2, 0, 0.5, 0, 1, 0],
        t_max=[90, 70, 100, 85, 95, 80, 75, 110],
        source="tests/conftest.py",
    )


@pytest.fixture(scope="session")
def asym() -> Robot:
    return asymmetric_robot()


def random_poses(
    robot: Robot, n: int, seed: int, angle: float = 0.3, margin: float = 0.3
) -> np.ndarray:
    """Uniform random poses inside the exit-point box, with random small angles [rad]."""
    rng = np.random.default_rng(seed)
    lo = robot.a.min(axis=0) + margin
    hi = robot.a.max(axis=0) - margin
    lo[2] = 0.1
    hi[2] = robot.a[:, 2].min() - margin
    p = rng.uniform(lo, hi, size=(n, 3))
    r = rng.uniform(-angle, angle, size=(n, 3))
    return np.hstack([p, r])
