"""Real-time controller of a CDPR: computed torque, collision reaction, cable release.

Paper: Rousseau, Chevallereau, Caro, Mechatronics 86 (2022), section 3.2-3.4 (Eq. 15-21,
Table 1, Fig. 13) and section 6.2 (Fig. 22). Theory and choices: docs/control.md.

One object, :class:`Controller`, called once per period (1 kHz) with what a real robot
measures::

    torques, status = controller.step(t, q, q_dot, tau_measured)

``q``, ``q_dot``: drum angles [rad] and rates [rad/s], (m,); ``tau_measured``: the
tension sensors [N], (m,) (None for a missing sample). ``torques`` (m,) [N m] is always
finite; ``status`` (:class:`ControlStatus`) says the mode, why, and what the controller
computed. ``step`` never raises: any fault (a non-finite or missing sensor sample, a
stuck or implausible tension sensor, a tension/encoder disagreement, an encoder jump, a
torque saturated too long, a tension solve without solution, a trajectory leaving the
static feasible workspace, a gap, a repeat or a reversal of the clock (the watchdog), a
bad input, an internal error) latches the ``stop`` mode: zero torque and the brakes on
(``status.brake``), with the reason in ``status.reason`` and its kind in
``status.fault`` (docs/control.md#faults). ``status.state`` names the reaction's state
and ``status.heartbeat`` counts the periods done (a drive's safe torque off watches it).

The law (Eq. 20), per cable i::

    Gamma = I_m (q''_d + K_v e' + K_p e + K_i int e)          corrector Gamma_C
          + f_s sgn(q') + f_v q'                               friction compensation
          + r_d tau_ff,     tau_ff = -W^+ w_ext + N lam         feed-forward (Eq. 21)

with e = q_d - q and tau_ff the minimum-norm tension distribution (Eq. 19) at the
desired pose, from :class:`cdpr_ws.tension.realtime.RealtimeSolver`.

Length/angle model (:class:`cdpr_ws.drive.WinchModel`): the drum angle q winds the cable in, so the
unstretched length from the drum to the platform is ``L0 = L_zero - r_d q``; the
cable is elastic, ``tau = ES (l + l_d - L0) / L0`` with l = |A_i B_i| and l_d the fixed
length from the drum to the exit pulley. The desired angle puts the desired tension in
the cable at the desired pose (elastic compensation; off: the paper's inelastic model
``L0 = l + l_d``).

Modes (Fig. 22): ``nominal``; ``stop`` (the paper's experiment: emergency stop on
detection, or any fault); ``release``: the detector flags cable k, the controller
brings the trajectory to rest and lowers cable k's upper bound along
t_max,k(t) = t_max,k - s(t - t_col)(t_max,k - t_min,k) (:mod:`cdpr_ws.release`); the
tension distribution moves cable k's load to the others at the same pose, and the
cable selector scales cable k's corrector torque by 1 - s(t). The controller does not
import the simulator.

The reaction is one explicit state machine (:mod:`cdpr_ws.control.fsm`: named states,
plain events, one transition table printed in docs/control.md#states); the fault
monitor (:mod:`.monitor`) and the watchdog (:mod:`.watchdog`) run outside the table in
every state. Modules: :mod:`.config` (settings and named constants), :mod:`.law`
(Eq. 20 and the fused period), :mod:`.isolation`, :mod:`.monitor`, :mod:`.watchdog`,
:mod:`.fsm`, :mod:`.period` (the running period), :mod:`.stop` (the controlled stop),
:mod:`.release` (release and retreat), :mod:`.restart` (re-arming), :mod:`.plans`
(tables prepared at construction), :mod:`.controller` (:class:`Controller`).
"""

from .config import (
    CONTROLLED_STOPS,
    DEFAULT_DETECTOR,
    DETECTORS,
    INPUT_LIMIT,
    ISOLATION_RULES,
    MODES,
    REACTIONS,
    REARM_ALIGNED,
    REARM_CONFIRM_TIME,
    REARM_RESUME_TIME,
    REARM_WIND_SPEED,
    RELEASE_MODES,
    SLACK_WIND_SPEED,
    STILL_PRESSED_PICKS,
    TABLE1_GAINS,
    WIND_BACK_SPEED,
    WIND_BACK_TIME,
    WIND_IN_NEAR,
    WIND_IN_SPEED,
    YIELD_HEADROOM,
    YIELD_HYSTERESIS,
    YIELD_TIME,
    ControllerConfig,
    Gains,
)
from .controller import Controller
from .fsm import EVENTS, FAULT_REACTIONS, STATES, TABLE
from .law import _ControlLaw as _ControlLaw  # tests/test_pulleys.py
from .status import ControlStatus
from .watchdog import HEARTBEAT_TIMEOUT

__all__ = [
    "CONTROLLED_STOPS",
    "DEFAULT_DETECTOR",
    "DETECTORS",
    "EVENTS",
    "FAULT_REACTIONS",
    "HEARTBEAT_TIMEOUT",
    "INPUT_LIMIT",
    "ISOLATION_RULES",
    "MODES",
    "REACTIONS",
    "REARM_ALIGNED",
    "REARM_CONFIRM_TIME",
    "REARM_RESUME_TIME",
    "REARM_WIND_SPEED",
    "RELEASE_MODES",
    "SLACK_WIND_SPEED",
    "STATES",
    "STILL_PRESSED_PICKS",
    "TABLE",
    "TABLE1_GAINS",
    "WIND_BACK_SPEED",
    "WIND_BACK_TIME",
    "WIND_IN_NEAR",
    "WIND_IN_SPEED",
    "YIELD_HEADROOM",
    "YIELD_HYSTERESIS",
    "YIELD_TIME",
    "ControlStatus",
    "Controller",
    "ControllerConfig",
    "Gains",
]
