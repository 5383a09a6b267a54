"""What the controller reports at every period (:class:`ControlStatus`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# ----------------------------------------------------------------------------- status
@dataclass(slots=True)
class ControlStatus:
    """What the controller did at one period.

    Attributes:
        t: controller clock [s].
        mode: ``"nominal"``, ``"release"`` or ``"stop"``.
        reason: why the controller is not nominal ("" when nominal).
        fault: the kind of the stop: ``"collision"``, ``"sensor"``, ``"solver"``, ``"sfw"``,
            ``"encoder"``, ``"watchdog"``, ``"actuator"``, ``"input"``, ``"internal"``;
            "" otherwise.
        brake: the brakes must be on (stop; a controlled stop engages them once the
            trajectory is at rest, ``stop_decel`` after the stop).
        detected: (m,) bool, the detector's collision flags.
        t_col: detection time [s] (NaN: none).
        released: released cable 1..m (0: none).
        s: release profile value s(t - t_col) [-].
        x_d: desired pose (6,) [m, rad].
        tau_ff: feed-forward tensions (m,) [N] (NaN when not computed).
        t_max: upper tension bounds used (m,) [N].
        q_d: desired drum angles (m,) [rad].
        e: angle error q_d - q (m,) [rad].
        state: the reaction's state (:data:`cdpr_ws.control.fsm.STATES`:
            ``nominal``, ``stop_decel``, ``braked``, ...).
        heartbeat: periods completed since construction or reset() [-]: a drive that
            sees it unchanged for ``watchdog.HEARTBEAT_TIMEOUT`` periods engages safe
            torque off.
    """

    t: float
    mode: str
    reason: str
    fault: str
    brake: bool
    detected: np.ndarray
    t_col: float
    released: int
    s: float
    x_d: np.ndarray
    tau_ff: np.ndarray
    t_max: np.ndarray
    q_d: np.ndarray
    e: np.ndarray
    state: str = ""
    heartbeat: int = 0
