"""Benchmark and figure: CRAFT's rescue-time map (issue 22 §7) against the SFW alone.

Measured in one run, on CRAFT's default box at ``--step`` (default 0.1 m), zero
orientation, gravity alone:

1. the baseline: ``compute_workspace(kinds="sfw")``, best of ``--repeat`` rounds;
2. ``compute_rescue_workspace`` with ``retreat="none"`` (the classification with every
   rsfw_k and the release map, then the in-place times) on the whole grid: its wall time
   against the baseline, and the (pose, cable) pairs the ``fastest`` and ``needed`` modes
   would send to the retreat planner;
3. ``fastest`` on the z-slices ``--z`` only (the same grid, the box cut to those
   slices), one process: the planning time per pair (mean, p50, p99) and so the
   estimated cost of the whole grid (pairs x mean time / processes), labelled as an
   estimate. Those slices' map is plotted to ``rescue_map.png`` (and ``--img``).

Prints the figures and writes them to ``--out`` as JSON. Usage::

    python3 studies/bench_rescue.py [--step 0.1] [--z 1.0] [--repeat 3]
        [--out out/bench_rescue] [--img docs/img]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import time
from pathlib import Path

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws.plotting import plot_rescue_slices, save_figure
from cdpr_ws.rescue import RescueSettings, compute_rescue_workspace
from cdpr_ws.workspace import Grid, compute_workspace


def _machine() -> dict:
    return {
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_average": list(os.getloadavg()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=0.1)
    ap.add_argument("--z", type=float, nargs="+", default=[1.0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="out/bench_rescue")
    ap.add_argument("--img", default="docs/img")
    args = ap.parse_args(argv)
    robot = load_robot("craft")
    grid = Grid.default(robot, args.step)
    out: dict = {"step": args.step, "points": grid.n_points, "machine_before": _machine()}

    base = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        sfw = compute_workspace(robot, grid, ["sfw"], workers=1)
        base.append(time.perf_counter() - t0)
    out["sfw_only_s"] = min(base)
    n_sfw = sfw.count("sfw")
    out["sfw_points"] = n_sfw

    none = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = compute_rescue_workspace(
            robot, grid, settings=RescueSettings(retreat="none"), workers=1
        )
        none.append(time.perf_counter() - t0)
    out["in_place_map_s"] = min(none)
    sel = res.mask("sfw")
    ip = res.rescue_time[:, sel]
    out["pairs"] = int(ip.size)
    out["pairs_fastest"] = int(np.count_nonzero(ip > 0))
    out["pairs_needed"] = int(np.count_nonzero(np.isinf(ip)))

    zs = grid.axes()[2]
    iz = sorted({int(np.argmin(np.abs(zs - z))) for z in args.z})
    lo, hi = grid.box_min.copy(), grid.box_max.copy()
    lo[2], hi[2] = zs[iz[0]], zs[iz[-1]]
    part = Grid(lo, hi, grid.step)
    t0 = time.perf_counter()
    rmap = compute_rescue_workspace(robot, part, settings=RescueSettings(), workers=1)
    wall = time.perf_counter() - t0
    plans = rmap.rescue["retreat_plans"]
    per = rmap.rescue["retreat_time"] / plans if plans else float("nan")
    out["slices"] = {
        "z": [float(zs[i]) for i in iz],
        "points": part.n_points,
        "retreat_plans": plans,
        "retreat_time_s": rmap.rescue["retreat_time"],
        "wall_s": wall,
        "mean_plan_ms": 1e3 * per,
        "summary": rmap.rescue_summary(),
    }
    out["estimate_fastest_full_grid_s_1_process"] = out["pairs_fastest"] * per
    out["estimate_needed_full_grid_s_1_process"] = out["pairs_needed"] * per
    out["machine_after"] = _machine()

    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    fig = plot_rescue_slices(rmap, zs=[float(zs[i]) for i in iz])
    png = save_figure(fig, folder / "rescue_map.png")
    if args.img:
        shutil.copy(png, Path(args.img) / "rescue_map.png")
    (folder / "bench_rescue.json").write_text(json.dumps(out, indent=2, default=str) + "\n")
    b = out["sfw_only_s"]
    print(f"grid {grid.shape} at {args.step:g} m: {grid.n_points} points, {n_sfw} in the SFW")
    print(f"baseline compute_workspace(sfw), 1 thread: {b:.3f} s")
    print(
        f"rescue map, in place only (retreat none), 1 thread: {out['in_place_map_s']:.3f} s "
        f"({out['in_place_map_s'] / b:.1f}x the SFW)"
    )
    print(
        f"pairs: {out['pairs']}; to plan with fastest {out['pairs_fastest']}, with needed "
        f"{out['pairs_needed']}"
    )
    s = out["slices"]
    print(
        f"fastest on z = {s['z']} m: {s['retreat_plans']} plans in {s['retreat_time_s']:.1f} s "
        f"(mean {s['mean_plan_ms']:.1f} ms per plan), wall {s['wall_s']:.1f} s"
    )
    print(
        f"estimate for the whole grid, 1 process: fastest "
        f"{out['estimate_fastest_full_grid_s_1_process'] / 60:.0f} min "
        f"({out['estimate_fastest_full_grid_s_1_process'] / b:.0f}x the SFW), needed "
        f"{out['estimate_needed_full_grid_s_1_process'] / 60:.0f} min"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
