"""The winch (drive) model of a CDPR: drum angle, unstretched cable length, tension.

Shared by the controller (:mod:`cdpr_ws.control`, which inverts it for the desired drum
angles) and the plant (:mod:`cdpr_ws.sim`, which uses it with its own stiffness and
drum-to-exit length). Below both in the data flow: it imports neither. Theory:
docs/control.md, "Length/angle model".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .model import get_model
from .robot import Robot

__all__ = ["DEFAULT_DRUM_TO_EXIT", "WinchModel", "home_pose"]

DEFAULT_DRUM_TO_EXIT = 2.5
"""Cable length from the drum to the exit pulley A_i [m]. ASSUMPTION: the paper does
not give it; CRAFT's winches stand near the floor (section 4.4 pulls the cable "between
the drum and the exit point" at a height marked on the frame) and its pulleys are at
about 2.78 m, so about 2.5 m of cable runs up each pillar. It enters the cable stiffness
ES / (l + l_d). Not a robot-file field (docs/control.md)."""


def home_pose(robot: Robot) -> np.ndarray:
    """The reference pose where the drum angles are zero: the centre of the exit-point
    frame in x, y, 1.3 m high, level [m, rad]."""
    c = robot.a.mean(axis=0)
    return np.array([c[0], c[1], 1.3, 0.0, 0.0, 0.0])


# ------------------------------------------------------------------------ winch model
@dataclass(frozen=True, eq=False)
class WinchModel:
    """Length/angle model of the winches, shared by the controller and a plant model.

    Drum angle q [rad] > 0 winds the cable in. With L_zero the unstretched cable length
    from the drum to the platform anchor at q = 0::

        L0(q) = L_zero - r_d q                     unstretched length [m]
        tau   = ES (l + l_d - L0) / L0             tension [N], >= 0 (slack: 0)

    where l = |A_i B_i| [m] and l_d the drum-to-exit length [m].

    Attributes:
        drum_radius: r_d (m,) [m].
        drum_to_exit: l_d (m,) [m].
        es: axial stiffness product ES [N].
        length_zero: L_zero (m,) [m].
    """

    drum_radius: np.ndarray
    drum_to_exit: np.ndarray
    es: float
    length_zero: np.ndarray

    def __post_init__(self) -> None:
        r = np.array(self.drum_radius, dtype=float).reshape(-1)
        m = r.shape[0]
        for name, arr in (
            ("drum_radius", r),
            ("drum_to_exit", np.broadcast_to(np.asarray(self.drum_to_exit, float), (m,))),
            ("length_zero", np.broadcast_to(np.asarray(self.length_zero, float), (m,))),
        ):
            if not np.all(np.isfinite(arr)):
                raise InputError(f"winch {name}: not finite: {arr.tolist()}")
            low = 0.0 if name == "drum_to_exit" else 1e-12
            if np.any(arr < low):
                raise InputError(f"winch {name}: must be {'>= 0' if low == 0 else '> 0'} [m]")
            a = np.array(arr, dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        es = float(self.es)
        if not math.isfinite(es) or es <= 0:
            raise InputError(f"winch es: must be a stiffness product > 0 [N], got {self.es!r}")
        object.__setattr__(self, "es", es)

    @property
    def m(self) -> int:
        """Number of cables."""
        return int(self.drum_radius.shape[0])

    @classmethod
    def from_robot(
        cls,
        robot: Robot,
        *,
        drum_to_exit: float | np.ndarray = DEFAULT_DRUM_TO_EXIT,
        es: float | None = None,
        zero_pose: np.ndarray | None = None,
    ) -> WinchModel:
        """The winches of ``robot``: its drum radii (robot.drive), ES = cable.es_axial, and
        q = 0 where the unstretched length equals the geometric length at ``zero_pose``
        (default :func:`home_pose`).

        Raises:
            InputError: the robot file has no [drive] table.
        """
        if robot.drive is None:
            raise InputError(
                f"robot {robot.name!r} has no [drive] table (drum radius, motor inertia, "
                "friction): the controller and the simulator need one"
            )
        pose = home_pose(robot) if zero_pose is None else np.asarray(zero_pose, dtype=float)
        lengths = get_model(robot).cable_lengths(pose)[0]
        l_d = np.broadcast_to(np.asarray(drum_to_exit, dtype=float), (robot.m,))
        return cls(
            drum_radius=robot.drive.drum_radius,
            drum_to_exit=l_d,
            es=robot.cable.es_axial if es is None else es,
            length_zero=lengths + l_d,
        )

    def unstretched(self, q: np.ndarray) -> np.ndarray:
        """L0(q) = L_zero - r_d q [m] for drum angles q [rad]."""
        return self.length_zero - self.drum_radius * np.asarray(q, dtype=float)

    def angles(self, lengths: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        """Drum angles [rad] that give tensions ``tau`` [N] (None: 0, the inelastic model)
        at cable lengths |A_i B_i| ``lengths`` [m]."""
        total = np.asarray(lengths, dtype=float) + self.drum_to_exit
        if tau is not None:
            total = total / (1.0 + np.asarray(tau, dtype=float) / self.es)
        return (self.length_zero - total) / self.drum_radius

    def tension(self, lengths: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Static tensions [N] at cable lengths [m] and drum angles [rad] (0 when slack)."""
        l0 = self.unstretched(q)
        return np.maximum(0.0, self.es * (np.asarray(lengths) + self.drum_to_exit - l0) / l0)
