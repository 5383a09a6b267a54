"""Study: adaptive refinement against the uniform grid, volume error vs evaluated poses.

On CRAFT's default box at ``--step`` (default 0.02 m, 5.4 million points), in one run:

1. the uniform grid: ``compute_workspace`` with kinds sfw and rsfw_1..8, no margins,
   no release map (what the refinement computes too), the reference volumes;
2. coarser uniform grids (``--uniform-steps``), the other way to spend fewer poses;
3. ``refine_workspace`` for each ``levels:finest[:band]`` of ``--configs`` (band
   default ``DEFAULT_BAND`` when finest > 0): the poses it classified (of which in
   the band), its CPU and wall time, and the relative error of its sfw and rsfw_k
   volumes against the uniform ones (the largest over the nine sets is the figure of
   merit), whether every classified point has the uniform grid's class, and whether
   it meets issue 11 §7's target (every set within 0.2 % at <= 1/5 of the uniform
   grid's CPU).

Writes ``adaptive_refinement.json``, ``adaptive_refinement.md`` (the table) and
``adaptive_refinement.png`` (error against poses and against CPU, log-log) into
``--out``, and prints the table. Usage::

    python3 studies/adaptive_refinement.py [--step 0.02] [--out out/adaptive_refinement]
        [--configs 2:0 3:0 3:1:0 3:1 3:1:0.05 ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from cdpr_ws import io as cdpr_io
from cdpr_ws import load_robot
from cdpr_ws.refine import DEFAULT_BAND, refine_workspace
from cdpr_ws.workspace import Grid, compute_workspace

KINDS = ("sfw", "rsfw")
DEFAULT_CONFIGS = (
    *("2:0", "3:0", "4:0", "5:0"),
    *("2:1:0", "3:1:0", "4:1:0", "5:1:0"),
    *("2:1", "3:1", "4:1", "5:1"),
    *("3:1:0.05", "3:1:0.2", "3:2", "4:2"),
)
TARGET_ERROR = 0.002
"""Issue 11 §7: every set within 0.2 % of the uniform grid's volume ..."""
TARGET_CPU = 0.2
"""... at no more than 1/5 of the uniform grid's CPU."""


def parse_config(text: str) -> tuple[int, int, float]:
    """``levels:finest[:band]`` -> (levels, finest, band); band defaults to
    ``DEFAULT_BAND`` (used only when finest > 0)."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise SystemExit(f"--configs: expected levels:finest[:band], got {text!r}")
    band = float(parts[2]) if len(parts) == 3 else DEFAULT_BAND
    return int(parts[0]), int(parts[1]), band


def main(argv: list[str] | None = None) -> dict:
    """Run the study; returns the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.02, help="fine grid step [m]")
    parser.add_argument("--configs", nargs="+", default=list(DEFAULT_CONFIGS))
    parser.add_argument(
        "--uniform-steps",
        nargs="*",
        type=float,
        default=[0.04, 0.06, 0.08],
        help="coarser uniform grids for comparison [m]",
    )
    parser.add_argument("--out", default="out/adaptive_refinement")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    robot = load_robot("craft")
    grid = Grid.default(robot, args.step)
    compute_workspace(robot, Grid.default(robot, 0.3))  # warm-up: load the generated C
    w0, c0 = time.perf_counter(), time.process_time()
    uni = compute_workspace(robot, grid, KINDS, margins=False, release_map=False)
    uniform = {
        "poses": grid.n_points,
        "wall_s": time.perf_counter() - w0,
        "cpu_s": time.process_time() - c0,
        "volumes": {k: uni.volume(k) for k in uni.kinds},
    }
    coarse = []  # the other way to spend fewer poses: a coarser uniform grid
    for step in args.uniform_steps:
        g = Grid.default(robot, step)
        w0, c0 = time.perf_counter(), time.process_time()
        res = compute_workspace(robot, g, KINDS, margins=False, release_map=False)
        cpu = time.process_time() - c0
        errors = {k: res.volume(k) / uni.volume(k) - 1.0 for k in uni.kinds}
        coarse.append(
            {
                "step_m": step,
                "poses": g.n_points,
                "wall_s": time.perf_counter() - w0,
                "cpu_s": cpu,
                "cpu_fraction": cpu / uniform["cpu_s"],
                "max_abs_rel_error": max(abs(v) for v in errors.values()),
                "sfw_rel_error": errors["sfw"],
            }
        )
    rows = []
    for cfg in args.configs:
        levels, finest, band = parse_config(cfg)
        w0, c0 = time.perf_counter(), time.process_time()
        ref = refine_workspace(robot, grid, KINDS, levels=levels, finest=finest, band=band)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        ev = ref.evaluated
        errors = {k: ref.volume(k) / uni.volume(k) - 1.0 for k in uni.kinds}
        rows.append(
            {
                "levels": levels,
                "finest": finest,
                "band": band if finest else None,
                "coarse_step_m": args.step * 2**levels,
                "evaluated_poses": ref.evaluated_points,
                "band_poses": sum(st.band_points for st in ref.stats),
                "pose_fraction": ref.evaluated_points / grid.n_points,
                "wall_s": wall,
                "cpu_s": cpu,
                "cpu_fraction": cpu / uniform["cpu_s"],
                "max_abs_rel_error": max(abs(v) for v in errors.values()),
                "sfw_rel_error": errors["sfw"],
                "rel_errors": errors,
                "classified_points_agree": all(
                    np.array_equal(ref.result.masks[k][ev], uni.masks[k][ev]) for k in uni.kinds
                ),
            }
        )
        rows[-1]["meets_target"] = bool(
            rows[-1]["max_abs_rel_error"] <= TARGET_ERROR and rows[-1]["cpu_fraction"] <= TARGET_CPU
        )
        print(_row(rows[-1]), flush=True)
    report = {
        "command": "python3 studies/adaptive_refinement.py " + " ".join(sys.argv[1:]),
        "load_average_start": load0,
        "load_average_end": os.getloadavg(),
        "grid": grid.to_dict() | {"poses": grid.n_points},
        "uniform": uniform,
        "adaptive": rows,
        "coarser_uniform": coarse,
    }
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    table = format_table(report)
    print(table)
    cdpr_io.write_json(folder / "adaptive_refinement.json", report)
    cdpr_io.write_text(folder / "adaptive_refinement.md", table + "\n")
    plot(report, folder / "adaptive_refinement.png")
    return report


HEADER = (
    "| levels | finest | band | coarse step [m] | poses classified | in the band | of uniform "
    "| CPU [s] | CPU / uniform | max abs volume error (sfw, rsfw_1..8) | sfw error "
    "| classified points agree | target met |\n"
    "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|"
)


def _row(r: dict) -> str:
    band = "-" if r["band"] is None else f"{r['band']:g}"
    return (
        f"| {r['levels']} | {r['finest']} | {band} | {r['coarse_step_m']:.2f} | "
        f"{r['evaluated_poses']:,} | {r['band_poses']:,} | {100 * r['pose_fraction']:.1f} % | "
        f"{r['cpu_s']:.2f} | {r['cpu_fraction']:.3f} | {100 * r['max_abs_rel_error']:.3f} % | "
        f"{100 * r['sfw_rel_error']:+.3f} % | {'yes' if r['classified_points_agree'] else 'NO'} "
        f"| {'yes' if r['meets_target'] else 'no'} |"
    )


def format_table(r: dict) -> str:
    """The markdown table of a report."""
    u = r["uniform"]
    lines = [
        f"CRAFT, default box, step {r['grid']['step']} m: uniform grid {u['poses']:,} poses, "
        f"{u['wall_s']:.1f} s wall, {u['cpu_s']:.1f} s CPU (sfw + rsfw_1..8, no margins); "
        f"load average {r['load_average_start'][0]:.1f} at start, "
        f"{r['load_average_end'][0]:.1f} at end",
        "",
        "Target met: max abs volume error <= 0.2 % and CPU / uniform <= 0.2.",
        "",
        HEADER,
    ]
    lines += [_row(row) for row in r["adaptive"]]
    lines += [
        "",
        f"Coarser uniform grids against the same {r['grid']['step']} m volumes (the "
        'counting rule\'s first-order bias, docs/workspace-evidence.md "CRAFT"):',
        "",
        "| uniform step [m] | poses | of the fine grid | CPU [s] | CPU / fine grid "
        "| max abs volume error | sfw error |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {c['step_m']:.2f} | {c['poses']:,} | {100 * c['poses'] / u['poses']:.1f} % | "
        f"{c['cpu_s']:.1f} | {c['cpu_fraction']:.3f} | {100 * c['max_abs_rel_error']:.3f} % | "
        f"{100 * c['sfw_rel_error']:+.3f} % |"
        for c in r["coarser_uniform"]
    ]
    return "\n".join(lines)


def plot(r: dict, path: Path) -> None:
    """Volume error against classified poses (left) and against CPU / uniform (right),
    one marker per configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 2, figsize=(12.0, 4.8), sharey=True)
    groups = (
        ("finest level 0", "o", lambda row: row["finest"] == 0),
        ("finest level > 0, band 0", "s", lambda row: row["finest"] > 0 and row["band"] == 0),
        ("finest level > 0, band > 0", "D", lambda row: row["finest"] > 0 and row["band"] != 0),
    )
    for ax, key, coarse_key in (
        (axes[0], "evaluated_poses", "poses"),
        (axes[1], "cpu_fraction", "cpu_fraction"),
    ):
        for name, marker, keep in groups:
            rows = [row for row in r["adaptive"] if keep(row)]
            if not rows:
                continue
            x = [row[key] for row in rows]
            y = [max(row["max_abs_rel_error"], 1e-7) * 100 for row in rows]
            ax.loglog(x, y, marker=marker, linestyle="none", label=f"adaptive, {name}")
            for q, (row, xi, yi) in enumerate(zip(rows, x, y, strict=True)):
                label = f"{row['levels']}:{row['finest']}"
                if row["finest"] and row["band"]:
                    label += f":{row['band']:g}"
                ax.annotate(
                    label,
                    (xi, yi),
                    textcoords="offset points",
                    xytext=(5, 5 - 11 * (q % 2)),
                    fontsize=7,
                )
        c = r.get("coarser_uniform", [])
        if c:
            ax.loglog(
                [row[coarse_key] for row in c],
                [row["max_abs_rel_error"] * 100 for row in c],
                marker="^",
                color="black",
                label="uniform, coarser step",
            )
            for row in c:
                ax.annotate(
                    f"{row['step_m']:g} m",
                    (row[coarse_key], row["max_abs_rel_error"] * 100),
                    textcoords="offset points",
                    xytext=(5, 3),
                    fontsize=8,
                )
        ax.axhline(100 * TARGET_ERROR, color="grey", linestyle="--", label="0.2 % target")
    axes[0].axvline(r["uniform"]["poses"] / 5, color="grey", linestyle=":", label="1/5 of uniform")
    axes[1].axvline(TARGET_CPU, color="grey", linestyle=":", label="1/5 of uniform")
    axes[0].set_xlabel("poses classified")
    axes[1].set_xlabel("CPU / uniform grid's CPU (same run)")
    axes[1].xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    axes[1].set_xticks(
        [0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0], ["0.01", "0.02", "0.05", "0.1", "0.2", "0.5", "1"]
    )
    axes[0].set_ylabel("max |volume error|, sfw and rsfw_1..8 [%]")
    fig.suptitle(
        f"CRAFT, against the uniform {r['grid']['step']} m grid ({r['uniform']['poses']:,} "
        "poses; 0 plotted as 1e-5 %); labels levels:finest[:band]",
        fontsize=10,
    )
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    with cdpr_io.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
