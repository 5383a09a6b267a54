"""Frame design: a family of robots described in a ``design.toml``, evaluated design by
design on one parametric model, in sweeps that write one row per design.

    >>> from cdpr_ws.design import load_spec, evaluate_design
    >>> spec = load_spec("docs/examples/design_craft.toml")     # doctest: +SKIP
    >>> row = evaluate_design(spec, spec.midpoint())              # doctest: +SKIP

The spec (docs/design.md) names a base robot, the parameters with their bounds (a
coordinate of some exit or anchor points, set, offset or scaled; the mass; t_min, t_max),
the constraints (linear in the parameters, a minimum distance between points, points
kept within a box: their post), the evaluation grid and the metrics. A design is a
dict ``{parameter name: value}``; :meth:`DesignSpec.robot` turns it into a standalone
:class:`~cdpr_ws.robot.Robot`, and :func:`evaluate_design` classifies the grid with
:func:`~cdpr_ws.workspace.compute_workspace` after binding the robot to the family's
:class:`~cdpr_ws.model.ParametricModel` (compiled once per process, never per design).

:func:`run_sweep` evaluates a list of designs through an executor
(:mod:`cdpr_ws.executor`: local processes, or Dask distributed) and keeps
``results.csv`` and ``summary.json`` in its folder, rewritten atomically as rows arrive,
so an interrupted sweep resumes where it stopped.
"""

from __future__ import annotations

import csv
import ctypes
import hashlib
import io as _io
import itertools
import json
import math
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import io as cdpr_io
from .errors import CdprError, DataFileError, InputError, UnknownNameError
from .executor import Executor, LocalExecutor
from .extras import require
from .model import use_parametric_model
from .refine import DEFAULT_BAND, MAX_LEVELS, refine_workspace
from .release import ISO_TRANSIENT_LIMIT
from .rescue import RETREAT_MODES, RescueSettings, rescue_times
from .robot import Robot, load_robot, loads_from_table
from .sets import LoadSet, OrientationSet
from .workspace import (
    GEOMETRY_KINDS,
    RESCUE_KIND,
    Grid,
    boundary_points,
    code_volumes_with_bounds,
    compute_workspace,
    expand_kinds,
    load_workspace,
    volumes_with_bounds,
)

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = [
    "SAMPLERS",
    "Constraint",
    "DesignFileError",
    "DesignSpec",
    "DesignView",
    "Parameter",
    "RescueMetric",
    "design_workspaces",
    "evaluate_batch",
    "evaluate_design",
    "evaluate_robot",
    "evaluate_task",
    "load_spec",
    "metric_unit",
    "objective_names",
    "objective_value",
    "run_sweep",
    "sample_designs",
    "spec_from_dict",
]

TARGETS = ("a", "b", "com", "mass", "t_min", "t_max")
"""What a parameter changes: exit points ``a`` [m], anchor points ``b`` [m], the centre of
mass ``com`` [m], the platform ``mass`` [kg], the tension bounds ``t_min``/``t_max`` [N]."""

MODES = ("set", "offset", "scale")
"""How a parameter's value v acts on the base value x: ``set`` x = s v, ``offset``
x = x + s v, ``scale`` x = x (1 + s (v - 1)) (s: the cable's sign, default 1)."""

SAMPLERS = ("sobol", "lhs", "grid", "saltelli")
"""Design samplers of :func:`sample_designs`."""

EXTENSIBLE = ("sobol", "saltelli")
"""Samplers whose list for a larger n starts with the list for a smaller one (a sweep of
them grows by re-running with a larger ``-n``)."""

CONSTRAINT_KINDS = ("linear", "min_distance", "within", "task_box")

CAPACITY_QUANTILES = ("min", "q1", "median", "q3")
"""The capacity margin's quantiles over a design's SFW kept as columns ``capacity_<q>``
[N] (least, first quartile, median, third quartile)."""

FEASIBILITY_SAMPLES = 4096
"""Quasi-random designs drawn at load time to check that the constraints leave some."""

MAX_DRAWS = 1 << 20
"""Most candidate designs drawn by :func:`sample_designs` to find N within constraints."""

FLUSH_PERIOD = 1.0
"""results.csv and summary.json are rewritten at most this often while a sweep runs [s]
(and always when it ends, is interrupted or fails); more rarely for a large table, see
:data:`FLUSH_SHARE`."""

FLUSH_SHARE = 0.02
"""Largest share of a sweep's wall time spent rewriting its table: after a rewrite that
took t seconds, the next comes no sooner than max(FLUSH_PERIOD, t / FLUSH_SHARE). A
rewrite costs about 0.2 ms per row (summary.json holds every row), so a table of 10,000
rows, rewritten every second, would take a whole core from the designs (the serial
part of a large sweep); it is rewritten about every 2 minutes instead."""

ERR_SUFFIX = "_err"
"""Suffix of a metric's discretisation error column: ``sfw_err`` beside ``sfw`` (a
half-width, in the metric's unit: docs/design.md, "Error bars")."""

RESULTS_NAME = "results.csv"
ROBOTS_DIR = "robots"
"""Subfolder of a sweep with one standalone robot file per evaluated design, <id>.toml."""
SUMMARY_NAME = "summary.json"
FORMAT = "cdpr_ws.design_sweep"
FORMAT_VERSION = 1


class DesignFileError(CdprError):
    """A design spec is malformed; the message names the file, the field and the value."""

    def __init__(self, message: str, *, source: str | None, field: str | None = None, value=None):
        self.source, self.field, self.value = source, field, value
        where = [str(source)] if source else []
        if field:
            where.append(f"field '{field}'")
        text = ": ".join([*where, message])
        if value is not None:
            text += f" (got {value!r})"
        super().__init__(text)


# ---------------------------------------------------------------------- the spec
@dataclass(frozen=True)
class Parameter:
    """One design parameter.

    Attributes:
        name: its name (a CSV column).
        target: one of :data:`TARGETS`.
        lower, upper: bounds of the value (lower < upper) [m, kg, N, or - for scale].
        mode: one of :data:`MODES`.
        cables: 1-based cables it acts on (``a``, ``b``, ``t_min``, ``t_max``).
        axes: 0-based coordinates it acts on (``a``, ``b``, ``com``).
        signs: one sign per cable (a symmetric group: +1 and -1 mirror each other).
        levels: values per axis of a grid sweep.
    """

    name: str
    target: str
    lower: float
    upper: float
    mode: str = "set"
    cables: tuple[int, ...] = ()
    axes: tuple[int, ...] = ()
    signs: tuple[float, ...] = ()
    levels: int = 3

    def apply(self, value: float, arrays: dict[str, Any]) -> None:
        """Change ``arrays`` (a, b, com, mass, t_min, t_max of a robot) by ``value``."""
        if self.target == "mass":
            arrays["mass"] = _act(self.mode, arrays["mass"], value, 1.0)
            return
        arr = arrays[self.target]
        if self.target == "com":
            for ax in self.axes:
                arr[ax] = _act(self.mode, arr[ax], value, 1.0)
            return
        for cable, sign in zip(self.cables, self.signs, strict=True):
            i = cable - 1
            if self.target in ("t_min", "t_max"):
                arr[i] = _act(self.mode, arr[i], value, sign)
            else:
                for ax in self.axes:
                    arr[i, ax] = _act(self.mode, arr[i, ax], value, sign)


def _act(mode: str, base: float, value: float, sign: float) -> float:
    if mode == "set":
        return sign * value
    if mode == "offset":
        return base + sign * value
    return base * (1.0 + sign * (value - 1.0))


@dataclass(frozen=True)
class Constraint:
    """One constraint on a design.

    Attributes:
        kind: ``linear``: ``min <= sum terms[p] value[p] <= max``; ``min_distance``: every
            two of the ``points`` (``a`` or ``b``) of ``cables`` at least ``distance``
            apart [m]; ``within``: those points inside ``box`` (x0 x1 y0 y1 z0 z1) [m].
        where: the spec field (``constraints[2]``), for messages.
    """

    kind: str
    where: str
    terms: tuple[tuple[str, float], ...] = ()
    min: float = -math.inf
    max: float = math.inf
    points: str = "a"
    cables: tuple[int, ...] = ()
    distance: float = 0.0
    box: tuple[float, ...] = ()

    def holds(self, values: dict[str, float], arrays: dict[str, Any]) -> bool:
        """Whether the design (its values and its robot's arrays) satisfies it."""
        if self.kind == "linear":
            s = sum(c * values[p] for p, c in self.terms)
            return self.min - 1e-12 <= s <= self.max + 1e-12
        pts = arrays[self.points][[c - 1 for c in self.cables]]
        if self.kind == "within":
            lo, hi = np.array(self.box[0::2]), np.array(self.box[1::2])
            return bool(np.all((pts >= lo - 1e-12) & (pts <= hi + 1e-12)))
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
        d[np.diag_indices(len(pts))] = np.inf
        return bool(d.min(initial=np.inf) >= self.distance - 1e-12)


@dataclass(frozen=True)
class Adaptive:
    """How a design's grid is refined (``[grid] adaptive = LEVELS``, ``adaptive_finest``,
    ``adaptive_band``): :func:`cdpr_ws.refine.refine_workspace` with these ``levels``,
    ``finest`` and ``band``, on the spec's grid as the fine grid."""

    levels: int
    finest: int = 1
    band: float = 0.1


RESCUE_METRIC = "rescue_volume"
"""The rescue-time metric's column and objective (issue 22 §7): the volume [m^3] of the
SFW's grid points where a hand caught on any cable is freed within ``rescue_within``."""

RESCUE_RETREAT_DEFAULT = "none"
"""A design's rescue times are the in-place release's unless the spec opts into the
retreat planner (``[metrics] rescue_retreat``): tens of milliseconds to 0.1 s per plan,
about 22,000 plans for a 0.1 m CRAFT design, against about 0.05 s for all its in-place
times (docs/design.md, "Rescue volume")."""


@dataclass(frozen=True)
class RescueMetric:
    """The rescue-time metric of a spec (``rescue_time`` in ``[metrics] kinds``):
    ``rescue_volume``, the volume [m^3] of the SFW's grid points where the worst cable's
    rescue time (:func:`cdpr_ws.rescue.rescue_times`, criterion ``half_f_adm``, the
    default in-place profile) is at most ``within`` [s] (``[metrics] rescue_within``,
    default :data:`~cdpr_ws.release.ISO_TRANSIENT_LIMIT`, 0.5 s). ``retreat``
    (``[metrics] rescue_retreat``, one of :data:`~cdpr_ws.rescue.RETREAT_MODES`,
    default ``none``): where the retreat planner runs; with ``none`` a pose whose hand
    cannot be freed in place on some cable does not count."""

    within: float = ISO_TRANSIENT_LIMIT
    retreat: str = RESCUE_RETREAT_DEFAULT

    def settings(self) -> RescueSettings:
        """The :class:`~cdpr_ws.rescue.RescueSettings` of the map (its defaults but the
        retreat)."""
        return RescueSettings(retreat=self.retreat)


@dataclass(frozen=True, eq=False)
class DesignSpec:
    """A design space (the content of a ``design.toml``; see docs/design.md).

    Attributes:
        name: the family's name (prefix of the design robots' names).
        base: the base robot.
        parameters: the parameters, in the order they are applied.
        constraints: the constraints.
        grid: the evaluation grid (one box for every design, so volumes compare).
        loads: the load set every design must hold (``[grid.loads]``, the robot file's
            ``[loads]`` format); it becomes each design robot's ``[loads]``, so the
            standalone files carry it. None: the base robot's own.
        orientations: an orientation set (``[grid] orientation_box`` and
            ``orientation_samples``): a point counts when feasible at every sampled
            orientation. None: the grid's one orientation.
        adaptive: evaluate each design by adaptive refinement of the grid
            (``[grid] adaptive``, :class:`Adaptive`); None: every grid point.
        kinds: workspace kinds evaluated (``expand_kinds`` names).
        releasable_at_least: the r of the ``releasable_ge_<r>`` volumes.
        source: the spec file, for messages.
        text: the spec's content (its digest identifies a sweep folder).
        task_box: a box (x0 x1 y0 y1 z0 z1) [m] that must lie in the SFW (``[constraints]
            task_box``): each design's ``task_box_outside`` counts the points of a grid
            of the box at the spec's step that are not in its SFW; None: no task box.
            The optimiser takes it as a constraint; sweeps record the column.
        base_given: the spec names its base robot (False: the default, CRAFT).
        rescue: the rescue-time metric (``rescue_time`` in ``[metrics] kinds``,
            :class:`RescueMetric`): each design's ``rescue_volume``; None: not computed.
    """

    name: str
    base: Robot
    parameters: tuple[Parameter, ...]
    constraints: tuple[Constraint, ...]
    grid: Grid
    kinds: tuple[str, ...]
    releasable_at_least: tuple[int, ...]
    source: str | None = None
    loads: LoadSet | None = None
    orientations: OrientationSet | None = None
    adaptive: Adaptive | None = None
    text: str = field(default="", repr=False)
    task_box: tuple[float, ...] | None = None
    base_given: bool = True
    rescue: RescueMetric | None = None

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, in order."""
        return tuple(p.name for p in self.parameters)

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of the parameters, in order (each in its parameter's unit)."""
        return np.array([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of the parameters, in order (each in its parameter's unit)."""
        return np.array([p.upper for p in self.parameters])

    def digest(self) -> str:
        """Digest of the spec text and the base robot (a sweep folder belongs to one)."""
        h = hashlib.sha256(self.text.encode())
        h.update(self.base.to_toml().encode())
        return h.hexdigest()[:16]

    def midpoint(self) -> dict[str, float]:
        """The design at the middle of every parameter's bounds."""
        return {p.name: 0.5 * (p.lower + p.upper) for p in self.parameters}

    def check_values(self, values: dict[str, float]) -> dict[str, float]:
        """``values`` as floats, every parameter given and within bounds (else InputError)."""
        unknown = sorted(set(values) - set(self.names))
        if unknown:
            raise InputError(
                f"unknown design parameter {unknown[0]!r}; the spec has {', '.join(self.names)}"
            )
        out = {}
        for p in self.parameters:
            if p.name not in values:
                raise InputError(f"design parameter {p.name!r} is missing")
            v = float(values[p.name])
            if not p.lower <= v <= p.upper:
                raise InputError(
                    f"design parameter {p.name} = {v:g} is outside [{p.lower:g}, {p.upper:g}]"
                )
            out[p.name] = v
        return out

    def arrays(self, values: dict[str, float]) -> dict[str, Any]:
        """The robot arrays (a, b, com, mass, t_min, t_max) of a design."""
        base = self.base
        arrays: dict[str, Any] = {
            "a": np.array(base.a, dtype=float),
            "b": np.array(base.b, dtype=float),
            "com": np.array(base.com, dtype=float),
            "mass": float(base.mass),
            "t_min": np.array(base.t_min, dtype=float),
            "t_max": np.array(base.t_max, dtype=float),
        }
        for p in self.parameters:
            p.apply(float(values[p.name]), arrays)
        return arrays

    def satisfies(self, values: dict[str, float]) -> bool:
        """Whether the design satisfies every constraint."""
        arrays = self.arrays(values)
        return all(c.holds(values, arrays) for c in self.constraints)

    def robot(self, values: dict[str, float]) -> Robot:
        """The standalone robot of a design, named ``<spec name>-<design id>``, with the
        spec's grid box as its ``[workspace] box``.

        Raises:
            RobotFileError: the design is not a valid robot (t_min >= t_max, two cables
                made one, a negative mass); a sweep records it as the design's error.
        """
        arrays = self.arrays(values)
        return replace(
            self.base,
            name=f"{self.name}-{design_id(values)}",
            a=arrays["a"],
            b=arrays["b"],
            com=arrays["com"],
            mass=arrays["mass"],
            t_min=arrays["t_min"],
            t_max=arrays["t_max"],
            workspace_box=self.box(),
            loads=self.base.loads if self.loads is None else self.loads,
            source=f"design {design_id(values)} of {self.source or self.name}",
        )

    def box(self) -> tuple[float, ...]:
        """The evaluation grid's box (x0 x1 y0 y1 z0 z1) [m]: every design robot carries it
        as its ``[workspace] box``, so ``cdpr-ws workspace`` on its file uses the same grid."""
        g = self.grid
        return tuple(float(v) for pair in zip(g.box_min, g.box_max, strict=True) for v in pair)

    def columns(self) -> list[str]:
        """The results table's columns."""
        m = self.base.m
        cols = ["index", "id", *self.names, "status", "error", "eval_cpu", "eval_time"]
        metrics = list(self.kinds)
        if "capacity" in self.kinds:
            metrics += [f"capacity_{q}" for q in CAPACITY_QUANTILES]
        if self.release_map:
            metrics += ["min_rsfw", *(f"releasable_ge_{r}" for r in self.releasable_at_least)]
        if self.rescue is not None:
            metrics += [RESCUE_METRIC]
        cols += [c for metric in metrics for c in (metric, f"{metric}{ERR_SUFFIX}")]
        if self.task_box is not None:
            cols += ["task_box_outside"]
        if self.release_map:
            cols += [f"hist_{k}" for k in range(m + 1)]
        return cols

    @property
    def release_map(self) -> bool:
        """Every rsfw_k is evaluated, so the release map and its metrics are recorded."""
        return all(f"rsfw_{k}" in self.kinds for k in range(1, self.base.m + 1))


def design_id(values: dict[str, float]) -> str:
    """A short digest of a design's values (its row's key: resuming skips it)."""
    text = json.dumps({k: repr(float(v)) for k, v in sorted(values.items())})
    return "d" + hashlib.sha256(text.encode()).hexdigest()[:11]


# ---------------------------------------------------------------------- loading
def _need(table: dict, key: str, where: str, source: str | None) -> Any:
    if key not in table:
        raise DesignFileError("missing required key", source=source, field=f"{where}{key}")
    return table[key]


def _num(value: Any, source: str | None, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DesignFileError("expected a finite number", source=source, field=where, value=value)
    return float(value)


def _keys(table: Any, allowed: set[str], where: str, source: str | None) -> dict:
    if not isinstance(table, dict):
        raise DesignFileError("must be a table", source=source, field=where or "<top>")
    unknown = sorted(set(table) - allowed)
    if unknown:
        prefix = f"{where}." if where else ""
        raise DesignFileError(
            f"unknown key; allowed keys are {', '.join(sorted(allowed))}",
            source=source,
            field=f"{prefix}{unknown[0]}",
        )
    return table


def _cables(value: Any, m: int, source: str | None, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value:
        raise DesignFileError(
            "expected a non-empty list of cables", source=source, field=where, value=value
        )
    out = []
    for c in value:
        if isinstance(c, bool) or not isinstance(c, int) or not 1 <= c <= m:
            raise DesignFileError(
                f"cables are numbered 1..{m}", source=source, field=where, value=c
            )
        out.append(int(c))
    if len(set(out)) != len(out):
        raise DesignFileError("a cable is listed twice", source=source, field=where, value=value)
    return tuple(out)


def _parameter(tab: Any, i: int, m: int, source: str | None) -> Parameter:
    where = f"parameters[{i}]"
    allowed = {"name", "target", "lower", "upper", "mode", "cables", "axis", "signs", "levels"}
    tab = _keys(tab, allowed, where, source)
    name = _need(tab, "name", f"{where}.", source)
    if not isinstance(name, str) or not name.isidentifier():
        raise DesignFileError(
            "must be a name (letters, digits, _)", source=source, field=f"{where}.name", value=name
        )
    target = _need(tab, "target", f"{where}.", source)
    if target not in TARGETS:
        raise DesignFileError(
            f"unknown target; available: {', '.join(TARGETS)}",
            source=source,
            field=f"{where}.target",
            value=target,
        )
    lower = _num(_need(tab, "lower", f"{where}.", source), source, f"{where}.lower")
    upper = _num(_need(tab, "upper", f"{where}.", source), source, f"{where}.upper")
    if not lower < upper:
        raise DesignFileError(
            f"bounds inverted or empty: lower {lower:g} is not below upper {upper:g}",
            source=source,
            field=f"{where}.upper",
            value=upper,
        )
    mode = tab.get("mode", "set")
    if mode not in MODES:
        raise DesignFileError(
            f"unknown mode; available: {', '.join(MODES)}",
            source=source,
            field=f"{where}.mode",
            value=mode,
        )
    cables: tuple[int, ...] = ()
    axes: tuple[int, ...] = ()
    if target in ("a", "b", "t_min", "t_max"):
        if target in ("a", "b"):
            cables = _cables(
                _need(tab, "cables", f"{where}.", source), m, source, f"{where}.cables"
            )
        else:
            cables = _cables(tab.get("cables", list(range(1, m + 1))), m, source, f"{where}.cables")
    elif "cables" in tab:
        raise DesignFileError(
            f"a {target} parameter takes no cables", source=source, field=f"{where}.cables"
        )
    if target in ("a", "b", "com"):
        axis = _need(tab, "axis", f"{where}.", source)
        if (
            not isinstance(axis, str)
            or not axis
            or set(axis) - set("xyz")
            or len(set(axis)) < len(axis)
        ):
            raise DesignFileError(
                'expected axes among x, y, z (e.g. "z" or "xy")',
                source=source,
                field=f"{where}.axis",
                value=axis,
            )
        axes = tuple("xyz".index(ch) for ch in axis)
    elif "axis" in tab:
        raise DesignFileError(
            f"a {target} parameter takes no axis", source=source, field=f"{where}.axis"
        )
    signs_raw = tab.get("signs", [1.0] * len(cables))
    if not isinstance(signs_raw, list) or len(signs_raw) != len(cables):
        raise DesignFileError(
            f"expected one sign per cable ({len(cables)})",
            source=source,
            field=f"{where}.signs",
            value=signs_raw,
        )
    signs = tuple(_num(s, source, f"{where}.signs") for s in signs_raw)
    levels = tab.get("levels", 3)
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 1:
        raise DesignFileError(
            "expected an integer >= 1", source=source, field=f"{where}.levels", value=levels
        )
    return Parameter(name, target, lower, upper, mode, cables, axes, signs, levels)


def _constraint(tab: Any, i: int, names: tuple[str, ...], m: int, source: str | None):
    where = f"constraints[{i}]"
    tab = _keys(
        tab, {"kind", "terms", "min", "max", "points", "cables", "distance", "box"}, where, source
    )
    kind = _need(tab, "kind", f"{where}.", source)
    if kind not in CONSTRAINT_KINDS:
        raise DesignFileError(
            f"unknown constraint kind; available: {', '.join(CONSTRAINT_KINDS)}",
            source=source,
            field=f"{where}.kind",
            value=kind,
        )
    if kind == "linear":
        terms = _need(tab, "terms", f"{where}.", source)
        if not isinstance(terms, dict) or not terms:
            raise DesignFileError(
                "expected a table {parameter = coefficient}", source=source, field=f"{where}.terms"
            )
        for p in terms:
            if p not in names:
                raise DesignFileError(
                    f"unknown parameter; the spec has {', '.join(names)}",
                    source=source,
                    field=f"{where}.terms.{p}",
                    value=p,
                )
        pairs = tuple((p, _num(c, source, f"{where}.terms.{p}")) for p, c in terms.items())
        lo = _num(tab.get("min", -math.inf), source, f"{where}.min") if "min" in tab else -math.inf
        hi = _num(tab.get("max", math.inf), source, f"{where}.max") if "max" in tab else math.inf
        if "min" not in tab and "max" not in tab:
            raise DesignFileError("give min, max or both", source=source, field=f"{where}.max")
        if lo > hi:
            raise DesignFileError(
                f"min {lo:g} is above max {hi:g}", source=source, field=f"{where}.max", value=hi
            )
        return Constraint(kind, where, terms=pairs, min=lo, max=hi)
    if kind == "task_box":
        _keys(tab, {"kind", "box"}, where, source)
        return Constraint(
            kind, where, box=_box6(_need(tab, "box", f"{where}.", source), source, f"{where}.box")
        )
    points = tab.get("points", "a")
    if points not in ("a", "b"):
        raise DesignFileError(
            'expected "a" (exit points) or "b" (anchor points)',
            source=source,
            field=f"{where}.points",
            value=points,
        )
    cables = _cables(tab.get("cables", list(range(1, m + 1))), m, source, f"{where}.cables")
    if kind == "min_distance":
        d = _num(_need(tab, "distance", f"{where}.", source), source, f"{where}.distance")
        if d <= 0:
            raise DesignFileError("must be > 0 [m]", source=source, field=f"{where}.distance")
        return Constraint(kind, where, points=points, cables=cables, distance=d)
    box = _box6(_need(tab, "box", f"{where}.", source), source, f"{where}.box")
    return Constraint(kind, where, points=points, cables=cables, box=box)


def _box6(box: Any, source: str | None, where: str) -> tuple[float, ...]:
    """A box x0 x1 y0 y1 z0 z1 [m] of a spec field, validated."""
    if not isinstance(box, list) or len(box) != 6:
        raise DesignFileError(
            "expected 6 numbers x0 x1 y0 y1 z0 z1 [m]", source=source, field=where, value=box
        )
    vals = tuple(_num(v, source, where) for v in box)
    if any(vals[k] > vals[k + 1] for k in (0, 2, 4)):
        raise DesignFileError("box bounds inverted", source=source, field=where, value=list(vals))
    return vals


def spec_from_dict(
    data: dict[str, Any], *, source: str | None = None, root: Path | None = None, text: str = ""
) -> DesignSpec:
    """Build and validate a :class:`DesignSpec` from a parsed ``design.toml``.

    ``root`` is the folder a relative ``base`` robot path is taken from.

    Raises:
        DesignFileError: the spec is malformed, or no design satisfies the constraints;
            the message names the file and the field.
    """
    _keys(data, {"design", "grid", "metrics", "parameters", "constraints"}, "", source)
    design = _keys(_need(data, "design", "", source), {"name", "base"}, "design", source)
    name = design.get("name", "design")
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "-_" for c in name):
        raise DesignFileError(
            "must be a name (letters, digits, - and _)",
            source=source,
            field="design.name",
            value=name,
        )
    base_ref = design.get("base", "craft")
    if not isinstance(base_ref, str):
        raise DesignFileError("expected a robot name or path", source=source, field="design.base")
    path = Path(base_ref)
    if (
        root is not None
        and not path.is_absolute()
        and (base_ref.endswith(".toml") or "/" in base_ref)
    ):
        path = root / path
        base_ref = str(path)
    try:
        base = load_robot(base_ref)
    except CdprError as err:
        raise DesignFileError(f"base robot: {err}", source=source, field="design.base") from err
    m = base.m
    params_raw = _need(data, "parameters", "", source)
    if not isinstance(params_raw, list) or not params_raw:
        raise DesignFileError(
            "must be a non-empty array of tables [[parameters]]", source=source, field="parameters"
        )
    params = tuple(_parameter(t, i, m, source) for i, t in enumerate(params_raw, start=1))
    names = tuple(p.name for p in params)
    for i, n in enumerate(names, start=1):
        if names.index(n) != i - 1:
            raise DesignFileError(
                "parameter name used twice", source=source, field=f"parameters[{i}].name", value=n
            )
    cons_raw = data.get("constraints", [])
    if isinstance(cons_raw, dict):  # the table form: [constraints] task_box = [...]
        _keys(cons_raw, {"task_box"}, "constraints", source)
        cons_raw = [{"kind": "task_box", "box": cons_raw["task_box"]}] if cons_raw else []
    if not isinstance(cons_raw, list):
        raise DesignFileError(
            "must be an array of tables [[constraints]] or a table [constraints]",
            source=source,
            field="constraints",
        )
    every = [_constraint(t, i, names, m, source) for i, t in enumerate(cons_raw, start=1)]
    boxes = [c for c in every if c.kind == "task_box"]
    if len(boxes) > 1:
        raise DesignFileError("give one task_box", source=source, field=boxes[1].where)
    constraints = tuple(c for c in every if c.kind != "task_box")
    grid_tab = _keys(
        data.get("grid", {}),
        {
            "step",
            "box",
            "orientation",
            "loads",
            "orientation_box",
            "orientation_samples",
            "adaptive",
            "adaptive_finest",
            "adaptive_band",
        },
        "grid",
        source,
    )
    loads, orientations = _grid_sets(grid_tab, source)
    adaptive = _adaptive(grid_tab, source)
    step = _num(grid_tab.get("step", 0.1), source, "grid.step")
    rpy = grid_tab.get("orientation", [0.0, 0.0, 0.0])
    try:
        if "box" in grid_tab:
            box = grid_tab["box"]
            if not isinstance(box, list) or len(box) != 6:
                raise DesignFileError(
                    "expected 6 numbers x0 x1 y0 y1 z0 z1 [m]", source=source, field="grid.box"
                )
            grid = Grid.from_box([_num(v, source, "grid.box") for v in box], step, rpy)
        else:
            grid = Grid.default(base, step, rpy)
    except DesignFileError:
        raise
    except CdprError as err:
        raise DesignFileError(str(err), source=source, field="grid") from err
    metrics = _keys(
        data.get("metrics", {}),
        {"kinds", "releasable_at_least", "rescue_within", "rescue_retreat"},
        "metrics",
        source,
    )
    try:
        kinds = expand_kinds(metrics.get("kinds", "all"), m)
    except CdprError as err:
        raise DesignFileError(str(err), source=source, field="metrics.kinds") from err
    rescue = _rescue_metric(metrics, kinds, base, loads, orientations, adaptive, source)
    kinds = tuple(k for k in kinds if k != RESCUE_KIND)
    geometry = [k for k in kinds if k in GEOMETRY_KINDS]
    if adaptive is not None and geometry:
        raise DesignFileError(
            "adaptive refinement evaluates the tension kinds only; compute the geometry "
            "kinds on a uniform grid (drop [grid] adaptive)",
            source=source,
            field="metrics.kinds",
            value=geometry[0],
        )
    r_raw = metrics.get("releasable_at_least", [max(m - 2, 1), m - 1])
    if not isinstance(r_raw, list) or any(
        isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= m for r in r_raw
    ):
        raise DesignFileError(
            f"expected a list of integers in 1..{m}",
            source=source,
            field="metrics.releasable_at_least",
            value=r_raw,
        )
    spec = DesignSpec(
        name=name,
        base=base,
        parameters=params,
        constraints=constraints,
        grid=grid,
        kinds=kinds,
        releasable_at_least=tuple(sorted(set(r_raw))),
        source=source,
        loads=loads,
        orientations=orientations,
        adaptive=adaptive,
        text=text or json.dumps(data, sort_keys=True, default=str),
        task_box=boxes[0].box if boxes else None,
        base_given="base" in design,
        rescue=rescue,
    )
    _check_satisfiable(spec)
    return spec


def _rescue_metric(
    metrics: dict[str, Any],
    kinds: tuple[str, ...],
    base: Robot,
    loads: LoadSet | None,
    orientations: OrientationSet | None,
    adaptive: Adaptive | None,
    source: str | None,
) -> RescueMetric | None:
    """The spec's :class:`RescueMetric` (``rescue_time`` in ``metrics.kinds``, with
    ``rescue_within`` and ``rescue_retreat``), validated; None when not asked for."""
    if RESCUE_KIND not in kinds:
        for key in ("rescue_within", "rescue_retreat"):
            if key in metrics:
                raise DesignFileError(
                    f"needs '{RESCUE_KIND}' in metrics.kinds (the rescue_volume metric)",
                    source=source,
                    field=f"metrics.{key}",
                    value=metrics[key],
                )
        return None
    within = metrics.get("rescue_within", ISO_TRANSIENT_LIMIT)
    if (
        isinstance(within, bool)
        or not isinstance(within, (int, float))
        or not math.isfinite(within)
        or within < 0
    ):
        raise DesignFileError(
            "expected a time >= 0 [s] (the worst cable's rescue time counted)",
            source=source,
            field="metrics.rescue_within",
            value=within,
        )
    retreat = metrics.get("rescue_retreat", RESCUE_RETREAT_DEFAULT)
    if retreat not in RETREAT_MODES:
        raise DesignFileError(
            f"expected one of {', '.join(RETREAT_MODES)}",
            source=source,
            field="metrics.rescue_retreat",
            value=retreat,
        )
    why = None
    if getattr(base, "redundancy", None) != 2:
        why = (
            f"needs the release and retreat planners, which need m = 8 cables; the base "
            f"robot has m = {base.m}"
        )
    elif adaptive is not None:
        why = "needs every point's release map: compute it on a uniform grid (drop adaptive)"
    elif orientations is not None:
        why = "is computed at the grid's one orientation: drop orientation_box"
    elif (loads is not None and not loads.empty) or (
        loads is None and base.loads is not None and not base.loads.empty
    ):
        why = (
            "is computed under gravity alone, as the release and retreat planners: drop "
            "the load set ([grid.loads], or the base robot's [loads])"
        )
    if why is not None:
        raise DesignFileError(
            f"the {RESCUE_KIND} kind {why}", source=source, field="metrics.kinds", value=RESCUE_KIND
        )
    return RescueMetric(float(within), str(retreat))


def _grid_sets(
    grid_tab: dict[str, Any], source: str | None
) -> tuple[LoadSet | None, OrientationSet | None]:
    """The ``[grid]`` load set (``loads``, the robot file's ``[loads]`` table) and
    orientation set (``orientation_box``, ``orientation_samples``), validated."""
    loads = None
    if "loads" in grid_tab:
        try:
            loads = loads_from_table(grid_tab["loads"], source)
        except CdprError as err:
            raise DesignFileError(str(err), source=source, field="grid.loads") from err
    orientations = None
    if "orientation_box" in grid_tab:
        if "orientation" in grid_tab:
            raise DesignFileError(
                "give orientation or orientation_box, not both", source=source, field="grid"
            )
        box = grid_tab["orientation_box"]
        samples = grid_tab.get("orientation_samples", 3)
        try:
            orientations = OrientationSet(box, samples)
        except CdprError as err:
            raise DesignFileError(
                str(err), source=source, field="grid.orientation_box", value=box
            ) from err
    elif "orientation_samples" in grid_tab:
        raise DesignFileError(
            "orientation_samples needs orientation_box", source=source, field="grid"
        )
    return loads, orientations


def _adaptive(grid_tab: dict[str, Any], source: str | None) -> Adaptive | None:
    """``[grid] adaptive`` (levels), ``adaptive_finest`` and ``adaptive_band``, validated
    as :func:`cdpr_ws.refine.refine_workspace` takes them."""

    if "adaptive" not in grid_tab:
        for key in ("adaptive_finest", "adaptive_band"):
            if key in grid_tab:
                raise DesignFileError(
                    "needs [grid] adaptive = LEVELS", source=source, field=f"grid.{key}"
                )
        return None
    levels = grid_tab["adaptive"]
    if isinstance(levels, bool) or not isinstance(levels, int) or not 1 <= levels <= MAX_LEVELS:
        raise DesignFileError(
            f"expected the refinement depth, an integer 1..{MAX_LEVELS}",
            source=source,
            field="grid.adaptive",
            value=levels,
        )
    finest = grid_tab.get("adaptive_finest", min(1, levels))
    if isinstance(finest, bool) or not isinstance(finest, int) or not 0 <= finest <= levels:
        raise DesignFileError(
            f"expected an integer 0..adaptive = {levels}",
            source=source,
            field="grid.adaptive_finest",
            value=finest,
        )
    band = _num(grid_tab.get("adaptive_band", DEFAULT_BAND), source, "grid.adaptive_band")
    if band < 0:
        raise DesignFileError(
            "must be >= 0 (a fraction)", source=source, field="grid.adaptive_band", value=band
        )
    return Adaptive(levels, finest, band)


def _check_satisfiable(spec: DesignSpec) -> None:
    """DesignFileError naming the constraint when no probe design satisfies it."""
    if not spec.constraints:
        return
    probes = [
        _scaled(spec, u)
        for u in _unit_samples(len(spec.parameters), "sobol", 0, FEASIBILITY_SAMPLES)
    ]
    d = len(spec.parameters)
    if d <= 12:
        for corner in itertools.product((0.0, 1.0), repeat=d):
            probes.append(_scaled(spec, np.array(corner)))
    held = np.zeros((len(probes), len(spec.constraints)), dtype=bool)
    for i, values in enumerate(probes):
        arrays = spec.arrays(values)
        held[i] = [c.holds(values, arrays) for c in spec.constraints]
    if held.all(axis=1).any():
        return
    counts = held.sum(axis=0)
    worst = int(np.argmin(counts))
    field_name = spec.constraints[worst].where if counts[worst] == 0 else "constraints"
    why = (
        "no design within the parameters' bounds satisfies this constraint"
        if counts[worst] == 0
        else "no design within the parameters' bounds satisfies every constraint at once"
    )
    raise DesignFileError(
        f"{why} ({len(probes)} designs probed)", source=spec.source, field=field_name
    )


def load_spec(path: str | Path) -> DesignSpec:
    """Load and validate a ``design.toml`` (docs/design.md).

    Raises:
        DesignFileError: missing, unreadable, not TOML, or malformed (names the field).
    """
    p = Path(path)
    source = str(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise DesignFileError(f"cannot read the file: {err}", source=source) from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise DesignFileError(f"invalid TOML: {err}", source=source) from err
    return spec_from_dict(data, source=source, root=p.resolve().parent, text=text)


# ---------------------------------------------------------------------- sampling
def _unit_samples(d: int, method: str, seed: int, n: int) -> np.ndarray:
    from scipy.stats import qmc

    if method == "sobol":
        k = max(1, math.ceil(math.log2(max(n, 1))))
        return qmc.Sobol(d, scramble=True, seed=seed).random_base2(k)[:n]
    return qmc.LatinHypercube(d, seed=seed).random(n)


def _scaled(spec: DesignSpec, u: np.ndarray) -> dict[str, float]:
    vals = spec.lower + u * (spec.upper - spec.lower)
    return {p.name: float(v) for p, v in zip(spec.parameters, vals, strict=True)}


def sample_designs(
    spec: DesignSpec, method: str = "sobol", n: int = 64, *, seed: int = 0
) -> list[dict[str, float]]:
    """Designs of the space that satisfy its constraints.

    ``sobol`` (scrambled, seeded) and ``lhs`` (Latin hypercube) give the first ``n``
    quasi-random designs that satisfy the constraints (the same list for the same
    seed, and a longer ``n`` extends it for Sobol); ``grid`` gives every combination of
    each parameter's ``levels`` values from lower to upper (``n`` ignored).

    ``saltelli`` gives Saltelli's scheme for Sobol indices (SALib's ``sobol.sample``, on
    a scrambled Sobol sequence, no second-order terms): ``n`` base samples, so n (d + 2)
    designs, in blocks of d + 2 that :func:`cdpr_ws.sensitivity.sobol_indices` needs
    whole. They cover the parameters' whole box: the constraints are *not* applied (the
    indices describe each metric as a function on the box), and a larger ``n`` extends
    the list.
    """
    if method not in SAMPLERS:
        raise UnknownNameError("design sampler", method, SAMPLERS)
    if method == "saltelli":
        return _saltelli(spec, n, seed)
    if method == "grid":
        axes = [np.linspace(p.lower, p.upper, p.levels) for p in spec.parameters]
        cands = (
            {p.name: float(v) for p, v in zip(spec.parameters, combo, strict=True)}
            for combo in itertools.product(*axes)
        )
        return [v for v in cands if spec.satisfies(v)]
    if n < 1:
        raise InputError(f"the number of designs must be >= 1, got {n}")
    draws = n
    while True:
        out = []
        for u in _unit_samples(len(spec.parameters), method, seed, draws):
            values = _scaled(spec, u)
            if spec.satisfies(values):
                out.append(values)
                if len(out) == n:
                    return out
        if draws >= MAX_DRAWS:
            raise InputError(
                f"only {len(out)} of {draws} {method} designs satisfy the constraints of "
                f"{spec.source or spec.name}; ask for fewer designs or widen the bounds"
            )
        draws = min(MAX_DRAWS, draws * 4)


def _saltelli(spec: DesignSpec, n: int, seed: int) -> list[dict[str, float]]:
    if n < 2:
        raise InputError(f"saltelli needs >= 2 base samples, got {n}")
    sample = require("SALib.sample.sobol", "the saltelli sampler", "design")
    problem = {
        "num_vars": len(spec.parameters),
        "names": list(spec.names),
        "bounds": [[p.lower, p.upper] for p in spec.parameters],
    }
    with warnings.catch_warnings():  # SALib warns when n is not a power of 2
        warnings.simplefilter("ignore", UserWarning)
        x = sample.sample(problem, n, calc_second_order=False, scramble=True, seed=seed)
    return [{p: float(v) for p, v in zip(spec.names, row, strict=True)} for row in x]


# ---------------------------------------------------------------------- evaluation
def _metrics(spec: DesignSpec, res: Any, rescue: np.ndarray | None = None) -> dict[str, Any]:
    """A design's metrics, each with its error bar ``<metric>_err`` (docs/design.md,
    "Error bars"): a volume's from the boundary points of its mask
    (:func:`~cdpr_ws.workspace.volume_bounds`), a capacity quantile's from them and
    from the margin's variation between neighbouring points. ``rescue``: the mask of
    the points rescued within the spec's time (:func:`_rescue_mask`), with a
    :class:`RescueMetric`."""
    row: dict[str, Any] = {}
    packed = _packed_metrics(spec, res)
    if packed is not None:  # an adaptive refinement's codes: no mask built
        bounds, hist = packed
    else:
        masks = {k: res.mask(k) for k in spec.kinds}
        if spec.release_map:
            for r in spec.releasable_at_least:
                masks[f"releasable_ge_{r}"] = masks["sfw"] & (res.releasable >= r)
        if rescue is not None:
            masks[RESCUE_METRIC] = rescue
        bounds = volumes_with_bounds(masks, res.grid.step)
        hist = res.releasable_histogram() if spec.release_map else None
    for name, (v, lo, hi) in bounds.items():
        if name in spec.kinds or name == RESCUE_METRIC:
            row[name], row[name + ERR_SUFFIX] = v, _half_width(v, lo, hi)
    if "capacity" in spec.kinds:
        for name, (q, lo, hi) in _capacity_quantiles(res).items():
            row[name], row[name + ERR_SUFFIX] = q, _half_width(q, lo, hi)
    if spec.release_map:
        m = spec.base.m
        rsfw = [f"rsfw_{k}" for k in range(1, m + 1)]
        v = min(row[k] for k in rsfw)
        lo, hi = min(bounds[k][1] for k in rsfw), min(bounds[k][2] for k in rsfw)
        row["min_rsfw"], row["min_rsfw" + ERR_SUFFIX] = v, _half_width(v, lo, hi)
        for r in spec.releasable_at_least:
            name = f"releasable_ge_{r}"
            row[name], row[name + ERR_SUFFIX] = bounds[name][0], _half_width(*bounds[name])
        for k in range(m + 1):
            row[f"hist_{k}"] = int(hist[k])
    return row


def _packable(spec: DesignSpec, res: Any) -> bool:
    """Whether :func:`_packed_metrics` takes ``res``: the packed codes of an adaptive
    refinement (:class:`cdpr_ws.refine.PackedMasks`), up to 16 sets in and out."""
    names = getattr(res.masks, "names", ())
    n_out = len(spec.kinds) + (len(spec.releasable_at_least) if spec.release_map else 0)
    return getattr(res.masks, "codes", None) is not None and len(names) <= 16 and n_out <= 16


def _packed_metrics(spec: DesignSpec, res: Any) -> tuple[dict, np.ndarray | None] | None:
    """(volumes_with_bounds of the metric masks, the release histogram or None) from
    the packed codes of an adaptive refinement, or None when not :func:`_packable`.
    The codes of the metric masks (the kinds, then each ``releasable_ge_<r>``: in the
    SFW, with at least r rsfw_k holding the point) are a table look-up of the
    refinement's codes, made on the way by :func:`code_volumes_with_bounds`, and the
    histogram is counted from the refinement's codes: the same masks and counts as
    from the masks themselves, without building one."""
    if not _packable(spec, res):
        return None
    codes, src = res.masks.codes, res.masks.names
    names = list(spec.kinds)
    if spec.release_map:
        names += [f"releasable_ge_{r}" for r in spec.releasable_at_least]
    values = np.arange(1 << len(src))
    bit = {k: (values >> q) & 1 for q, k in enumerate(src)}
    table = np.zeros(len(values), dtype=np.uint16)
    for q, k in enumerate(spec.kinds):
        table |= (bit[k] << q).astype(np.uint16)
    per_code = np.zeros(len(values), dtype=np.int64)
    if spec.release_map:
        m = spec.base.m
        count = sum(bit[f"rsfw_{k}"] for k in range(1, m + 1))
        for j, r in enumerate(spec.releasable_at_least):
            table |= ((bit["sfw"] & (count >= r)) << (len(spec.kinds) + j)).astype(np.uint16)
    bounds = code_volumes_with_bounds(
        codes, names, res.grid.step, table=table, source_hist=per_code
    )
    hist = None
    if spec.release_map:
        in_sfw = bit["sfw"] == 1
        hist = np.array([per_code[in_sfw & (count == k)].sum() for k in range(m + 1)])
    return bounds, hist


def _half_width(value: float, lo: float, hi: float) -> float:
    """The least e with [lo, hi] inside [value - e, value + e] (NaN for a NaN value)."""
    if not math.isfinite(value):
        return math.nan
    return max(value - lo, hi - value, 0.0)


_CAPACITY_LEVELS = {
    "capacity_min": 0.0,
    "capacity_q1": 0.25,
    "capacity_median": 0.5,
    "capacity_q3": 0.75,
}
"""The capacity-margin quantiles a design reports (their columns and quantile levels)."""


def _capacity_quantiles(res: Any) -> dict[str, tuple[float, float, float]]:
    """{column: (quantile, lo, hi)} [N] of the capacity margin over the capacity set.

    The quantile is over the set's grid points; (lo, hi) brackets the quantile over
    the continuous set, under the grid-resolves-the-set assumption of
    :func:`~cdpr_ws.workspace.volume_bounds`, with two first-order allowances: a point
    stands for its cube, over which the margin varies by at most d = the sum over the
    axes of half the largest difference to its two neighbours in the set; and the
    outer boundary points may belong to the set, at a margin near 0 (the margin is 0
    on the set's boundary). lo: the quantile of max(margin - d, 0) over the set and its
    outer boundary points (at 0); hi: that of margin + d over the set less its inner
    boundary points. NaN for an empty set."""
    mask = res.mask("capacity")
    if not mask.any() or "capacity" not in res.margins:
        return {name: (math.nan, math.nan, math.nan) for name in _CAPACITY_LEVELS}
    margin = np.where(mask, res.margins["capacity"].astype(float), np.nan)
    spread = np.zeros(mask.shape)
    for axis in range(3):
        diff = np.abs(np.diff(margin, axis=axis))  # NaN where either point is out
        pad = [(0, 0)] * 3
        pad[axis] = (1, 0)
        before = np.pad(diff, pad, constant_values=np.nan)
        pad[axis] = (0, 1)
        after = np.pad(diff, pad, constant_values=np.nan)
        with np.errstate(invalid="ignore"):
            spread += 0.5 * np.nan_to_num(np.fmax(before, after), nan=0.0)
    inner, outer = boundary_points(mask)
    low = np.concatenate([np.maximum(margin[mask] - spread[mask], 0.0), np.zeros(outer.sum())])
    sure = mask & ~inner
    high = (margin + spread)[sure]
    out = {}
    for name, level in _CAPACITY_LEVELS.items():
        q = float(np.quantile(margin[mask], level))
        hi = float(np.quantile(high, level)) if high.size else math.inf
        out[name] = (q, float(np.quantile(low, level)), hi)
    return out


def evaluate_design(
    spec: DesignSpec, values: dict[str, float], *, index: int = 0, codegen: bool = True
) -> dict[str, Any]:
    """One design's row: index, id, parameters, status (``ok`` or ``error``), error (the
    message, or empty), eval_cpu (the process's CPU time) and eval_time (wall) [s], each
    kind's volume [m^3], and with every rsfw_k the least rsfw_k volume ``min_rsfw``
    [m^3], the ``releasable_ge_<r>`` volumes [m^3] and the release-map histogram
    ``hist_<k>`` (grid points with k releasable cables).

    A design that fails (an invalid robot, a numerical failure) is a row with status
    ``error`` and the message; its volumes are NaN. Never raises for a design's sake.
    """
    t0 = time.perf_counter()
    c0 = time.process_time()
    row: dict[str, Any] = {"index": int(index), "id": design_id(values)}
    row.update({p: float(values[p]) for p in spec.names})
    try:
        robot = spec.robot(values)
        use_parametric_model(robot, codegen=codegen)
        row.update(evaluate_robot(spec, robot, codegen=codegen))
        row["status"], row["error"] = "ok", ""
    except Exception as err:  # a failing design is a row, never a crashed sweep
        row["status"] = "error"
        row["error"] = (
            f"{type(err).__name__}: {err}" if not isinstance(err, CdprError) else str(err)
        )
        if not isinstance(err, CdprError):
            row["error"] += " | " + traceback.format_exc(limit=2).replace("\n", " ")[-300:]
    row["eval_time"] = time.perf_counter() - t0
    row["eval_cpu"] = time.process_time() - c0
    cols = spec.columns()
    for c in cols[cols.index("eval_time") + 1 :]:
        row.setdefault(c, math.nan)  # a failed design's metrics
    return row


MALLOC_THRESHOLDS = (1 << 25, 1 << 26)
"""(mmap, trim) thresholds [bytes] of the C allocator (glibc) of a process that
evaluates designs. A design's numpy temporaries are a few hundred kB to a few MB each;
in a sweep's worker processes glibc's own thresholds left them to fresh mmaps, their
pages faulted in anew every time: a 0.1 m design took 0.104-0.107 s of CPU in a local
pool's worker against 0.065-0.071 s with these (measured), and 0.10-0.12 s under a Dask
nanny, which sets ``MALLOC_TRIM_THRESHOLD_=65536`` (glibc then stops adapting). With
them, allocations up to 32 MB reuse the heap, and at most 64 MB of freed memory stays
with the process."""

_MALLOC: dict[str, bool] = {}


def _tune_malloc() -> bool:
    """Set :data:`MALLOC_THRESHOLDS` once per process, on Linux with glibc (its
    ``mallopt``); True when they were set (now or before)."""
    if "done" not in _MALLOC:
        ok = False
        if sys.platform.startswith("linux"):
            try:
                mallopt = ctypes.CDLL("libc.so.6").mallopt
                m_mmap_threshold, m_trim_threshold = -3, -1  # glibc's malloc.h
                ok = mallopt(m_mmap_threshold, MALLOC_THRESHOLDS[0]) == 1
                ok = mallopt(m_trim_threshold, MALLOC_THRESHOLDS[1]) == 1 and ok
            except (OSError, AttributeError):  # not glibc
                ok = False
        _MALLOC["done"] = ok
    return _MALLOC["done"]


def evaluate_task(task: tuple[DesignSpec, dict[str, float], int]) -> dict[str, Any]:
    """:func:`evaluate_design` of ``(spec, values, index)``: the unit an executor ships
    (:func:`run_sweep` has each worker run :func:`_tune_malloc` once, before its first)."""
    spec, values, index = task
    return evaluate_design(spec, values, index=index)


def evaluate_batch(tasks: list[tuple[DesignSpec, dict[str, float], int]]) -> list[dict]:
    """:func:`evaluate_task` of each task, in order: several designs shipped as one task
    (their spec pickled once), so that a cluster's scheduler handles one task, not one
    per design (:data:`DASK_BATCH`)."""
    return [evaluate_task(t) for t in tasks]


DASK_BATCH = 16
"""Most designs in one task on a Dask cluster (about 1 s of work at 0.1 m): a sweep
ships ceil(n / batch) tasks, with batch = n / (8 workers) up to this, so every worker
still has 8 tasks to balance the load. A task costs the scheduler and the client about
a millisecond of CPU each, in the client's process for a LocalCluster, on cores the
designs need. Local processes take one design per task (their cost is a pipe write)."""


def _batch_size(executor: Executor, n: int) -> int:
    """Designs per task on ``executor`` for n designs (:data:`DASK_BATCH`)."""
    if executor.kind != "dask":
        return 1
    return max(1, min(DASK_BATCH, n // (8 * max(1, executor.workers))))


# ---------------------------------------------------------------------- sweeps
@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out: the folder. rows: every row of the folder's table, by index.
        evaluated: designs evaluated by this run. skipped: designs already in the table.
        failed: rows with status ``error`` in the table. elapsed: wall time [s].
    """

    out: Path
    rows: list[dict[str, Any]]
    evaluated: int
    skipped: int
    failed: int
    elapsed: float


def _cell(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def csv_text(columns: list[str], rows: Iterable[dict[str, Any]]) -> str:
    buf = _io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c, math.nan)) for c in columns])
    return buf.getvalue()


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``results.csv`` (numbers as float, index and hist_* as int).

    Raises:
        DataFileError: unreadable, or a row is not numeric where it must be.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise DataFileError(f"{p}: cannot read: {err}") from err
    rows = []
    for n, raw in enumerate(csv.DictReader(_io.StringIO(text)), start=2):
        row: dict[str, Any] = {}
        for k, v in raw.items():
            if k in ("id", "status", "error"):
                row[k] = v
                continue
            try:
                integer = (k == "index" or k.startswith("hist_")) and v != "nan"
                row[k] = int(v) if integer else float(v)
            except (TypeError, ValueError) as err:
                raise DataFileError(f"{p}: row {n}, column {k}: not a number: {v!r}") from err
        rows.append(row)
    return rows


def _check_same_sweep(out: Path, old: dict[str, Any], meta: dict[str, Any]) -> None:
    """DataFileError naming the difference when ``meta`` (this run's sampler, seed and
    designs requested) would mix another sweep into the folder's: another sampler or
    seed, fewer designs than it holds, or another n of a sampler that a larger n does
    not extend (lhs)."""
    for key in ("sampler", "seed", "optimiser"):
        if key in old and key in meta and old[key] != meta[key]:
            raise DataFileError(
                f"{out}: holds a sweep made with {key} {old[key]!r}, not {meta[key]!r}; "
                "use another --out"
            )
    if "requested" in old and "requested" in meta and old.get("sampler") != "grid":
        before, now = int(old["requested"]), int(meta["requested"])
        if now < before or (now != before and old.get("sampler") not in EXTENSIBLE):
            raise DataFileError(
                f"{out}: holds a {old.get('sampler')} sweep of n = {old.get('n', before)} "
                f"({before} designs), not n = {meta.get('n', now)}; "
                + (
                    "a larger n extends it, use another --out for fewer"
                    if old.get("sampler") in EXTENSIBLE
                    else "a larger n does not extend it, use another --out"
                )
            )


class _Table:
    """The sweep folder's rows, rewritten atomically (results.csv, then summary.json)."""

    def __init__(self, spec: DesignSpec, out: Path, meta: dict[str, Any]) -> None:
        self.spec = spec
        self.out = out
        self.meta = meta
        self.columns = spec.columns()
        self.rows: dict[str, dict[str, Any]] = {}
        self.last = 0.0
        self.period = FLUSH_PERIOD  # grows with the cost of a rewrite (FLUSH_SHARE)
        self.dirty = False
        summary = out / SUMMARY_NAME
        results = out / RESULTS_NAME
        if summary.is_file():
            try:
                old = json.loads(summary.read_text(encoding="utf-8"))
            except (OSError, ValueError) as err:
                raise DataFileError(f"{summary}: not a readable sweep summary: {err}") from err
            if not isinstance(old, dict) or old.get("format") != FORMAT:
                raise DataFileError(f"{summary}: not a design sweep summary ({FORMAT})")
            if old.get("spec_digest") != spec.digest():
                raise DataFileError(
                    f"{out}: holds a sweep of another design space (spec digest "
                    f"{old.get('spec_digest')}, this spec {spec.digest()}); use another --out"
                )
            _check_same_sweep(out, old, meta)
        if results.is_file():
            for row in read_results(results):
                self.rows[row["id"]] = row

    def add(self, row: dict[str, Any], values: dict[str, float] | None = None) -> None:
        """Keep ``row``; with the design's ``values``, write its standalone robot file
        ``robots/<id>.toml`` (atomically, before the row is kept)."""
        if values is not None and row.get("status") == "ok":
            folder = self.out / ROBOTS_DIR
            folder.mkdir(exist_ok=True)
            cdpr_io.write_text(folder / f"{row['id']}.toml", self.spec.robot(values).to_toml())
        self.rows[row["id"]] = row
        self.dirty = True
        if time.monotonic() - self.last >= self.period:
            self.flush()

    def sorted_rows(self) -> list[dict[str, Any]]:
        return sorted(self.rows.values(), key=lambda r: (r["index"], r["id"]))

    def flush(self) -> None:
        t0 = time.monotonic()
        rows = self.sorted_rows()
        ok = [r for r in rows if r.get("status") == "ok"]
        best = {}
        for metric in self.columns[self.columns.index("eval_time") + 1 :]:
            vals = [r for r in ok if not math.isnan(float(r.get(metric, math.nan)))]
            if vals and not metric.startswith("hist_") and not metric.endswith(ERR_SUFFIX):
                top = max(vals, key=lambda r: float(r[metric]))
                best[metric] = {"id": top["id"], "index": top["index"], "value": top[metric]}
        summary = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "spec": self.spec.source,
            "spec_path": str(Path(self.spec.source).resolve()) if self.spec.source else None,
            "spec_digest": self.spec.digest(),
            "base_robot": self.spec.base.name,
            "grid": {
                **self.spec.grid.to_dict(),
                "loads": None if self.spec.loads is None else self.spec.loads.describe(),
                "orientation_set": None
                if self.spec.orientations is None
                else self.spec.orientations.to_dict(),
            },
            "parameters": list(self.spec.names),
            "columns": self.columns,
            "units": "volumes [m^3], eval_cpu and eval_time [s], hist_k [grid points]",
            **self.meta,
            "designs": len(rows),
            "failed": len(rows) - len(ok),
            "best": best,
            "rows": rows,
        }
        with cdpr_io.AtomicGroup() as group:
            with group.open(self.out / RESULTS_NAME, "w") as f:
                f.write(csv_text(self.columns, rows))
            with group.open(self.out / SUMMARY_NAME, "w") as f:
                f.write(cdpr_io.dumps_json(summary, indent=1))
        self.last = time.monotonic()
        self.period = max(FLUSH_PERIOD, (self.last - t0) / FLUSH_SHARE)
        self.dirty = False


def run_sweep(
    spec: DesignSpec,
    designs: list[dict[str, float]],
    out: str | Path,
    *,
    executor: Executor | None = None,
    progress: Callable[[int, int], object] | None = None,
    meta: dict[str, Any] | None = None,
    first_index: int = 0,
    indices: list[int] | None = None,
) -> SweepResult:
    """Evaluate ``designs`` (from :func:`sample_designs`) into the folder ``out``.

    Rows already in ``out/results.csv`` (same design id) are skipped, so re-running
    the same sweep resumes it. Rows are kept in memory and ``results.csv`` and
    ``summary.json`` are rewritten atomically (:mod:`cdpr_ws.io`) at most every
    ``FLUSH_PERIOD`` seconds (less often for a large table: :data:`FLUSH_SHARE`) and
    when the sweep ends, fails or is interrupted: Ctrl-C loses only the designs in
    flight.

    Args:
        executor: where designs run (default: :class:`~cdpr_ws.executor.LocalExecutor`
            on every core).
        progress: called with (done, total) after each design, total counting this
            run's designs only.
        meta: extra JSON fields for summary.json (the sampler, seed, executor).
        first_index: the ``index`` of ``designs[0]`` (the next ones follow).
        indices: the ``index`` of each design instead (an optimiser's trial numbers).

    Raises:
        DataFileError: ``out`` holds a sweep of another spec, or cannot be written.
    """
    t0 = time.perf_counter()
    folder = Path(out)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DataFileError(f"{folder}: cannot create the folder: {err}") from err
    table = _Table(spec, folder, meta or {})
    todo = []
    if indices is None:
        indices = list(range(first_index, first_index + len(designs)))
    for i, values in zip(indices, designs, strict=True):
        if design_id(values) not in table.rows:
            todo.append((spec, values, i))
    skipped = len(designs) - len(todo)
    own = executor is None
    ex = LocalExecutor() if own else executor
    done = 0
    lost: dict[int, str] = {}
    try:
        if progress is not None:
            progress(0, len(todo))
        size = _batch_size(ex, len(todo))
        batches = [todo[s : s + size] for s in range(0, len(todo), size)]
        # the allocator thresholds: once in each process that evaluates designs
        for position, result in ex.map_unordered(evaluate_batch, batches, setup=_tune_malloc):
            first = position * size
            if not isinstance(result, list):  # lost beyond retries (KilledWorker)
                for k in range(len(batches[position])):
                    lost[first + k] = f"{type(result).__name__}: {result}"
                continue
            for k, row in enumerate(result):
                table.add(row, todo[first + k][1])
                done += 1
                if progress is not None:
                    progress(done, len(todo))
        for position, (_, values, i) in enumerate(todo):
            if design_id(values) in table.rows:
                continue
            # the executor gave up on it (its worker died too often): record why
            why = lost.get(position, "no result")
            row = {"index": i, "id": design_id(values), **values}
            row.update(status="error", error=f"the executor lost this design: {why}")
            row["eval_time"] = row["eval_cpu"] = 0.0
            cols = spec.columns()
            row.update({c: math.nan for c in cols[cols.index("eval_time") + 1 :]})
            table.add(row)
    finally:
        try:
            table.flush()
        except OSError as err:
            raise DataFileError(f"{folder}: cannot write the results: {err}") from err
        if own:
            ex.close()
    rows = table.sorted_rows()
    return SweepResult(
        out=folder,
        rows=rows,
        evaluated=done,
        skipped=skipped,
        failed=sum(r.get("status") != "ok" for r in rows),
        elapsed=time.perf_counter() - t0,
    )


# ---------------------------------------------------------------------- objectives
OBJECTIVES = (
    "sfw",
    "release_safe",
    "releasable_ge_<r>",
    "min_rsfw",
    "mean_releasable",
    "sfw_rsfw_floor",
    "sfw_interference_free",
    "interference_free",
    "capacity_min",
    "capacity_q1",
    "capacity_median",
    "capacity_q3",
    "task_box_outside",
    RESCUE_METRIC,
)
"""Objectives of the optimiser (:mod:`cdpr_ws.design_optimize`), each maximised unless
asked otherwise: the SFW volume [m^3]; the release-safe volume [m^3]; the volume where at
least r cables are releasable (r in the spec's ``releasable_at_least``) [m^3]; min_k
rsfw_k [m^3]; the mean number of releasable cables over the SFW's grid points [cables];
the SFW volume subject to every rsfw_k / sfw >= ``floor`` (below the floor: minus the
shortfall of the least fraction, so any design that meets it ranks above every one that
does not) [m^3]; and, when the spec's ``[metrics] kinds`` holds them, the
interference-free volumes [m^3] and the capacity margin's least value and quartiles over
the SFW [N]; with a ``task_box``, the points of the task box outside the SFW [points];
with ``rescue_time`` in the kinds, ``rescue_volume``: the volume where a hand caught on
any cable is freed within ``rescue_within`` [m^3] (:class:`RescueMetric`)."""


def objective_names(spec: DesignSpec) -> list[str]:
    """The objectives this spec's rows carry (:data:`OBJECTIVES` made concrete)."""
    names = ["sfw"] if "sfw" in spec.kinds else []
    if spec.release_map:
        names += ["release_safe", "min_rsfw", "mean_releasable", "sfw_rsfw_floor"]
        names += [f"releasable_ge_{r}" for r in spec.releasable_at_least]
    names += [k for k in ("sfw_interference_free", "interference_free") if k in spec.kinds]
    if "capacity" in spec.kinds:
        names += [f"capacity_{q}" for q in CAPACITY_QUANTILES]
    if spec.task_box is not None:
        names += ["task_box_outside"]
    if spec.rescue is not None:
        names += [RESCUE_METRIC]
    return names


def metric_unit(name: str) -> str:
    """The unit of a results column or objective, as written in brackets on an axis."""
    if name.startswith("capacity"):
        return "N"
    if name.startswith("hist_") or name == "task_box_outside":
        return "points"
    if name == "mean_releasable":
        return "cables"
    if name in ("eval_cpu", "eval_time"):
        return "s"
    return "m³"


def objective_value(spec: DesignSpec, objective: str, row: dict[str, Any], floor: float = 0.0):
    """The objective of a design's row, in the unit of :func:`metric_unit` (NaN for a
    failed design).

    Raises:
        UnknownNameError: ``objective`` is not one of :func:`objective_names`.
    """
    names = objective_names(spec)
    if objective not in names:
        raise UnknownNameError("design objective", objective, names)
    if row.get("status") != "ok":
        return math.nan
    if objective == "mean_releasable":
        points = float(row["sfw"]) / spec.grid.cell_volume
        hist = [float(row[f"hist_{k}"]) for k in range(1, spec.base.m + 1)]
        return sum(k * h for k, h in enumerate(hist, start=1)) / points if points else 0.0
    if objective != "sfw_rsfw_floor":
        return float(row[objective])
    return sfw_under_floor(float(row["sfw"]), float(row["min_rsfw"]), floor)


def rsfw_fraction(row: dict[str, Any]) -> float:
    """min_k rsfw_k / sfw of a row [-] (0 for an empty SFW)."""
    sfw = float(row["sfw"])
    return float(row["min_rsfw"]) / sfw if sfw > 0 else 0.0


def sfw_under_floor(sfw: float, min_rsfw: float, floor: float) -> float:
    """The SFW volume [m^3] when min_rsfw / sfw >= ``floor``, else minus the shortfall."""
    frac = min_rsfw / sfw if sfw > 0 else 0.0
    return sfw if frac >= floor else -(floor - frac)


def evaluate_robot(spec: DesignSpec, robot: Robot, *, codegen: bool = True) -> dict[str, Any]:
    """The metrics of any robot (the base, a ``best.toml``) on the spec's grid, as a row
    (by adaptive refinement when the spec has ``[grid] adaptive``)."""
    if spec.adaptive is not None:
        res = _refined(spec, robot, codegen)
        return {"status": "ok", "error": "", **_metrics(spec, res)}
    kinds = spec.kinds
    if spec.rescue is not None:  # the rescue times need the SFW and the release map
        kinds = expand_kinds([*kinds, "sfw", "rsfw"], robot.m)
    res = compute_workspace(
        robot,
        spec.grid,
        kinds,
        margins="capacity" in spec.kinds,  # the capacity margin's distribution
        release_map=spec.release_map or spec.rescue is not None,
        workers=1,
        codegen=codegen,
        loads=robot.loads if spec.loads is None else spec.loads,
        orientations=spec.orientations,
    )
    rescue = None if spec.rescue is None else _rescue_mask(spec.rescue, robot, res)
    row = {"status": "ok", "error": "", **_metrics(spec, res, rescue)}
    if spec.task_box is not None:
        row["task_box_outside"] = _task_box_outside(spec, robot)
    return row


def _rescue_mask(metric: RescueMetric, robot: Robot, res: Any) -> np.ndarray:
    """(nx, ny, nz) bool: the SFW points of ``res`` (classified with the release map)
    where the worst cable's rescue time (:func:`cdpr_ws.rescue.rescue_times` at the
    grid's poses, in this process) is finite and at most ``metric.within``."""
    grid = res.grid
    sfw = res.mask("sfw").reshape(-1)
    idx = np.flatnonzero(sfw)
    low = res.min_tension.reshape(robot.m, -1)[:, idx].T.astype(float)
    times = rescue_times(robot, grid.poses()[idx], low, metric.settings(), workers=1)
    worst = times.worst
    out = np.zeros(grid.n_points, dtype=bool)
    out[idx] = np.isfinite(worst) & (worst <= metric.within)
    return out.reshape(grid.shape)


def _refined(spec: DesignSpec, robot: Robot, codegen: bool) -> Any:
    """The spec's grid classified by adaptive refinement, as a WorkspaceResult with the
    release count per point (the number of rsfw_k masks that hold it: exactly the
    uniform grid's count at each point the refinement got right), except when
    :func:`_packable`: then :func:`_metrics` counts it from the packed codes, and the
    result has no release map."""
    ad = spec.adaptive
    ref = refine_workspace(
        robot,
        spec.grid,
        spec.kinds,
        levels=ad.levels,
        finest=ad.finest,
        band=ad.band,
        workers=1,
        codegen=codegen,
        loads=robot.loads if spec.loads is None else spec.loads,
        orientations=spec.orientations,
    )
    res = ref.result
    if not spec.release_map:
        return res
    if _packable(spec, res):  # _metrics counts from the codes: no release map needed
        return res
    count = np.zeros(spec.grid.shape, dtype=np.uint8)
    for k in range(1, robot.m + 1):
        count += res.mask(f"rsfw_{k}")
    return replace(res, releasable=count)


def _task_box_outside(spec: DesignSpec, robot: Robot) -> int:
    """Points of the task box's grid (``Grid.from_box``: from its lower corner at the
    spec's step, with the spec's orientation, load and orientation sets) that are not in
    ``robot``'s SFW [points]."""
    g = spec.grid
    grid = Grid.from_box(spec.task_box, g.step, g.orientation)
    res = compute_workspace(
        robot,
        grid,
        ["sfw"],
        margins=False,
        release_map=False,
        workers=1,
        loads=robot.loads if spec.loads is None else spec.loads,
        orientations=spec.orientations,
    )
    return int(grid.n_points - res.count("sfw"))


# ---------------------------------------------------------------------- one design to view
VIEW_DIR = "view"
"""Subfolder of a sweep or optimisation folder with the saved workspaces of the designs
opened by ``cdpr-ws view --design`` (``view/<id>/``) and of the base robot (``view/base/``)."""


@dataclass(frozen=True)
class DesignView:
    """A design of a sweep and its base robot, each with its workspace saved on the
    spec's grid (so that the viewer loads one and compares it with the other).

    Attributes:
        robot: the design's robot. base: the spec's base robot. row: the design's row.
        design_dir, base_dir: their saved workspaces (``WorkspaceResult.save``).
    """

    robot: Robot
    base: Robot
    row: dict[str, Any]
    design_dir: Path
    base_dir: Path


def _table_folder(folder: Path) -> Path:
    """The folder holding results.csv: a sweep's own, or an optimisation's evaluations/."""
    for cand in (folder, folder / "evaluations"):
        if (cand / RESULTS_NAME).is_file() and (cand / SUMMARY_NAME).is_file():
            return cand
    raise DataFileError(
        f"{folder}: not a design sweep or optimisation folder (no {RESULTS_NAME} and "
        f"{SUMMARY_NAME} in it or in its evaluations/)"
    )


def design_workspaces(folder: str | Path, ident: str) -> DesignView:
    """Design ``ident`` (its id, or its index: an optimisation's trial number) of the
    sweep or optimisation in ``folder``, with its workspace and the base robot's
    computed on the spec's grid and saved under ``folder/view/`` (kept: a second call
    loads them). The spec is the one the folder was made with (its digest is checked).

    Raises:
        DataFileError: not a sweep folder, the spec cannot be found or has changed.
        InputError: no design ``ident``, or it failed (its row's error).
    """
    root = Path(folder)
    table = _table_folder(root)
    summary = json.loads((table / SUMMARY_NAME).read_text(encoding="utf-8"))
    rows = read_results(table / RESULTS_NAME)
    text = str(ident).strip()
    match = [r for r in rows if r["id"] == text or (text.isdigit() and r["index"] == int(text))]
    if not match:
        some = ", ".join(r["id"] for r in rows[:3])
        raise InputError(
            f"{root}: no design {text!r} (give an id of {RESULTS_NAME}, e.g. {some}, or an index)"
        )
    row = match[0]
    if row["status"] != "ok":
        raise InputError(f"{root}: design {row['id']} failed: {row['error']}")
    where = summary.get("spec_path") or summary.get("spec")
    if not where or not Path(where).is_file():
        raise DataFileError(f"{root}: the spec it was made with ({where}) is not found")
    spec = load_spec(where)
    if spec.digest() != summary.get("spec_digest"):
        raise DataFileError(
            f"{root}: {where} has changed since the sweep (digest {spec.digest()}, the "
            f"folder's {summary.get('spec_digest')}); its designs cannot be rebuilt"
        )
    values = {p: float(row[p]) for p in spec.names}
    robot = spec.robot(values)
    use_parametric_model(robot)
    view = root / VIEW_DIR
    out = {}
    for name, rob in (("base", spec.base), (row["id"], robot)):
        target = view / name
        try:
            if load_workspace(target).robot_digest == rob.digest():
                out[name] = target
                continue
        except CdprError:
            pass
        res = compute_workspace(
            rob,
            spec.grid,
            "all",
            loads=rob.loads if spec.loads is None else spec.loads,
            orientations=spec.orientations,
        )
        res.save(target)
        out[name] = target
    return DesignView(robot, spec.base, row, out[row["id"]], out["base"])
