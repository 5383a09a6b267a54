"""Benchmark and CRAFT numbers of the interference test (issue 11 section 4).

Measured in one run, on CRAFT's default box (exit-point footprint, z from 0 to the lowest
exit point), zero orientation:

1. at ``--step`` (default 0.05 m, 347,480 poses), one thread each, best of ``--repeat``
   rounds run round-robin: the gravity-only classification
   ``cdpr_ws.feasibility.classify_poses`` (without and with the release map) and the
   workspace path ``compute_workspace(kinds="sfw", margins=False, release_map=False,
   workers=1)``, against ``interference_free`` and its two parts
   (``cable_cable_clearance``, exact on every pair, and
   ``platform_cable_intersections``) on the same poses. The issue asks for
   interference <= 2x the classification per pose;
2. at ``--count-step`` (default 0.1 m): how many poses are interference-free, in the SFW
   (``compute_workspace`` public API), in both (``sfw_interference_free``), and why the
   others are not (a cable cuts the platform box, which cable, two cables closer than the
   clearance).

Prints the figures and writes them to ``--out`` as JSON. Usage::

    python3 studies/bench_interference.py [--step 0.05] [--count-step 0.1] [--repeat 5]
        [--out out/bench_interference]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from cdpr_ws import io as cdpr_io
from cdpr_ws import load_robot
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.interference import (
    BOX_TOL,
    SHARED_TRIM,
    cable_cable_clearance,
    interference_free,
    platform_cable_intersections,
)
from cdpr_ws.workspace import Grid, compute_workspace


def counts(robot, step: float) -> dict:
    """Interference-free, SFW and their intersection on the default grid at ``step``."""
    grid = Grid.default(robot, step)
    sfw = compute_workspace(robot, grid, kinds=["sfw"], margins=False, release_map=False).masks[
        "sfw"
    ]
    x = grid.poses()
    free = interference_free(robot, x).reshape(grid.shape)
    cuts = platform_cable_intersections(robot, x)
    clear = cable_cable_clearance(robot, x)
    close = (clear.distance < robot.cable.diameter).reshape(grid.shape)
    cut_any = cuts.any(axis=1).reshape(grid.shape)
    both = sfw & free
    in_sfw = sfw.reshape(-1)
    worst = int(np.argmin(np.where(in_sfw, clear.distance, np.inf)))
    vol = grid.cell_volume
    return {
        "grid": grid.to_dict() | {"poses": grid.n_points},
        "clearance_m": robot.cable.diameter,
        "box_tol_m": BOX_TOL,
        "shared_trim_m": SHARED_TRIM,
        "points": {
            "interference_free": int(free.sum()),
            "sfw": int(sfw.sum()),
            "sfw_interference_free": int(both.sum()),
            "sfw_not_interference_free": int((sfw & ~free).sum()),
            "platform_cut": int(cut_any.sum()),
            "platform_cut_in_sfw": int((cut_any & sfw).sum()),
            "cables_too_close": int(close.sum()),
            "cables_too_close_in_sfw": int((close & sfw).sum()),
        },
        "volumes_m3": {
            "interference_free": float(free.sum() * vol),
            "sfw": float(sfw.sum() * vol),
            "sfw_interference_free": float(both.sum() * vol),
        },
        "platform_cuts_per_cable_1_to_m": cuts.sum(axis=0).tolist(),
        "platform_cuts_per_cable_in_sfw": cuts[in_sfw].sum(axis=0).tolist(),
        "closest_pair_in_sfw": {
            "distance_m": float(clear.distance[worst]),
            "cables_1_to_m": (clear.pair[worst] + 1).tolist(),
            "position_m": x[worst, :3].tolist(),
        },
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.05, help="grid step of the timing [m]")
    parser.add_argument("--count-step", type=float, default=0.1, help="grid step of counts [m]")
    parser.add_argument("--repeat", type=int, default=5, help="rounds; the best is reported")
    parser.add_argument("--out", default="out/bench_interference")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    robot = load_robot("craft")
    grid = Grid.default(robot, args.step)
    x = grid.poses()
    n = x.shape[0]
    classify_poses(robot, x[:1000])  # warm-up: load the generated C

    runs = {
        "classify_poses, no release map": lambda: classify_poses(robot, x, release_map=False),
        "classify_poses, release map": lambda: classify_poses(robot, x),
        "compute_workspace sfw, 1 thread": lambda: compute_workspace(
            robot, grid, kinds=["sfw"], margins=False, release_map=False, workers=1
        ),
        "interference_free": lambda: interference_free(robot, x),
        "cable_cable_clearance (every pair exact)": lambda: cable_cable_clearance(robot, x),
        "platform_cable_intersections": lambda: platform_cable_intersections(robot, x),
    }
    rows = {name: {"wall_s": np.inf, "cpu_s": np.inf} for name in runs}
    for _ in range(args.repeat):  # round robin, so a busy spell of the machine hits all
        for name, fun in runs.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fun()
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            if wall < rows[name]["wall_s"]:
                rows[name] = {"wall_s": wall, "cpu_s": cpu}
    for v in rows.values():
        v["us_per_pose"] = 1e6 * v["wall_s"] / n
    ours = rows["interference_free"]["wall_s"]
    ratios = {f"interference_free / {name}": ours / rows[name]["wall_s"] for name in list(runs)[:3]}
    report = {
        "command": "python3 studies/bench_interference.py " + " ".join(sys.argv[1:]),
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "load_average_start": load0,
            "load_average_end": os.getloadavg(),
        },
        "grid": grid.to_dict() | {"poses": n},
        "runs": rows,
        "ratios": ratios,
        "counts": counts(robot, args.count_step),
    }
    print(format_report(report))
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "bench_interference.json"
    cdpr_io.write_json(path, report)
    return report


def format_report(r: dict) -> str:
    g = r["grid"]
    m = r["machine"]
    lines = [
        f"CRAFT, default box, step {g['step']} m: {g['poses']:,} poses, one thread "
        f"(load average {m['load_average_start'][0]:.2f} at start, "
        f"{m['load_average_end'][0]:.2f} at end, {m['cpus']} CPUs)",
        f"{'run':<44} {'wall [s]':>9} {'cpu [s]':>9} {'us/pose':>9}",
    ]
    for name, v in r["runs"].items():
        lines.append(f"{name:<44} {v['wall_s']:9.3f} {v['cpu_s']:9.3f} {v['us_per_pose']:9.2f}")
    for name, v in r["ratios"].items():
        lines.append(f"{name}: {v:.3f}")
    c = r["counts"]
    p, vol = c["points"], c["volumes_m3"]
    lines += [
        f"counts at step {c['grid']['step']} m ({c['grid']['poses']:,} poses), clearance "
        f"{c['clearance_m'] * 1e3:g} mm, box_tol {c['box_tol_m'] * 1e3:g} mm:",
        f"  interference-free {p['interference_free']:,} ({vol['interference_free']:.3f} m^3), "
        f"SFW {p['sfw']:,} ({vol['sfw']:.3f} m^3), "
        f"sfw_interference_free {p['sfw_interference_free']:,} "
        f"({vol['sfw_interference_free']:.3f} m^3)",
        f"  platform box cut: {p['platform_cut']:,} ({p['platform_cut_in_sfw']:,} in the SFW); "
        f"cables closer than the clearance: {p['cables_too_close']:,} "
        f"({p['cables_too_close_in_sfw']:,} in the SFW)",
        f"  box cuts per cable 1..m: {c['platform_cuts_per_cable_1_to_m']}, in the SFW: "
        f"{c['platform_cuts_per_cable_in_sfw']}",
        f"  closest pair in the SFW: cables {c['closest_pair_in_sfw']['cables_1_to_m']} at "
        f"{c['closest_pair_in_sfw']['distance_m'] * 1e3:.1f} mm, position "
        f"{[round(v, 3) for v in c['closest_pair_in_sfw']['position_m']]} m",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
