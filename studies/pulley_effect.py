"""Pulleys: how much CRAFT's SFW and each RSFW_k change with 30 mm swivelling pulleys.

CRAFT as shipped has point exit points. This study gives every cable a pulley of radius
``--radius`` (default 0.03 m) whose swivel axis is vertical through its exit point, the
cable coming up from a winch below (axis (0, 0, -1), the robot file's default: the
pulley plane turns about the post to face the anchor), classifies CRAFT's default box
at ``--step`` (default 0.05 m) with and without the pulleys, and prints the Markdown
tables of docs/workspace.md ("Pulleys"): per set, the points and volumes without and
with the pulleys, the relative change, and the poses that change class (gained, lost);
the heights of the SFW's poses and of those that change class; over the SFW, the
wrapped arcs and how far the cables' tangent points move from the exit points; and the
classification time with and without the pulleys, measured in the same run.
It writes ``pulley_effect.json`` into ``--out`` (default ``out/pulley_effect/``).

Usage::

    python3 studies/pulley_effect.py [--radius 0.03] [--step 0.05] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws.model import get_model
from cdpr_ws.robot import robot_from_dict
from cdpr_ws.workspace import Grid, compute_workspace


def with_pulleys(robot, radius: float):
    """``robot`` with a pulley of ``radius`` [m] on every cable, default axis."""
    table = robot.to_dict()
    table["name"] = f"{robot.name}_pulleys"
    table["pulley"] = {"radius": float(radius)}
    return robot_from_dict(table, source=f"{robot.name} + {radius:g} m pulleys")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--radius", type=float, default=0.03)
    parser.add_argument("--step", type=float, default=0.05)
    parser.add_argument("--out", default="out/pulley_effect")
    args = parser.parse_args(argv)
    point = load_robot("craft")
    pulleys = with_pulleys(point, args.radius)
    grid = Grid.default(point, args.step)
    kinds = ["sfw"] + [f"rsfw_{k}" for k in range(1, point.m + 1)]
    res, seconds = {}, {}
    for name, robot in (("point", point), ("pulleys", pulleys)):
        compute_workspace(robot, Grid.default(point, 0.5), kinds)  # compile first
        best = math.inf
        for _ in range(3):  # the best of 3 warm runs: the machine is shared
            t0 = time.perf_counter()
            res[name] = compute_workspace(robot, grid, kinds, margins=False, release_map=False)
            best = min(best, time.perf_counter() - t0)
        seconds[name] = best
    rows = []
    z = grid.positions()[:, 2]
    heights = {}
    for kind in kinds:
        a, b = res["point"].mask(kind).ravel(), res["pulleys"].mask(kind).ravel()
        va, vb = res["point"].volume(kind), res["pulleys"].volume(kind)
        rows.append(
            {
                "set": kind,
                "points_point": int(a.sum()),
                "points_pulleys": int(b.sum()),
                "volume_point": va,
                "volume_pulleys": vb,
                "change": (vb - va) / va if va else float("nan"),
                "gained": int(np.sum(b & ~a)),
                "lost": int(np.sum(a & ~b)),
            }
        )
        if kind == "sfw":
            for label, mask in (("sfw", a), ("gained", b & ~a), ("lost", a & ~b)):
                heights[label] = np.percentile(z[mask], [0, 25, 50, 75, 100]).tolist()
    # where the cables leave their pulleys, over the SFW (every 50th pose)
    model = get_model(pulleys)
    x = grid.poses()[res["point"].mask("sfw").ravel()][::50]
    exits, free = model.exit_points(x)
    arcs = model.cable_lengths(x) - free
    shift = exits - point.a[None]
    report = {
        "robot": point.name,
        "radius": args.radius,
        "axis": [0.0, 0.0, -1.0],
        "step": args.step,
        "grid_points": grid.n_points,
        "rows": rows,
        "sfw_heights": heights,
        "seconds": seconds,
        "arc": [float(arcs.min()), float(arcs.max())],
        "wrap_angle": [float(arcs.min() / args.radius), float(arcs.max() / args.radius)],
        "exit_rise": [float(shift[..., 2].min()), float(shift[..., 2].max())],
        "exit_horizontal": [
            float(np.linalg.norm(shift[..., :2], axis=-1).min()),
            float(np.linalg.norm(shift[..., :2], axis=-1).max()),
        ],
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "pulley_effect.json").write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"CRAFT, default box at {args.step:g} m ({grid.n_points:,} poses), every cable "
        f"over a {args.radius * 1000:g} mm pulley, vertical swivel axis (winch below):\n"
    )
    print(
        "| set | points, point exits | points, pulleys | volume, point [m³] | "
        "volume, pulleys [m³] | change | gained | lost |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['set']} | {r['points_point']:,} | {r['points_pulleys']:,} | "
            f"{r['volume_point']:.4f} | {r['volume_pulleys']:.4f} | {100 * r['change']:+.2f} % | "
            f"{r['gained']:,} | {r['lost']:,} |"
        )
    print("\nHeights z [m] of the SFW poses, and of those the pulleys add or remove:\n")
    print("| poses | min | 25 % | median | 75 % | max |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, q in heights.items():
        print(f"| {label} | " + " | ".join(f"{v:.2f}" for v in q) + " |")
    print(
        f"\nOver the SFW (every 50th pose, {x.shape[0]:,} poses x {point.m} cables): arc "
        f"r beta {1000 * report['arc'][0]:.1f} to {1000 * report['arc'][1]:.1f} mm "
        f"(beta {report['wrap_angle'][0]:.2f} to {report['wrap_angle'][1]:.2f} rad); the "
        f"cable leaves the pulley {1000 * report['exit_rise'][0]:.1f} to "
        f"{1000 * report['exit_rise'][1]:.1f} mm above its exit point and "
        f"{1000 * report['exit_horizontal'][0]:.1f} to "
        f"{1000 * report['exit_horizontal'][1]:.1f} mm away from it horizontally."
    )
    print(
        f"\nClassification time (sfw and the 8 rsfw_k, compiled model, best of 3 warm runs, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores): point exits "
        f"{seconds['point']:.2f} s, pulleys {seconds['pulleys']:.2f} s "
        f"({seconds['pulleys'] / seconds['point']:.2f}x)."
    )
    return report


if __name__ == "__main__":
    main()
