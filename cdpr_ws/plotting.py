"""Matplotlib helpers: feasibility polygons (paper Fig. 24), release tensions (Fig. 23),
and an animation of the polygon during a release.

matplotlib is imported inside the functions (never at import time). Figures are built
with ``matplotlib.figure.Figure`` (no pyplot, no GUI backend needed); pass ``ax=`` to
draw into an axes of your own. Files are written atomically
(:func:`cdpr_ws.io.atomic_path`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .extras import require
from .io import atomic_path
from .palette import (
    LAMBDA_COLOR,
    OUTSIDE_COLOR,
    POLYGON_ALPHA,
    POLYGON_COLOR,
    RESCUE_COLORS,
    RESCUE_NEVER_COLOR,
    cable_color,
    polygon_view,
    rescue_class,
    rescue_labels,
)

__all__ = [
    "animate_release",
    "cable_color",
    "plot_polygon",
    "plot_polygons",
    "plot_release_tensions",
    "plot_rescue_slices",
    "polygon_view",
    "rescue_slice",
    "save_figure",
]


def _new_figure(figsize: tuple[float, float]) -> Any:
    require("matplotlib", "plotting")  # MissingExtraError: install cdpr-ws[plot]
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_polygon(
    poly: Any,
    ax: Any = None,
    *,
    view: Sequence[float] | None = None,
    title: str | None = None,
    released: int | None = None,
    legend: bool = True,
) -> Any:
    """Draw a :class:`~cdpr_ws.polygon.FeasibilityPolygon` as in the paper's Fig. 24.

    The 2m constraint lines are paired by colour per cable, solid for the max bound and
    dotted for the min bound; the polygon is filled green (a segment is drawn as a thick
    green line, a point as a green marker); lambda* is the blue dot.

    Args:
        poly: the polygon.
        ax: matplotlib axes; default a new figure's.
        view: (x0, x1, y0, y1) [N]; default :func:`polygon_view`.
        title: axes title.
        released: a cable number whose lines are drawn thicker.
        legend: add a legend (one entry per cable, plus polygon and lambda*).

    Returns:
        The axes.
    """
    if ax is None:
        ax = _new_figure((5.5, 5.0)).add_subplot()
    x0, x1, y0, y1 = view if view is not None else polygon_view(poly)
    span = max(x1 - x0, y1 - y0)
    for line in poly.lines:
        if not line.finite:
            continue
        a, c = line.normal, line.offset
        foot = a * (c / float(a @ a))
        d = np.array([-a[1], a[0]]) / np.hypot(a[0], a[1])
        centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        # a chord long enough to cross the view box wherever the foot is
        reach = np.linalg.norm(foot - centre) + 2.0 * span
        p = np.stack([foot - reach * d, foot + reach * d])
        ax.plot(
            p[:, 0],
            p[:, 1],
            color=cable_color(line.cable),
            linestyle="-" if line.bound == "max" else ":",
            linewidth=2.2 if line.cable == released else 1.2,
            label=f"cable {line.cable}" if line.bound == "max" else None,
        )
    v = poly.vertices
    if poly.dimension == 2:
        ax.fill(
            v[:, 0], v[:, 1], color=POLYGON_COLOR, alpha=POLYGON_ALPHA, label="feasible polygon"
        )
    elif poly.dimension == 1:
        ax.plot(v[:, 0], v[:, 1], color=POLYGON_COLOR, linewidth=5, label="feasible segment")
    elif poly.dimension == 0:
        ax.plot(v[:, 0], v[:, 1], "o", color=POLYGON_COLOR, markersize=10, label="feasible point")
    if not poly.empty:
        ax.plot(
            [poly.lam[0]],
            [poly.lam[1]],
            "o",
            color=LAMBDA_COLOR,
            markersize=7,
            zorder=5,
            label=r"$\lambda^*$ (min $\|\tau\|^2$)",
        )
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel(r"$\lambda_1$ [N]")
    ax.set_ylabel(r"$\lambda_2$ [N]")
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(fontsize=7, loc="upper right", framealpha=0.85)
    return ax


def plot_polygons(
    polys: Sequence[Any],
    titles: Sequence[str] | None = None,
    *,
    released: int | None = None,
    same_view: bool = False,
) -> Any:
    """A row of polygons (Fig. 24 a, b, c); returns the Figure.

    ``same_view`` uses one view box for all (as in an animation); otherwise each
    polygon gets its own.
    """
    n = len(polys)
    fig = _new_figure((4.6 * n, 4.6))
    axes = fig.subplots(1, n, squeeze=False)[0]
    view = polygon_view(list(polys)) if same_view else None
    for i, (ax, p) in enumerate(zip(axes, polys, strict=True)):
        plot_polygon(
            p,
            ax,
            view=view,
            title=None if titles is None else titles[i],
            released=released,
            legend=False,
        )
    # One legend for the row, below the panels: inside an axes it can hide a polygon
    # that has collapsed to a point or a segment (a partial release) and lambda*.
    handles: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    if handles:
        fig.legend(
            list(handles.values()),
            list(handles.keys()),
            loc="outside lower center",
            ncol=min(len(handles), 6),
            fontsize=7,
            framealpha=0.85,
        )
    return fig


def plot_release_tensions(
    traj: Any, ax: Any = None, *, instants: Sequence[float] = (), labels: Sequence[str] = ()
) -> Any:
    """The tensions tau_i(t) during a release, with t_max,k(t) (paper Fig. 23).

    Args:
        traj: a :class:`~cdpr_ws.release.ReleaseTrajectory`.
        ax: axes; default a new figure's.
        instants: times [s] to mark with vertical lines (the Fig. 24 instants).
        labels: their labels (default t1, t2, ...).

    Returns:
        The axes.
    """
    if ax is None:
        ax = _new_figure((8.0, 4.5)).add_subplot()
    for i in range(traj.m):
        ax.plot(
            traj.t,
            traj.tau[:, i],
            color=cable_color(i + 1),
            linewidth=2.0 if i == traj.index else 1.3,
            label=rf"$\tau_{{{i + 1}}}$",
        )
    ax.plot(
        traj.t,
        traj.t_max_k,
        "--",
        color=cable_color(traj.cable),
        linewidth=1.0,
        label=rf"$t_{{max,{traj.cable}}}(t)$",
    )
    if not traj.found_all:
        bad = ~traj.found
        ax.fill_between(
            traj.t, 0, 1, where=bad, color="0.85", transform=ax.get_xaxis_transform(), zorder=0
        )
    for j, t in enumerate(instants):
        lab = labels[j] if j < len(labels) else f"t{j + 1}"
        ax.axvline(t, color="0.3", linestyle=":", linewidth=1.0)
        ax.annotate(
            lab,
            (t, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, -12),
            textcoords="offset points",
            fontsize=9,
        )
    top = np.nanmax(traj.tau) if np.any(traj.found) else float(traj.t_max.max())
    ax.set_ylim(-1.0, 1.15 * top + 1.0)
    ax.set_xlim(traj.t[0], traj.t[-1])
    ax.set_xlabel("time since the collision t [s]")
    ax.set_ylabel("cable tension [N]")
    ax.set_title(f"release of cable {traj.cable} ({traj.profile.name} profile)")
    ax.legend(fontsize=8, ncol=2, loc="upper right", framealpha=0.85)
    ax.grid(alpha=0.3)
    return ax


def save_figure(fig: Any, path: str | Path, dpi: int = 130) -> Path:
    """Save a Figure atomically; the format follows the file suffix."""
    path = Path(path)
    suffix = path.suffix or ".png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=suffix.lstrip("."))
    return path


def animate_release(
    traj: Any,
    path: str | Path,
    *,
    frames: int = 60,
    fps: int = 12,
    dpi: int = 80,
    end_t: float | None = None,
) -> Path:
    """Write an animated GIF of the feasibility polygon during a release.

    Frames are evenly spaced samples of ``traj`` up to ``end_t`` [s] (default the end
    of the rise, where the cable is fully released; the whole trajectory if it holds
    no rise). The view box is fixed (the nominal polygon's), so the max line of the
    released cable is seen sliding onto its min line. Uses matplotlib.animation with
    Pillow's GIF writer; written atomically.

    Returns:
        The path written.
    """
    require("matplotlib", "animate_release")  # MissingExtraError: install cdpr-ws[plot]
    require("PIL", "animate_release")
    from matplotlib.animation import FuncAnimation, PillowWriter

    path = Path(path)
    if end_t is None:
        end_t = traj.profile.rise
    last = int(np.searchsorted(traj.t, end_t + 1e-12))
    last = max(min(last, traj.samples), 1)
    idx = np.unique(np.linspace(0, last - 1, max(2, int(frames))).round().astype(int))
    polys = [traj.polygon(int(i)) for i in idx]
    view = polygon_view(polys)
    fig = _new_figure((5.5, 5.0))
    ax = fig.add_subplot()

    def draw(f: int) -> list:
        ax.clear()
        i = int(idx[f])
        p = polys[f]
        plot_polygon(
            p,
            ax,
            view=view,
            released=traj.cable,
            legend=True,
            title=(
                f"t = {traj.t[i] * 1000:.0f} ms, t_max,{traj.cable} = {traj.t_max_k[i]:.1f} N"
                + ("" if p.found else " (infeasible)")
            ),
        )
        return []

    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    with atomic_path(path) as tmp:
        anim.save(tmp, writer=PillowWriter(fps=fps), dpi=dpi)
    return path


def rescue_slice(res: Any, z: float, cable: int | None = None) -> dict[str, Any]:
    """What :func:`plot_rescue_slices` draws on the grid plane nearest ``z`` [m]: ``z``
    (the plane's height [m]), ``times`` (nx, ny) [s] (the cable's, or the worst over the
    cables for None; NaN outside the SFW), ``classes`` (nx, ny) (:func:`rescue_class`,
    -1 outside the SFW) and ``n`` (the SFW points of the plane)."""
    zs = res.grid.axes()[2]
    iz = int(np.argmin(np.abs(zs - float(z))))
    full = res.rescue_worst() if cable is None else _rescue_of(res, cable)
    sfw = res.mask("sfw")[:, :, iz]
    times = np.where(sfw, full[:, :, iz].astype(float), np.nan)
    return {"z": float(zs[iz]), "times": times, "classes": rescue_class(times), "n": int(sfw.sum())}


def _rescue_of(res: Any, cable: int) -> np.ndarray:
    if res.rescue_time is None:
        res.rescue_worst()  # raises the InputError that says how to compute one
    if isinstance(cable, bool) or not 1 <= int(cable) <= res.m:
        raise InputError(f"cable: no cable {cable!r}; cables are numbered 1..{res.m}")
    return res.rescue_time[int(cable) - 1]


def plot_rescue_slices(
    res: Any, zs: Sequence[float] | None = None, cable: int | None = None
) -> Any:
    """The rescue-time map of a workspace result as z-slices (issue 22 §7): one panel per
    height of ``zs`` [m] (default: three heights across the grid), coloured by the
    discrete classes of :data:`cdpr_ws.palette.RESCUE_BINS` (a labelled colour bar in
    s, "never" for a hand no release frees), points outside the SFW light grey and
    hatched; x and y in m; each panel names its z and its n (SFW points). ``cable``
    1..m, or None for the worst over the cables. Returns a matplotlib Figure; the
    numbers it draws are :func:`rescue_slice`'s."""
    from matplotlib.collections import PatchCollection
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch, Rectangle

    g = res.grid
    if zs is None:
        axis = g.axes()[2]
        zs = [float(axis[i]) for i in np.unique(np.linspace(0, len(axis) - 1, 5)[1:4].astype(int))]
    zs = list(zs)
    fig = _new_figure((3.6 * len(zs) + 1.6, 3.9))
    axes = fig.subplots(1, len(zs), squeeze=False)[0]
    colors = [*RESCUE_COLORS, RESCUE_NEVER_COLOR]
    cmap = ListedColormap(colors).with_extremes(bad=OUTSIDE_COLOR)
    norm = BoundaryNorm(np.arange(len(colors) + 1) - 0.5, len(colors))
    xs, ys, _ = g.axes()
    half = g.step / 2
    extent = (xs[0] - half, xs[-1] + half, ys[0] - half, ys[-1] + half)
    image = None
    for ax, z in zip(axes, zs, strict=True):
        sl = rescue_slice(res, z, cable)
        cls = np.ma.masked_less(sl["classes"].astype(float), 0)
        image = ax.imshow(
            cls.T, origin="lower", extent=extent, cmap=cmap, norm=norm, interpolation="nearest"
        )
        out_ij = np.argwhere(sl["classes"] < 0)
        rects = [Rectangle((xs[i] - half, ys[j] - half), g.step, g.step) for i, j in out_ij]
        ax.add_collection(
            PatchCollection(
                rects, facecolor="none", edgecolor="#8c8c8c", hatch="///", linewidth=0.0
            )
        )
        ax.set_title(f"z = {sl['z']:.2f} m, n = {sl['n']} SFW points", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    bar = fig.colorbar(image, ax=list(axes), ticks=np.arange(len(colors)), shrink=0.85)
    bar.ax.set_yticklabels(rescue_labels(), fontsize=7)
    bar.set_label("time to free the hand [s]")
    info = res.rescue or {}
    who = "worst over the cables" if cable is None else f"cable {int(cable)}"
    fig.suptitle(
        f"Rescue time, {who} ({info.get('criterion', '?')}, retreat {info.get('retreat', '?')})",
        fontsize=10,
    )
    fig.legend(
        handles=[Patch(facecolor=OUTSIDE_COLOR, hatch="///", label="outside the SFW")],
        loc="lower left",
        fontsize=7,
    )
    return fig
