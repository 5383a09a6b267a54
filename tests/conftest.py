"""Shared fixtures: the CRAFT robot, an asymmetric 8-cable robot, and random poses;
the suite's compiled-code cache and its hypothesis profiles.

Compiled-code cache: the suite never reads or writes the user's cache
(``~/.cache/cdpr_ws`` or ``$CDPR_WS_CACHE``). It sets ``CDPR_WS_CACHE`` to one temporary
folder per session, shared by every test and subprocess of the session and removed at
its end, so a stale or foreign shared library cannot make a test pass or fail. Set
``CDPR_WS_TEST_CACHE=DIR`` to keep the compiled code in DIR and reuse it across runs
(about 9 s of C compilation per robot model saved).

Hypothesis: the ``ci`` profile (derandomized, so every run draws the same examples; no
deadline; failing examples printed as reproducible blobs) is loaded when ``CI`` is set
(``.ci/run`` sets it), the ``dev`` profile (random, no deadline) otherwise;
``HYPOTHESIS_PROFILE=NAME`` chooses one explicitly. The pytest header names the profile
and the cache folder.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np
import pytest
from hypothesis import settings

from cdpr_ws.robot import Robot, load_robot

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
_PROFILE = os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev")
settings.load_profile(_PROFILE)

_CACHE: dict[str, str] = {}


def pytest_configure(config: pytest.Config) -> None:
    keep = os.environ.get("CDPR_WS_TEST_CACHE")
    if keep:
        os.makedirs(keep, exist_ok=True)
        _CACHE["dir"] = keep
    else:
        _CACHE["dir"] = tempfile.mkdtemp(prefix="cdpr_ws-test-cache-")
        _CACHE["remove"] = _CACHE["dir"]
    _CACHE["previous"] = os.environ.get("CDPR_WS_CACHE", "")
    os.environ["CDPR_WS_CACHE"] = _CACHE["dir"]


def pytest_unconfigure(config: pytest.Config) -> None:
    if "dir" not in _CACHE:
        return
    if _CACHE["previous"]:
        os.environ["CDPR_WS_CACHE"] = _CACHE["previous"]
    else:
        os.environ.pop("CDPR_WS_CACHE", None)
    if "remove" in _CACHE:
        shutil.rmtree(_CACHE["remove"], ignore_errors=True)
    _CACHE.clear()


def pytest_report_header(config: pytest.Config) -> list[str]:
    p = settings.get_profile(_PROFILE)
    seed = "derandomized" if p.derandomize else "random seed (printed on failure)"
    kept = " (CDPR_WS_TEST_CACHE)" if os.environ.get("CDPR_WS_TEST_CACHE") else " (temporary)"
    return [
        f"hypothesis profile: {_PROFILE} ({seed}, deadline={p.deadline}, "
        f"print_blob={p.print_blob})",
        f"cdpr_ws compiled-code cache: {_CACHE.get('dir')}{kept}",
    ]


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
