"""The look shared by the matplotlib plots (:mod:`cdpr_ws.plotting`) and the browser
viewer (``cdpr_ws_viz``): the cable palette, the lambda-space colours, the workspace
layer colours, and the view box of a lambda-space figure.

Pure Python and numpy: no matplotlib, plotly or viser import, so both sides (and
studies) can use it. Colours are ``"#rrggbb"`` strings, which matplotlib and plotly
both accept; the workspace layers are RGB tuples, which viser wants.
docs/viewer.md ("Colours") lists them.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "CABLE_PALETTE",
    "COMPARE_COLORS",
    "COUNT_COLORS",
    "LAMBDA_COLOR",
    "LAYER_COLORS",
    "MIN_TENSION_CMAP",
    "OUTSIDE_COLOR",
    "POLYGON_ALPHA",
    "POLYGON_COLOR",
    "RELEASABLE_CMAP",
    "RESCUE_BINS",
    "RESCUE_COLORS",
    "RESCUE_NEVER_COLOR",
    "cable_color",
    "hex_color",
    "polygon_view",
    "rescue_class",
    "rescue_labels",
    "rgb",
    "rgba",
]

CABLE_PALETTE = (
    "#d62728",  # red (matplotlib tab:red)
    "#ff7f0e",  # orange
    "#9467bd",  # purple
    "#8c564b",  # brown
    "#e377c2",  # pink
    "#7f7f7f",  # grey
    "#bcbd22",  # olive
    "#17becf",  # cyan
    "#000000",  # black
    "#ffd700",  # gold
    "#000080",  # navy
    "#008080",  # teal
)
"""Colour of cable 1, 2, ... (cable 1 red, as in the paper's Fig. 24); it repeats after
12 cables."""

POLYGON_COLOR = "#2ca02c"
"""The feasible polygon in the lambda-space (green, matplotlib tab:green)."""

POLYGON_ALPHA = 0.45
"""Opacity of the polygon's fill [-]."""

LAMBDA_COLOR = "#1f77b4"
"""lambda*, the minimum-norm point (blue, matplotlib tab:blue)."""

LAYER_COLORS: dict[str, tuple[int, int, int]] = {
    "sfw": (44, 160, 44),  # green
    "pinv": (31, 119, 180),  # blue
    "rsfw_k": (255, 127, 14),  # orange
    "release_safe": (148, 103, 189),  # purple
}
"""RGB (sRGB) of each workspace layer of the viewer (points and meshes)."""

COMPARE_COLORS: dict[str, tuple[int, int, int]] = {
    "only_a": (23, 190, 207),  # cyan (tab:cyan)
    "only_b": (227, 119, 194),  # pink (tab:pink)
    "both": (127, 127, 127),  # grey
}
"""RGB of the parts of a comparison of two designs' sets: only in A, only in B, both."""

RELEASABLE_CMAP = "viridis"
"""matplotlib colour map of the release map's releasable-cable count: count c of m
cables is drawn at c / m (0 dark purple, m yellow), a discrete scale of m + 1 colours."""

COUNT_COLORS = (
    "#67000d",  # 0: dark red
    "#d62728",  # 1: red
    "#ff7f0e",  # 2: orange
    "#bcbd22",  # 3: olive
    "#2ca02c",  # 4: green
    "#17becf",  # 5: cyan
    "#1f77b4",  # 6: blue
    "#9467bd",  # 7: purple
    "#e377c2",  # 8: pink
    "#8c564b",  # 9: brown
    "#000080",  # 10: navy
    "#ffd700",  # 11: gold
    "#000000",  # 12: black
)
"""One distinct colour per count 0, 1, 2, ... (releasable cables per point in the design
report's maps): neighbouring counts never share a hue, unlike a sequential map."""

OUTSIDE_COLOR = "#d9d9d9"
"""Points outside the SFW in the design report's maps (light grey): not a count."""

MIN_TENSION_CMAP = "magma_r"
"""matplotlib colour map of ``min_tension_k`` [N], the lowest tension cable k can be
brought down to: 0 N (light, fully releasable) to t_max,k (dark)."""


RESCUE_BINS = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
"""Upper edges [s] of the rescue-time classes (the map is discrete): < 0.05 s, 0.05-0.1,
0.1-0.2, 0.2-0.5 (the ISO/TS 15066 transient), 0.5-1, 1-2, 2-5, >= 5 s; a hand that no
release frees ("never", inf) is a class of its own."""

RESCUE_COLORS = (
    "#1a9850",
    "#66bd63",
    "#a6d96a",
    "#d9ef8b",
    "#fee08b",
    "#fdae61",
    "#f46d43",
    "#d73027",
)
"""One colour per finite rescue-time class of :data:`RESCUE_BINS` (ColorBrewer RdYlGn,
reversed: green is fast, red slow)."""

RESCUE_NEVER_COLOR = "#3f007d"
"""The "never freed" class (dark purple, apart from the red end of the scale)."""


def rescue_class(time: Any) -> np.ndarray:
    """Class index of rescue times [s] (any shape): 0..len(RESCUE_BINS) for the finite
    classes, len(RESCUE_BINS) + 1 for inf ("never"); NaN (no value) is -1."""
    t = np.asarray(time, dtype=float)
    out = np.searchsorted(np.asarray(RESCUE_BINS), t, side="right").astype(int)
    out = np.where(np.isinf(t), len(RESCUE_BINS) + 1, out)
    return np.where(np.isnan(t), -1, out)


def rescue_labels() -> list[str]:
    """The label of every rescue-time class, in order, units included."""
    b = RESCUE_BINS
    labels = [f"< {b[0]:g} s"]
    labels += [f"{lo:g}-{hi:g} s" for lo, hi in itertools.pairwise(b)]
    return [*labels, f">= {b[-1]:g} s", "never"]


def cable_color(cable: int) -> str:
    """The colour of cable 1..m (numbered from 1, as the user sees it)."""
    return CABLE_PALETTE[(int(cable) - 1) % len(CABLE_PALETTE)]


def rgb(color: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` -> (r, g, b), each 0..255."""
    h = color.lstrip("#")
    if len(h) != 6:
        raise ValueError(f"not a #rrggbb colour: {color!r}")
    return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))


def hex_color(color: tuple[int, int, int] | np.ndarray) -> str:
    """(r, g, b), each 0..255 -> ``"#rrggbb"``."""
    r, g, b = (int(v) for v in color)
    return f"#{r:02x}{g:02x}{b:02x}"


def rgba(color: str, alpha: float) -> str:
    """``"#rrggbb"`` and an opacity [-] -> a CSS ``"rgba(r, g, b, a)"`` string."""
    r, g, b = rgb(color)
    return f"rgba({r}, {g}, {b}, {alpha:g})"


def polygon_view(
    polygons: Any,
    extra: np.ndarray | None = None,
    pad: float = 0.25,
    min_half: float = 2.0,
) -> tuple[float, float, float, float]:
    """A square view box (x0, x1, y0, y1) [N] in the lambda-space.

    It holds every polygon's vertices and finite lambda*, the origin and the ``extra``
    points (K, 2) [N]; its half side is the larger half extent of those points times
    ``1 + 2 pad``, and at least ``min_half`` [N]. Equal scales on both axes.

    Args:
        polygons: one :class:`~cdpr_ws.polygon.FeasibilityPolygon` or a sequence of them
            (anything with ``vertices`` (V, 2) and ``lam`` (2,)).
        extra: more points to hold, (K, 2) [N].
        pad: margin, as a fraction of the points' extent on each side [-].
        min_half: smallest half side [N].
    """
    if not isinstance(polygons, Sequence):
        polygons = [polygons]
    pts = [np.zeros((1, 2))]
    if extra is not None:
        pts.append(np.asarray(extra, dtype=float).reshape(-1, 2))
    for p in polygons:
        v = np.asarray(p.vertices, dtype=float).reshape(-1, 2)
        pts.append(v[np.all(np.isfinite(v), axis=1)])
        lam = np.asarray(p.lam, dtype=float).reshape(2)
        if np.all(np.isfinite(lam)):
            pts.append(lam[None])
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = max(float(np.max(0.5 * (hi - lo))) * (1.0 + 2.0 * pad), float(min_half))
    return (
        float(centre[0] - half),
        float(centre[0] + half),
        float(centre[1] - half),
        float(centre[1] + half),
    )
