"""The collision detector as the controller sees it: construction, flags, re-arming."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..collision import contact_ranges
from ..detection import CollisionDetector
from ..errors import InputError
from ..localisation import LocalisedDetector
from ..robot import Robot
from .config import ControllerConfig


# ------------------------------------------------------------------------- detector
class _NoDetector:
    def __init__(self, m: int) -> None:
        self._flags = np.zeros(m, dtype=bool)

    def update(self, tau_measured, tau_ff, t):
        return self._flags

    def reset(self) -> None:
        pass


def _rearm(detector: Any) -> None:
    """Re-arm a detector from the current measurement (``rearm()`` where it has one,
    else ``reset()``): during a release the measured tensions differ from the
    reference by the redistribution that the plant follows with a lag."""
    getattr(detector, "rearm", detector.reset)()


def _plain(value: Any, m: int) -> bool:
    """A float64 ndarray of shape (m,): the fast path's inputs (checked in C)."""
    return type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (m,)


def _flags_of(result: Any, m: int) -> np.ndarray:
    """Per-cable bool flags (m,) from a detector's update() result."""
    if isinstance(result, np.ndarray):
        return result.astype(bool, copy=False).reshape(-1)
    flags = getattr(result, "flags", None)
    if flags is None:
        flags = getattr(result, "v_col", None)
    if flags is None:
        flags = result[0] if isinstance(result, tuple) else result
    arr = np.asarray(flags, dtype=bool).reshape(-1)
    if arr.shape != (m,):
        raise InputError(f"detector returned flags of shape {arr.shape}, expected ({m},)")
    return arr


def _names(flags: np.ndarray) -> str:
    """The flagged cables' numbers (1..m), comma-separated."""
    return ", ".join(str(int(i) + 1) for i in np.nonzero(flags)[0])


def make_detector(
    robot: Robot, cfg: ControllerConfig, f_adm: float, es: float, winch: Any, poses: Any
) -> Any:
    """The detector that ``cfg.detector`` names (an object is used as it is).

    Args:
        f_adm: admissible contact force [N]; es: ES of the thresholds [N]; winch: the
            winch model; poses: a callable returning the trajectory's poses (N, 6) for
            the reachable-contact thresholds.
    """
    kind = cfg.detector
    if not isinstance(kind, str):
        return kind
    if kind == "none":
        return _NoDetector(robot.m)
    if cfg.detector_contact == "mid":
        contact: Any = "mid"
    else:
        contact = contact_ranges(robot, poses(), cfg.z_band).union()
    if kind == "localised":  # the band rule (tolerant), relaxed by a contact estimate
        band = CollisionDetector.from_robot(
            robot, f_adm=f_adm, es=es, filter="tolerant", contact=contact
        )
        return LocalisedDetector(robot, band, winch, f_adm=f_adm)
    return CollisionDetector.from_robot(robot, f_adm=f_adm, es=es, filter=kind, contact=contact)
