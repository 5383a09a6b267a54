"""The rescue-time map (issue 22 §7): per pose and per cable k, how long it takes to free a
hand caught on cable k, by releasing in place or by retreating.

    >>> from cdpr_ws import load_robot
    >>> from cdpr_ws.rescue import RescueSettings, compute_rescue_workspace
    >>> from cdpr_ws.workspace import Grid
    >>> robot = load_robot("craft")
    >>> grid = Grid.from_box([1.5, 1.5, 1.5, 1.5, 0.5, 1.5], 0.5)
    >>> res = compute_rescue_workspace(robot, grid, settings=RescueSettings(retreat="none"))
    >>> res.rescue_time.shape   # (m, nx, ny, nz) [s], inf where no release frees the hand
    (8, 1, 1, 3)

No second model of the release: both times come from the planners' own definitions.

* **Freed.** ``criterion="half_f_adm"`` (the default): the hand force is under f_adm / 2,
  that is tau_k <= tau_adm / 2 with tau_adm = :func:`cdpr_ws.collision.tension_threshold`
  (tau_k(0), f_adm, ES), the detection threshold of cable k at the flag tension tau_k(0)
  (the retreat's ``time_to_half_f_adm``, docs/release.md "Results"). ``criterion =
  "release"``: cable k slack, tau_k <= t_min,k + ``release_tol`` (the retreat's
  ``time_to_release``).
* **In place** (:func:`cdpr_ws.release.release_trajectory`, the paper's profile): cable
  k's bound t_max,k(t) = t_max,k - s(t) (t_max,k - t_min,k) comes down and the
  minimum-norm tensions follow it, tau_k(t) = min(tau_k(0), t_max,k(t)). The hand is
  freed when the bound reaches the threshold: ``profile.time_at((t_max,k - thr) /
  (t_max,k - t_min,k))`` (0 when tau_k(0) is already at or under it). It exists when the
  pose lets cable k go that low: the release map's ``min_tension_k`` <= thr (a partial
  release in place is enough for the f_adm / 2 criterion).
* **Retreat** (:func:`cdpr_ws.retreat.plan_retreat`): the plan's time to the criterion,
  the relief at once and the motion into RSFW_k included (inside RSFW_k the planner
  releases in place with its relief ramp); inf when no plan is found.
* ``rescue_time`` is the smaller of the two, inf where neither frees the hand and at
  every pose outside the SFW; ``rescue_method`` says which (:data:`METHODS`).

Only the retreat planner is costly (milliseconds per pair, docs/benchmarks.md): the
settings' ``retreat`` says where it runs (:data:`RETREAT_MODES`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .collision import admissible_force, tension_threshold
from .errors import CdprError, InputError, UnknownNameError
from .executor import get_executor
from .lambda_space import FEAS_TOL
from .release import ReleaseProfile, make_profile
from .retreat import RetreatLimits, plan_retreat
from .robot import Robot, robot_from_toml
from .sets import LoadSet
from .tension import clamp_to_bounds, solve_tensions
from .workspace import Grid, WorkspaceResult, compute_workspace, expand_kinds

__all__ = [
    "CRITERIA",
    "METHODS",
    "RETREAT_MODES",
    "RescueSettings",
    "RescueTimes",
    "compute_rescue_workspace",
    "in_place_times",
    "rescue_times",
]

CRITERIA = ("half_f_adm", "release")
"""When a hand counts as freed: ``half_f_adm`` (hand force under f_adm / 2, tau_k <=
tau_adm / 2) or ``release`` (cable k slack, tau_k <= t_min,k + release_tol)."""

RETREAT_MODES = ("fastest", "needed", "none")
"""Where the retreat planner runs: ``fastest`` (every pair whose in-place time is not 0,
so the map holds the faster of the two everywhere), ``needed`` (only where the in-place
release does not free the hand: cheaper, and the in-place time elsewhere, an upper bound
of the fastest) or ``none`` (in place only; inf where it does not free the hand)."""

METHODS = ("none", "in_place", "retreat")
"""Codes of ``rescue_method``: 0 no release frees the hand (or the pose is outside the
SFW), 1 the in-place release profile, 2 the retreat planner."""

RETREAT_BATCH = 32
"""(pose, cable) pairs per retreat task: the progress granularity (about 0.2-1 s)."""

MAP_DT = 0.01
"""Default sample period of the map's retreat plans [s]: 10 ms, as the retreat study
(docs/release-evidence.md); the times are then multiples of it."""


def _default_limits() -> RetreatLimits:
    return RetreatLimits(dt=MAP_DT)


def _default_profile() -> ReleaseProfile:
    return make_profile("trapezoid", 0.2, 0.2, 0.2)


@dataclass(frozen=True)
class RescueSettings:
    """How the rescue times are computed.

    Attributes:
        criterion: when a hand is freed, one of :data:`CRITERIA` (default ``half_f_adm``).
        retreat: where the retreat planner runs, one of :data:`RETREAT_MODES` (default
            ``fastest``).
        profile: the in-place release profile (default trapezoid, rise = hold = fall =
            0.2 s, as ``cdpr-ws release``); the retreat uses its rise only.
        limits: the retreat limits (default :class:`~cdpr_ws.retreat.RetreatLimits` with
            dt = :data:`MAP_DT`).
        f_adm: admissible contact force [N]; None: the robot cable's
            :func:`~cdpr_ws.collision.admissible_force`.
        es: stiffness product of the threshold [N]; None: the robot's ``es_calibrated``.
    """

    criterion: str = "half_f_adm"
    retreat: str = "fastest"
    profile: ReleaseProfile = field(default_factory=_default_profile)
    limits: RetreatLimits = field(default_factory=_default_limits)
    f_adm: float | None = None
    es: float | None = None

    def __post_init__(self) -> None:
        if self.criterion not in CRITERIA:
            raise UnknownNameError("rescue criterion", str(self.criterion), CRITERIA)
        if self.retreat not in RETREAT_MODES:
            raise UnknownNameError("rescue retreat mode", str(self.retreat), RETREAT_MODES)
        if not isinstance(self.profile, ReleaseProfile):
            raise InputError(f"profile: expected a ReleaseProfile, got {self.profile!r}")
        if not isinstance(self.limits, RetreatLimits):
            raise InputError(f"limits: expected a RetreatLimits, got {self.limits!r}")
        for name in ("f_adm", "es"):
            v = getattr(self, name)
            if v is None:
                continue
            ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
            if not ok or v <= 0:
                raise InputError(f"{name}: must be a finite number > 0 [N], got {v!r}")
            object.__setattr__(self, name, float(v))

    def resolved(self, robot: Robot) -> tuple[float, float]:
        """(f_adm [N], ES [N]) for ``robot``: the given values or the robot's defaults."""
        f_adm = (
            admissible_force(cable_diameter=robot.cable.diameter)
            if self.f_adm is None
            else self.f_adm
        )
        es = float(robot.cable.es_calibrated if self.es is None else self.es)
        return float(f_adm), es

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (what a saved workspace keeps)."""
        return {
            "criterion": self.criterion,
            "retreat": self.retreat,
            "profile": self.profile.to_dict(),
            "limits": self.limits.to_dict(),
            "f_adm": self.f_adm,
            "es": self.es,
        }


@dataclass(frozen=True, eq=False)
class RescueTimes:
    """Rescue times of n poses and m cables.

    Attributes:
        in_place: (n, m) time to free the hand by the in-place release profile [s], inf
            where it does not free it.
        retreat: (n, m) the retreat planner's time [s]; inf where no plan frees the hand,
            NaN where the planner was not run (:data:`RETREAT_MODES`).
        time: (n, m) the smaller of the two [s] (NaN retreat ignored), inf where neither.
        method: (n, m) uint8 code of :data:`METHODS`.
        tau_0: (n, m) flag tensions of the in-place release [N] (NaN outside the SFW).
        threshold: (n, m) the in-place criterion's tension [N].
        plans: retreat plans run; plan_time: their total wall time [s].
    """

    in_place: np.ndarray
    retreat: np.ndarray
    time: np.ndarray
    method: np.ndarray
    tau_0: np.ndarray
    threshold: np.ndarray
    plans: int = 0
    plan_time: float = 0.0

    @property
    def worst(self) -> np.ndarray:
        """(n,) the largest time over the cables [s] (inf if any cable cannot be freed)."""
        return self.time.max(axis=1)


def in_place_times(
    robot: Robot,
    poses: np.ndarray,
    min_tension: np.ndarray,
    settings: RescueSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time (n, m) [s], tau_0 (n, m) [N], threshold (n, m) [N]) of the in-place release
    profile at ``poses`` (n, 6) [m, rad], from the release map ``min_tension`` (n, m) [N]
    (NaN where cable k cannot be brought down; a pose outside the SFW has NaN
    everywhere). Batched: one ``solve_tensions`` call. inf where it does not free the hand
    (see the module docstring)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    n, m = poses.shape[0], robot.m
    lo, hi = np.asarray(robot.t_min, float), np.asarray(robot.t_max, float)
    f_adm, es = settings.resolved(robot)
    tau0 = np.full((n, m), np.nan)
    if n:
        sol = solve_tensions(robot, poses, None, lo, hi, method="polygon")
        tau0[sol.found] = clamp_to_bounds(sol.tau, lo, hi)[sol.found]  # as the release
    with np.errstate(invalid="ignore"):
        if settings.criterion == "half_f_adm":
            thr = 0.5 * tension_threshold(np.nan_to_num(tau0, nan=0.0), f_adm, es)
            thr = np.where(np.isnan(tau0), np.nan, thr)
        else:
            thr = np.broadcast_to(lo + settings.limits.release_tol, (n, m)).copy()
        reach = np.isfinite(tau0) & (min_tension <= thr + FEAS_TOL)
        span = hi - lo
        frac = np.clip((hi - thr) / span, 0.0, 1.0)
    out = np.full((n, m), np.inf)
    prof = settings.profile
    if prof.shape == "linear":  # time_at is s * rise: the same products, in one go
        out[reach] = np.where(tau0[reach] <= thr[reach], 0.0, frac[reach] * prof.rise)
        return out, tau0, thr
    for i, k in zip(*np.nonzero(reach), strict=True):
        out[i, k] = 0.0 if tau0[i, k] <= thr[i, k] else prof.time_at(float(frac[i, k]))
    return out, tau0, thr


def _retreat_time(robot: Robot, pose: np.ndarray, cable: int, settings: RescueSettings) -> float:
    """The retreat planner's time to the criterion [s] (inf when no plan)."""
    f_adm, es = settings.resolved(robot)
    try:
        plan = plan_retreat(
            robot, pose, cable, settings.limits, profile=settings.profile, f_adm=f_adm, es=es
        )
    except CdprError:  # a pose the planner refuses (outside its SFW at rest): no plan
        return math.inf
    if not plan.found:
        return math.inf
    t = plan.time_to_half_f_adm if settings.criterion == "half_f_adm" else plan.time_to_release
    return math.inf if t is None else float(t)


_WORKER_ROBOTS: dict[str, Robot] = {}


def retreat_task(item: tuple[str, RescueSettings, np.ndarray, np.ndarray]) -> np.ndarray:
    """One batch of retreat plans (a module-level function, so a worker process can run
    it): ``(robot_toml, settings, poses (b, 6), cables (b,) 1..m)`` -> times (b,) [s]."""
    toml, settings, poses, cables = item
    robot = _WORKER_ROBOTS.get(toml)
    if robot is None:
        robot = robot_from_toml(toml, source="<rescue worker>")
        _WORKER_ROBOTS.clear()
        _WORKER_ROBOTS[toml] = robot
    return np.array(
        [_retreat_time(robot, p, int(c), settings) for p, c in zip(poses, cables, strict=True)]
    )


def rescue_times(
    robot: Robot,
    poses: np.ndarray,
    min_tension: np.ndarray,
    settings: RescueSettings | None = None,
    *,
    workers: int | None = None,
    progress: Callable[[int, int], object] | None = None,
) -> RescueTimes:
    """Rescue times at ``poses`` (n, 6) [m, rad] of the SFW, with their release map
    ``min_tension`` (n, m) [N] (module docstring).

    Args:
        robot: an 8-cable robot (the release and retreat planners need redundancy 2).
        poses: (n, 6) poses; a pose outside the SFW gets inf (give NaN min_tension).
        min_tension: (n, m) the release map at the poses [N].
        settings: :class:`RescueSettings` (default: its defaults).
        workers: processes for the retreat plans (default 1: this process).
        progress: called with (pairs planned, pairs to plan) after each batch.
    """
    settings = RescueSettings() if settings is None else settings
    if getattr(robot, "redundancy", None) != 2:
        raise InputError(
            f"rescue_time needs the release and retreat planners, which need m = 8 cables; "
            f"robot {robot.name!r} has m = {robot.m}"
        )
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    n, m = poses.shape[0], robot.m
    min_tension = np.asarray(min_tension, dtype=float).reshape(n, m)
    inplace, tau0, thr = in_place_times(robot, poses, min_tension, settings)
    retreat = np.full((n, m), np.nan)
    sfw = np.isfinite(tau0).all(axis=1)
    if settings.retreat == "fastest":
        todo = sfw[:, None] & (inplace > 0.0)
    elif settings.retreat == "needed":
        todo = sfw[:, None] & np.isinf(inplace)
    else:
        todo = np.zeros((n, m), dtype=bool)
    pi, ki = np.nonzero(todo)
    total = int(pi.size)
    t0 = time.perf_counter()
    if progress is not None:
        progress(0, total)
    if total:
        toml = robot.to_toml()
        items = [
            (toml, settings, poses[pi[s : s + RETREAT_BATCH]], ki[s : s + RETREAT_BATCH] + 1)
            for s in range(0, total, RETREAT_BATCH)
        ]
        done = 0
        with get_executor(workers=1 if workers is None else int(workers)) as ex:
            for pos, out in ex.map_unordered(retreat_task, items):
                if isinstance(out, BaseException):
                    raise out
                s = pos * RETREAT_BATCH
                retreat[pi[s : s + out.size], ki[s : s + out.size]] = out
                done += out.size
                if progress is not None:
                    progress(done, total)
    best = np.where(np.isnan(retreat), np.inf, retreat)
    use_retreat = best < inplace
    t = np.where(use_retreat, best, inplace)
    method = np.where(np.isinf(t), 0, np.where(use_retreat, 2, 1)).astype(np.uint8)
    t[~sfw] = np.inf
    method[~sfw] = 0
    return RescueTimes(
        in_place=inplace,
        retreat=retreat,
        time=t,
        method=method,
        tau_0=tau0,
        threshold=thr,
        plans=total,
        plan_time=time.perf_counter() - t0,
    )


def compute_rescue_workspace(
    robot: Robot,
    grid: Grid,
    kinds: Any = ("sfw", "rescue_time"),
    *,
    settings: RescueSettings | None = None,
    workers: int | None = None,
    progress: Callable[[float], object] | None = None,
    progress_bar: bool = False,
    **workspace_args: Any,
) -> WorkspaceResult:
    """:func:`~cdpr_ws.workspace.compute_workspace` of ``kinds`` with the ``rescue_time``
    kind added: the classification (with every rsfw_k and the release map, which the
    in-place times need), then :func:`rescue_times` at the SFW's points.

    The result holds ``rescue_time`` (m, nx, ny, nz) [s] (inf outside the SFW and where
    no release frees the hand), ``rescue_method`` (m, nx, ny, nz) (:data:`METHODS`),
    ``rescue`` (the settings and the cost) and the kind ``rescue_time``: the SFW points
    where every cable can be freed (finite worst time). Only at one orientation under
    gravity (``loads`` and ``orientations`` are refused).

    Args:
        robot, grid: as compute_workspace (8 cables).
        kinds: the kinds to keep; ``rescue_time`` is added when missing.
        settings: :class:`RescueSettings`.
        workers: threads of the classification and processes of the retreat plans
            (default: up to 2 threads, 1 process).
        progress: called with the fraction done (0..1): the classification is the first
            1 %, the retreat plans the rest.
        progress_bar: a tqdm bar on stderr over the retreat plans (on a terminal only).
        workspace_args: passed to compute_workspace (``method``, ``tol``, ``codegen``).
    """
    settings = RescueSettings() if settings is None else settings
    for key in ("loads", "orientations"):
        if workspace_args.get(key) is not None:
            raise InputError(
                f"rescue_time is computed at one orientation under gravity alone; "
                f"{key} are not supported with it"
            )
    if "release_map" in workspace_args or "margins" in workspace_args:
        raise InputError("rescue_time keeps the margins and the release map it needs")
    m = robot.m
    if getattr(robot, "redundancy", None) != 2:
        raise InputError(
            f"rescue_time needs the release and retreat planners, which need m = 8 cables; "
            f"robot {robot.name!r} has m = {m}"
        )
    wanted = expand_kinds(kinds, m)
    base = tuple(k for k in wanted if k != "rescue_time")
    need = expand_kinds(["sfw", "rsfw", *base], m)
    t0 = time.perf_counter()
    res = compute_workspace(
        robot,
        grid,
        need,
        workers=None if workers is None else max(1, min(2, int(workers))),
        loads=LoadSet(),  # gravity alone, as the release and retreat planners
        **workspace_args,
    )
    if progress is not None:
        progress(0.01)
    sfw = res.mask("sfw").reshape(-1)
    idx = np.flatnonzero(sfw)
    low = res.min_tension.reshape(m, -1)[:, idx].T.astype(float)
    poses = grid.poses()[idx]
    bar = _bar(robot) if progress_bar else None

    def report(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.n = done
            bar.refresh()
        if progress is not None:
            progress(0.01 + 0.99 * (done / total if total else 1.0))

    try:
        times = rescue_times(robot, poses, low, settings, workers=workers, progress=report)
    finally:
        if bar is not None:
            bar.close()
    shape = grid.shape
    full_t = np.full((m, grid.n_points), np.inf, dtype=np.float32)
    full_m = np.zeros((m, grid.n_points), dtype=np.uint8)
    full_t[:, idx] = times.time.T
    full_m[:, idx] = times.method.T
    rescue_t = full_t.reshape(m, *shape)
    free_all = np.isfinite(rescue_t).all(axis=0) & res.mask("sfw")
    keep = expand_kinds([*base, "rescue_time"], m)
    masks = {k: res.masks[k] for k in keep if k != "rescue_time"}
    masks["rescue_time"] = free_all
    margins = {k: v for k, v in res.margins.items() if k in masks}
    info = {
        **settings.to_dict(),
        "f_adm_used": settings.resolved(robot)[0],
        "es_used": settings.resolved(robot)[1],
        "retreat_plans": times.plans,
        "retreat_time": times.plan_time,
        "classify_time": res.compute_time,
    }
    release_kept = all(f"rsfw_{k}" in keep for k in range(1, m + 1))
    return dataclasses.replace(
        res,
        kinds=keep,
        masks=masks,
        margins=margins,
        releasable=res.releasable if release_kept else None,
        min_tension=res.min_tension if release_kept else None,
        rescue_time=rescue_t,
        rescue_method=full_m.reshape(m, *shape),
        rescue=info,
        compute_time=time.perf_counter() - t0,
    )


def _bar(robot: Robot) -> Any:
    import sys

    from tqdm import tqdm

    return tqdm(
        total=0,
        unit="plan",
        desc=f"rescue_time {robot.name}",
        disable=not sys.stderr.isatty(),
        leave=False,
        file=sys.stderr,
    )
