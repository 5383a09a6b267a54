"""The paper's closed-loop experiments and their seeded campaign (sections 4.2, 5, 6.2).

Four experiments, each a function of a seed (docs/simulation.md#experiments):

* ``nominal``: the circular translation without contact (Fig. 15-16): predicted
  (tau_ff) against measured tensions; every detection is a false alarm;
* ``impacts``: a brief half-sine hand force on a random cable during the circle
  (section 5.1, Fig. 20a), stop on detection; the run lasts until the impact is over;
* ``crushing``: a hand of ISO/TS 15066 stiffness backed by a fixed surface, placed in
  a random cable's path during the circle (Fig. 20b): the robot's motion crushes it, and
  the hand force is an outcome; release on detection (a stop where the hold pose is
  outside RSFW_k); the run lasts until the force has decayed;
* ``release``: the platform holds p = [2.5, 3, 0.5, 0, 0, 0], a hand presses cable 1
  and stays; the detector triggers the release of Fig. 22 (Fig. 23).

Contacts are drawn at a fraction x uniform over the human-reachable part of the
cable (:func:`cdpr_ws.collision.contact_ranges` at the pose of the contact), with the
impacts' peak forces drawn below or above f_adm. Every hand force reported (peak, time
above f_adm) is the force the plant applied (``SimResult.hand_force``). The outcome of
a run is a :class:`RunOutcome`; a set of runs is summarised by :func:`summarise` with
the JSON keys of ``cdpr-ws simulate``, every statistic with its n.

The plant's apparent contact stiffness is measured the way the paper calibrates the
robot (section 4.4): :func:`calibrate_plant`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from . import io as cdpr_io
from .collision import (
    CalibrationData,
    admissible_force,
    calibrate_es,
    contact_ranges,
    deflection_exact,
    delta_tau_exact,
)
from .control import DEFAULT_DETECTOR, MODES, YIELD_HEADROOM, Controller, ControllerConfig
from .errors import InputError, UnknownNameError
from .feasibility import FEAS_TOL, classify_poses
from .model import get_model
from .robot import Robot
from .sim import (
    Contact,
    HalfSine,
    HandAt,
    HandTrapezoid,
    Plant,
    PlantConfig,
    Ramp,
    SimResult,
    simulate,
)
from .trajectory import Circle, Hold, Quintic, paper_circle, workspace_centre

__all__ = [
    "DEFAULT_DETECTOR",
    "EXPERIMENTS",
    "MAX_PERIOD",
    "RELEASE_POSE",
    "Bench",
    "BenchConfig",
    "PlantCalibration",
    "RunOutcome",
    "calibrate_plant",
    "max_circle_radius",
    "plot_run",
    "run_experiment",
    "run_one",
    "summarise",
]

EXPERIMENTS = ("nominal", "impacts", "crushing", "release")
RELEASE_POSE = (2.5, 3.0, 0.5, 0.0, 0.0, 0.0)
"""The paper's release pose [m, rad] (section 6.2), inside RSFW_1 of CRAFT."""
RETREAT_POSE = (1.75, 2.0, 0.5, 0.0, 0.0, 0.0)
"""The release experiment's pose with ``BenchConfig.retreat`` [m, rad]: outside RSFW_1
of CRAFT (cable 1 cannot go below 4.4 N there), so the controller retreats. Deeper
outside RSFW_1 (e.g. [1, 1, 0.5], 27.3 N: ``BenchConfig.release_pose``) the former
isolation rule picked cable 5, the antagonist of the pressed cable, in most runs; the
wrench rule picks cable 1 (docs/control.md#isolation)."""
RETREAT_TOLERANCE = 2.0
"""The plant's tension of a retreat's released cable counts as released at t_min,k +
this [N] (the drum's friction, compensated from a model that may be off by a factor 2
in the realistic plant, holds a few newtons in a slack-going cable)."""

_EXP_ID = {name: i for i, name in enumerate(EXPERIMENTS)}
MAX_PERIOD = 3600.0
"""Largest circle period [s] accepted by :class:`BenchConfig` (the simulation stores
every 1 ms sample of the run)."""


def max_circle_radius(robot: Robot) -> float:
    """Largest radius [m] of the paper circle (around the exit-point frame's centre in x,
    y) that keeps the platform's footprint inside the box of the exit points."""
    c = workspace_centre(robot)[:2]
    lo = robot.a[:, :2].min(axis=0)
    hi = robot.a[:, :2].max(axis=0)
    half = 0.5 * float(np.max(robot.platform_size[:2]))
    return float(min(np.min(c - lo), np.min(hi - c)) - half)


BENCH_SETS = (
    "reaction",
    "release_mode",
    "isolation",
    "detector",
    "detector_es",
    "detector_contact",
    "f_adm",
)
"""ControllerConfig fields a :class:`Bench` sets itself (not in BenchConfig.controller)."""


@dataclass(frozen=True, eq=False)
class BenchConfig:
    """Settings shared by the experiments.

    Attributes:
        detector: detection filter (``"paper"``, ``"fast"``, ...; cdpr_ws.detection;
            default :data:`DEFAULT_DETECTOR`).
        detector_es: ES of the thresholds [N]: a number, ``"robot"`` (the robot file's
            ``es_calibrated``, the paper's 625 N for CRAFT) or ``"calibrated"`` (the lower
            5 % quantile of :func:`calibrate_plant` on this plant).
        detector_contact: ``"reachable"`` or ``"mid"`` (see ControllerConfig).
        radius, period: the circle [m], [s] (the paper gives neither); 0 < period <=
            :data:`MAX_PERIOD` (3600 s), 0 < radius <= the largest radius that keeps the
            platform inside the exit-point box in x and y (:func:`max_circle_radius`,
            1.65 m for CRAFT), checked by :class:`Bench`.
        f_adm: admissible force [N] (None: 20 N from the robot's cable).
        plant: the plant settings.
        clear_below: a contact whose peak hand force is at most this fraction of f_adm
            is "clearly below" f_adm (a detection is a false alarm).
        above_min, above_max: campaign peaks above f_adm, as fractions of f_adm.
        below_min, below_max: campaign peaks below f_adm, as fractions of f_adm.
        stop_after: simulated time kept after a stop [s].
        retreat: the release experiment starts at :data:`RETREAT_POSE`, outside RSFW_1,
            with ``release_mode="retreat"`` (docs/simulation.md#experiments).
        release_pose: the release experiment's pose [m, rad] (None: :data:`RETREAT_POSE`
            with ``retreat``, else :data:`RELEASE_POSE`).
        isolation: the controller's isolation rule (``ControllerConfig.isolation``).
        controller: further :class:`~cdpr_ws.control.ControllerConfig` fields of every
            controller of the bench, by name (e.g. ``{"stop_hold": 0.0}``; None: none).
    """

    detector: str = DEFAULT_DETECTOR
    detector_es: float | str = "robot"
    detector_contact: str = "reachable"
    radius: float = 0.5
    period: float = 10.0
    f_adm: float | None = None
    plant: PlantConfig = field(default_factory=PlantConfig)
    clear_below: float = 0.5
    above_min: float = 1.1
    above_max: float = 2.5
    below_min: float = 0.2
    below_max: float = 0.9
    stop_after: float = 0.3
    retreat: bool = False
    release_pose: tuple[float, ...] | None = None
    isolation: str = "wrench_length"
    controller: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        for name, v in (("radius", self.radius), ("period", self.period)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a finite number > 0, got {v!r}")
        if self.period > MAX_PERIOD:
            raise InputError(
                f"period must be <= {MAX_PERIOD:g} s (one circle per hour), got {self.period:g}"
            )
        es = self.detector_es
        if isinstance(es, str):
            if es not in ("robot", "calibrated"):
                raise UnknownNameError("detector ES", es, ("robot", "calibrated", "<number>"))
        elif not (math.isfinite(float(es)) and float(es) > 0):
            raise InputError(f"detector_es must be > 0 [N], got {es!r}")
        if self.release_pose is not None:
            pose = tuple(float(v) for v in self.release_pose)
            if len(pose) != 6 or not all(math.isfinite(v) for v in pose):
                raise InputError(
                    f"release_pose: expected 6 finite numbers, got {self.release_pose!r}"
                )
            object.__setattr__(self, "release_pose", pose)
        if self.controller is not None:
            known = {f.name for f in fields(ControllerConfig)}
            bad = sorted(set(self.controller) - known)
            if bad:
                raise InputError(
                    f"bench controller: unknown ControllerConfig field(s) {', '.join(bad)}"
                )
            own = sorted(set(self.controller) & set(BENCH_SETS))
            if own:
                raise InputError(
                    f"bench controller: {', '.join(own)} set by the bench itself (use "
                    f"the BenchConfig field or the experiment)"
                )
            ControllerConfig(**self.controller)  # the values: checked now, by name
            object.__setattr__(self, "controller", dict(self.controller))
        if not 0 < self.below_min < self.below_max <= 1.0 <= self.above_min < self.above_max:
            raise InputError(
                "campaign peaks must satisfy 0 < below_min < below_max <= 1 <= above_min "
                "< above_max (fractions of f_adm)"
            )


# ------------------------------------------------------------------- calibration
@dataclass(frozen=True)
class PlantCalibration:
    """The paper's section 4.4 calibration run on the simulated plant.

    A force f_adm is applied at the mid-point of each cable in turn, at several poses,
    with the controller holding the pose; the tension rise (mean over 0.3 s after
    settling, noise-free sensors) against the tension before gives one apparent ES per
    sample by inverting :func:`cdpr_ws.collision.delta_tau_exact` at x = 1/2.

    Attributes:
        f_c: applied force [N].
        poses: (P, 6) poses [m, rad].
        tau: (P, m) tension before the contact [N].
        delta_tau: (P, m) tension rise of the pushed cable [N].
        cross_talk: (P, m) largest rise of another cable during that contact [N].
        es: (P, m) apparent ES per sample [N] (NaN where not invertible).
        es_fit: least-squares ES over all samples (collision.calibrate_es) [N].
        es_q05: 5 % quantile of the per-sample ES [N].
        es_min: smallest per-sample ES [N].
    """

    f_c: float
    poses: np.ndarray
    tau: np.ndarray
    delta_tau: np.ndarray
    cross_talk: np.ndarray
    es: np.ndarray
    es_fit: float
    es_q05: float
    es_min: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "f_c": self.f_c,
            "poses": self.poses.tolist(),
            "tau": self.tau.tolist(),
            "delta_tau": self.delta_tau.tolist(),
            "cross_talk": self.cross_talk.tolist(),
            "es": [[v if math.isfinite(v) else None for v in row] for row in self.es.tolist()],
            "es_fit": self.es_fit,
            "es_q05": self.es_q05,
            "es_min": self.es_min,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PlantCalibration:
        """Inverse of :meth:`to_dict`."""
        return cls(
            f_c=float(d["f_c"]),
            poses=np.array(d["poses"], dtype=float),
            tau=np.array(d["tau"], dtype=float),
            delta_tau=np.array(d["delta_tau"], dtype=float),
            cross_talk=np.array(d["cross_talk"], dtype=float),
            es=np.array(d["es"], dtype=float),  # null (NaN) -> nan
            es_fit=float(d["es_fit"]),
            es_q05=float(d["es_q05"]),
            es_min=float(d["es_min"]),
        )


def _cache_file(key: str) -> Path:
    root = os.environ.get("CDPR_WS_CACHE")
    base = Path(root) if root else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    folder = base if root else base / "cdpr_ws"
    return folder / f"plant_calibration_{key}.json"


def calibrate_plant(
    robot: Robot,
    plant_config: PlantConfig | None = None,
    poses: Sequence[Sequence[float]] | None = None,
    f_c: float | None = None,
    *,
    cache: bool = True,
) -> PlantCalibration:
    """Run the section 4.4 calibration on the simulated plant (see :class:`PlantCalibration`).

    Args:
        robot: the robot.
        plant_config: plant settings (the sensor noise is switched off here).
        poses: calibration poses; default four points of the paper circle and the
            release pose.
        f_c: applied force [N]; default f_adm of the robot's cable.
        cache: reuse a result stored in the cache folder for the same inputs.
    """
    cfg = replace(PlantConfig() if plant_config is None else plant_config, sensor_noise=0.0)
    f = admissible_force(cable_diameter=robot.cable.diameter) if f_c is None else float(f_c)
    if poses is None:
        circle = paper_circle(robot)
        pts = [circle.sample(circle.ramp + circle.period * j / 4.0)[0] for j in range(4)]
        poses = [*pts, np.array(RELEASE_POSE)]
    pose_arr = np.array(poses, dtype=float).reshape(-1, 6)
    key_src = json.dumps(
        {
            "robot": robot.digest(),
            "drive": robot.summary().get("drive"),
            "cable": robot.summary()["cable"],
            "plant": asdict_plant(cfg),
            "poses": pose_arr.round(12).tolist(),
            "f": f,
            "version": 1,
        },
        sort_keys=True,
    )
    key = hashlib.sha256(key_src.encode()).hexdigest()[:16]
    path = _cache_file(key)
    if cache and path.is_file():
        try:
            return PlantCalibration.from_dict(json.loads(path.read_text()))
        except (ValueError, KeyError, TypeError):
            pass
    m = robot.m
    rise, hold, gap = 0.5, 1.3, 0.4
    period = rise + hold + 0.2 + gap
    tau0 = np.full((len(pose_arr), m), np.nan)
    dtau = np.full_like(tau0, np.nan)
    cross = np.full_like(tau0, np.nan)
    plant = None
    dt = cfg.dt
    for p, pose in enumerate(pose_arr):
        ctrl = Controller(robot, Hold(pose), ControllerConfig(detector="none", stuck_samples=0))
        if plant is None:
            plant = Plant(robot, ctrl.winch, cfg)
        contacts = [
            Contact(
                k + 1, 0.5, HandTrapezoid(f, t0=0.5 + period * k, rise=rise, hold=hold, fall=0.2)
            )
            for k in range(m)
        ]
        res = simulate(robot, ctrl, 0.5 + period * m, plant=plant, contacts=contacts)
        for k in range(m):
            ta = 0.5 + period * k
            before = slice(round((ta - 0.3) / dt), round(ta / dt))
            during = slice(round((ta + rise + hold - 0.3) / dt), round((ta + rise + hold) / dt))
            t_b = res.tau[before].mean(axis=0)
            t_d = res.tau[during].mean(axis=0)
            rise_all = t_d - t_b
            tau0[p, k] = t_b[k]
            dtau[p, k] = rise_all[k]
            cross[p, k] = np.max(np.delete(rise_all, k))
    es = np.full_like(tau0, np.nan)
    for idx in np.ndindex(es.shape):
        t0v, dv = tau0[idx], dtau[idx]
        if not (dv > 0 and t0v >= 0):
            continue

        def gap_fn(e: float, t0v: float = t0v, dv: float = dv) -> float:
            return float(delta_tau_exact(t0v, f, e, 0.5)) - dv

        lo, hi = 1.0, 1.0e7
        if gap_fn(lo) < 0 < gap_fn(hi):
            es[idx] = brentq(gap_fn, lo, hi, xtol=1e-6)
    ok = np.isfinite(es)
    data = CalibrationData(
        tau=tau0[ok],
        f_c=np.full(int(ok.sum()), f),
        tau_total=(tau0 + dtau)[ok],
        x=np.full(int(ok.sum()), 0.5),
        source="simulated plant",
    )
    fit = calibrate_es(data)
    cal = PlantCalibration(
        f_c=f,
        poses=pose_arr,
        tau=tau0,
        delta_tau=dtau,
        cross_talk=cross,
        es=es,
        es_fit=float(fit.es),
        es_q05=float(np.quantile(es[ok], 0.05)),
        es_min=float(np.min(es[ok])),
    )
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        cdpr_io.write_json(path, cal.to_dict(), indent=None)
    return cal


def asdict_plant(cfg: PlantConfig) -> dict[str, Any]:
    """The plant settings as a JSON-ready dict."""
    return {k: v for k, v in asdict(cfg).items()}


# -------------------------------------------------------------------------- bench
class Bench:
    """A robot, a compiled plant and the experiment settings, reused across runs.

    Args:
        robot: the robot (m = 8, with a [drive] table).
        config: :class:`BenchConfig`.
    """

    def __init__(self, robot: Robot, config: BenchConfig | None = None) -> None:
        self.robot = robot
        self.config = cfg = BenchConfig() if config is None else config
        self.f_adm = (
            admissible_force(cable_diameter=robot.cable.diameter)
            if cfg.f_adm is None
            else float(cfg.f_adm)
        )
        r_max = max_circle_radius(robot)
        if cfg.radius > r_max:
            raise InputError(
                f"radius {cfg.radius:g} m: the circle leaves the frame of {robot.name} "
                f"(the platform must stay inside the exit-point box: radius <= {r_max:.3g} m)"
            )
        self.circle = paper_circle(robot, cfg.radius, cfg.period)
        self.calibration: PlantCalibration | None = None
        es = cfg.detector_es
        if es == "robot":
            self.detector_es = float(robot.cable.es_calibrated)
        elif es == "calibrated":
            self.calibration = calibrate_plant(robot, cfg.plant)
            self.detector_es = self.calibration.es_q05
        else:
            self.detector_es = float(es)
        self._plant: Plant | None = None
        self._controllers: dict[tuple, Controller] = {}
        self._counterfactual: Bench | None = None

    def plant(self, winch) -> Plant:
        """The compiled plant (built once)."""
        if self._plant is None:
            self._plant = Plant(self.robot, winch, self.config.plant)
        return self._plant

    def counterfactual(self) -> Bench:
        """The bench of the same runs without reaction (built once, sharing this bench's
        plant): no detector, and no tension/encoder disagreement stop (a hand that the
        robot keeps pushing can slacken a cable, which the check takes for a sensor
        fault: that stop would be a reaction too); the other controller fields (an
        ablation's) are left out."""
        if self._counterfactual is None:
            cfg = replace(self.config, detector="none", controller={"disagreement_samples": 0})
            cf = Bench(self.robot, cfg)
            cf._plant = self._plant
            self._counterfactual = cf
        return self._counterfactual

    def controller(
        self,
        trajectory: Any,
        reaction: str,
        key: tuple,
        detector: Any = None,
        *,
        cache: bool = True,
    ) -> Controller:
        """A controller for ``trajectory`` (cached by ``key``; ``cache=False``: a fresh
        one, not kept: a campaign's one-off trajectories); ``detector``: a detector
        object in place of the configured one (:class:`~cdpr_ws.control.Controller`)."""
        ctrl = self._controllers.get(key) if cache else None
        if ctrl is None:
            cfg = self.config
            ctrl = Controller(
                self.robot,
                trajectory,
                ControllerConfig(
                    reaction=reaction,
                    release_mode="retreat" if cfg.retreat else "in_place",
                    isolation=cfg.isolation,
                    detector=cfg.detector,
                    detector_es=self.detector_es,
                    detector_contact=cfg.detector_contact,
                    f_adm=self.f_adm,
                    # a noise-free sensor repeats its value at rest: no stuck check
                    **{
                        "stuck_samples": 50 if cfg.plant.sensor_noise > 0 else 0,
                        **(cfg.controller or {}),
                    },
                ),
                detector=detector,
            )
            if cache:
                self._controllers[key] = ctrl
        return ctrl


# ------------------------------------------------------------------------ outcomes
@dataclass(eq=False)
class RunOutcome:
    """The outcome of one run.

    Attributes:
        experiment: the experiment name; seed: the run's seed.
        cable: contacted cable 1..m (0: no contact); x: contact fraction; peak: the
            profile's peak (force [N] or depth [m]); mode: contact mode.
        category: ``"none"`` (no contact), ``"clear_below"`` (peak <= clear_below f_adm),
            ``"below"`` (<= f_adm) or ``"above"``. The peak is the prescribed one for a
            force contact (the hand keeps pushing whatever the robot does) and the largest
            force the hand felt for a displacement or obstacle contact (the robot's doing).
        max_hand_force: [N]; time_above_f_adm: total time with the hand force > f_adm [s];
            final_hand_force: at the end of the run [N] (a crushed hand still held: at
            least RELIEF_FRACTION f_adm). All three from the force the plant applied to the
            hand (SimResult.hand_force, the largest over each period's inner steps), not
            from a prescribed profile.
        detected: a collision flag was raised; flagged: the first flagged cables (1..m).
        t_detect: detection time [s] (NaN: none).
        t_cross_threshold: first time from the contact's start that the true tension of
            the contacted cable exceeded the detector's admissible tension tau_adm(tau_ff)
            [s] (NaN: never; with model error it can be the contact's start itself).
        t_cross_force: first time the hand force exceeded f_adm [s] (NaN: never).
        reaction_time: t_detect - t_cross_threshold [s] (the paper's section 5.2 measure,
            on the true rather than the measured tension).
        reaction_time_force: t_detect - t_cross_force [s] (< 0: detected before f_adm).
        missed: category above and no detection; false_alarm: a detection in nominal
            motion (no contact); nuisance: a detection of a clearly-below force contact
            (a light touch, <= clear_below f_adm: a nuisance stop, not a false alarm:
            there was a hand); wrong_cable: the first flagged cable
            is not the contacted one; released_cable: the first cable the controller
            released (0: none); released_cables: every release of the run, in order
            (1..m); wrong_release: any of them is not the contacted one; final_mode: the
            controller's mode at the end of the run (nominal, release or stop).
        max_pose_error: max |p - p_d| over the run [m]; pose_error_at_detection,
            max_pose_error_after_detection, final_pose_error: the same at the detection,
            after it, and at the end [m] (the release holds the pose: the error after the
            detection is the redistribution's; before it, the hand's push);
            max_tension_error: max |tau - tau_ff| before any contact or stop [N].
        stop_tension_excess: (runs that stop) the largest true tension minus its t_max
            from the stop on, over every cable (<= 0: every cable within t_max) [N];
            stop_sfw_margin: the least SFW margin of the plant's pose from the stop on
            (every 10th period; >= 0: in the SFW) [N]; stop_overshoot: the largest
            |p - p_d| from the stop on (the platform's departure from its decelerating
            path and braked pose) [m]. stop_free_tension_excess, stop_free_sfw_margin:
            the same over the periods of the stop when no hand touches any cable (a
            hand still pushing loads the cable and the platform itself: that part is
            the hand's, not the stop's) [N]. stop_start_excess: the largest tension
            minus its t_max over the stop's first :data:`STOP_START_PERIODS` periods
            (> 0: over t_max before the stop could act, the detection's delay) [N].
        final_tension_released: (release) the released cable's tension at the end of the
            hold phase [N]; release_time: (release) from t_cross_force to the hand force
            back below f_adm [s].
        time_to_release, time_to_half_f_adm: (release with retreat) from the detection,
            the first time from which the plant's tension of the released cable stays
            <= t_min,k + :data:`RETREAT_TOLERANCE`, and the hand force <= f_adm / 2,
            until the hand leaves (0.1 s into the hold at the target) [s];
            final_hand_force: the mean hand force over the last 50 ms before the hand
            leaves [N]; retreat_target: the target pose [m, rad]; retreat_path_length
            [m]; planned_time_to_release: the plan's
            time_to_release [s].
        time_to_below_f_adm, time_to_free: (crushing; the rescue, issue 22 §1) from the
            first flag, the first time from which the hand force on the touched cable
            stays <= f_adm, and the hand stays free (force < :data:`FREED_FORCE`, or the
            touched cable slack: true tension <= ``ControllerConfig.slack_tension``),
            up to the end of the run [s] (NaN: not by the end, or no flag).
            left_sfw: the plant's true pose left the SFW (margin < -FEAS_TOL) at a
            sampled period (every 10th) from the flag on (from the contact's start
            without a flag); sfw_margin_after_flag: its least SFW margin there [N].
            reaction_excess: max over the cables of min(R_i - t_max_i, R_i - C_i), R_i
            and C_i the largest true tension of cable i from the flag on in this run
            and in the same seeded run without reaction [N] (> 0: over t_max, and above
            what the run without reaction reaches); over_t_max_by_reaction:
            reaction_excess > FEAS_TOL (None: not checked). The run without reaction is
            only needed (and only run) when a tension of this run is over t_max:
            otherwise reaction_excess is R - t_max <= 0 (:func:`reaction_over_t_max`).
        stop_reason: the controller's stop reason ("" if none).
        wall_time: wall-clock time of the run's loop [s]; real_time_factor: simulated
            time / wall time [-].
        compiled: the plant and the controller ran compiled C code (SimResult.compiled).
        sim: the run's SimResult (kept only when asked).
    """

    experiment: str
    seed: int
    cable: int = 0
    x: float = math.nan
    peak: float = math.nan
    mode: str = ""
    category: str = "none"
    max_hand_force: float = 0.0
    time_above_f_adm: float = 0.0
    final_hand_force: float = 0.0
    detected: bool = False
    flagged: list[int] = field(default_factory=list)
    t_detect: float = math.nan
    t_cross_threshold: float = math.nan
    t_cross_force: float = math.nan
    reaction_time: float = math.nan
    reaction_time_force: float = math.nan
    missed: bool = False
    false_alarm: bool = False
    nuisance: bool = False
    wrong_cable: bool = False
    released_cable: int = 0
    released_cables: list[int] = field(default_factory=list)
    wrong_release: bool = False
    final_mode: str = ""
    max_pose_error: float = math.nan
    pose_error_at_detection: float = math.nan
    max_pose_error_after_detection: float = math.nan
    final_pose_error: float = math.nan
    max_tension_error: float = math.nan
    stop_tension_excess: float = math.nan
    stop_sfw_margin: float = math.nan
    stop_overshoot: float = math.nan
    stop_start_excess: float = math.nan
    stop_free_tension_excess: float = math.nan
    stop_free_sfw_margin: float = math.nan
    final_tension_released: float = math.nan
    release_time: float = math.nan
    time_to_release: float = math.nan
    time_to_half_f_adm: float = math.nan
    final_hand_force: float = math.nan
    retreat_target: list[float] | None = None
    retreat_path_length: float = math.nan
    planned_time_to_release: float = math.nan
    time_to_below_f_adm: float = math.nan
    time_to_free: float = math.nan
    left_sfw: bool | None = None
    sfw_margin_after_flag: float = math.nan
    reaction_excess: float = math.nan
    over_t_max_by_reaction: bool | None = None
    stop_reason: str = ""
    wall_time: float = 0.0
    real_time_factor: float = math.nan
    compiled: bool = True
    sim: SimResult | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (without the SimResult)."""
        out = {k: v for k, v in self.__dict__.items() if k != "sim"}
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in out.items()
        }


def _finite(values: list[float]) -> list[float]:
    """The finite values (NaN: a figure the run did not have)."""
    return [v for v in values if math.isfinite(v)]


def _nanmax(values: np.ndarray) -> float:
    """Largest finite-or-inf value, NaN (no RuntimeWarning) when every value is NaN (a
    run whose plant diverged at once)."""
    v = np.asarray(values, dtype=float)
    ok = ~np.isnan(v)
    return float(np.max(v[ok])) if ok.any() else math.nan


def _releases(released: np.ndarray, s: np.ndarray | None = None) -> list[int]:
    """The releases of a run, in order, from its per-sample released cable (0: none):
    one entry per release (a run of the same non-zero cable). With the per-sample
    profile value ``s``, a run in which s never rose above 0 is no release: the cable
    was named but nothing lowered (a retreat renamed while it came to rest,
    docs/control.md#rename, or a run that ended first)."""
    r = np.asarray(released, dtype=int)
    start = (r > 0) & np.concatenate(([True], r[1:] != r[:-1]))
    idx = np.flatnonzero(start)
    if s is None:
        return [int(c) for c in r[idx]]
    lowered = np.asarray(s, dtype=float) > 0.0
    ends = np.concatenate((np.flatnonzero(r[1:] != r[:-1]) + 1, [r.size]))
    out = []
    for i in idx:
        end = ends[np.searchsorted(ends, i, side="right")]
        if lowered[i:end].any():
            out.append(int(r[i]))
    return out


def _first(mask: np.ndarray, t: np.ndarray) -> float:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else math.nan


def _outcome(
    bench: Bench,
    name: str,
    seed: int,
    ctrl: Controller,
    res: SimResult,
    contact: Contact | None,
    peak: float,
) -> RunOutcome:
    f_adm = bench.f_adm
    dt = ctrl.config.dt
    out = RunOutcome(experiment=name, seed=seed, stop_reason=res.stop_reason)
    if res.mode.size:
        out.final_mode = MODES[int(res.mode[-1])]
    out.wall_time = res.wall_time
    out.real_time_factor = res.real_time_factor
    out.compiled = res.compiled
    det_t = res.detection_time
    out.detected = det_t is not None
    if out.detected:
        out.t_detect = float(det_t)
        i = round((det_t - res.t[0]) / dt)
        out.flagged = [int(c) + 1 for c in np.flatnonzero(res.detected[i])]
    err = res.pose_error()
    out.max_pose_error = _nanmax(err)
    out.final_pose_error = float(err[-1])
    if out.detected:
        i = round((out.t_detect - res.t[0]) / dt)
        out.pose_error_at_detection = float(err[i])
        out.max_pose_error_after_detection = _nanmax(err[i:])
    t_quiet = min(
        contact.t0 if contact is not None else math.inf,
        res.stop_time if res.stop_time is not None else math.inf,
    )
    quiet = res.t < t_quiet
    if quiet.any():
        out.max_tension_error = _nanmax(np.abs(res.tau[quiet] - res.tau_ff[quiet]))
    if res.stop_time is not None:  # issue 13 §4: within t_max and the SFW in every stop
        during = res.t >= res.stop_time
        if during.any():
            out.stop_tension_excess = float(np.max(res.tau[during] - bench.robot.t_max))
            out.stop_overshoot = _nanmax(err[during])
            first = int(np.flatnonzero(during)[0])
            start = res.tau[first : first + STOP_START_PERIODS]
            out.stop_start_excess = float(np.max(start - bench.robot.t_max))
            every = np.flatnonzero(during)[::10]
            margin = classify_poses(bench.robot, res.pose[every], release_map=False).margin_sfw
            out.stop_sfw_margin = float(np.min(margin))
            free = during & ~np.any(res.hand_force > 0.0, axis=1)
            if free.any():
                out.stop_free_tension_excess = float(np.max(res.tau[free] - bench.robot.t_max))
                sampled = free[every]
                if sampled.any():
                    out.stop_free_sfw_margin = float(np.min(margin[sampled]))
    if contact is None:
        out.false_alarm = out.detected
        return out
    k = contact.cable - 1
    out.cable = contact.cable
    out.x = float(contact.x)
    out.peak = float(peak)
    out.mode = contact.mode
    f = res.hand_force[:, k]
    out.max_hand_force = float(f.max())
    out.time_above_f_adm = float(np.count_nonzero(f > f_adm) * dt)
    out.final_hand_force = float(f[-1])
    out.t_cross_force = _first(f > f_adm, res.t)
    valid = np.isfinite(res.tau_ff[:, k])
    thr = np.full(res.t.shape, np.nan)
    thr[valid] = ctrl.detector.threshold_at(res.tau_ff[valid])[:, k]
    # from the contact's start: on a plant that is not the model the true tension can be
    # above tau_adm(tau_ff) before any contact (the model error), and that is no contact
    out.t_cross_threshold = _first((res.tau[:, k] > thr) & (res.t >= contact.t0), res.t)
    out.reaction_time = out.t_detect - out.t_cross_threshold
    out.reaction_time_force = out.t_detect - out.t_cross_force
    # a force contact is classed by its prescribed peak (the hand keeps pushing whatever
    # the robot does, and a stop ends the run early); a displacement contact by what the
    # hand actually felt (its force depends on the robot's reaction)
    intended = max(out.max_hand_force, peak if contact.mode == "force" else 0.0)
    if intended <= bench.config.clear_below * f_adm:
        out.category = "clear_below"
    elif intended <= f_adm:
        out.category = "below"
    else:
        out.category = "above"
    out.released_cables = _releases(res.released, res.s)
    if out.released_cables:
        out.released_cable = out.released_cables[0]
        # every release of the run, not only the first, against the pressed cable
        out.wrong_release = any(c != contact.cable for c in out.released_cables)
    out.missed = out.category == "above" and not out.detected
    # an early detection of the release experiment's hand (which keeps moving in) is
    # the point of the experiment, not a false alarm
    out.nuisance = out.category == "clear_below" and out.detected and contact.mode == "force"
    out.wrong_cable = out.detected and contact.cable not in out.flagged
    return out


# ---------------------------------------------------------------------- scenarios
def _rng(seed: int, name: str) -> np.random.Generator:
    if int(seed) < 0:
        raise InputError(f"seed must be >= 0, got {seed!r}")
    return np.random.default_rng([int(seed), _EXP_ID[name], 20220728])


def _peak(rng: np.random.Generator, cfg: BenchConfig, f_adm: float, side: str | None) -> float:
    above = rng.random() < 0.5 if side is None else side == "above"
    lo, hi = (cfg.above_min, cfg.above_max) if above else (cfg.below_min, cfg.below_max)
    return float(rng.uniform(lo, hi) * f_adm)


def _contact_fraction(robot: Robot, pose: np.ndarray, cable: int, cfg_z, rng) -> float:
    cr = contact_ranges(robot, pose, z_band=cfg_z)
    k = cable - 1
    if not cr.reachable[k]:
        return 0.5
    return float(rng.uniform(cr.x_min[k], cr.x_max[k]))


def run_one(
    bench: Bench,
    name: str,
    seed: int,
    *,
    side: str | None = None,
    cable: int | None = None,
    x: float | None = None,
    keep: bool = False,
) -> RunOutcome:
    """One seeded run of experiment ``name`` (:data:`EXPERIMENTS`).

    Args:
        bench: the bench.
        name: experiment.
        seed: the run's seed (noise, contact draws).
        side: ``"above"`` or ``"below"`` f_adm for the peak (None: a fair coin).
        cable, x: force the contacted cable (1..m) and fraction (impacts, crushing,
            release).
        keep: keep the SimResult in the outcome (for plots).
    """
    if name not in EXPERIMENTS:
        raise UnknownNameError("experiment", name, EXPERIMENTS)
    robot = bench.robot
    cfg = bench.config
    rng = _rng(seed, name)
    f_adm = bench.f_adm
    z_band = (0.5, 2.0)
    contact = None
    peak = math.nan
    if name == "release":
        pose0 = np.array(_release_pose(cfg))
        traj: Any = Hold(pose0)
        ctrl = bench.controller(traj, "release", ("release",))
        k = 1 if cable is None else int(cable)
        xf = _contact_fraction(robot, pose0, k, z_band, rng) if x is None else x
        # the hand moves into the cable at 0.1-0.3 m/s up to three times the depth that
        # gives 2 f_adm with the platform held (the platform gives way, so less), and
        # stays until the cable is released
        depth = 3.0 * _depth_for_force(bench, ctrl, k, xf, 2.0 * f_adm)
        speed = float(rng.uniform(0.1, 0.3))
        rise = depth / speed
        prof = ctrl.config.release_profile
        plan = ctrl.planned_retreat(k) if cfg.retreat else None
        # with a retreat the hand stays where it is in space (the cable moves with the
        # platform, over it or off it) until 0.1 s into the hold at the target (s(t) = 1
        # comes at the end of the relief's ramp, long before)
        wait = 0.1
        if plan is not None:
            wait += max(plan.duration - s_full_time(plan), 0.0)
        contact = Contact(
            k,
            xf,
            Ramp(speed, depth, t0=0.3),
            mode="displacement",
            withdraw_after_release=wait,
            withdraw_time=0.2,
        )
        peak = depth
        duration = 0.3 + min(rise, 3.0) + prof.duration + 0.5
        if plan is not None:
            duration += plan.duration
        res = simulate(
            robot, ctrl, duration, plant=bench.plant(ctrl.winch), contacts=[contact], seed=seed
        )
        out = _outcome(bench, name, seed, ctrl, res, contact, peak)
        _release_metrics(out, res, ctrl, f_adm)
        if cfg.retreat:
            _retreat_metrics(out, res, ctrl, f_adm, wait)
    else:
        circle: Circle = bench.circle
        ctrl = bench.controller(circle, "stop", ("circle",))
        plant = bench.plant(ctrl.winch)
        if name == "nominal":
            res = simulate(robot, ctrl, circle.duration + 0.5, plant=plant, seed=seed)
        else:
            t_c = float(rng.uniform(circle.ramp + 0.5, circle.ramp + circle.period - 2.0))
            k = int(rng.integers(1, robot.m + 1)) if cable is None else int(cable)
            pose = circle.sample(t_c)[0]
            xf = _contact_fraction(robot, pose, k, z_band, rng) if x is None else x
            peak = _peak(rng, cfg, f_adm, side)
            if name == "impacts":
                # the hand's force is prescribed whatever the robot does: the run lasts
                # until the impact is over (its force on the hand is then 0), and
                # IMPACT_AFTER longer, for the platform's spring-back
                profile: Any = HalfSine(peak, float(rng.uniform(0.15, 0.5)), t0=t_c)
                contact = Contact(k, xf, profile, mode="force")
                res = simulate(
                    robot,
                    ctrl,
                    profile.end + IMPACT_AFTER,
                    plant=plant,
                    contacts=[contact],
                    seed=seed,
                )
            else:  # crushing: the force is the robot's doing, no prescribed peak
                ctrl = bench.controller(circle, "release", _CRUSH_KEY)
                contact, res = _crushing(bench, robot, seed, k, xf, t_c)
                peak = math.nan
        out = _outcome(bench, name, seed, ctrl, res, contact, peak)
        if name == "crushing":
            _release_metrics(out, res, ctrl, f_adm)
            _rescue_metrics(bench, out, res, ctrl)
            _crush_reaction_check(bench, out, res, contact, seed)
    if keep:
        out.sim = res
    return out


STOP_START_PERIODS = 5
"""A stop "starts over t_max" when a tension is over t_max within its first this many
periods (5 ms: the realistic plant's 2 ms sensor delay and the drum's first response),
before the stop can act on it."""
IMPACT_AFTER = 3.0
"""An impact run lasts this long after the impact is over [s]: the platform's spring-back
when the hand lets go (about 0.1 s to its first peak), the stop's wind-back and
settling, and its brakes (at rest + stop_hold at the earliest) are in the record, and
so in the stop figures."""
_CRUSH_KEY = ("circle", "release")
RELIEF_FRACTION = 0.05
"""A crushed hand is relieved once its force has stayed below this fraction of f_adm
(1 N for CRAFT) for :data:`RELIEF_TIME`."""
RELIEF_TIME = 0.2
"""[s] (see :data:`RELIEF_FRACTION`); the rescue figure's times also need their condition
to hold this long before the run ends."""
FREED_FORCE = 1.0
"""A hand is free when its force is below this [N] (issue 22 §1), or its cable slack."""
TRAP_TIME = 3.0
"""A crushing run ends at the latest this long after the controller's first reaction
[s]: a hand still crushed then is trapped (a stop holds the cable where it is)."""


def relief_level(f_adm: float) -> float:
    """The hand force [N] under which a crushing run may end (:class:`_ForceDecayed`):
    RELIEF_FRACTION f_adm, at most :data:`FREED_FORCE`, so a run does not end before its
    hand counts as free (the rescue figure's definition)."""
    return min(RELIEF_FRACTION * float(f_adm), FREED_FORCE)


class _ForceDecayed:
    """``until`` of a crushing run (:func:`cdpr_ws.sim.simulate`): true once the
    controller has reacted (a detection) and is no longer releasing, and every hand force
    has stayed below ``level`` [N] for ``hold`` [s]; or ``trap`` [s] after the reaction."""

    def __init__(self, level: float, hold: float, trap: float, dt: float) -> None:
        self.level = level
        # hold / dt + 1 quiet rows span ``hold`` (the rescue's times need that span:
        # :func:`_stays_from`); hold / dt rows span one period less, and a run that ends
        # there never counts its hand free
        self.need = round(hold / dt) + 1
        self.trap = trap
        self.quiet = 0
        self.t_react = math.inf

    def __call__(self, t: float, status: Any, hand_force: np.ndarray) -> bool:
        if math.isinf(self.t_react) and not math.isnan(status.t_col):
            self.t_react = t
        self.quiet = self.quiet + 1 if float(hand_force.max()) < self.level else 0
        if math.isinf(self.t_react):
            return False
        if t >= self.t_react + self.trap:
            return True
        return self.quiet >= self.need and status.mode != "release"


def _crushing(bench: Bench, robot: Robot, seed: int, k: int, xf: float, t_c: float):
    """A hand of ISO/TS 15066 stiffness placed against cable k at fraction xf at t_c,
    in the cable's path, backed by a fixed surface (contact mode ``"obstacle"``): the
    circle's motion crushes it, the detector reacts and the controller releases the cable
    (or stops where the hold pose is outside RSFW_k); the hand is pulled out 0.1 s after
    the cable is released. The run lasts until the hand's force has decayed
    (:class:`_ForceDecayed`), at most :data:`TRAP_TIME` after the reaction or the end of
    the circle. Returns (contact, SimResult)."""
    circle = bench.circle
    ctrl = bench.controller(circle, "release", _CRUSH_KEY)
    contact = Contact(
        k,
        xf,
        HandAt(0.0, t0=t_c),
        mode="obstacle",
        withdraw_after_release=0.1,
        withdraw_time=0.2,
    )
    dt = ctrl.config.dt
    until = _ForceDecayed(relief_level(bench.f_adm), RELIEF_TIME, TRAP_TIME, dt)
    res = simulate(
        robot,
        ctrl,
        circle.duration + 0.5,
        plant=bench.plant(ctrl.winch),
        contacts=[contact],
        seed=seed,
        until=until,
    )
    return contact, res


def _depth_for_force(bench: Bench, ctrl: Controller, cable: int, x: float, f: float) -> float:
    """Hand displacement [m] that gives force f [N] at fraction x of ``cable`` with the
    cable's nominal tension, by the exact model with the plant's apparent ES."""
    robot = bench.robot
    pose = np.asarray(ctrl.trajectory.sample(0.0)[0], dtype=float)
    res = ctrl.solver.solve(pose, ctrl.t_min, ctrl.t_max)
    length = float(get_model(robot).cable_lengths(pose)[0, cable - 1])
    plant = bench.plant(ctrl.winch)
    tau = max(float(res.tau[cable - 1]), 0.0)  # a slack cable: the solver gives -1e-16
    l_d = float(plant.winch.drum_to_exit[cable - 1])
    es = (plant.winch.es + tau) * length / (length + l_d)
    d = float(deflection_exact(tau / es, f / es, x))
    return d * length


def _release_metrics(out: RunOutcome, res: SimResult, ctrl: Controller, f_adm: float) -> None:
    if out.cable == 0:
        return
    k = out.cable - 1
    f = res.hand_force[:, k]
    if math.isfinite(out.t_cross_force):
        i0 = int(np.flatnonzero(f > f_adm)[0])
        below = np.flatnonzero(f[i0:] <= f_adm)
        out.release_time = float(below[0] * ctrl.config.dt) if below.size else math.inf
    released = np.flatnonzero(res.mode == 1)
    if released.size:
        prof = ctrl.config.release_profile
        t_end_hold = res.t[released[0]] + prof.rise + prof.hold
        i = int(np.searchsorted(res.t, t_end_hold)) - 1
        out.final_tension_released = float(res.tau[max(i, 0), k])


def _hold_end(res: SimResult, k: int) -> int | None:
    """Index of the last sample of the first release of cable k (0-based) with s = 1:
    the end of its hold (None: no such release)."""
    rel = np.flatnonzero(res.released == k + 1)
    if rel.size == 0:
        return None
    run = rel[: int(np.argmax(np.diff(np.concatenate((rel, [rel[-1] + 2]))) > 1)) + 1]
    full = run[res.s[run] >= 1.0]
    return int(full[-1]) if full.size else None


def s_full_time(plan: Any) -> float:
    """Plan time [s] at which a retreat plan's s(t) first reaches 1 (the end of the
    relief's ramp onto cable k's relief level; the profile's rise before issue 22 §3),
    from which a plant's contact counts its ``withdraw_after_release``."""
    full = np.flatnonzero(np.asarray(plan.s) >= 1.0)
    return float(plan.t[full[0]]) if full.size else float(plan.duration)


def _retreat_metrics(
    out: RunOutcome, res: SimResult, ctrl: Controller, f_adm: float, wait: float
) -> None:
    """The retreat's figures (:class:`RunOutcome`), from the plant: over the detection
    to the hand's withdrawal (``wait`` [s] after s(t) reached 1, in the hold at the
    target; the fall that follows restores the cable)."""
    plan = ctrl.retreat
    if plan is not None:
        out.retreat_target = None if plan.target_pose is None else plan.target_pose.tolist()
        out.retreat_path_length = float(plan.path_length)
        if plan.time_to_release is not None:
            out.planned_time_to_release = float(plan.time_to_release)
    if out.cable == 0 or not out.detected or out.released_cable != out.cable:
        return
    k = out.cable - 1
    end = _hold_end(res, k)
    if end is None:
        return
    full = np.flatnonzero((res.released == k + 1) & (res.s >= 1.0))
    leave = int(np.searchsorted(res.t, res.t[full[0]] + wait - 1e-9))
    end = min(end, leave - 1)
    i0 = int(np.searchsorted(res.t, out.t_detect - 1e-9))
    t = res.t[i0 : end + 1]
    tau_k = res.tau[i0 : end + 1, k]
    f = res.hand_force[i0 : end + 1, k]

    def since(ok: np.ndarray) -> float:
        if ok.size == 0 or not ok[-1]:
            return math.nan
        bad = np.flatnonzero(~ok)
        return float((t[bad[-1] + 1] if bad.size else t[0]) - out.t_detect)

    out.time_to_release = since(tau_k <= ctrl.t_min[k] + RETREAT_TOLERANCE)
    out.time_to_half_f_adm = since(f <= 0.5 * f_adm)
    last = max(1, round(0.05 / ctrl.config.dt))
    out.final_hand_force = float(np.mean(f[-last:]))


# ------------------------------------------------------------------------- rescue
RESCUE_FORCE_WINDOW = 0.5
"""``force_below_f_adm_0_5s``: the hand force below f_adm within this long of the flag
[s] (the ISO/TS 15066 transient)."""
RESCUE_FREE_WINDOW = 3.0
"""``freed_3s``: the hand free within this long of the flag [s]."""
RESCUE_KEYS = (
    "n",
    "force_below_f_adm_0_5s",
    "freed_3s",
    "wrong_cable",
    "left_sfw",
    "over_t_max_by_reaction",
)
"""The rescue figure's counts (issue 22 §1), in order: :func:`rescue_counts`."""


def _stays_from(ok: np.ndarray, t: np.ndarray, t0: float, hold: float = 0.0) -> float:
    """The first time [s] after t0 from which ``ok`` holds at every later row of the run,
    minus t0 (0 if it holds from t0 on; NaN if not at the last row, or if it holds for
    less than ``hold`` [s] before the run ends: a run cut just after the hand came free
    does not show that it stays free). Rows before t0 are not looked at."""
    sel = t >= t0 - 1e-9
    ok, t = np.asarray(ok, dtype=bool)[sel], t[sel]
    if ok.size == 0 or not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    start = t[bad[-1] + 1] if bad.size else t[0]
    if t[-1] - start < hold - 1e-9:
        return math.nan
    return float(start - t0)


def _rescue_metrics(bench: Bench, out: RunOutcome, res: SimResult, ctrl: Controller) -> None:
    """The rescue's per-run figures of :class:`RunOutcome` (time_to_below_f_adm,
    time_to_free, left_sfw, sfw_margin_after_flag) from the plant's record."""
    if out.cable == 0:
        return
    k = out.cable - 1
    f = res.hand_force[:, k]
    if out.detected:
        at = out.t_detect
        out.time_to_below_f_adm = _stays_from(f <= bench.f_adm, res.t, at, RELIEF_TIME)
        free = (f < FREED_FORCE) | (res.tau[:, k] <= ctrl.config.slack_tension)
        out.time_to_free = _stays_from(free, res.t, at, RELIEF_TIME)
    t0 = out.t_detect if out.detected else res.contacts[0].t0
    every = np.flatnonzero(res.t >= t0 - 1e-9)[::10]
    if every.size:
        margin = classify_poses(bench.robot, res.pose[every], release_map=False).margin_sfw
        out.sfw_margin_after_flag = -_nanmax(-margin)
        out.left_sfw = bool(np.any(~(margin >= -FEAS_TOL)))


def reaction_over_t_max(
    res: SimResult, t_max: np.ndarray, t_flag: float, cf: SimResult | None
) -> float:
    """max over the cables of min(R_i - t_max_i, R_i - C_i) [N]: R_i, C_i the largest
    true tension of cable i from ``t_flag`` [s] on, in the reaction run ``res`` and in
    the run without reaction ``cf`` (over the same periods: the shorter run's); > 0: a
    tension over t_max that the run without reaction does not reach. With ``cf`` None,
    max_i (R_i - t_max_i), which must be <= 0 (no tension over t_max: nothing to compare).
    """
    i0 = int(np.searchsorted(res.t, t_flag - 1e-9))
    if cf is None:
        reach = res.tau[i0:].max(axis=0) if res.t.size > i0 else np.full(t_max.shape, -np.inf)
        over = reach - t_max
        if np.any(over > FEAS_TOL):
            raise InputError(
                "reaction_over_t_max: a tension is over t_max: it needs the run without reaction"
            )
        return float(over.max())
    n = min(res.t.size, cf.t.size)
    if n <= i0:
        return -math.inf
    r = res.tau[i0:n].max(axis=0)
    c = cf.tau[i0:n].max(axis=0)
    return float(np.max(np.minimum(r - t_max, r - c)))


def _crush_reaction_check(
    bench: Bench, out: RunOutcome, res: SimResult, contact: Contact, seed: int
) -> None:
    """over_t_max_by_reaction of a crushing run: the same seeded run without reaction
    (:meth:`Bench.counterfactual`, as long as this one) only if a tension is over t_max."""
    t_max = np.asarray(bench.robot.t_max, dtype=float)
    t0 = out.t_detect if out.detected else contact.t0
    i0 = int(np.searchsorted(res.t, t0 - 1e-9))
    cf = None
    if res.t.size > i0 and np.any(res.tau[i0:].max(axis=0) - t_max > FEAS_TOL):
        cfb = bench.counterfactual()
        cf_ctrl = cfb.controller(bench.circle, "stop", ("circle", "counterfactual"))
        cf = simulate(
            bench.robot,
            cf_ctrl,
            res.duration,
            plant=cfb.plant(cf_ctrl.winch),
            contacts=[contact],
            seed=seed,
        )
    out.reaction_excess = reaction_over_t_max(res, t_max, t0, cf)
    out.over_t_max_by_reaction = out.reaction_excess > FEAS_TOL


def released_another(o: dict[str, Any]) -> bool:
    """A run (a :meth:`RunOutcome.to_dict`) released another cable than the touched one
    (any of its releases; no release at all is not another cable)."""
    return any(int(c) != int(o["cable"]) for c in o.get("released_cables") or [])


def _within(v: Any, limit: float) -> bool:
    return v is not None and math.isfinite(float(v)) and float(v) <= limit


def rescue_counts(outcomes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The rescue figure (issue 22 §1) over runs (:meth:`RunOutcome.to_dict` dicts, or
    the campaign's rows with the same keys): counts over the ``n`` runs with a contact.

    * ``force_below_f_adm_0_5s``: the hand force stays <= f_adm from at most
      :data:`RESCUE_FORCE_WINDOW` after the flag (``time_to_below_f_adm``);
    * ``freed_3s``: the hand free (force < :data:`FREED_FORCE` or the cable slack) from
      at most :data:`RESCUE_FREE_WINDOW` after the flag (``time_to_free``);
    * ``wrong_cable``: another cable than the touched one released (:func:`released_another`);
    * ``left_sfw``: the true pose left the SFW from the flag on;
    * ``over_t_max_by_reaction``: a tension over t_max that the same seeded run without
      reaction does not reach.

    A run without a flag counts as neither below f_adm nor freed (``not_flagged``);
    ``unchecked``: runs whose over_t_max_by_reaction was not measured (left out of that
    count). ``excluded``: runs left out of every count, by reason.
    """
    runs = [o for o in outcomes if int(o.get("cable") or 0) > 0]
    return {
        "n": len(runs),
        "force_below_f_adm_0_5s": sum(
            _within(o.get("time_to_below_f_adm"), RESCUE_FORCE_WINDOW) for o in runs
        ),
        "freed_3s": sum(_within(o.get("time_to_free"), RESCUE_FREE_WINDOW) for o in runs),
        "wrong_cable": sum(released_another(o) for o in runs),
        "left_sfw": sum(o.get("left_sfw") is True for o in runs),
        "over_t_max_by_reaction": sum(o.get("over_t_max_by_reaction") is True for o in runs),
        "not_flagged": sum(not o.get("detected") for o in runs),
        "unchecked": {
            "left_sfw": sum(o.get("left_sfw") is None for o in runs),
            "over_t_max_by_reaction": sum(o.get("over_t_max_by_reaction") is None for o in runs),
        },
        "excluded": {"no contact": len(outcomes) - len(runs)},
    }


# ----------------------------------------------------------------------- campaign
def _sides(runs: int) -> list[str]:
    return ["above" if i % 2 == 0 else "below" for i in range(runs)]


def run_experiment(
    bench: Bench,
    name: str,
    runs: int,
    seed: int = 0,
    *,
    keep_first: bool = False,
    progress: Callable[[int], None] | None = None,
) -> list[RunOutcome]:
    """``runs`` seeded runs of ``name`` (seeds seed, seed + 1, ...); contact peaks
    alternate above and below f_adm. ``progress(i)`` is called after each run."""
    if runs < 1:
        raise InputError(f"runs must be >= 1, got {runs!r}")
    if seed < 0:
        raise InputError(f"seed must be >= 0, got {seed!r}")
    sides = _sides(runs)
    out = []
    for i in range(runs):
        side = None if name in ("nominal", "release") else sides[i]
        out.append(run_one(bench, name, seed + i, side=side, keep=keep_first and i == 0))
        if progress is not None:
            progress(i)
    return out


def _stats(values: list[float]) -> dict[str, Any]:
    v = np.array([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0}
    return {
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
        "min": float(v.min()),
        "max": float(v.max()),
        "n": int(v.size),
    }


def summarise(bench: Bench, name: str, outcomes: list[RunOutcome], seed: int) -> dict[str, Any]:
    """The JSON summary of a set of runs (``cdpr-ws simulate --json``).

    Every statistic carries its n, and the runs left out of it are counted by reason:
    the reaction times are over the contacts above f_adm detected on the pressed cable
    (``reaction_time_n``); ``reaction_time_excluded`` counts the others (``missed``:
    never detected, ``wrong_cable``: only another cable flagged first,
    ``no_threshold_crossing``: detected before the true tension crossed tau_adm, so there
    is no crossing to time from); ``n`` gives the number of runs behind each worst case.
    """
    # reaction times only where the pressed cable was flagged: a detection on another
    # cable (cross-talk) times a different event; those runs are counted separately
    contacts = [o for o in outcomes if o.cable > 0]
    above = [o for o in contacts if o.category == "above"]
    hit = [o for o in above if o.detected and not o.wrong_cable]
    rt = [float(o.reaction_time) for o in hit if math.isfinite(o.reaction_time)]
    rtf = [float(o.reaction_time_force) for o in hit if math.isfinite(o.reaction_time_force)]
    rt_stats = _stats(rt)
    cats = {c: sum(o.category == c for o in outcomes) for c in ("clear_below", "below", "above")}
    fin = [o.final_tension_released for o in outcomes if math.isfinite(o.final_tension_released)]
    rel = [o.release_time for o in outcomes if math.isfinite(o.release_time)]
    pose_err = np.array([o.max_pose_error for o in outcomes])
    tens_err = [o.max_tension_error for o in outcomes if math.isfinite(o.max_tension_error)]
    rtfs = [o.real_time_factor for o in outcomes if math.isfinite(o.real_time_factor)]
    stops = [o for o in outcomes if math.isfinite(o.stop_tension_excess)]
    relief = RELIEF_FRACTION * bench.f_adm
    summary: dict[str, Any] = {
        "experiment": name,
        "robot": bench.robot.name,
        "runs": len(outcomes),
        "seed": seed,
        "detector": bench.config.detector,
        "detector_es": bench.detector_es,
        "detector_contact": bench.config.detector_contact,
        "f_adm": bench.f_adm,
        "reaction_times": rt,
        "reaction_time_n": len(rt),
        "reaction_time_mean": rt_stats["mean"],
        "reaction_time_std": rt_stats["std"],
        "reaction_time_min": rt_stats["min"],
        "reaction_time_max": rt_stats["max"],
        "reaction_time_excluded": {
            "missed": sum(not o.detected for o in above),
            "wrong_cable": sum(o.detected and o.wrong_cable for o in above),
            "no_threshold_crossing": len(hit) - len(rt),
        },
        "reaction_times_force": rtf,
        "reaction_time_force_n": len(rtf),
        "reaction_time_force_excluded_no_crossing": len(hit) - len(rtf),
        "n_contacts": len(contacts),
        "n_above": len(above),
        "n_detected": sum(o.detected for o in above),
        "n_wrong_cable": sum(o.detected and o.wrong_cable for o in above),
        "n_missed": sum(not o.detected for o in above),
        "missed": sum(o.missed for o in outcomes),
        "false_alarms": sum(o.false_alarm for o in outcomes),
        "nuisance_stops": sum(o.nuisance for o in outcomes),
        "detections": sum(o.detected for o in outcomes),
        "wrong_cable": sum(o.wrong_cable for o in outcomes),
        "wrong_cable_detections": sum(
            o.detected and o.category == "above" and o.wrong_cable for o in outcomes
        ),
        "releases": sum(o.released_cable > 0 for o in outcomes),
        "wrong_release": sum(o.wrong_release for o in outcomes),
        "final_modes": {m: sum(o.final_mode == m for o in outcomes) for m in MODES},
        "categories": cats,
        "early_detections_below": sum(o.detected and o.category == "below" for o in outcomes),
        "max_hand_force": max((o.max_hand_force for o in outcomes), default=0.0),
        "time_above_f_adm": max((o.time_above_f_adm for o in outcomes), default=0.0),
        "above_f_adm_runs": sum(o.time_above_f_adm > 0 for o in contacts),
        "over_500ms_runs": sum(o.time_above_f_adm > 0.5 for o in contacts),
        "trapped": sum(o.final_hand_force >= relief for o in contacts),
        "max_pose_error": _nanmax(pose_err),
        "max_tension_error": max(tens_err, default=None),
        "final_tension_released": max(fin) if fin else None,
        "release_time_max": max(rel) if rel else None,
        "real_time_factor": float(np.median(rtfs)) if rtfs else None,
        "real_time_factor_min": min(rtfs) if rtfs else None,
        "stops": len(stops),
        "stop_tension_excess": max((o.stop_tension_excess for o in stops), default=None),
        "stops_over_t_max": sum(o.stop_tension_excess > FEAS_TOL for o in stops),
        "stops_over_t_max_at_start": sum(o.stop_start_excess > FEAS_TOL for o in stops),
        "stop_sfw_margin": min((o.stop_sfw_margin for o in stops), default=None),
        "stops_outside_sfw": sum(o.stop_sfw_margin < -FEAS_TOL for o in stops),
        "stop_overshoot": max((o.stop_overshoot for o in stops), default=None),
        "stop_free_tension_excess": max(
            _finite([o.stop_free_tension_excess for o in stops]), default=None
        ),
        "stops_free_over_t_max": sum(o.stop_free_tension_excess > FEAS_TOL for o in stops),
        "stop_free_sfw_margin": min(_finite([o.stop_free_sfw_margin for o in stops]), default=None),
        "stops_free_outside_sfw": sum(o.stop_free_sfw_margin < -FEAS_TOL for o in stops),
        "n": {
            "stop_free": sum(math.isfinite(o.stop_free_tension_excess) for o in stops),
            "stops": len(stops),
            "max_hand_force": len(contacts),
            "time_above_f_adm": len(contacts),
            "max_pose_error": int(np.count_nonzero(~np.isnan(pose_err))),
            "max_tension_error": len(tens_err),
            "final_tension_released": len(fin),
            "release_time_max": len(rel),
            "real_time_factor": len(rtfs),
        },
        "compiled": all(o.compiled for o in outcomes),
        "plant": asdict_plant(bench.config.plant),
        "controller_overrides": dict(bench.config.controller or {}),
        "outcomes": [o.to_dict() for o in outcomes],
    }
    if name == "crushing":
        summary["rescue"] = rescue_counts(summary["outcomes"])
    if bench.config.retreat:
        summary["retreat"] = _retreat_summary(outcomes, _release_pose(bench.config))
    if bench.calibration is not None:
        summary["calibration"] = {
            "es_fit": bench.calibration.es_fit,
            "es_q05": bench.calibration.es_q05,
            "es_min": bench.calibration.es_min,
        }
    return summary


def _release_pose(cfg: BenchConfig) -> tuple[float, ...]:
    """The release experiment's pose [m, rad] (``BenchConfig.release_pose``)."""
    if cfg.release_pose is not None:
        return cfg.release_pose
    return RETREAT_POSE if cfg.retreat else RELEASE_POSE


def _retreat_summary(
    outcomes: list[RunOutcome], pose: tuple[float, ...] = RETREAT_POSE
) -> dict[str, Any]:
    """The ``retreat`` object of the release experiment's summary with a retreat."""
    freed = [o for o in outcomes if math.isfinite(o.time_to_release)]
    half = [o for o in outcomes if math.isfinite(o.time_to_half_f_adm)]
    fin = [o.final_hand_force for o in outcomes if math.isfinite(o.final_hand_force)]
    return {
        "pose": list(pose),
        "tolerance": RETREAT_TOLERANCE,
        "runs": len(outcomes),
        "retreats": sum(o.retreat_target is not None for o in outcomes),
        "released": len(freed),
        "under_half_f_adm": len(half),
        "time_to_release": _stats([o.time_to_release for o in freed]),
        "time_to_half_f_adm": _stats([o.time_to_half_f_adm for o in half]),
        "planned_time_to_release": _stats([o.planned_time_to_release for o in outcomes]),
        "final_hand_force_max": max(fin) if fin else None,
    }


# -------------------------------------------------------------------------- plots
def plot_run(bench: Bench, outcome: RunOutcome, path: str | Path) -> Path:
    """The figure of one run (needs ``outcome.sim``), written atomically as PNG.

    * nominal: predicted (tau_ff) and measured tensions, cable 1 and all cables
      (paper Fig. 15-16);
    * impacts, crushing: measured, filtered, estimated (tau_ff) and admissible tension of
      the contacted cable with the collision flag, and the hand force (Fig. 20);
    * release: the tensions (Fig. 23), the pose deviation and the hand force against
      f_adm and the 500 ms window.
    """
    import matplotlib  # here, not at the top: only plots need it, and it is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = outcome.sim
    if res is None:
        raise InputError("plot_run: the outcome has no SimResult (run with keep=True)")
    t = res.t
    name = outcome.experiment
    f_adm = bench.f_adm
    fig, axes = plt.subplots(3 if name != "nominal" else 2, 1, figsize=(9, 9), sharex=True)
    if name == "nominal":
        ax = axes[0]
        ax.plot(t, res.tau_measured[:, 0], lw=0.6, color="0.6", label="measured $\\tau_m$")
        ax.plot(t, res.tau[:, 0], lw=1.0, label="true $\\tau$")
        ax.plot(t, res.tau_ff[:, 0], lw=1.2, ls="--", label="predicted $\\tau_{ff}$")
        ax.set_ylabel("cable 1 tension [N]")
        ax.set_title("circular translation: predicted and measured tension (cf. Fig. 15-16)")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[1]
        for i in range(1, res.tau.shape[1]):
            (ln,) = ax.plot(t, res.tau[:, i], lw=0.9, label=f"cable {i + 1}")
            ax.plot(t, res.tau_ff[:, i], lw=0.9, ls="--", color=ln.get_color())
        ax.set_ylabel("tension [N] (dashed: $\\tau_{ff}$)")
        ax.legend(ncol=4, fontsize=7, loc="upper right")
    elif name in ("impacts", "crushing"):
        k = outcome.cable - 1
        ctrl = _controller_of(bench, name)
        valid = np.isfinite(res.tau_ff[:, k])
        thr = np.full(t.shape, np.nan)
        thr[valid] = ctrl.detector.threshold_at(res.tau_ff[valid])[:, k]
        ax = axes[0]
        ax.plot(t, res.tau_measured[:, k], lw=0.5, color="0.6", label="measured $\\tau_m$")
        n_ok = int(np.count_nonzero(valid))
        if n_ok > 1:
            trace = ctrl.detector.run(res.tau_measured[:n_ok], res.tau_ff[:n_ok], t[:n_ok])
            filt = trace.value[:, k] + res.tau_ff[:n_ok, k]
            ax.plot(t[:n_ok], filt, lw=1.0, label="filtered (detector)")
        ax.plot(t, res.tau_ff[:, k], lw=1.2, ls="--", label="estimated $\\tau_{ff}$")
        ax.plot(t, thr, lw=1.2, color="tab:red", label="admissible $\\tau_{adm}$")
        ax.set_ylabel(f"cable {outcome.cable} tension [N]")
        ax.legend(loc="upper left", fontsize=8)
        ax.set_title(
            f"{name}: cable {outcome.cable}, x = {outcome.x:.2f}, "
            f"peak {outcome.max_hand_force:.1f} N (cf. Fig. 20)"
        )
        ax = axes[1]
        ax.plot(t, res.detected[:, k].astype(float), color="tab:green", label="collision flag")
        ax.plot(t, (res.mode == 2).astype(float) * 0.9, color="k", ls=":", label="stop")
        ax.set_ylabel("flag")
        ax.legend(loc="upper left", fontsize=8)
        ax = axes[2]
        ax.plot(t, res.hand_force[:, k], label="force on the hand")
        ax.axhline(f_adm, color="tab:red", ls="--", label="$f_C^{adm}$")
        ax.set_ylabel("hand force [N]")
        ax.legend(loc="upper left", fontsize=8)
    elif bench.config.retreat:
        _plot_retreat(axes, bench, outcome, res)
    else:
        k = outcome.cable - 1
        ax = axes[0]
        for i in range(res.tau.shape[1]):
            ax.plot(t, res.tau[:, i], lw=1.0, label=f"cable {i + 1}")
        ax.plot(t, res.t_max[:, k], color="k", ls=":", label=f"$\\tau_{{max,{k + 1}}}(t)$")
        ax.set_ylabel("tension [N]")
        ax.set_title("release of the collided cable (cf. Fig. 23)")
        ax.legend(ncol=5, fontsize=7, loc="upper right")
        ax = axes[1]
        ax.plot(t, res.pose_error() * 1000.0)
        ax.set_ylabel("|p - p_d| [mm]")
        ax = axes[2]
        ax.plot(t, res.hand_force[:, k], label="force on the hand")
        ax.axhline(f_adm, color="tab:red", ls="--", label="$f_C^{adm}$")
        if math.isfinite(outcome.t_cross_force):
            ax.axvspan(
                outcome.t_cross_force,
                outcome.t_cross_force + 0.5,
                color="0.9",
                label="500 ms (ISO/TS 15066)",
            )
        ax.set_ylabel("hand force [N]")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    path = Path(path)
    try:
        with cdpr_io.atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return path


def _plot_retreat(axes, bench: Bench, outcome: RunOutcome, res: SimResult) -> None:
    """The release-with-retreat figure: tau_k with its bound t_max,k(t) and the other
    tensions, the platform's distance from its start, the hand force against f_adm and
    f_adm / 2, with the detection, time_to_release and time_to_half_f_adm marked."""
    t = res.t
    k = outcome.cable - 1
    f_adm = bench.f_adm
    marks = [("detection", outcome.t_detect, "k")]
    for label, v, color in (
        ("time_to_release", outcome.time_to_release, "tab:green"),
        ("time_to_half_f_adm", outcome.time_to_half_f_adm, "tab:purple"),
    ):
        if math.isfinite(v):
            marks.append((f"{label} {v:.3f} s", outcome.t_detect + v, color))
    ax = axes[0]
    for i in range(res.tau.shape[1]):
        if i != k:
            ax.plot(t, res.tau[:, i], lw=0.6, color="0.75")
    ax.plot(t, res.tau[:, k], lw=1.4, color="tab:blue", label=f"$\\tau_{{{k + 1}}}$ (plant)")
    ax.plot(t, res.t_max[:, k], color="k", ls=":", label=f"$t_{{max,{k + 1}}}(t)$")
    ax.axhline(RETREAT_TOLERANCE, color="tab:green", ls="--", lw=0.8, label="$t_{min}$ + tol")
    ax.set_ylabel("tension [N] (grey: other cables)")
    target = outcome.retreat_target
    where = "" if target is None else f" to [{target[0]:.2f}, {target[1]:.2f}, {target[2]:.2f}] m"
    ax.set_title(f"release of cable {k + 1} outside RSFW_{k + 1}: retreat{where}")
    ax = axes[1]
    ax.plot(t, np.linalg.norm(res.pose[:, :3] - res.pose[0, :3], axis=1) * 1000.0, label="moved")
    ax.plot(t, res.pose_error() * 1000.0, label="|p - p_d|")
    ax.set_ylabel("[mm]")
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[2]
    ax.plot(t, res.hand_force[:, k], label="force on the hand (plant)")
    ax.axhline(f_adm, color="tab:red", ls="--", label="$f_C^{adm}$")
    ax.axhline(0.5 * f_adm, color="tab:purple", ls=":", label="$f_C^{adm}/2$")
    ax.set_ylabel("hand force [N]")
    for axis in axes:
        for label, v, color in marks:
            if math.isfinite(v):
                axis.axvline(v, color=color, lw=0.8, ls="-.", label=label if axis is ax else None)
    ax.legend(loc="upper right", fontsize=8)
    axes[0].legend(loc="upper right", fontsize=8)


def _controller_of(bench: Bench, name: str) -> Controller:
    key = ("release",) if name == "release" else ("circle",)
    return bench._controllers[key]


# -------------------------------------------------------------- the stop criterion
CAMPAIGN_PHASES = 8
"""The stop campaign's circles start at one of this many phases around the circle, so
that a contact 0.5-2 s after the start ramp meets every part of it (docs/simulation.md
#stop-criterion)."""
CAMPAIGN_CONTACT_START = (0.5, 2.0)
"""A stop-campaign contact starts this long after the circle's start ramp [s] (drawn
uniformly): 2 s of the circle's 10 s period are 72 degrees, more than the 45 degrees
between two phases."""
CAMPAIGN_AFTER = 0.3
"""A stop-campaign run ends this long [s] after the hand has left and the brakes are
on (or after the hand has left, for a run that never stops) ..."""
CAMPAIGN_LONGEST = 7.0
"""... and at the latest this long after the hand has left [s] (the stop's brake
timeout, 5 s after the motion came to rest, is inside it)."""


def paid_out(controller: Controller) -> np.ndarray:
    """The drum angles (m,) [rad] a controlled stop has paid out so far (0 outside a
    stop). The one place this module reads a private field of the controller
    (``Controller._stop.pay``): the yield is not in :class:`~cdpr_ws.control.ControlStatus`."""
    return np.array(controller._stop.pay, dtype=float)


class _StopProbe:
    """``until`` of a stop-campaign run (:func:`cdpr_ws.sim.simulate`): records each
    period's paid-out drum angles (:func:`paid_out`) and brake, and ends the run
    :data:`CAMPAIGN_AFTER` after the hand has left (``t_gone`` [s]) and the brakes are
    on, at the latest :data:`CAMPAIGN_LONGEST` after it; a run that has not stopped by
    ``t_gone`` + :data:`CAMPAIGN_AFTER` ends then."""

    def __init__(self, ctrl: Controller, n: int, t0: float, t_gone: float) -> None:
        self.ctrl = ctrl
        self.t0 = t0
        self.dt = ctrl.config.dt
        self.t_gone = t_gone
        self.pay = np.zeros((n, ctrl.m))
        self.brake = np.zeros(n, dtype=bool)
        self.t_stop = math.inf
        self.t_brake = math.inf

    def __call__(self, t: float, status: Any, hand_force: np.ndarray) -> bool:
        k = round((t - self.t0) / self.dt)
        self.pay[k] = paid_out(self.ctrl)
        self.brake[k] = status.brake
        if status.mode == "stop" and math.isinf(self.t_stop):
            self.t_stop = t
        if status.brake and math.isinf(self.t_brake):
            self.t_brake = t
        if t < self.t_gone + CAMPAIGN_AFTER:
            return False
        if math.isinf(self.t_stop):
            return True
        return t >= self.t_brake + CAMPAIGN_AFTER or t >= self.t_gone + CAMPAIGN_LONGEST


def detector_of(bench: Bench, kind: str) -> Any:
    """A fresh detector ``kind`` with the bench's thresholds (ES, f_adm, contact model,
    the circle's reachable band), built as the bench's controllers build theirs."""
    cfg = replace(bench.config, detector=kind)
    return Bench(bench.robot, cfg).controller(bench.circle, "stop", ("detector",)).detector


def _flags(step: Any) -> np.ndarray:
    """The (m,) flags of a detector's update() result (the flags, or a DetectionStep:
    an ndarray's own ``flags`` attribute is its memory layout, not a detector's)."""
    if isinstance(step, np.ndarray):
        return step.astype(bool, copy=False).reshape(-1)
    return np.asarray(getattr(step, "flags", step), dtype=bool).reshape(-1)


def first_flag(detector: Any, res: SimResult, end: int) -> tuple[int, list[int]] | None:
    """Replay ``detector`` (reset first) on the first ``end`` periods of a run that did
    not react (no stop, no release), as the controller steps it: ``observe(x_d, q)``
    where it has one, then ``update(tau_measured, tau_ff, t)``. Returns (period, flagged
    cables 1..m) of its first flag, or None. Up to that flag the run is the one the
    detector would have had in the loop: the law does not read the detector."""
    detector.reset()
    observe = getattr(detector, "observe", None)
    for i in range(min(end, res.t.size)):
        if observe is not None:
            observe(res.x_d[i], res.q_measured[i])
        flags = _flags(detector.update(res.tau_measured[i], res.tau_ff[i], float(res.t[i])))
        if flags.any():
            return i, [int(c) + 1 for c in np.flatnonzero(flags)]
    return None


class DetectorShadows:
    """A detector for a controller that never flags, and steps other detectors beside
    it on the same signals: their false alarms in a long run without a stop
    (:func:`nominal_hour`). A detector that flags is off for ``hold_off`` [s] (a stop
    and a restart take longer), then reset and on again: it counts at most one false
    alarm per ``hold_off``.

    Args:
        m: number of cables.
        detectors: name -> detector object (update, reset, optionally observe).
        hold_off: [s].
    """

    def __init__(self, m: int, detectors: dict[str, Any], hold_off: float = 1.0) -> None:
        self.detectors = dict(detectors)
        self.hold_off = float(hold_off)
        self._off = {k: -math.inf for k in detectors}
        self.events: dict[str, list[tuple[float, list[int]]]] = {k: [] for k in detectors}
        self._none = np.zeros(m, dtype=bool)
        self._observers = [d for d in detectors.values() if hasattr(d, "observe")]

    def observe(self, x_d: np.ndarray, q: np.ndarray) -> None:
        """Pass the desired pose [m, rad] and drum angles [rad] on."""
        for d in self._observers:
            d.observe(x_d, q)

    def update(self, tau_measured: np.ndarray, tau_ff: np.ndarray, t: float) -> np.ndarray:
        """Step every detector [N], [N], [s]; returns no flag."""
        for name, d in self.detectors.items():
            off = self._off[name]
            if t < off:
                continue
            if off > -math.inf:  # back after its hold-off, as after a restart
                self._off[name] = -math.inf
                d.reset()
            flags = _flags(d.update(tau_measured, tau_ff, t))
            if flags.any():
                self.events[name].append((float(t), [int(c) + 1 for c in np.flatnonzero(flags)]))
                self._off[name] = t + self.hold_off
        return self._none

    def reset(self) -> None:
        """Reset every detector and forget the events."""
        for name, d in self.detectors.items():
            d.reset()
            self.events[name] = []
            self._off[name] = -math.inf


def nominal_hour(bench: Bench, detectors: Sequence[str], hours: float = 1.0) -> dict[str, Any]:
    """One continuous run of the endless paper circle for ``hours`` [h] on the bench's
    plant, no contact, the controller with no detector and ``detectors`` stepped beside
    it (:class:`DetectorShadows`): each detector's false alarms (each off for 1 s after
    a flag, then reset), with their times [s] (the first 20) and cables."""
    robot = bench.robot
    circle = replace(bench.circle, turns=math.inf)
    shadows = DetectorShadows(robot.m, {k: detector_of(bench, k) for k in detectors})
    ctrl = bench.controller(circle, "stop", ("hour",), detector=shadows)
    duration = circle.ramp + 3600.0 * float(hours)
    res = simulate(robot, ctrl, duration, plant=bench.plant(ctrl.winch), seed=0, record_every=100)
    return {
        "duration": res.duration,
        "motion": res.duration - circle.ramp,
        "stop_reason": res.stop_reason,
        "wall_time": res.wall_time,
        "real_time_factor": res.real_time_factor,
        "false_alarms": {k: len(v) for k, v in shadows.events.items()},
        "events": {k: v[:20] for k, v in shadows.events.items()},
    }


def _category(fraction: float, clear_below: float) -> str:
    if fraction <= clear_below:
        return "clear_below"
    return "below" if fraction <= 1.0 else "above"


def stop_contact_run(
    bench: Bench,
    counterfactual: Bench,
    seed: int,
    *,
    cable: int,
    peak_fraction: float,
    phase: int,
    detectors: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One contact of the stop campaign (docs/simulation.md#stop-criterion), as a dict.

    A half-sine hand force of ``peak_fraction`` f_adm (0.15-0.5 s) on ``cable`` (1..m) at
    a fraction drawn over its reachable band, :data:`CAMPAIGN_CONTACT_START` after the
    start ramp of the paper circle started at phase ``phase`` of
    :data:`CAMPAIGN_PHASES`; the bench's controller reacts (``stop``). If it stopped,
    the same seeded run again with ``counterfactual``'s controller (no detector: no
    reaction) until the hand has left. Measures, with the plant's true tensions:

    * (a) ``free_excess`` [N], ``free_sfw_margin`` [N]: the largest tension minus t_max
      and the least SFW margin over the stop's periods with no hand on any cable;
    * (b) with a hand on a cable: ``b_excess`` [N], the largest over the cables of (its
      largest tension while a hand is on a cable, in the reaction run) - (the same
      without reaction); over the stop's periods with a hand on a cable,
      ``unpaid`` / ``unpaid_true``: cable-periods
      whose measured / true tension is above t_max - ``YIELD_HEADROOM`` while that
      cable is not being paid out (its paid-out angle did not grow that period);
    * (c) ``flag_excess`` [N]: the largest tension at the flag minus (t_max -
      ``YIELD_HEADROOM``); ``replays``: the same for each detector of ``detectors``
      (name -> object) replayed on the run without reaction (:func:`first_flag`), with
      its flag time, flags before the contact (a false alarm at the start-up), and the
      hand force at the flag.
    """
    robot = bench.robot
    f_adm = bench.f_adm
    rng = np.random.default_rng([int(seed), 0x5709, int(cable), int(phase)])
    circle = replace(bench.circle, phase0=2.0 * math.pi * int(phase) / CAMPAIGN_PHASES)
    t_c = circle.ramp + float(rng.uniform(*CAMPAIGN_CONTACT_START))
    pose = circle.sample(t_c)[0]
    x = _contact_fraction(robot, pose, cable, (0.5, 2.0), rng)
    peak = float(peak_fraction) * f_adm
    profile = HalfSine(peak, float(rng.uniform(0.15, 0.5)), t0=t_c)
    contact = Contact(cable, x, profile, mode="force")
    ctrl = bench.controller(circle, "stop", ("campaign", phase))
    dt = ctrl.config.dt
    longest = profile.end + CAMPAIGN_LONGEST + dt
    probe = _StopProbe(ctrl, round(longest / dt) + 1, 0.0, profile.end)
    res = simulate(
        robot,
        ctrl,
        longest,
        plant=bench.plant(ctrl.winch),
        contacts=[contact],
        seed=seed,
        until=probe,
    )
    o = _outcome(bench, "impacts", seed, ctrl, res, contact, peak)
    t_max = robot.t_max
    near = t_max - YIELD_HEADROOM
    out: dict[str, Any] = {
        "seed": int(seed),
        "cable": int(cable),
        "phase": int(phase),
        "x": float(x),
        "peak_fraction": float(peak_fraction),
        "category": _category(peak_fraction, bench.config.clear_below),
        "t_contact": t_c,
        "t_gone": profile.end,
        "detected": o.detected,
        "t_detect": o.t_detect,
        "flagged": o.flagged,
        "t_cross_force": o.t_cross_force,
        "stopped": res.stop_time is not None,
        "stop_time": res.stop_time,
        "stop_fault": res.stop_fault,
        "stop_reason": res.stop_reason,
        "braked_at": probe.t_brake,
        "end": res.duration,
        "max_hand_force": o.max_hand_force,
        "stop_excess": o.stop_tension_excess,
        "free_excess": o.stop_free_tension_excess,
        "free_sfw_margin": o.stop_free_sfw_margin,
        "stop_sfw_margin": o.stop_sfw_margin,
        "wall_time": res.wall_time,
        "counterfactual": None,
    }
    if o.detected:
        i = round((o.t_detect - res.t[0]) / dt)
        out["flag_excess"] = float(np.max(res.tau[i] - near))
        out["flag_hand_force"] = float(res.hand_force[i].max())
    base: SimResult | None = res  # the run without reaction the detectors replay on
    if res.stop_time is not None:
        base = None
        cf_ctrl = counterfactual.controller(circle, "stop", ("campaign", phase))
        cf = simulate(
            robot,
            cf_ctrl,
            profile.end + CAMPAIGN_AFTER,
            plant=counterfactual.plant(cf_ctrl.winch),
            contacts=[contact],
            seed=seed,
        )
        before = min(int(np.searchsorted(res.t, res.stop_time - 1e-9)), cf.t.size)
        out["counterfactual"] = {
            "stopped": cf.stop_time is not None,
            "stop_reason": cf.stop_reason,
            "wall_time": cf.wall_time,
            # the two runs are one up to the stop: their largest tension difference [N]
            "same_before_stop": float(np.max(np.abs(res.tau[:before] - cf.tau[:before]))),
        }
        if cf.stop_time is None:
            base = cf
            out.update(_hand_on_stop(res, cf, probe.pay[: res.t.size], near))
    if detectors and base is not None:
        end = round((profile.end + CAMPAIGN_AFTER) / dt)
        out["replays"] = {}
        for name, det in detectors.items():
            t0 = time.perf_counter()
            out["replays"][name] = _replay(det, base, end, t_c, near, cable)
            out["replays"][name]["wall_time"] = time.perf_counter() - t0
    return out


def _hand_on_stop(res: SimResult, cf: SimResult, pay: np.ndarray, near: np.ndarray) -> dict:
    """Part (b) of :func:`stop_contact_run` over the stop's periods with a hand on a
    cable (the reaction run ``res``, the run without reaction ``cf``, the paid-out
    angles ``pay`` (N, m) [rad], the level t_max - headroom ``near`` (m,) [N])."""
    n = min(res.t.size, cf.t.size)
    touch = np.any(res.hand_force[:n] > 0.0, axis=1)  # the same hands in both runs
    stop = res.t[:n] >= res.stop_time - 1e-9
    idx = np.flatnonzero(stop & touch)
    if idx.size == 0:
        return {"hand_periods": 0}
    # what each cable reaches while a hand is on a cable, with and without the reaction
    # (the two runs are the same up to the stop)
    react = res.tau[:n][touch].max(axis=0)
    without = cf.tau[:n][touch].max(axis=0)
    gap = react - without
    grow = np.diff(pay, axis=0, prepend=0.0)[idx] > 0.0
    unpaid = (res.tau_measured[idx] > near) & ~grow
    unpaid_true = (res.tau[idx] > near) & ~grow
    bad = np.argwhere(unpaid)
    return {
        "hand_periods": int(idx.size),
        "b_excess": float(gap.max()),
        "b_cable": int(np.argmax(gap)) + 1,
        "unpaid": int(unpaid.sum()),
        "unpaid_true": int(unpaid_true.sum()),
        "unpaid_first": None
        if bad.size == 0
        else [float(res.t[idx[bad[0, 0]]]), int(bad[0, 1]) + 1],
    }


def _replay(det: Any, res: SimResult, end: int, t_c: float, near: np.ndarray, cable: int):
    """One detector's flag on a run without reaction (:func:`first_flag`)."""
    hit = first_flag(det, res, end)
    if hit is None:
        return {"t_flag": None}
    i, flagged = hit
    t = float(res.t[i])
    f = res.hand_force[:, cable - 1]
    over = np.flatnonzero(f[:i] > 0.0)
    return {
        "t_flag": t,
        "before_contact": t < t_c,
        "flagged": flagged,
        "excess": float(np.max(res.tau[i] - near)),
        "hand_force": float(f[i]),
        "hand_left": bool(t >= t_c and over.size and f[i] == 0.0),
    }


# ------------------------------------------------------------- the rescue campaign
PINCH_KINDS = ("obstacle", "held")
"""The rescue campaign's dangerous pinches (docs/release.md#rescue-campaign): a hand
against an obstacle in the moving cable's path (the crushing experiment's contact) or
a held hand that presses the cable and stays (the release experiment's)."""
PINCH_REACTIONS = ("stop", "release", "retreat")
"""The compared reactions: ``stop``, release in place (a stop where the hold pose is
outside RSFW_k) and release with retreat (release_mode ``retreat``)."""
PINCH_START = 0.5
"""An obstacle pinch's motion starts this long after the run's start [s] ..."""
PINCH_MOTION = 3.0
"""... and lasts this long [s]: a quintic point-to-point move of :data:`PINCH_STEP`."""
PINCH_STEP = 0.5
"""Length of an obstacle pinch's horizontal move [m] (peak speed 0.31 m/s and peak
acceleration 0.32 m/s^2 over :data:`PINCH_MOTION`, the paper circle's 0.31 m/s and
0.2 m/s^2; 1.2 s flagged the start of the motion on the realistic plant)."""
PINCH_TRAVEL = 0.25
"""An obstacle pinch's cable point still moves at least this far into the hand after
the contact, normal to the cable [m] (the straight-cable estimate x (1 - s) |d_n|): less
is a touch, not a pinch. Chosen by the no-reaction runs of the 16 obstacle plans of seeds
0-15 on the realistic plant (the campaign's dangerous criterion): 4, 6 and 11 of them
pass f_adm at 0.05, 0.15 and 0.25 m; every plan still found a pose at 0.25 m."""
PINCH_Z = (0.3, 1.5)
"""The platform heights [m] of the pinch poses (a cable must also reach the hand band)."""
PINCH_MARGIN = 1.0
"""Every pose of a pinch's path is in the SFW with at least this margin [N]."""
ISOLATION_WINDOW = 0.05
"""The isolation's picks are recorded up to this long after the first flag [s] ..."""
ISOLATION_STEP = 0.01
"""... every this long [s] (issue 22 §2: right within 50 ms of the first flag)."""
_PINCH_KEEP = (
    "cable",
    "detected",
    "t_detect",
    "flagged",
    "released_cables",
    "wrong_release",
    "final_mode",
    "stop_reason",
    "max_hand_force",
    "final_hand_force",
    "time_above_f_adm",
    "time_to_below_f_adm",
    "time_to_free",
    "left_sfw",
    "sfw_margin_after_flag",
    "reaction_excess",
    "over_t_max_by_reaction",
    "wall_time",
)


def pinch_plan(
    robot: Robot, seed: int, *, cable: int, inside: bool, kind: str, tries: int = 40
) -> dict[str, Any] | None:
    """A pinch's pose, motion and contact, drawn from ``seed``: a start pose uniform
    over the exit-point box (0.35 m in from its sides, heights :data:`PINCH_Z`), for an
    obstacle pinch a move of :data:`PINCH_STEP` in a random horizontal direction (the
    cable point moving >= :data:`PINCH_TRAVEL` into the hand after the contact), kept
    where every pose of the path is in the SFW (margin >= :data:`PINCH_MARGIN`), the
    contact pose is inside RSFW_cable (``inside``) or outside it, and the cable has a
    part in the hand band (the contact fraction drawn over it). None: no such pose in
    ``tries`` batches of 256 draws."""
    if kind not in PINCH_KINDS:
        raise UnknownNameError("pinch kind", kind, PINCH_KINDS)
    rng = np.random.default_rng([int(seed), 0x22, int(cable), int(inside), PINCH_KINDS.index(kind)])
    k = cable - 1
    lo = robot.a[:, :2].min(axis=0) + 0.35
    hi = robot.a[:, :2].max(axis=0) - 0.35
    u = np.linspace(0.0, 1.0, 11)
    for _ in range(tries):
        n = 256
        p0 = np.zeros((n, 6))
        p0[:, :2] = rng.uniform(lo, hi, (n, 2))
        p0[:, 2] = rng.uniform(*PINCH_Z, n)
        th = rng.uniform(0.0, 2.0 * math.pi, n)
        step = PINCH_STEP if kind == "obstacle" else 0.0
        d = np.zeros((n, 6))
        d[:, 0], d[:, 1] = step * np.cos(th), step * np.sin(th)
        # the contact 15-60 % into the motion (the cable moving), or at the held pose
        t_c = PINCH_START + PINCH_MOTION * rng.uniform(0.15, 0.6, n) if step else np.full(n, 0.3)
        frac = np.clip((t_c - PINCH_START) / PINCH_MOTION, 0.0, 1.0)
        s_c = frac**3 * (10.0 - 15.0 * frac + 6.0 * frac**2) if step else np.zeros(n)
        path = p0[:, None, :] + u[None, :, None] * d[:, None, :]
        pc = p0 + s_c[:, None] * d
        feas = classify_poses(robot, np.vstack([path.reshape(-1, 6), pc]))
        ok_path = (feas.margin_sfw[: n * u.size].reshape(n, -1) >= PINCH_MARGIN).all(axis=1)
        rs = feas.margin_rsfw[n * u.size :, k] >= -feas.tol
        for i in np.flatnonzero(ok_path & (rs == bool(inside))):
            cr = contact_ranges(robot, pc[i])
            if not cr.reachable[k]:
                continue
            x = float(rng.uniform(cr.x_min[k], cr.x_max[k]))
            e = pc[i, :3] + robot.b[k] - robot.a[k]  # (a level platform: R = I)
            e /= np.linalg.norm(e)
            d_n = d[i, :3] - np.dot(d[i, :3], e) * e
            if step and x * (1.0 - s_c[i]) * np.linalg.norm(d_n) < PINCH_TRAVEL:
                continue
            return {
                "kind": kind,
                "cable": int(cable),
                "region": "inside" if inside else "outside",
                "pose0": p0[i].tolist(),
                "goal": (p0[i] + d[i]).tolist(),
                "t_contact": float(t_c[i]),
                "contact_pose": pc[i].tolist(),
                "rsfw_margin": float(feas.margin_rsfw[n * u.size + i, k]),
                "x": x,
                "speed": float(rng.uniform(0.1, 0.3)),
            }
    return None


def _pinch_trajectory(plan: dict[str, Any]) -> Any:
    if plan["kind"] == "held":
        return Hold(np.array(plan["pose0"]))
    return Quintic(np.array(plan["pose0"]), np.array(plan["goal"]), PINCH_MOTION, t0=PINCH_START)


def isolation_picks(iso: Controller, res: SimResult, i_flag: int, every: int, count: int):
    """The cable (1..m) the isolation rule of ``iso`` (:meth:`Controller.isolate`) names
    at rows i_flag, i_flag + every, ... (``count`` rows) of a run, from what a controller
    has in that period: the low-pass (``isolation_time``) of tau_m - tau_ff recomputed
    from the recorded samples, the drum angles and the tension sample."""
    gain = 1.0 - math.exp(-iso.config.dt / iso.config.isolation_time)
    want = {i_flag + j * every for j in range(count)}
    last = min(max(want), res.t.size - 1)
    r = np.zeros(res.tau.shape[1])
    out = []
    for i in range(last + 1):
        r += gain * (res.tau_measured[i] - res.tau_ff[i] - r)
        if i in want:
            tau_hat = res.tau_ff[i] + r
            acc = desired_acceleration(res.x_d, i, iso.config.dt)
            out.append(
                iso.isolate(res.x_d[i], tau_hat, res.q_measured[i], res.tau_measured[i], acc)
            )
    return out


def desired_acceleration(x_d: np.ndarray, i: int, dt: float) -> np.ndarray:
    """The desired acceleration of the platform's reference point at row i of a run
    sampled every period [m/s^2]: the central second difference of the desired poses
    (the controller has it from its trajectory; rows 0 and last: at rest)."""
    if i <= 0 or i >= x_d.shape[0] - 1:
        return np.zeros(3)
    return (x_d[i + 1, :3] - 2.0 * x_d[i, :3] + x_d[i - 1, :3]) / dt**2


def pinch_run(
    benches: dict[str, Bench],
    iso: Controller,
    seed: int,
    plan: dict[str, Any],
) -> dict[str, Any]:
    """One dangerous pinch of the rescue campaign (:func:`pinch_plan`) under each reaction
    of ``benches`` (name -> bench: ``stop`` and ``release`` on an in-place bench,
    ``retreat`` on a bench with ``retreat``), and once without reaction
    (:meth:`Bench.counterfactual` of the first bench, as long as the longest planned
    reaction run, whatever the reactions did: ``cf_duration``).
    ``flag_before_contact``: a reaction run flagged before the hand came (a false alarm:
    the campaign leaves the pinch out). Each reaction run ends as a crushing run does
    (:class:`_ForceDecayed`: the force decayed, or :data:`TRAP_TIME` after the flag).
    Per reaction, the rescue's figures (:func:`rescue_counts`' keys); for the pinch:
    ``dangerous`` (the hand force passes f_adm without reaction), and the isolation's
    picks (:func:`isolation_picks`) every :data:`ISOLATION_STEP` up to
    :data:`ISOLATION_WINDOW` after the first flag, on the run without reaction (the same
    run up to the flag)."""
    first = next(iter(benches.values()))
    robot = first.robot
    f_adm = first.f_adm
    k = plan["cable"]
    traj = _pinch_trajectory(plan)
    out: dict[str, Any] = {"seed": int(seed), **plan, "reactions": {}}
    runs: dict[str, SimResult] = {}
    contact = None
    planned = 0.0  # the longest planned run (a reaction run may end sooner, by until)
    for name, bench in benches.items():
        reaction = "stop" if name == "stop" else "release"
        ctrl = bench.controller(traj, reaction, ("pinch",), cache=False)
        dt = ctrl.config.dt
        if plan["kind"] == "obstacle":
            contact = Contact(k, plan["x"], HandAt(0.0, t0=plan["t_contact"]), mode="obstacle",
                              withdraw_after_release=0.1, withdraw_time=0.2)  # fmt: skip
            duration = PINCH_START + PINCH_MOTION + TRAP_TIME + 1.0
        else:
            depth = 3.0 * _depth_for_force(bench, ctrl, k, plan["x"], 2.0 * f_adm)
            rise = depth / plan["speed"]
            plan_k = ctrl.planned_retreat(k) if name == "retreat" else None
            wait = 0.1 + (0.0 if plan_k is None else max(plan_k.duration - s_full_time(plan_k), 0))
            contact = Contact(k, plan["x"], Ramp(plan["speed"], depth, t0=plan["t_contact"]),
                              mode="displacement", withdraw_after_release=wait,
                              withdraw_time=0.2)  # fmt: skip
            duration = plan["t_contact"] + min(rise, 3.0) + TRAP_TIME + 1.0
            if plan_k is not None:
                duration += plan_k.duration
        planned = max(planned, duration)
        until = _ForceDecayed(relief_level(f_adm), RELIEF_TIME, TRAP_TIME, dt)
        res = simulate(robot, ctrl, duration, plant=bench.plant(ctrl.winch), contacts=[contact],
                       seed=seed, until=until)  # fmt: skip
        o = _outcome(bench, "crushing", seed, ctrl, res, contact, math.nan)
        _release_metrics(o, res, ctrl, f_adm)
        _rescue_metrics(bench, o, res, ctrl)
        runs[name] = res
        out["reactions"][name] = {key: getattr(o, key) for key in _PINCH_KEEP}
        out["reactions"][name]["end"] = res.duration
        # a retreat's renames while it came to rest: (t, from, to), docs/control.md#rename
        out["reactions"][name]["renamed"] = [list(r) for r in ctrl._release.renamed]
        # a hand still pressed after a release's restore: (t, restored cable, firing),
        # docs/control.md#still-pressed
        out["reactions"][name]["still_pressed"] = [list(e) for e in ctrl._restored.events]
    cfb = first.counterfactual()
    cf_ctrl = cfb.controller(traj, "stop", ("pinch", "counterfactual"), cache=False)
    # as long as the longest planned run, not the longest run: whether the pinch is
    # dangerous is the pinch's, not the reactions' (their runs end when the hand is free)
    cf = simulate(robot, cf_ctrl, planned + ISOLATION_WINDOW, plant=cfb.plant(cf_ctrl.winch),
                  contacts=[contact], seed=seed)  # fmt: skip
    out["cf_duration"] = cf.duration
    t_max = np.asarray(robot.t_max, dtype=float)
    f_cf = cf.hand_force[:, k - 1]
    out["dangerous"] = bool(f_cf.max() > f_adm)
    out["flag_before_contact"] = any(
        r["detected"] and r["t_detect"] < plan["t_contact"] for r in out["reactions"].values()
    )
    out["cf_max_hand_force"] = float(f_cf.max())
    out["cf_stop_reason"] = cf.stop_reason
    out["cf_max_excess"] = float(np.max(cf.tau - t_max))
    for name, res in runs.items():
        r = out["reactions"][name]
        t0 = r["t_detect"] if r["detected"] else plan["t_contact"]
        i0 = int(np.searchsorted(res.t, t0 - 1e-9))
        n = min(i0, cf.t.size)
        r["same_before_flag"] = float(np.max(np.abs(res.tau[:n] - cf.tau[:n]), initial=0.0))
        r["reaction_excess"] = reaction_over_t_max(res, t_max, t0, cf)
        r["over_t_max_by_reaction"] = r["reaction_excess"] > FEAS_TOL
    flags = [r["t_detect"] for r in out["reactions"].values() if r["detected"]]
    out["isolation"] = None
    if flags:
        t_flag = min(flags)
        i_flag = int(np.searchsorted(cf.t, t_flag - 1e-9))
        every = round(ISOLATION_STEP / iso.config.dt)
        count = round(ISOLATION_WINDOW / ISOLATION_STEP) + 1
        picks = isolation_picks(iso, cf, i_flag, every, count)
        out["isolation"] = {
            "t_flag": float(t_flag),
            "offsets": [j * ISOLATION_STEP for j in range(len(picks))],
            "picks": picks,
            "same_flag_time": all(abs(t - t_flag) < 1e-9 for t in flags),
        }
    return out
