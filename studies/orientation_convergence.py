"""Orientation sets: how CRAFT's total-orientation SFW converges with the sampling.

For a tilt box of +-5 and +-10 degrees in roll and pitch (yaw 0), computes the SFW kept
at every one of N x N sampled orientations (corners included) for N = 2, 3, 5, 9, on
CRAFT's default box at ``--step`` (default 0.1 m), and writes into ``--out`` (default
``out/orientation_convergence/``):

* ``orientation_convergence.json``: per tilt and N, the orientations, SFW points and
  volume, the change from the previous N, and the compute time;
* ``orientation_convergence.png``: the SFW volume against N, one line per tilt.

It prints the Markdown table of docs/workspace.md ("Orientation sets").

Usage::

    python3 studies/orientation_convergence.py [--step 0.1] [--samples 2 3 5 9] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt

from cdpr_ws import load_robot
from cdpr_ws.plotting import save_figure
from cdpr_ws.sets import OrientationSet
from cdpr_ws.workspace import Grid, compute_workspace

TILTS_DEG = (5.0, 10.0)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.1)
    parser.add_argument("--samples", type=int, nargs="+", default=[2, 3, 5, 9])
    parser.add_argument("--out", default="out/orientation_convergence")
    args = parser.parse_args(argv)
    robot = load_robot("craft")
    grid = Grid.default(robot, args.step)
    level = compute_workspace(robot, grid, "sfw", margins=False, release_map=False)
    rows = []
    for tilt in TILTS_DEG:
        t = math.radians(tilt)
        previous = None
        for n in args.samples:
            o = OrientationSet((-t, t, -t, t, 0.0, 0.0), n)
            res = compute_workspace(
                robot, grid, "sfw", margins=False, release_map=False, orientations=o
            )
            count = res.count("sfw")
            rows.append(
                {
                    "tilt_deg": tilt,
                    "samples": n,
                    "orientations": o.to_dict()["count"],
                    "sfw_points": count,
                    "sfw_volume": res.volume("sfw"),
                    "fraction_of_level_sfw": count / level.count("sfw"),
                    "change_from_previous": None if previous is None else count - previous,
                    "compute_time": res.compute_time,
                }
            )
            previous = count
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "robot": robot.name,
        "step": args.step,
        "points": grid.n_points,
        "level_sfw_points": level.count("sfw"),
        "level_sfw_volume": level.volume("sfw"),
        "rows": rows,
    }
    (out / "orientation_convergence.json").write_text(json.dumps(result, indent=2) + "\n")
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for tilt in TILTS_DEG:
        sel = [r for r in rows if r["tilt_deg"] == tilt]
        ax.plot(
            [r["samples"] for r in sel],
            [r["sfw_volume"] for r in sel],
            "o-",
            label=f"±{tilt:g}° roll and pitch",
        )
    ax.axhline(level.volume("sfw"), color="k", lw=0.8, ls="--", label="level platform")
    ax.set_xlabel("samples per axis N")
    ax.set_ylabel("SFW volume [m³]")
    ax.legend()
    save_figure(fig, out / "orientation_convergence.png")
    print(
        f"CRAFT, default box, step {args.step:g} m ({grid.n_points:,} points); level "
        f"platform: {level.count('sfw'):,} SFW points, {level.volume('sfw'):.3f} m³.\n"
    )
    print(
        "| tilt (roll, pitch) | N per axis | orientations | SFW points | SFW [m³] | "
        "of the level SFW | change from previous N | time [s] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        change = "-" if r["change_from_previous"] is None else f"{r['change_from_previous']:+,}"
        print(
            f"| ±{r['tilt_deg']:g}° | {r['samples']} | {r['orientations']} | "
            f"{r['sfw_points']:,} | {r['sfw_volume']:.3f} | {r['fraction_of_level_sfw']:.3f} | "
            f"{change} | {r['compute_time']:.1f} |"
        )
    return result


if __name__ == "__main__":
    main()
