"""The 1 kHz controller object (:class:`Controller`); see the package docstring."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..collision import admissible_force
from ..drive import WinchModel
from ..errors import InputError
from ..release import ReleaseBounds
from ..retreat import RetreatPlan
from ..robot import Robot
from ..tension.realtime import RealtimeSolver
from .config import REARM_RESUME_TIME, ControllerConfig
from .detectors import make_detector
from .fsm import FAULT_REACTIONS, TABLE, Machine, Stop
from .isolation import _Isolation
from .law import _ControlLaw, _FusedLaw
from .monitor import Checks, StuckCounter, _FaultMonitor
from .period import Running
from .plans import Plans, _RetreatTrack
from .reference import Reference, Settle
from .release import ReleaseReaction
from .restart import Restart
from .restored import Restored
from .status import ControlStatus
from .stop import ControlledStop, braked_status
from .stoplaw import _StopLaw
from .watchdog import Watchdog

__all__ = ["Controller"]


class Controller:
    """The 1 kHz controller (package docstring; docs/control.md).

    Args:
        robot: the robot; needs a [drive] table and m = 8 cables (redundancy 2).
        trajectory: the desired trajectory (:mod:`cdpr_ws.trajectory`), with
            ``sample(t) -> (x, x_dot, x_ddot)``.
        config: :class:`ControllerConfig`.
        winch: the length/angle model; default :meth:`WinchModel.from_robot` with
            ``config.drum_to_exit``.
        detector: a detector object (overrides ``config.detector``).
        solver: the tension solver (default a RealtimeSolver of the robot).
        t_start: clock time [s] of the first period (for the SFW check).

    Attributes:
        codegen_used: the controller's generated C code (control law, fused period, a
            controlled stop's period) is compiled; False: interpreted CasADi, because
            ``config.codegen`` is off or because compilation failed (then with a
            :class:`cdpr_ws.model.CodegenWarning`).
            The default RealtimeSolver reports its own ``solver.codegen_used``.
        t_sfw_exit: first time [s] the trajectory leaves the SFW (inf: never).
        fsm: the reaction's state machine (:class:`cdpr_ws.control.fsm.Machine`).
    """

    def __init__(
        self,
        robot: Robot,
        trajectory: Any,
        config: ControllerConfig | None = None,
        *,
        winch: WinchModel | None = None,
        detector: Any = None,
        solver: Any = None,
        t_start: float = 0.0,
    ) -> None:
        self.robot = robot
        self.config = cfg = ControllerConfig() if config is None else config
        self.m = m = robot.m
        self.winch = (
            WinchModel.from_robot(robot, drum_to_exit=cfg.drum_to_exit) if winch is None else winch
        )
        if self.winch.m != m:
            raise InputError(f"winch model has {self.winch.m} cables, the robot {m}")
        if robot.drive is None:  # from_robot raised already when winch was None
            raise InputError(f"robot {robot.name!r} has no [drive] table")
        self.trajectory = trajectory
        self.solver = RealtimeSolver(robot, codegen=cfg.codegen) if solver is None else solver
        self.t_min = robot.t_min.copy()
        self.t_max = robot.t_max.copy()
        self.f_adm = (
            float(cfg.f_adm)
            if cfg.f_adm is not None
            else admissible_force(cable_diameter=robot.cable.diameter)
        )
        self.detector_es = float(
            robot.cable.es_calibrated if cfg.detector_es is None else cfg.detector_es
        )
        self.plans = Plans(robot, trajectory, cfg, self.f_adm, self.detector_es, t_start)
        self.t_sfw_exit = self.plans.t_sfw_exit
        self.detector = detector if detector is not None else make_detector(
            robot, cfg, self.f_adm, self.detector_es, self.winch, self._contact_poses
        )  # fmt: skip
        self._observe = getattr(self.detector, "observe", None)
        self._build_functions(solver)
        self._ones = np.ones(m)
        self._iso_gain = 1.0 - math.exp(-cfg.dt / cfg.isolation_time)
        self._slow_gain = 1.0 - math.exp(-cfg.dt / 0.1)
        self._nan = np.full(m, np.nan)
        # everything a release needs, prepared before it is needed: the RSFW table
        # (plans) and each cable's bounds t_max(u), u = t - t_col (None: t_max not finite)
        self._release_bounds = [
            ReleaseBounds(cfg.release_profile, k + 1, self.t_min, self.t_max, t_start=0.0)
            if math.isfinite(self.t_max[k])
            else None
            for k in range(m)
        ]
        self._release_reasons = [f"releasing cable {k + 1}" for k in range(m)]
        self._watchdog = Watchdog(cfg.dt, cfg.watchdog_gap)
        self._stuck = StuckCounter(m, cfg)
        self.fsm = Machine(self)
        self._stop = ControlledStop(self)
        self._release = ReleaseReaction(self)
        self._restored = Restored(self)
        self._restart = Restart(self)
        self._running = Running(self)
        ref, settle, checks = Reference(self), Settle(self), Checks(self)
        self._desired, self._traj_time = ref.desired, ref.traj_time
        self._start_settling, self._settled = settle.start, settle.settled
        self._inputs, self._previous = checks.inputs, checks.previous
        self._monitor_period = checks.monitor_period
        self.periods = {
            "start": self._restart.start_period,
            "running": self._running.period,
            "stopping": self._stop.period,
            "braked": self._braked_period,
            "confirm": self._restart.confirm_period,
            "wind_in": self._restart.wind_in_period,
            "resume": self._resume_period,
        }
        self.reset()

    def _build_functions(self, solver: Any) -> None:
        """The compiled calls: the law, the fault monitor, the fused period (unless a
        solver was given: it is then called, then the law, then the checks) and the
        wrench isolation rule (a release controller's)."""
        cfg, robot, m = self.config, self.robot, self.m
        lim = cfg.torque_limit
        self.torque_limit = (
            2.0 * np.asarray(self.winch.drum_radius, dtype=float) * float(np.max(self.t_max))
            + np.asarray(robot.drive.coulomb_friction, dtype=float)
            if lim is None
            else np.full(m, float(lim))
        )
        self._law = _ControlLaw(robot, self.winch, cfg, self.torque_limit)
        self._monitor = _FaultMonitor(robot, self.winch, cfg, self.torque_limit)
        self._fused = _FusedLaw(robot, self._law, cfg, self._monitor) if solver is None else None
        self._stop_law = _StopLaw(robot, self, cfg) if solver is None else None
        self._at = None if self._fused is None else self._fused.at
        self.tension_range = self._monitor.tension_range
        wrench = cfg.reaction == "release" and cfg.isolation != "residual"
        self._isolation = self._make_isolation() if wrench else None
        self.codegen_used = (
            self._law.codegen_used
            and self._monitor.codegen_used
            and (self._fused is None or self._fused.codegen_used)
            and (self._stop_law is None or self._stop_law.codegen_used)
            and (self._isolation is None or self._isolation.codegen_used)
        )

    def _contact_poses(self) -> np.ndarray:
        """Poses every 0.1 s over the trajectory's horizon (one period of an endless
        trajectory), for the reachable-contact thresholds."""
        traj = self.trajectory
        horizon = self.plans.horizon()
        ts = np.linspace(0.0, horizon, max(2, int(horizon / 0.1) + 1))
        return np.array([traj.sample(float(t))[0] for t in ts])

    # ------------------------------------------------------------------ queries
    def _rsfw_over(self, k: int, t0: float, t1: float) -> bool:
        """:meth:`cdpr_ws.control.plans.Plans.rsfw_over` (kept for tests and studies)."""
        return self.plans.rsfw_over(k, t0, t1)

    def planned_retreat(self, cable: int, t: float = 0.0) -> RetreatPlan | None:
        """The retreat of ``cable`` (1..m) planned at construction for a release decided
        at clock time t [s] (from its hold pose; None: the hold pose is in RSFW_k, no
        retreat was found, or ``release_mode`` is not ``"retreat"``)."""
        if not isinstance(cable, (int, np.integer)) or not 1 <= int(cable) <= self.m:
            raise InputError(f"cable: expected a cable number 1..{self.m}, got {cable!r}")
        track = self.plans.retreat_track(int(cable) - 1, self.plans.hold_window(float(t))[1])
        return None if track is None else track.plan

    @property
    def retreat(self) -> RetreatPlan | None:
        """The plan of the retreat under way or done since the last reset (None: none)."""
        return None if self._track is None else self._track.plan

    @property
    def mode(self) -> str:
        """Current mode: nominal, release or stop."""
        return self.fsm.state.mode

    @property
    def state(self) -> str:
        """Current state of the reaction (:data:`cdpr_ws.control.fsm.STATES`)."""
        return self.fsm.state.name

    def initial_angles(self, t: float = 0.0) -> np.ndarray:
        """Drum angles q_d [rad] at time t of the trajectory (to start a robot or a plant)."""
        x = self.trajectory.sample(t)[0]
        res = self.solver.solve(np.asarray(x, dtype=float), self.t_min, self.t_max)
        if not res.found:
            raise InputError(f"the trajectory's pose at t = {t:g} s has no feasible tensions")
        z = np.zeros(self.m)
        _, q_d, _, _, _ = self._law(x, np.zeros(6), np.zeros(6), res.tau, z, z, z, z, z)
        return q_d

    def _make_isolation(self) -> _Isolation:
        """The compiled misfits of the configured ``wrench`` or ``wrench_length`` rule."""
        use = self.config.isolation == "wrench_length"
        return _Isolation(self.robot, self.winch, self.config, use_lengths=use)

    def isolate(self, x_d: Any, tau: Any, q: Any, tau_now: Any = None, acc: Any = None) -> int:
        """The cable (1..m) that the configured isolation rule names for a contact, as a
        release would (docs/control.md#isolation).

        Args:
            x_d: the desired pose (6,) [m, rad].
            tau: the measured tensions (m,) [N] (the controller uses their 20 ms
                low-pass).
            q: the drum angles (m,) [rad] (the ``wrench`` rule estimates the platform's
                pose from them).
            tau_now: the period's tensions (m,) [N] for that estimate (default ``tau``).
            acc: the desired acceleration of the platform's reference point (3,)
                [m/s^2] (default at rest): the wrench rules take its inertia out.
        """
        x_d = np.asarray(x_d, dtype=float).reshape(6)
        tau = np.asarray(tau, dtype=float).reshape(self.m)
        q = np.asarray(q, dtype=float).reshape(self.m)
        if self.config.isolation == "residual":
            tau_ff = self.solver.solve(x_d, self.t_min, self.t_max).tau
            return int(np.argmax(tau - tau_ff)) + 1
        if self._isolation is None:
            self._isolation = self._make_isolation()
        now = tau if tau_now is None else np.asarray(tau_now, dtype=float).reshape(self.m)
        a = None if acc is None else np.asarray(acc, dtype=float).reshape(3)
        return int(np.argmin(self._isolation(x_d, tau, q, now, a))) + 1

    # ------------------------------------------------------------------ reset, rearm
    def reset(self) -> None:
        """A new run: integrators, latches, detector, watchdog and fault counters
        cleared, the state ``start``. The first period measures how far each drum is
        from its path: within ``REARM_ALIGNED`` it runs nominal, else the restart
        procedure winds the offset in at a bounded rate (nothing is assumed wound in)."""
        m = self.m
        self._reason = ""
        self._fault = ""
        self._ie = np.zeros(m)
        self._released = -1
        self._t_col = math.nan
        self._bounds = None
        self._pause_t = math.nan  # clock time when a release or a stop began to slow the motion
        self._decel = self.config.release_decel  # ... over this time [s]
        self._resume_t = math.nan  # clock time when a restart's resume began [s]
        self._shift = 0.0  # clock - trajectory time outside a pause [s] (after a restart)
        self._tau_now = 0.0  # this period's trajectory time [s]
        self._tau_env = self.t_max.copy()  # max of tau_ff since the release started
        self._residual = np.zeros(m)  # low-passed tau_m - tau_ff (cable isolation)
        self.isolation_misfit = np.full(m, np.nan)  # the wrench rule's chi_k [N^2]
        self._flags_at_release = np.zeros(m, dtype=bool)
        self._armed = False  # second-collision detection armed during a release
        self._slow_res = np.zeros(m)  # slower low-pass of the residual (settling)
        self._settle_n = 0  # periods the residuals have been settled
        self._wait_n = 0  # periods waited for them
        self._last: ControlStatus | None = None
        self._detected = np.zeros(m, dtype=bool)
        self._in_contact = False  # a collision was reacted to (monitor.CONTACT_SLACK)
        self._choice = (-1, 1, 0.0, None)  # this period's release decision
        self._clear_monitor()
        self._track: _RetreatTrack | None = None  # the retreat under way or done
        self._t_retreat = math.inf  # clock time of the retreat's plan time 0 [s]
        self._t_lo: np.ndarray | None = None  # a retreat period's lower bounds [N]
        self._tau_k_run = math.inf  # the running minimum of a retreat's tau_k [N]
        self._offset = np.zeros(6)  # hold pose - the plan's start pose [m, rad]
        self._offset_on = False
        self._w_ext: np.ndarray | None = None  # this period's wrench (None: gravity)
        self._row = 0  # this period's row of the retreat track
        self._at_target = False  # the retreat's motion is over
        self._release.reset()
        self._stop.reset()
        self._restart.reset()
        self._watchdog.reset()
        self.fsm.reset()
        self.detector.reset()

    def _clear_monitor(self) -> None:
        """The fault monitor's memory: previous sample, counters, last offsets."""
        m = self.m
        self._stuck.reset()
        self._t_enc = math.nan  # clock of the previous monitored period [s] (encoder)
        self._q_prev = np.zeros(m)
        self._qd_prev = np.zeros(m)
        self._fcount = np.zeros(3 * m)  # implausible, disagreement, saturation counters
        self._delta = np.zeros(m)  # the equilibrium's single-sensor offsets [N]

    def rearm(self) -> None:
        """Ask for a restart after a stop (``braked`` -> ``rearm_confirm``): sensors
        confirmed, the offsets wound in at a bounded rate, then the trajectory resumes
        from where it came to rest (docs/control.md#restart).

        Raises:
            InputError: the controller is not braked.
        """
        if self.fsm.state.name != "braked":
            raise InputError(f"rearm: only a braked controller re-arms, state is {self.state!r}")
        self.fsm.fire("rearm", self._watchdog.t_prev)

    def _enter_rearm_confirm(self, t: float) -> None:
        """Begin the restart at the trajectory's rest pose (the stop's, or the trajectory
        at clock t for the first period after reset())."""
        tau_rest = self._tau_now if self._last is not None else float(t)
        if not math.isnan(self._pause_t):  # a controlled stop or a release came to rest
            tau_rest = self._pause_t - self._shift + 0.5 * self._decel
        self._released, self._track, self._t_retreat = -1, None, math.inf
        self._t_lo, self._tau_k_run = None, math.inf
        self._pause_t, self._t_col, self._fault = math.nan, math.nan, ""
        self._reason = "restart: confirming the sensors, brakes on"
        self._detected = np.zeros(self.m, dtype=bool)
        self._in_contact = False
        self._stop.reset()
        self._clear_monitor()
        self._ie = np.zeros(self.m)
        self._restart.begin(tau_rest)

    def _enter_resume(self, t: float) -> None:
        """The trajectory accelerates from its rest pose; the detector starts afresh."""
        self._resume_t = float(t)
        self.detector.reset()

    def _resume_period(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """A running period while the trajectory comes back to speed."""
        if t - self._resume_t >= REARM_RESUME_TIME:
            # full speed: the clock runs ahead of the trajectory by the restart's delay
            self._shift = t - (self._restart.tau_rest + 0.5 * REARM_RESUME_TIME)
            self._resume_t = math.nan
            self._reason = ""
            self.fsm.fire("resumed", t)
        return self._running.period(t, q, q_dot, tau_measured)

    # ------------------------------------------------------------------ the loop
    def step(
        self, t: float, q: Any, q_dot: Any, tau_measured: Any
    ) -> tuple[np.ndarray, ControlStatus]:
        """One control period at clock time t [s]; see the package docstring.

        Never raises; returns finite torques [N m] (m,) and a :class:`ControlStatus`
        whose ``state`` is the state after the period and ``heartbeat`` the count of
        periods done.
        """
        try:
            torque, status = self._step(t, q, q_dot, tau_measured)
        except Stop as stop:
            torque, status = self._on_stop(stop.fault, stop.reason, t, q, q_dot, tau_measured)
        except Exception as err:
            reason = f"internal error: {type(err).__name__}: {err}"
            torque, status = self._on_stop("internal", reason, t, q, q_dot, tau_measured)
        status.state = self.fsm.state.name
        if isinstance(t, (int, float)) and math.isfinite(t):
            status.heartbeat = self._watchdog.beat(float(t))
        else:
            status.heartbeat = self._watchdog.heartbeat
        return torque, status

    def _step(self, t: Any, q: Any, q_dot: Any, tau_measured: Any):
        """One period in the current state; the watchdog first (outside the table, in
        every state but ``braked``). A fault raises :class:`Stop`."""
        state = self.fsm.state
        if state.kind != "braked":
            if not isinstance(t, (int, float)) or not math.isfinite(t):
                raise Stop("input", f"clock time not finite: {t!r}")
            why = self._watchdog.check(float(t))
            if why:
                raise Stop("watchdog", why)
        return state.step(self, t, q, q_dot, tau_measured)

    def _on_stop(self, fault: str, reason: str, t: Any, q: Any, q_dot: Any, tau_measured: Any):
        """A fault or a stop request in this period: the ``stop1`` or ``stop0`` event
        (the fault's category, :data:`cdpr_ws.control.fsm.FAULT_REACTIONS`); a
        controlled stop runs its first period now, and a fault in it brakes."""
        state = self.fsm.state
        t_ok = isinstance(t, (int, float)) and math.isfinite(t)
        t_f = float(t) if t_ok else math.nan
        if state.kind == "braked":
            return self._braked_period(t)
        if state.mode == "stop":  # a fault during a stop or a restart: brake now
            self._reason += f"; braked at t = {t_f:.3f} s: {reason}"
            self.fsm.fire("stop0", t_f)
            return self._braked_period(t)
        self._fault, self._reason = fault, reason
        category = FAULT_REACTIONS.get(fault, (0,))[0]
        controlled = category == 1 and self.config.stop_decel > 0.0 and t_ok
        # (a state without a category-1 row brakes: the fault table's fallback to 0)
        controlled = controlled and (state.name, "stop1") in TABLE
        new = self.fsm.fire("stop1" if controlled else "stop0", t_f)
        if new.kind != "stopping":
            return self._braked_period(t)
        self._stop.enter(fault, t_f, tau_measured)
        try:
            return self._stop.period(t_f, q, q_dot, tau_measured)
        except Stop as stop:
            reason = stop.reason
        except Exception as err:
            reason = f"internal error: {type(err).__name__}: {err}"
        self._reason += f"; braked at t = {t_f:.3f} s: {reason}"
        if self.fsm.state.kind != "braked":
            self.fsm.fire("stop0", t_f)
        return self._braked_period(t)

    def _braked_period(self, t: Any):
        """Zero torque, the brakes on."""
        return braked_status(self, t)

    def _status(self, t, x, tau_ff, t_max, q_d, e, brake, flags=None, k=-1, s=0.0):
        """The period's :class:`ControlStatus`."""
        return ControlStatus(
            t=float(t),
            mode=self.fsm.state.mode,
            reason=self._reason,
            fault=self._fault,
            brake=brake,
            detected=(self._detected if flags is None else flags).copy(),
            t_col=self._t_col,
            released=k + 1,
            s=s,
            x_d=x.copy(),
            tau_ff=tau_ff,
            t_max=t_max,
            q_d=q_d,
            e=e,
            state=self.fsm.state.name,
        )
