"""Benchmark: CRAFT's workspace under a load set of 8 wrench vertices against gravity alone.

Measured in one run, on CRAFT's default box at ``--step`` (default 0.05 m, 347,480
points), every kind (sfw, pinv, rsfw_1..8, release_safe), margins and the release map,
best of ``--repeat`` rounds run round-robin (so both see the same machine load):

1. gravity alone (the baseline);
2. a load set of 4 wrenches x 2 payload masses = 8 vertices (the target: <= 8x the
   baseline);
3. the classification kernel alone (``polygon_margins``) at one and at 8 vertices, on
   the same decomposed poses, to show where the time goes.

Prints the figures and the ratios and writes them to ``--out`` as JSON. Usage::

    python3 studies/bench_loads.py [--step 0.05] [--repeat 3] [--workers N]
        [--out out/bench_loads]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws.feasibility import decomposed_statics, polygon_margins
from cdpr_ws.sets import LoadSet
from cdpr_ws.workspace import Grid, compute_workspace

WRENCHES = [
    [6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [-6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 5.0, -10.0, 0.5, 0.0, 0.0],
    [0.0, -5.0, 4.0, 0.0, -0.5, 0.3],
]
"""[N, N m] The four wrenches; with the payload range, 8 vertices."""


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.05)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default="out/bench_loads")
    args = parser.parse_args(argv)
    robot = load_robot("craft")
    grid = Grid.default(robot, args.step)
    loads = LoadSet(wrenches=WRENCHES, payload=(0.5, 3.0), payload_point=[0.0, 0.0, -0.1])
    cases = {"gravity": LoadSet(), "loads_8": loads}
    best = dict.fromkeys(cases, np.inf)
    counts = {}
    compute_workspace(robot, Grid.default(robot, 0.5))  # compile and warm up
    for _ in range(args.repeat):
        for name, ld in cases.items():
            t0 = time.perf_counter()
            res = compute_workspace(robot, grid, loads=ld, workers=args.workers)
            best[name] = min(best[name], time.perf_counter() - t0)
            counts[name] = {"sfw": res.count("sfw"), "rsfw_1": res.count("rsfw_1")}
    # the kernel alone, single thread, on a slice of the grid
    x = grid.poses(0, min(grid.n_points, 65536))
    verts = loads.vertices(robot, (0.0, 0.0, 0.0))
    parts = [decomposed_statics(robot, x, w_ext=v) for v in verts]
    nb = parts[0][3]
    tau_all = np.stack([p[2] for p in parts])
    kernel = {}
    for label, tau in (("1_vertex", tau_all[:1]), ("8_vertices", tau_all)):
        k = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            polygon_margins(tau, nb, robot.t_min, robot.t_max)
            k = min(k, time.perf_counter() - t0)
        kernel[label] = k / x.shape[0] * 1e6
    out = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "step": args.step,
        "points": grid.n_points,
        "vertices": loads.n_vertices,
        "wall_s": best,
        "ratio_loads_to_gravity": best["loads_8"] / best["gravity"],
        "us_per_point": {k: v / grid.n_points * 1e6 for k, v in best.items()},
        "kernel_us_per_point_single_thread": kernel,
        "kernel_ratio": kernel["8_vertices"] / kernel["1_vertex"],
        "counts": counts,
    }
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "bench_loads.json").write_text(json.dumps(out, indent=2) + "\n")
    print(
        f"CRAFT, default box, step {args.step:g} m, {grid.n_points:,} points, every kind, "
        f"margins and release map, best of {args.repeat}:"
    )
    for name in cases:
        print(
            f"  {name:<8} {best[name]:7.2f} s  {out['us_per_point'][name]:6.2f} us/point  "
            f"SFW {counts[name]['sfw']:,} points"
        )
    print(f"  ratio 8 vertices / gravity: {out['ratio_loads_to_gravity']:.2f} (target <= 8)")
    print(
        f"  kernel alone (polygon_margins, 1 thread): {kernel['1_vertex']:.2f} us/point at 1 "
        f"vertex, {kernel['8_vertices']:.2f} at 8 ({out['kernel_ratio']:.2f}x)"
    )
    return out


if __name__ == "__main__":
    main()
