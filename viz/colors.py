"""The tension colour scale of the viewer, and its legend.

A cable is drawn in one of three ways (see docs/viewer.md#colour-scale):

* **taut**: its tension tau_i [N] is mapped linearly from [t_min_i, t_max_i] onto
  matplotlib's perceptually uniform ``viridis`` map: dark purple at t_min, green
  half-way, yellow at t_max. Values outside the bounds are clipped to the ends;
* **slack**: tau_i below :data:`SLACK_TENSION` [N] (the cable carries almost
  nothing, for example a released cable) is light grey, :data:`SLACK_COLOR`;
* **infeasible**: when no tension vector within the bounds balances the platform
  (``found`` is False) every cable is red, :data:`INFEASIBLE_COLOR`, a hue that
  viridis never takes.
"""

from __future__ import annotations

import html
from functools import lru_cache

import numpy as np

from cdpr_ws.palette import MIN_TENSION_CMAP, RELEASABLE_CMAP, hex_color

__all__ = [
    "COLORMAP",
    "INFEASIBLE_COLOR",
    "SLACK_COLOR",
    "SLACK_TENSION",
    "cable_states",
    "colormap_colors",
    "discrete_legend_html",
    "display_colors",
    "gradient_legend_html",
    "layer_key_html",
    "legend_html",
    "min_tension_colors",
    "releasable_colors",
    "tension_colors",
    "tension_fraction",
]

COLORMAP = "viridis"
"""Name of the matplotlib colour map of taut cables."""

SLACK_TENSION = 0.5
"""A cable with a tension below this value [N] is drawn as slack."""

SLACK_COLOR = (190, 190, 190)
"""RGB of a slack cable (light grey)."""

INFEASIBLE_COLOR = (230, 30, 45)
"""RGB of every cable when the pose has no feasible tension distribution (red)."""

_LUT_SIZE = 256


@lru_cache(maxsize=8)
def _lut(name: str = COLORMAP) -> np.ndarray:
    """The matplotlib colour map ``name`` sampled at 256 points, (256, 3) uint8 sRGB."""
    from matplotlib import colormaps

    rgba = colormaps[name](np.linspace(0.0, 1.0, _LUT_SIZE))
    return np.round(rgba[:, :3] * 255.0).astype(np.uint8)


def colormap_colors(name: str, fraction: np.ndarray) -> np.ndarray:
    """sRGB colours (K, 3) uint8 of the matplotlib map ``name`` at ``fraction`` (K,) in
    [0, 1] (clipped; NaN counts as 0)."""
    frac = np.clip(np.nan_to_num(np.asarray(fraction, dtype=float), nan=0.0), 0.0, 1.0)
    idx = np.round(frac * (_LUT_SIZE - 1)).astype(int)
    return _lut(name)[idx]


def releasable_colors(count: np.ndarray, m: int) -> np.ndarray:
    """Release-map colours (K, 3) uint8 of the releasable-cable counts ``count`` (K,) of
    an m-cable robot: :data:`cdpr_ws.palette.RELEASABLE_CMAP` at count / m (m + 1
    discrete colours)."""
    return colormap_colors(RELEASABLE_CMAP, np.asarray(count, dtype=float) / float(m))


def min_tension_colors(value: np.ndarray, t_max_k: float) -> np.ndarray:
    """Release-map colours (K, 3) uint8 of ``min_tension_k`` values (K,) [N] on
    [0, t_max_k] [N] (:data:`cdpr_ws.palette.MIN_TENSION_CMAP`)."""
    return colormap_colors(MIN_TENSION_CMAP, np.asarray(value, dtype=float) / float(t_max_k))


_SWATCH = (
    "display:inline-block;width:14px;height:10px;margin:0 3px 0 8px;"
    "vertical-align:middle;border-radius:2px;background:{}"
)


def discrete_legend_html(title: str, labels: list[str], rgb: np.ndarray) -> str:
    """An HTML legend of one swatch per class: ``labels`` (K,) and sRGB ``rgb`` (K, 3)."""
    items = "".join(
        f'<span style="white-space:nowrap"><span style="{_SWATCH.format(hex_color(c))}">'
        f"</span>{html.escape(lab)}</span> "
        for lab, c in zip(labels, rgb, strict=True)
    )
    return (
        '<div style="font-size:0.8em;padding:2px 8px" class="cdpr-map-legend">'
        f"<div><b>{html.escape(title)}</b></div><div>{items}</div></div>"
    )


def layer_key_html(
    layers: list[tuple[str, tuple[int, int, int]]],
    comparison: list[tuple[str, tuple[int, int, int]]] | None = None,
) -> str:
    """The colour key of the drawn layers: one swatch per ``(name, rgb)`` of ``layers``,
    then the comparison's parts (``comparison``, same form) under their own title."""
    parts = []
    if layers:
        names = [n for n, _ in layers]
        parts.append(discrete_legend_html("Layers", names, np.array([c for _, c in layers])))
    if comparison:
        names = [n for n, _ in comparison]
        parts.append(
            discrete_legend_html("Comparison", names, np.array([c for _, c in comparison]))
        )
    return '<div class="cdpr-layer-key">' + "".join(parts) + "</div>"


def gradient_legend_html(title: str, cmap: str, lo: float, hi: float, unit: str) -> str:
    """An HTML legend of a continuous map ``cmap`` from ``lo`` to ``hi`` [unit]."""
    idx = np.round(np.linspace(0, _LUT_SIZE - 1, 9)).astype(int)
    lut = _lut(cmap)
    stops = ", ".join(f"{hex_color(lut[i])} {100.0 * k / 8:.1f}%" for k, i in enumerate(idx))
    ticks = "".join(
        f"<span>{v:g}</span>" for v in (round(lo, 3), round(0.5 * (lo + hi), 3), round(hi, 3))
    )
    return (
        '<div style="font-size:0.8em;padding:2px 8px" class="cdpr-map-legend">'
        f"<div><b>{html.escape(title)}</b> [{html.escape(unit)}]</div>"
        '<div style="height:12px;border-radius:3px;'
        f'background:linear-gradient(to right, {stops})"></div>'
        f'<div style="display:flex;justify-content:space-between">{ticks}</div></div>'
    )


def tension_fraction(tau: np.ndarray, t_min: np.ndarray, t_max: np.ndarray) -> np.ndarray:
    """Position of each tension on the scale, (tau - t_min) / (t_max - t_min) clipped to
    [0, 1]; NaN where tau is NaN.

    Args:
        tau: tensions (m,) [N]; t_min, t_max: bounds (m,) [N] (t_max finite).
    """
    tau = np.asarray(tau, dtype=float)
    lo = np.broadcast_to(np.asarray(t_min, dtype=float), tau.shape)
    hi = np.broadcast_to(np.asarray(t_max, dtype=float), tau.shape)
    span = np.where(np.isfinite(hi) & (hi > lo), hi - lo, 1.0)
    with np.errstate(invalid="ignore"):
        return np.clip((tau - lo) / span, 0.0, 1.0)


def cable_states(tau: np.ndarray, found: bool) -> list[str]:
    """Per cable ``"taut"``, ``"slack"`` or ``"infeasible"`` (see the module docstring)."""
    tau = np.asarray(tau, dtype=float)
    if not found or not np.all(np.isfinite(tau)):
        return ["infeasible"] * tau.shape[0]
    return ["slack" if t < SLACK_TENSION else "taut" for t in tau]


def tension_colors(
    tau: np.ndarray, t_min: np.ndarray, t_max: np.ndarray, found: bool
) -> np.ndarray:
    """RGB colour of each cable, (m, 3) uint8, on the scale of the module docstring.

    Args:
        tau: tensions (m,) [N]; NaN entries count as infeasible.
        t_min, t_max: tension bounds (m,) [N].
        found: a feasible tension distribution exists at this pose.
    """
    tau = np.asarray(tau, dtype=float)
    states = cable_states(tau, found)
    frac = tension_fraction(np.nan_to_num(tau, nan=0.0), t_min, t_max)
    idx = np.clip(np.round(frac * (_LUT_SIZE - 1)).astype(int), 0, _LUT_SIZE - 1)
    out = _lut()[idx].copy()
    for i, s in enumerate(states):
        if s == "slack":
            out[i] = SLACK_COLOR
        elif s == "infeasible":
            out[i] = INFEASIBLE_COLOR
    return out


def display_colors(rgb: np.ndarray) -> np.ndarray:
    """sRGB colours (..., 3) uint8 converted to the linear values viser's line-segment
    colours expect (three.js treats those vertex colours as linear and encodes them to
    sRGB on output; without this a cable would look lighter than its legend entry).

    Only for line segments: viser draws point-cloud colours as given (sRGB), and a
    mesh's colour is an sRGB material colour, so layers get the palette unchanged."""
    c = np.asarray(rgb, dtype=float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.round(lin * 255.0).astype(np.uint8)


def legend_html(t_min: np.ndarray, t_max: np.ndarray, title: str = "Cable tension") -> str:
    """An HTML legend: the gradient bar from t_min to t_max [N] plus the slack and
    infeasible swatches.

    Args:
        t_min, t_max: the tension bounds (m,) [N]. When they differ between cables the
            bar is labelled with each cable's own bounds, t_min,i and t_max,i.
    """
    lo = np.atleast_1d(np.asarray(t_min, dtype=float))
    hi = np.atleast_1d(np.asarray(t_max, dtype=float))
    idx = np.round(np.linspace(0, _LUT_SIZE - 1, 9)).astype(int)
    stops = ", ".join(f"{hex_color(_lut()[i])} {100.0 * k / 8:.1f}%" for k, i in enumerate(idx))
    if np.ptp(lo) == 0 and np.ptp(hi) == 0:
        labels = (f"{lo[0]:g}", f"{0.5 * (lo[0] + hi[0]):g}", f"{hi[0]:g}")
    else:
        labels = ("t_min,i", "(t_min,i + t_max,i) / 2", "t_max,i")
    swatch = (
        "display:inline-block;width:14px;height:10px;margin:0 4px 0 8px;"
        "vertical-align:middle;border-radius:2px;background:{}"
    )
    ticks = "".join(f"<span>{html.escape(t)}</span>" for t in labels)
    return (
        '<div style="font-size:0.8em;padding:2px 8px" class="cdpr-legend">'
        f"<div><b>{html.escape(title)}</b> [N]</div>"
        '<div style="height:12px;border-radius:3px;'
        f'background:linear-gradient(to right, {stops})"></div>'
        f'<div style="display:flex;justify-content:space-between">{ticks}</div>'
        f'<div><span style="{swatch.format(hex_color(SLACK_COLOR))}"></span>'
        f"slack (&lt; {SLACK_TENSION:g} N)"
        f'<span style="{swatch.format(hex_color(INFEASIBLE_COLOR))}"></span>infeasible pose'
        "</div></div>"
    )
