"""The comparison report of an optimised design against the base robot (PNG + JSON).

``write_report`` draws, into the optimisation folder:

* ``volumes.png``: the volumes of every kind and the >= r releasable volumes, base
  against best, as bars [m^3];
* ``slices.png``: one z-slice of the grid (the middle one of the z levels that hold
  base SFW points), SFW, the least RSFW_k and the release map (releasable cables per point), base
  on the first row and best on the second;
* ``history.png``: the objective of every evaluation and the best so far;
* ``report.json``: every number those figures plot (volumes, slice height and counts,
  the history), so a figure can be checked by its numbers.

matplotlib is the ``plot`` extra; it is imported inside the functions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .design import DesignSpec, OptimizeResult
from .extras import require
from .io import write_json
from .model import use_parametric_model
from .plotting import save_figure
from .workspace import WorkspaceResult, compute_workspace

__all__ = ["write_report"]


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
    return keys


def _least_rsfw(res: WorkspaceResult) -> str:
    return min((k for k in res.kinds if k.startswith("rsfw_")), key=res.count)


def write_report(spec: DesignSpec, result: OptimizeResult, out: str | Path) -> dict[str, Any]:
    """Write the report files into ``out``; return the report's numbers (report.json)."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    best_robot = spec.robot(result.best)
    use_parametric_model(best_robot)
    runs = {
        "base": compute_workspace(spec.base, spec.grid, "all", margins=False, workers=1),
        "best": compute_workspace(best_robot, spec.grid, "all", margins=False, workers=1),
    }
    keys = _volume_keys(spec)
    rows = {"base": result.base_row, "best": result.best_row}
    volumes = {name: {k: float(rows[name][k]) for k in keys} for name in rows}

    fig = _figure((max(6.0, 0.55 * len(keys)), 3.6))
    ax = fig.add_subplot()
    x = np.arange(len(keys))
    for j, name in enumerate(("base", "best")):
        ax.bar(x + (j - 0.5) * 0.4, [volumes[name][k] for k in keys], 0.4, label=name)
    ax.set_xticks(x, keys, rotation=60, ha="right")
    ax.set_ylabel("volume [m³]")
    ax.legend()
    ax.set_title(f"{spec.name}: base against best ({result.best_row['id']})")
    save_figure(fig, folder / "volumes.png")

    base = runs["base"]
    per_z = base.mask("sfw").sum(axis=(0, 1))
    filled = np.flatnonzero(per_z)
    iz = int(filled[len(filled) // 2]) if filled.size else 0  # mid-height of the SFW
    z = float(base.grid.axes()[2][iz])
    g = base.grid
    extent = (g.box_min[0], g.box_max[0], g.box_min[1], g.box_max[1])
    fig = _figure((11.0, 7.0))
    slices: dict[str, Any] = {"z": z, "iz": iz}
    for r, name in enumerate(("base", "best")):
        res = runs[name]
        least = _least_rsfw(res)
        panels = [
            ("sfw", res.mask("sfw")[:, :, iz], "SFW"),
            (least, res.mask(least)[:, :, iz], f"least RSFW: {least}"),
            ("releasable", res.releasable[:, :, iz], "releasable cables"),
        ]
        slices[name] = {}
        for c, (key, data, title) in enumerate(panels):
            ax = fig.add_subplot(2, 3, 3 * r + c + 1)
            vmax = res.m if key == "releasable" else 1
            im = ax.imshow(
                np.asarray(data, dtype=float).T,
                origin="lower",
                extent=extent,
                vmin=0,
                vmax=vmax,
                cmap="viridis",
                aspect="equal",
            )
            ax.set_title(f"{name}: {title}", fontsize=9)
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            if key == "releasable":
                fig.colorbar(im, ax=ax, shrink=0.8)
                slices[name]["releasable_histogram"] = np.bincount(
                    np.asarray(data).reshape(-1), minlength=res.m + 1
                ).tolist()
            else:
                slices[name][key] = int(np.count_nonzero(data))
    fig.suptitle(f"z = {z:.2f} m")
    save_figure(fig, folder / "slices.png")

    fig = _figure((6.5, 3.6))
    ax = fig.add_subplot()
    hist = result.history
    ax.plot([h["evaluation"] for h in hist], [h["objective"] for h in hist], ".", label="design")
    ax.plot(
        [h["evaluation"] for h in hist], [h["best_so_far"] for h in hist], "-", label="best so far"
    )
    ax.set_xlabel("evaluation")
    ax.set_ylabel("objective [m³]")
    ax.legend()
    save_figure(fig, folder / "history.png")

    report = {
        "volumes": volumes,
        "slices": slices,
        "best_id": result.best_row["id"],
        "best_values": result.best,
        "best_objective": result.best_value,
        "history": [[h["evaluation"], h["objective"], h["best_so_far"]] for h in hist],
        "files": ["volumes.png", "slices.png", "history.png"],
    }
    write_json(folder / "report.json", report)
    return report
