"""The reports of a design sweep and of an optimisation: an HTML page (plotly) and PNGs
(matplotlib), each with a JSON of every number it plots.

:func:`write_report` (an optimisation folder) draws

* ``volumes.png``: every volume of the base robot and the best design, as bars [m^3];
  a zero bar is drawn as a marker on the axis with a "0" label, so that it shows;
* ``slices.png``: one z-slice of the grid (the middle one of the z levels that hold base
  SFW points): the SFW, the least RSFW_k and the release map, base above best. The
  release map has one discrete colour per count of releasable cables and its own grey
  for the points outside the SFW (not "0 releasable"); every panel has a legend;
* ``history.png``: each objective per trial, named with its unit, feasible and
  infeasible trials apart, and the best so far for one objective;
* ``pareto.png``: with several objectives, every pair of objectives, the Pareto front
  marked, the base robot as a star;
* ``report.html``: the same study in plotly: parallel coordinates of the parameters
  and objectives, the scatter matrix of metrics against parameters, the Pareto front;
* ``report.json``: the numbers of all of them.

:func:`write_sweep_report` draws a sweep's ``report.html`` (parallel coordinates and the
scatter matrix) and ``report.json``; :func:`plot_sensitivity` the bar plot of Sobol
indices. matplotlib is the ``plot`` extra and plotly the ``viewer`` and ``design``
extras; both are imported inside the functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .design import RESCUE_METRIC, DesignSpec, metric_unit
from .design_optimize import OptimizeResult
from .extras import require
from .io import write_json, write_text
from .model import use_parametric_model
from .palette import COUNT_COLORS, OUTSIDE_COLOR, cable_color
from .plotting import save_figure
from .sensitivity import Sensitivity
from .workspace import WorkspaceResult, compute_workspace

__all__ = ["parameter_unit", "plot_sensitivity", "write_report", "write_sweep_report"]

OUTSIDE = -1
"""The release map's value of a point outside the SFW in the report's numbers."""

FRONT_COLOR = "#d62728"
OTHER_COLOR = "#7f7f7f"
BASE_COLOR = "#000000"


def parameter_unit(spec: DesignSpec, name: str) -> str:
    """The unit of a design parameter's value: m (points, com), kg, N, or - (scale)."""
    p = next(p for p in spec.parameters if p.name == name)
    if p.mode == "scale":
        return "-"
    return {"mass": "kg", "t_min": "N", "t_max": "N"}.get(p.target, "m")


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]"


def _figure(figsize: tuple[float, float]) -> Any:
    require("matplotlib", "the design report")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _volume_keys(spec: DesignSpec) -> list[str]:
    keys = list(spec.kinds)
    if spec.release_map:
        keys += [f"releasable_ge_{r}" for r in spec.releasable_at_least]
    if spec.rescue is not None:
        keys += [RESCUE_METRIC]
    return keys


def _least_rsfw(res: WorkspaceResult) -> str:
    return min((k for k in res.kinds if k.startswith("rsfw_")), key=res.count)


def release_categories(res: WorkspaceResult, iz: int) -> np.ndarray:
    """The release map of z-level ``iz`` with :data:`OUTSIDE` where the point is not in
    the SFW (nx, ny): the numbers the slice panel draws."""
    cat = np.asarray(res.releasable[:, :, iz], dtype=int).copy()
    cat[~res.mask("sfw")[:, :, iz]] = OUTSIDE
    return cat


def _bars(ax: Any, x: np.ndarray, values: Sequence[float], width: float, **kw: Any) -> None:
    """Bars, with a zero drawn as a marker and a "0" label on the axis (else invisible)."""
    ax.bar(x, values, width, **kw)
    zero = [xi for xi, v in zip(x, values, strict=True) if v == 0.0]
    if zero:
        ax.plot(zero, [0.0] * len(zero), "v", color=kw.get("color"), ms=6, clip_on=False)
        for xi in zero:
            ax.annotate("0", (xi, 0.0), xytext=(0, 6), textcoords="offset points", ha="center")


def write_report(spec: DesignSpec, result: OptimizeResult, out: str | Path) -> dict[str, Any]:
    """Write an optimisation's report files into ``out``; return its numbers
    (report.json)."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    best_robot = spec.robot(result.best)
    use_parametric_model(best_robot)
    kw = {"margins": False, "workers": 1, "orientations": spec.orientations}
    runs = {
        "base": compute_workspace(spec.base, spec.grid, "all", loads=_loads(spec, spec.base), **kw),
        "best": compute_workspace(
            best_robot, spec.grid, "all", loads=_loads(spec, best_robot), **kw
        ),
    }
    keys = _volume_keys(spec)
    rows = {"base": result.base_row, "best": result.best_row}
    volumes = {name: {k: float(rows[name][k]) for k in keys} for name in rows}
    report: dict[str, Any] = {
        "volumes": volumes,
        "best_id": result.best_row["id"],
        "best_values": result.best,
        "best_objective": result.best_value,
        "objectives": [o.label for o in result.objectives],
    }
    _volumes_png(spec, volumes, keys, result.best_row["id"], folder)
    report["slices"] = _slices_png(runs, folder)
    report["history"] = _history_png(spec, result, folder)
    files = ["volumes.png", "slices.png", "history.png"]
    if len(result.objectives) > 1:
        report["pareto_plot"] = _pareto_png(result, folder)
        files.append("pareto.png")
    report["html"] = _optimize_html(spec, result, folder)
    files.append("report.html")
    report["files"] = files
    write_json(folder / "report.json", report)
    return report


def _loads(spec: DesignSpec, robot: Any) -> Any:
    return robot.loads if spec.loads is None else spec.loads


def _volumes_png(
    spec: DesignSpec, volumes: dict[str, dict[str, float]], keys: list[str], best: str, folder: Path
) -> None:
    fig = _figure((max(6.0, 0.55 * len(keys)), 3.8))
    ax = fig.add_subplot()
    x = np.arange(len(keys))
    for j, (name, color) in enumerate((("base", OTHER_COLOR), ("best", FRONT_COLOR))):
        vals = [volumes[name][k] for k in keys]
        _bars(ax, x + (j - 0.5) * 0.4, vals, 0.4, label=f"{name}", color=color)
    ax.set_xticks(x, keys, rotation=60, ha="right")
    ax.set_ylabel("volume [m³]")
    ax.legend(title="robot")
    ax.set_title(f"{spec.name}: base against best ({best}); ▼ 0 marks a zero volume")
    save_figure(fig, folder / "volumes.png")


def _slices_png(runs: dict[str, WorkspaceResult], folder: Path) -> dict[str, Any]:
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    base = runs["base"]
    per_z = base.mask("sfw").sum(axis=(0, 1))
    filled = np.flatnonzero(per_z)
    iz = int(filled[len(filled) // 2]) if filled.size else 0  # mid-height of the SFW
    g = base.grid
    z = float(g.axes()[2][iz])
    extent = (
        g.box_min[0] - 0.5 * g.step,
        g.box_max[0] + 0.5 * g.step,
        g.box_min[1] - 0.5 * g.step,
        g.box_max[1] + 0.5 * g.step,
    )
    m = base.m
    fig = _figure((15.0, 7.4))
    slices: dict[str, Any] = {"z": z, "iz": iz}
    for r, name in enumerate(("base", "best")):
        res = runs[name]
        least = _least_rsfw(res)
        slices[name] = {}
        for c, key in enumerate(("sfw", least)):
            ax = fig.add_subplot(2, 3, 3 * r + c + 1)
            data = np.asarray(res.mask(key)[:, :, iz], dtype=int)
            color = "#2ca02c" if key == "sfw" else "#ff7f0e"
            cmap = ListedColormap([OUTSIDE_COLOR, color])
            ax.imshow(data.T, origin="lower", extent=extent, cmap=cmap, vmin=0, vmax=1)
            ax.legend(
                handles=[
                    Patch(color=color, label=f"in {key}"),
                    Patch(color=OUTSIDE_COLOR, label=f"not in {key}"),
                ],
                fontsize=7,
                loc="upper left",
                bbox_to_anchor=(1.0, 1.0),
            )
            ax.set_title(f"{name}: {key}" + (" (least RSFW_k)" if key != "sfw" else ""), fontsize=9)
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            slices[name][key] = int(np.count_nonzero(data))
        ax = fig.add_subplot(2, 3, 3 * r + 3)
        cat = release_categories(res, iz)
        colors = [OUTSIDE_COLOR, *COUNT_COLORS[: m + 1]]
        cmap = ListedColormap(colors)
        norm = BoundaryNorm(np.arange(-1.5, m + 1.5), cmap.N)
        ax.imshow(cat.T, origin="lower", extent=extent, cmap=cmap, norm=norm)
        counts = {int(k): int(np.count_nonzero(cat == k)) for k in range(-1, m + 1)}
        present = [k for k in range(-1, m + 1) if counts[k]]
        handles = [
            Patch(
                color=colors[k + 1],
                label="outside SFW" if k == OUTSIDE else f"{k} releasable",
            )
            for k in present
        ]
        ax.legend(
            handles=handles,
            fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.0, 1.0),
            title="cables",
            title_fontsize=7,
        )
        ax.set_title(f"{name}: releasable cables per SFW point", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        slices[name]["release_categories"] = {str(k): counts[k] for k in range(-1, m + 1)}
    fig.suptitle(f"z = {z:.2f} m")
    save_figure(fig, folder / "slices.png")
    return slices


def _history_png(spec: DesignSpec, result: OptimizeResult, folder: Path) -> dict[str, Any]:
    objs = result.objectives
    fig = _figure((6.5, 2.6 * len(objs) + 0.6))
    out: dict[str, Any] = {"trial": [r["trial"] for r in result.history]}
    for i, o in enumerate(objs):
        ax = fig.add_subplot(len(objs), 1, i + 1)
        feas = [r for r in result.history if r["feasible"]]
        infeas = [r for r in result.history if not r["feasible"] and r["status"] == "ok"]
        ax.plot(
            [r["trial"] for r in feas],
            [r[o.name] for r in feas],
            ".",
            color=OTHER_COLOR,
            label="design (feasible)",
        )
        if infeas:
            ax.plot(
                [r["trial"] for r in infeas],
                [r[o.name] for r in infeas],
                "x",
                color="#9467bd",
                label="design (outside a constraint)",
            )
        front = [r for r in result.history if r["pareto"]]
        ax.plot(
            [r["trial"] for r in front],
            [r[o.name] for r in front],
            "o",
            mfc="none",
            color=FRONT_COLOR,
            label="Pareto design" if len(objs) > 1 else "best",
        )
        if len(objs) == 1:
            ax.step(
                [r["trial"] for r in result.history],
                [r["best_so_far"] for r in result.history],
                where="post",
                color=FRONT_COLOR,
                label="best so far",
            )
            out["best_so_far"] = [r["best_so_far"] for r in result.history]
        ax.set_ylabel(_label(o.name, metric_unit(o.name)) + f" ({o.label.split(':')[1]})")
        ax.set_xlabel("trial")
        ax.legend(fontsize=7)
        out[o.name] = [r[o.name] for r in result.history]
    save_figure(fig, folder / "history.png")
    return out


def _pareto_png(result: OptimizeResult, folder: Path) -> dict[str, Any]:
    objs = result.objectives
    pairs = [(a, b) for i, a in enumerate(objs) for b in objs[i + 1 :]]
    fig = _figure((5.0 * min(len(pairs), 3), 4.2 * math.ceil(len(pairs) / 3)))
    feas = [r for r in result.history if r["feasible"]]
    front = [r for r in feas if r["pareto"]]
    out: dict[str, Any] = {"pareto_trials": [r["trial"] for r in front], "pairs": []}
    for k, (a, b) in enumerate(pairs):
        ax = fig.add_subplot(math.ceil(len(pairs) / 3), min(len(pairs), 3), k + 1)
        base = result.base_objectives
        groups = [
            (feas, ".", OTHER_COLOR, 6, f"feasible design ({len(feas)})"),
            (
                sorted(front, key=lambda r: r[a.name]),
                "o",
                FRONT_COLOR,
                6,
                f"Pareto front ({len(front)})",
            ),
            ([{a.name: base[a.name], b.name: base[b.name]}], "*", BASE_COLOR, 12, "base robot"),
        ]
        for rows, marker, color, size, label in groups:
            xs, ys = [r[a.name] for r in rows], [r[b.name] for r in rows]
            ax.plot(xs, ys, marker, color=color, ms=size, label=label)
        ax.set_xlabel(_label(a.name, metric_unit(a.name)) + f" ({a.label.split(':')[1]})")
        ax.set_ylabel(_label(b.name, metric_unit(b.name)) + f" ({b.label.split(':')[1]})")
        ax.legend(fontsize=7)
        out["pairs"].append([a.name, b.name])
    save_figure(fig, folder / "pareto.png")
    return out


def _base(result: OptimizeResult, name: str) -> float:
    return float(result.base_objectives.get(name, math.nan))


# ---------------------------------------------------------------------- HTML (plotly)
def _html_page(title: str, figures: list[Any], notes: str = "") -> str:
    parts = [f.to_html(full_html=False, include_plotlyjs=(k == 0)) for k, f in enumerate(figures)]
    body = "\n".join(parts)
    return (
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{title}</title></head>'
        f"<body><h2>{title}</h2><p>{notes}</p>{body}</body></html>"
    )


def _axis_names(spec: DesignSpec, metrics: Sequence[str]) -> dict[str, str]:
    names = {p: _label(p, parameter_unit(spec, p)) for p in spec.names}
    names.update({m: _label(m, metric_unit(m)) for m in metrics})
    return names


def _parallel(
    rows: list[dict[str, Any]], dims: list[str], names: dict[str, str], color: str, title: str
) -> Any:
    go = require("plotly.graph_objects", "the design report", "design")
    ok = [r for r in rows if all(_finite(r.get(d)) for d in dims)]
    values = [float(r[color]) for r in ok]
    return go.Figure(
        go.Parcoords(
            line={
                "color": values,
                "colorscale": "Viridis",
                "showscale": True,
                "colorbar": {"title": {"text": names[color]}},
            },
            dimensions=[{"label": names[d], "values": [float(r[d]) for r in ok]} for d in dims],
        ),
        layout={"title": {"text": f"{title} ({len(ok)} designs; colour: {names[color]})"}},
    )


def _scatter_matrix(
    spec: DesignSpec,
    rows: list[dict[str, Any]],
    metrics: list[str],
    names: dict[str, str],
    highlight: set[str] | None = None,
) -> Any:
    """Metrics (rows of panels) against parameters (columns), one trace per group."""
    go = require("plotly.graph_objects", "the design report", "design")
    sub = require("plotly.subplots", "the design report", "design")
    params = list(spec.names)
    fig = sub.make_subplots(rows=len(metrics), cols=len(params), shared_xaxes="columns")
    ok = [r for r in rows if r.get("status") == "ok"]
    groups = [("design", [r for r in ok if not highlight or r["id"] not in highlight], OTHER_COLOR)]
    if highlight:
        groups.append(("Pareto design", [r for r in ok if r["id"] in highlight], FRONT_COLOR))
    for i, m in enumerate(metrics, start=1):
        for j, p in enumerate(params, start=1):
            for label, group, color in groups:
                fig.add_trace(
                    go.Scatter(
                        x=[float(r[p]) for r in group],
                        y=[float(r[m]) for r in group],
                        mode="markers",
                        marker={"size": 4, "color": color},
                        name=label,
                        legendgroup=label,
                        showlegend=(i == 1 and j == 1),
                    ),
                    row=i,
                    col=j,
                )
            if i == len(metrics):
                fig.update_xaxes(title_text=names[p], row=i, col=j)
            if j == 1:
                fig.update_yaxes(title_text=names[m], row=i, col=j)
    fig.update_layout(
        height=220 * len(metrics) + 120,
        width=max(700, 260 * len(params)),
        title={"text": f"metrics against parameters ({len(ok)} designs)"},
    )
    return fig


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _sweep_metrics(spec: DesignSpec, rows: list[dict[str, Any]]) -> list[str]:
    keys = ["sfw", "min_rsfw", *(f"releasable_ge_{r}" for r in spec.releasable_at_least)]
    keys += ["release_safe", "capacity_median", "task_box_outside"]
    cols = set(spec.columns())
    return [k for k in keys if k in cols and any(_finite(r.get(k)) for r in rows)]


def write_sweep_report(spec: DesignSpec, rows: list[dict[str, Any]], out: str | Path) -> Path:
    """A sweep's ``report.html`` (parallel coordinates, the scatter matrix of metrics
    against parameters) and ``report.json`` (the numbers they plot); returns the page."""
    folder = Path(out)
    metrics = _sweep_metrics(spec, rows)
    names = _axis_names(spec, metrics)
    dims = [*spec.names, *metrics]
    color = metrics[0] if metrics else spec.names[0]
    figs = [
        _parallel(rows, dims, names, color, f"{spec.name}: sweep"),
        _scatter_matrix(spec, rows, metrics, names),
    ]
    ok = [r for r in rows if r.get("status") == "ok"]
    page = folder / "report.html"
    notes = f"{len(ok)} designs evaluated, {len(rows) - len(ok)} failed (not drawn)"
    write_text(page, _html_page(f"design sweep {spec.name}", figs, notes))
    write_json(
        folder / "report.json",
        {
            "n": len(ok),
            "failed": len(rows) - len(ok),
            "axes": {d: names[d] for d in dims},
            "parallel": {d: [float(r[d]) for r in ok if _finite(r.get(d))] for d in dims},
            "scatter": {"rows": metrics, "cols": list(spec.names)},
        },
    )
    return page


def _optimize_html(spec: DesignSpec, result: OptimizeResult, folder: Path) -> dict[str, Any]:
    go = require("plotly.graph_objects", "the design report", "design")
    objs = [o.name for o in result.objectives]
    metrics = list(dict.fromkeys([*objs, *_sweep_metrics(spec, result.history)]))
    names = _axis_names(spec, metrics)
    feas = [r for r in result.history if r["feasible"]]
    front = [r for r in feas if r["pareto"]]
    figs = [
        _parallel(result.history, [*spec.names, *objs], names, objs[0], f"{spec.name}: trials"),
        _scatter_matrix(spec, result.history, metrics, names, {r["id"] for r in front}),
    ]
    a = objs[0]
    b = objs[1] if len(objs) > 1 else None
    fig = go.Figure()
    xs = (lambda rs: [r[a] for r in rs]) if b else (lambda rs: [r["trial"] for r in rs])
    ykey = b or a
    fig.add_trace(
        go.Scatter(
            x=xs(feas),
            y=[r[ykey] for r in feas],
            mode="markers",
            marker={"color": OTHER_COLOR},
            name="feasible design",
        )
    )
    pts = sorted(front, key=lambda r: r[a]) if b else front
    fig.add_trace(
        go.Scatter(
            x=xs(pts),
            y=[r[ykey] for r in pts],
            mode="markers+lines" if b else "markers",
            marker={"color": FRONT_COLOR, "size": 9},
            name="Pareto front" if b else "best",
        )
    )
    if b:
        fig.add_trace(
            go.Scatter(
                x=[_base(result, a)],
                y=[_base(result, b)],
                mode="markers",
                marker={"symbol": "star", "size": 14, "color": BASE_COLOR},
                name="base robot",
            )
        )
    fig.update_layout(
        title={"text": "Pareto front" if b else f"{a} per trial"},
        xaxis_title=names[a] if b else "trial",
        yaxis_title=names[ykey],
        showlegend=True,
    )
    figs.append(fig)
    failed = sum(r["status"] != "ok" for r in result.history)
    notes = (
        f"{result.evaluations} designs evaluated ({failed}"
        f" failed), {result.pruned} proposals outside the constraints not evaluated; "
        f"{len(front)} Pareto designs; objectives {', '.join(o.label for o in result.objectives)}"
    )
    write_text(folder / "report.html", _html_page(f"design optimize {spec.name}", figs, notes))
    return {
        "pareto": {
            "x": a if b else "trial",
            "y": ykey,
            "points": [[float(x), float(r[ykey])] for x, r in zip(xs(pts), pts, strict=True)],
        },
        "axes": {k: names[k] for k in [*spec.names, *metrics]},
    }


# ---------------------------------------------------------------------- sensitivity
def plot_sensitivity(sens: Sensitivity, path: str | Path) -> dict[str, Any]:
    """Bars of S1 and ST per parameter (95 % intervals as error bars), one panel per
    metric; returns the numbers drawn."""
    metrics = list(dict.fromkeys(r["metric"] for r in sens.rows))
    params = list(dict.fromkeys(r["parameter"] for r in sens.rows))
    cols = min(3, max(1, len(metrics)))
    nrows = math.ceil(len(metrics) / cols)
    fig = _figure((4.2 * cols, 3.2 * nrows))
    drawn: dict[str, Any] = {}
    x = np.arange(len(params))
    for k, m in enumerate(metrics):
        ax = fig.add_subplot(nrows, cols, k + 1)
        rows = [sens.index(m, p) for p in params]
        for j, (key, color) in enumerate((("S1", cable_color(1)), ("ST", cable_color(11)))):
            vals = [0.0 if math.isnan(r[key]) else r[key] for r in rows]
            err = [0.0 if math.isnan(r[f"{key}_conf"]) else r[f"{key}_conf"] for r in rows]
            _bars(ax, x + (j - 0.5) * 0.38, vals, 0.38, color=color, label=key, yerr=err, capsize=3)
            drawn.setdefault(m, {})[key] = vals
        ax.set_xticks(x, params, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel("Sobol index [-]")
        ax.set_title(f"{m} (n = {rows[0]['n']}, {rows[0]['excluded']} excluded)", fontsize=9)
        ax.axhline(0.0, color="black", lw=0.5)
        ax.legend(fontsize=7)
    save_figure(fig, path)
    return drawn
