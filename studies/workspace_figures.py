"""Paper Fig. 12 and Fig. 21: the static feasible workspaces of CRAFT, plus the release map.

Computes CRAFT's workspace on the default box (exit-point footprint, z from 0 to the
lowest exit point) at ``--step`` (default 0.05 m), zero orientation, under gravity, and
writes into ``--out`` (default ``out/workspace_figures/``):

* ``fig12_sfw_pinv.png``: Fig. 12, the SFW (purple) and its pseudo-inverse part, where
  lam = 0 already gives feasible tensions (green): a 3-D view of the boundary points and
  horizontal slices;
* ``fig21_sfw_rsfw1.png``: Fig. 21, (a) the SFW and (b) the RSFW of cable 1 (t_max,1 =
  0), cable 1's exit point in red; 3-D views and slices;
* ``release_map.png``: (new) per slice, the number of releasable cables and the
  smallest tension cable 1 can be brought to (min_tension_1);
* ``workspace_figures.json``: the volumes, counts and fractions the figures show, the
  releasable histogram, the most common sets of releasable cables, per-slice counts,
  and the convergence of the volumes with the step (0.2, 0.1, 0.05 m by default).

Usage::

    python3 studies/workspace_figures.py [--step 0.05] [--out DIR] [--slices Z ...]
        [--convergence 0.2 0.1 0.05]
"""

from __future__ import annotations

import argparse
import json
import os
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from scipy.ndimage import binary_erosion

from cdpr_ws import load_robot
from cdpr_ws.palette import MIN_TENSION_CMAP, RELEASABLE_CMAP
from cdpr_ws.plotting import cable_color, save_figure
from cdpr_ws.workspace import Grid, WorkspaceResult, compute_workspace

SFW_COLOR = "#8e44ad"  # purple, as in the paper's Fig. 12
PINV_COLOR = "#27ae60"  # green
RSFW_COLOR = "#e67e22"
MAX_SCATTER = 12_000  # boundary points drawn per set in the 3-D views


def shell(mask: np.ndarray) -> np.ndarray:
    """Points of the mask with a 6-neighbour outside it (the boundary layer)."""
    return mask & ~binary_erosion(mask, border_value=0)


def _scatter(ax: Any, res: WorkspaceResult, mask: np.ndarray, color: str, label: str) -> int:
    idx = np.argwhere(shell(mask))
    if len(idx) > MAX_SCATTER:
        idx = idx[np.random.default_rng(0).choice(len(idx), MAX_SCATTER, replace=False)]
    p = res.grid.box_min + res.grid.step * idx
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=2.0, c=color, alpha=0.6, label=label, lw=0)
    return len(idx)


def _frame(ax: Any, robot: Any, highlight: int | None = None) -> None:
    a = robot.a
    for i in range(robot.m):
        color = cable_color(i + 1) if highlight == i + 1 else "0.3"
        ax.scatter(*a[i], c=color, s=40 if highlight == i + 1 else 12, marker="o")
        ax.text(*a[i], f" {i + 1}", fontsize=7, color=color)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_box_aspect(np.ptp(np.vstack([a, [a[0, 0], a[0, 1], 0]]), axis=0))


def slice_index(res: WorkspaceResult, z: float) -> int:
    """Index of the grid layer nearest to height z [m]."""
    zs = res.grid.axes()[2]
    return int(np.argmin(np.abs(zs - z)))


def _slice_panel(
    ax: Any,
    res: WorkspaceResult,
    layers: list[tuple[np.ndarray, str]],
    iz: int,
    colors: list[str],
) -> dict[str, int]:
    """Categorical image of z layer iz: 0 outside, then one colour per nested layer;
    returns the number of points of each layer in the slice."""
    g = res.grid
    xs, ys, zs = g.axes()
    img = np.zeros(g.shape[:2], dtype=int)
    for level, (mask, _) in enumerate(layers, start=1):
        img[mask[:, :, iz]] = level
    cmap = ListedColormap(["#f4f4f4", *colors])
    half = g.step / 2
    ax.imshow(
        img.T,
        origin="lower",
        extent=(xs[0] - half, xs[-1] + half, ys[0] - half, ys[-1] + half),
        cmap=cmap,
        vmin=0,
        vmax=len(layers),
        interpolation="nearest",
    )
    ax.set_title(f"z = {zs[iz]:.2f} m", fontsize=9)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    return {name: int(np.count_nonzero(mask[:, :, iz])) for mask, name in layers}


def figure12(res: WorkspaceResult, robot: Any, slices: list[float], out: Path) -> dict:
    sfw, pinv = res.mask("sfw"), res.mask("pinv")
    fig = plt.figure(figsize=(13, 6.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    drawn = {
        "sfw_not_pinv": _scatter(ax, res, sfw & ~pinv, SFW_COLOR, "SFW, lam != 0 needed"),
        "pinv": _scatter(ax, res, pinv, PINV_COLOR, "pinv (lam = 0 feasible)"),
    }
    _frame(ax, robot)
    ax.set_title(
        f"Fig. 12: SFW {res.volume('sfw'):.2f} m³, pinv {res.volume('pinv'):.2f} m³ "
        f"({100 * res.fraction('pinv'):.0f} %)",
        fontsize=10,
    )
    ax.legend(loc="upper left", fontsize=8, markerscale=8)
    per_slice = {}
    for q, z in enumerate(slices[:4]):
        iz = slice_index(res, z)
        sub = fig.add_axes((0.52 + 0.24 * (q % 2), 0.53 - 0.47 * (q // 2), 0.22, 0.40))
        per_slice[f"{res.grid.axes()[2][iz]:.3f}"] = _slice_panel(
            sub, res, [(sfw, "sfw"), (pinv, "pinv")], iz, [SFW_COLOR, PINV_COLOR]
        )
    save_figure(fig, out / "fig12_sfw_pinv.png")
    plt.close(fig)
    return {"drawn_boundary_points": drawn, "slices": per_slice}


def figure21(res: WorkspaceResult, robot: Any, slices: list[float], out: Path) -> dict:
    sfw, rsfw = res.mask("sfw"), res.mask("rsfw_1")
    fig = plt.figure(figsize=(13, 9))
    drawn = {}
    for col, (mask, color, title, key) in enumerate(
        [
            (sfw, SFW_COLOR, f"(a) SFW: {res.volume('sfw'):.2f} m³", "sfw"),
            (
                rsfw,
                RSFW_COLOR,
                f"(b) RSFW, tau_1 = 0: {res.volume('rsfw_1'):.2f} m³ "
                f"({100 * res.fraction('rsfw_1'):.0f} % of the SFW)",
                "rsfw_1",
            ),
        ]
    ):
        ax = fig.add_subplot(2, 2, col + 1, projection="3d")
        drawn[key] = _scatter(ax, res, mask, color, key)
        _frame(ax, robot, highlight=1)
        ax.set_title(title, fontsize=10)
    per_slice = {}
    for q, z in enumerate(slices[:4]):
        iz = slice_index(res, z)
        sub = fig.add_axes((0.06 + 0.235 * q, 0.05, 0.2, 0.36))
        per_slice[f"{res.grid.axes()[2][iz]:.3f}"] = _slice_panel(
            sub, res, [(sfw, "sfw"), (rsfw, "rsfw_1")], iz, [SFW_COLOR, RSFW_COLOR]
        )
        sub.scatter(*robot.a[0, :2], c=cable_color(1), s=30, zorder=3)
    fig.suptitle("Fig. 21: static workspaces of CRAFT before and after releasing cable 1")
    save_figure(fig, out / "fig21_sfw_rsfw1.png")
    plt.close(fig)
    return {"drawn_boundary_points": drawn, "slices": per_slice}


def release_map_figure(res: WorkspaceResult, slices: list[float], out: Path) -> dict:
    g = res.grid
    xs, ys, zs = g.axes()
    half = g.step / 2
    extent = (xs[0] - half, xs[-1] + half, ys[0] - half, ys[-1] + half)
    fig, axes = plt.subplots(2, len(slices), figsize=(3.4 * len(slices), 6.6), squeeze=False)
    sfw = res.mask("sfw")
    stats = {}
    for q, z in enumerate(slices):
        iz = slice_index(res, z)
        count = np.where(sfw[:, :, iz], res.releasable[:, :, iz].astype(float), np.nan)
        im = axes[0, q].imshow(
            count.T, origin="lower", extent=extent, cmap=RELEASABLE_CMAP, vmin=0, vmax=res.m
        )
        axes[0, q].set_title(f"releasable cables, z = {zs[iz]:.2f} m", fontsize=9)
        low = res.min_tension[0, :, :, iz].astype(float)
        im2 = axes[1, q].imshow(
            low.T, origin="lower", extent=extent, cmap=MIN_TENSION_CMAP, vmin=0, vmax=res.t_max[0]
        )
        axes[1, q].set_title(f"min_tension_1 [N], z = {zs[iz]:.2f} m", fontsize=9)
        for ax in axes[:, q]:
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
        stats[f"{zs[iz]:.3f}"] = {
            "sfw_points": int(np.count_nonzero(sfw[:, :, iz])),
            "min_tension_1_max": float(np.nanmax(low)) if np.isfinite(low).any() else None,
            "min_tension_1_zero_points": int(np.count_nonzero(low == 0)),
        }
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="cables")
    fig.colorbar(im2, ax=axes[1].tolist(), shrink=0.8, label="N")
    save_figure(fig, out / "release_map.png")
    plt.close(fig)
    return stats


def release_sets(res: WorkspaceResult, top: int = 8) -> list[dict]:
    """The most common sets of releasable cables (1..m) among SFW points."""
    sfw = res.mask("sfw").reshape(-1)
    cols = np.stack([res.mask(f"rsfw_{k}").reshape(-1)[sfw] for k in range(1, res.m + 1)], 1)
    keys = Counter(tuple(int(k) + 1 for k in np.nonzero(row)[0]) for row in cols)
    return [{"cables": list(k), "points": n} for k, n in keys.most_common(top)]


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.05, help="grid step [m]")
    parser.add_argument("--out", default="out/workspace_figures")
    parser.add_argument(
        "--slices", type=float, nargs="+", default=[0.5, 1.0, 1.5, 2.0], help="z [m]"
    )
    parser.add_argument(
        "--convergence", type=float, nargs="*", default=[0.2, 0.1, 0.05], help="steps [m]"
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot("craft")
    res = compute_workspace(robot, Grid.default(robot, args.step), progress_bar=True)
    summary = res.summary()
    report: dict[str, Any] = {
        "robot": robot.name,
        "mass": robot.mass,
        "t_min": robot.t_min.tolist(),
        "t_max": robot.t_max.tolist(),
        "grid": res.grid.to_dict(),
        "volumes": summary["volumes"],
        "counts": summary["counts"],
        "fractions": summary["fractions"],
        "releasable_histogram": summary["releasable_histogram"],
        "common_release_sets": release_sets(res),
        "compute_time": res.compute_time,
        "fig12": figure12(res, robot, args.slices, out),
        "fig21": figure21(res, robot, args.slices, out),
        "release_map": release_map_figure(res, args.slices, out),
    }
    conv = []
    for step in args.convergence:
        r = res if step == args.step else compute_workspace(robot, Grid.default(robot, step))
        conv.append(
            {
                "step": step,
                "poses": r.grid.n_points,
                "volumes": r.volumes(),
                "rsfw_1_over_sfw": r.fraction("rsfw_1"),
                "compute_time": r.compute_time,
            }
        )
    report["convergence"] = conv
    path = out / "workspace_figures.json"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp, path)
    print(convergence_table(conv))
    print(
        f"rsfw_1 / sfw = {res.fraction('rsfw_1'):.3f} (paper section 6.1: about one half); "
        f"wrote {out}"
    )
    return report


def convergence_table(rows: list[dict]) -> str:
    """Markdown table of the volumes [m^3] per step."""
    head = (
        "| step [m] | points | SFW | pinv | RSFW_1 | RSFW_k min..max | release-safe | RSFW_1/SFW |"
    )
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        v = r["volumes"]
        rs = list(v["rsfw"].values())
        lines.append(
            f"| {r['step']:g} | {r['poses']:,} | {v['sfw']:.3f} | {v['pinv']:.3f} | "
            f"{v['rsfw']['1']:.3f} | {min(rs):.3f}..{max(rs):.3f} | {v['release_safe']:.3f} | "
            f"{r['rsfw_1_over_sfw']:.3f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
