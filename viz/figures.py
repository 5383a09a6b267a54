"""Plotly figures of the Release tab: the lambda-space feasibility polygon (paper
Fig. 24) and the tensions during a release (paper Fig. 23).

Trace names are part of the interface (the tests read the figure data by name):

* polygon figure: ``"cable i max"`` / ``"cable i min"`` (the 2m constraint lines,
  paired by colour, solid for max, dotted for min; the released cable's max line is
  drawn thicker), ``"feasible polygon"`` (filled, green; for a polygon collapsed to a
  segment or a point, the segment or point) and ``"lambda*"`` (the min-norm point,
  blue);
* tension figure: ``"tau i"`` (one per cable), ``"t_max,k"`` (the released cable's
  moving bound, dashed) and the current time as a vertical line (a layout shape).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdpr_ws.palette import (
    CABLE_PALETTE,
    LAMBDA_COLOR,
    POLYGON_ALPHA,
    POLYGON_COLOR,
    cable_color,
    polygon_view,
    rgba,
)

__all__ = [
    "CABLE_PALETTE",
    "VIEW_PAD",
    "cable_color",
    "clip_line",
    "line_foot",
    "polygon_figure",
    "polygon_view",
    "tensions_figure",
]

POLYGON_FILL = rgba(POLYGON_COLOR, POLYGON_ALPHA)
"""Fill of the feasible polygon (plotly colour)."""

VIEW_PAD = 0.3
"""Margin of the Release tab's lambda-space view, as a fraction of its extent [-]
(:func:`cdpr_ws.palette.polygon_view`)."""


def line_foot(normal: np.ndarray, offset: float) -> np.ndarray:
    """The point of the line ``normal . lam = offset`` nearest the origin (2,) [N]."""
    n = np.asarray(normal, dtype=float)
    return n * (float(offset) / float(n @ n))


def clip_line(normal: np.ndarray, offset: float, box: tuple) -> np.ndarray | None:
    """The part of the line ``normal . lam = offset`` inside ``box`` (x0, x1, y0, y1),
    as (2, 2) end points [N], or None when it misses the box."""
    n = np.asarray(normal, dtype=float)
    nn = float(n @ n)
    if not np.isfinite(offset) or nn == 0.0:
        return None
    p0 = n * (offset / nn)
    d = np.array([-n[1], n[0]]) / np.sqrt(nn)
    lo, hi = -np.inf, np.inf
    for k, (a, b) in enumerate(((box[0], box[1]), (box[2], box[3]))):
        if abs(d[k]) < 1e-15:
            if not a <= p0[k] <= b:
                return None
            continue
        s1, s2 = (a - p0[k]) / d[k], (b - p0[k]) / d[k]
        lo, hi = max(lo, min(s1, s2)), min(hi, max(s1, s2))
    if lo > hi:
        return None
    return np.stack([p0 + lo * d, p0 + hi * d])


def polygon_figure(poly: Any, box: tuple, *, released: int | None = None, title: str = "") -> Any:
    """The feasibility polygon of one pose in the lambda-space, as Fig. 24.

    Args:
        poly: a :class:`cdpr_ws.polygon.FeasibilityPolygon`.
        box: the view (x0, x1, y0, y1) [N] (keep it fixed along a release).
        released: the released cable 1..m, whose max line is drawn thicker.
        title: figure title.
    """
    import plotly.graph_objects as go

    fig = go.Figure()
    in_legend: set[int] = set()
    for line in poly.lines:
        seg = clip_line(line.normal, line.offset, box)
        if seg is None:
            continue
        first = line.cable not in in_legend  # one legend entry per cable
        in_legend.add(line.cable)
        is_rel = released is not None and line.cable == released and line.bound == "max"
        fig.add_trace(
            go.Scatter(
                x=seg[:, 0],
                y=seg[:, 1],
                mode="lines",
                name=f"cable {line.cable} {line.bound}",
                legendgroup=f"cable {line.cable}",
                legendgrouptitle=None,
                showlegend=first,
                line={
                    "color": cable_color(line.cable),
                    "width": 3.5 if is_rel else 1.5,
                    "dash": "solid" if line.bound == "max" else "dot",
                },
                hoverinfo="name",
            )
        )
    v = np.asarray(poly.vertices, dtype=float).reshape(-1, 2)
    if v.shape[0] >= 3:
        closed = np.vstack([v, v[:1]])
        fig.add_trace(
            go.Scatter(
                x=closed[:, 0],
                y=closed[:, 1],
                mode="lines",
                fill="toself",
                fillcolor=POLYGON_FILL,
                line={"color": POLYGON_COLOR, "width": 1},
                name="feasible polygon",
                hoverinfo="name",
            )
        )
    elif v.shape[0] > 0:  # collapsed to a segment or a point
        fig.add_trace(
            go.Scatter(
                x=v[:, 0],
                y=v[:, 1],
                mode="lines+markers",
                line={"color": POLYGON_COLOR, "width": 5},
                marker={"color": POLYGON_COLOR, "size": 8},
                name="feasible polygon",
            )
        )
    if np.all(np.isfinite(poly.lam)):
        fig.add_trace(
            go.Scatter(
                x=[float(poly.lam[0])],
                y=[float(poly.lam[1])],
                mode="markers",
                marker={"color": LAMBDA_COLOR, "size": 10},
                name="lambda*",
            )
        )
    fig.update_layout(
        title={"text": title, "font": {"size": 12}},
        margin={"l": 40, "r": 10, "t": 30, "b": 30},
        # equal scales that shrink the plot area (constrain="domain") rather than widen
        # the x range, so the lines clipped to the box reach the plot's edges
        xaxis={
            "title": "λ1 [N]",
            "range": [box[0], box[1]],
            "zeroline": False,
            "constrain": "domain",
        },
        yaxis={
            "title": "λ2 [N]",
            "range": [box[2], box[3]],
            "scaleanchor": "x",
            "scaleratio": 1,
            "zeroline": False,
            "constrain": "domain",
        },
        showlegend=False,  # the panel's cable key names the colours
    )
    return fig


def tensions_figure(traj: Any, t_now: float) -> Any:
    """Tensions tau_i(t) [N] during a release, with the released cable's bound
    t_max,k(t) and a vertical line at ``t_now`` [s], as Fig. 23.

    Args:
        traj: a :class:`cdpr_ws.release.ReleaseTrajectory`.
        t_now: the current time [s].
    """
    import plotly.graph_objects as go

    fig = go.Figure()
    for i in range(traj.m):
        fig.add_trace(
            go.Scatter(
                x=traj.t,
                y=traj.tau[:, i],
                mode="lines",
                name=f"tau {i + 1}",
                line={"color": cable_color(i + 1), "width": 2.5 if i == traj.index else 1.5},
            )
        )
    fig.add_trace(
        go.Scatter(
            x=traj.t,
            y=traj.t_max_k,
            mode="lines",
            name="t_max,k",
            line={"color": cable_color(traj.cable), "dash": "dash", "width": 1},
        )
    )
    fig.add_vline(x=float(t_now), line_width=1, line_color="#333333")
    fig.update_layout(
        margin={"l": 40, "r": 10, "t": 10, "b": 30},
        xaxis={"title": "t [s]"},
        yaxis={"title": "τ [N]"},
        showlegend=False,  # the panel's cable key names the colours
    )
    return fig
