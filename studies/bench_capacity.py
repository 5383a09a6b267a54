"""Benchmark and distribution: CRAFT's capacity margin against the gravity-only classification.

Measured in one run, single-threaded, on the default box of CRAFT (exit-point footprint,
z from 0 to the lowest exit point) at ``--step`` (default 0.05 m, 347,480 poses), best
wall time of ``--repeat`` rounds run round-robin (and the CPU time of that run):

1. the gravity-only classification of the same poses, three ways:
   ``classify_poses`` with everything (sfw, pinv, rsfw_1..8 and the release map: what
   ``compute_workspace`` computes per point), ``classify_poses(release_map=False)``, and
   ``compute_workspace(kinds=["sfw"], margins=False, workers=1)`` (grid included);
2. ``capacity_margin`` (null-space closed form, default length scale);
   ``capacity_decomposed`` on the statics and decomposition of ``Model.tda`` computed
   beforehand (the extra cost when a workspace pass shares them with the
   classification); and the direct SVD path on ``--direct-sample`` poses (the path of
   other m and rank-deficient W);
3. the ratios capacity / classification per pose (issue 11 section 7 asks for <= 2).

Then the distribution of the capacity margin over CRAFT's SFW at ``--dist-step``
(default 0.1 m; the SFW mask from ``compute_workspace``), for the default length scale
and for L = 1 m, and the count of poses where the margin's sign contradicts the SFW mask
(0 expected). Prints the figures and writes them to ``--out`` as JSON. Usage::

    python3 studies/bench_capacity.py [--step 0.05] [--repeat 5] [--dist-step 0.1]
        [--direct-sample 2000] [--out out/bench_capacity]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cdpr_ws import io as cdpr_io
from cdpr_ws import load_robot
from cdpr_ws.capacity import (
    capacity_decomposed,
    capacity_margin,
    default_length_scale,
    margin_distribution,
)
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.model import get_model
from cdpr_ws.robot import Robot
from cdpr_ws.workspace import Grid, compute_workspace

SIGN_TOL = 1e-6
"""[N] margins within this of 0 are not counted as contradicting the SFW mask."""


def round_robin(funs: dict[str, Callable[[], object]], repeat: int) -> dict[str, dict]:
    """Best wall time [s] of each function over ``repeat`` interleaved rounds."""
    best = {name: (np.inf, np.inf) for name in funs}
    for _ in range(repeat):
        for name, fun in funs.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fun()
            t = (time.perf_counter() - w0, time.process_time() - c0)
            best[name] = min(best[name], t)
    return {name: {"wall_s": w, "cpu_s": c} for name, (w, c) in best.items()}


def distribution(robot: Robot, step: float) -> dict:
    """Capacity-margin distribution over the SFW of ``robot`` at ``step`` [m]."""
    grid = Grid.default(robot, step)
    ws = compute_workspace(robot, grid, kinds=["sfw"], margins=False, release_map=False)
    sfw = ws.mask("sfw").reshape(-1)
    poses = grid.poses()
    out: dict = {"step": step, "poses": int(poses.shape[0]), "sfw_points": int(sfw.sum())}
    for name, length in (("default", None), ("1 m", 1.0)):
        res = capacity_margin(robot, poses, length_scale=length)
        out[f"L = {name}"] = {
            "length_scale_m": res.length_scale,
            "over_sfw": margin_distribution(res.margin, sfw),
            "outside_sfw": margin_distribution(res.margin, ~sfw),
            "sign_contradicts_sfw": int(
                np.count_nonzero(sfw & (res.margin < -SIGN_TOL))
                + np.count_nonzero(~sfw & (res.margin > SIGN_TOL))
            ),
            "direct_path_points": int(res.direct.sum()),
        }
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.05, help="grid step of the timing [m]")
    parser.add_argument("--repeat", type=int, default=5, help="rounds; the best is reported")
    parser.add_argument("--dist-step", type=float, default=0.1, help="distribution step [m]")
    parser.add_argument("--direct-sample", type=int, default=2000, help="poses, direct path")
    parser.add_argument("--out", default="out/bench_capacity")
    args = parser.parse_args(argv)

    robot = load_robot("craft")
    grid = Grid.default(robot, args.step)
    poses = grid.poses()
    n = poses.shape[0]
    rng = np.random.default_rng(0)
    sample = poses[rng.choice(n, size=min(args.direct_sample, n), replace=False)]
    # warm up: build and compile the model, fill the caches
    classify_poses(robot, poses[:4096])
    capacity_margin(robot, poses[:4096])
    capacity_margin(robot, sample[:16], method="direct")
    W, w, tau_p, nb, _ = get_model(robot, codegen=True).tda(poses)
    ok = np.ones(n, dtype=bool)
    length = default_length_scale(robot)
    load0 = os.getloadavg()
    funs: dict[str, Callable[[], object]] = {
        "classify_poses (all sets + release map)": lambda: classify_poses(robot, poses),
        "classify_poses (release_map=False)": lambda: classify_poses(
            robot, poses, release_map=False
        ),
        "compute_workspace (sfw only, 1 thread)": lambda: compute_workspace(
            robot, grid, kinds=["sfw"], margins=False, release_map=False, workers=1
        ),
        "capacity_margin": lambda: capacity_margin(robot, poses),
        "capacity_decomposed (given Model.tda)": lambda: capacity_decomposed(
            W, w, tau_p, nb, ok, robot.t_min, robot.t_max, length_scale=length
        ),
    }
    rows = round_robin(funs, args.repeat)
    for v in rows.values():
        v["us_per_pose"] = 1e6 * v["wall_s"] / n
        v["cpu_us_per_pose"] = 1e6 * v["cpu_s"] / n
    direct = round_robin(
        {"direct": lambda: capacity_margin(robot, sample, method="direct")}, args.repeat
    )["direct"]
    ratios = {
        f"{top} / {name}": {
            "wall": rows[top]["wall_s"] / v["wall_s"],
            "cpu": rows[top]["cpu_s"] / v["cpu_s"],
        }
        for top in ("capacity_margin", "capacity_decomposed (given Model.tda)")
        for name, v in rows.items()
        if name.startswith(("classify", "compute"))
    }
    report = {
        "command": "python3 studies/bench_capacity.py " + " ".join(sys.argv[1:]),
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "load_average_start": load0,
            "load_average_end": os.getloadavg(),
        },
        "grid": grid.to_dict() | {"poses": n},
        "length_scale_m": default_length_scale(robot),
        "runs": rows,
        "direct_path": {
            "poses": int(sample.shape[0]),
            "us_per_pose": 1e6 * direct["wall_s"] / sample.shape[0],
        },
        "ratios": ratios,
        "distribution": distribution(robot, args.dist_step),
    }
    print(format_report(report))
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "bench_capacity.json"
    cdpr_io.write_json(path, report)
    return report


def format_report(r: dict) -> str:
    g = r["grid"]
    m = r["machine"]
    lines = [
        f"CRAFT, default box, step {g['step']} m: {g['poses']:,} poses, one thread "
        f"(load average {m['load_average_start'][0]:.2f} at start, "
        f"{m['load_average_end'][0]:.2f} at end, {m['cpus']} CPUs)",
        f"{'run':<42} {'wall [s]':>9} {'cpu [s]':>9} {'us/pose':>9} {'cpu us/pose':>11}",
    ]
    for name, v in r["runs"].items():
        lines.append(
            f"{name:<42} {v['wall_s']:9.3f} {v['cpu_s']:9.3f} {v['us_per_pose']:9.2f} "
            f"{v['cpu_us_per_pose']:11.2f}"
        )
    d = r["direct_path"]
    lines.append(
        f"capacity_margin, direct SVD path ({d['poses']} poses): {d['us_per_pose']:.1f} us/pose"
    )
    for name, v in r["ratios"].items():
        lines.append(f"ratio {name}: {v['wall']:.2f} (wall), {v['cpu']:.2f} (cpu)")
    dist = r["distribution"]
    lines.append(
        f"capacity margin over the SFW, step {dist['step']} m "
        f"({dist['sfw_points']:,} of {dist['poses']:,} points) [N]:"
    )
    for key, v in dist.items():
        if not key.startswith("L = "):
            continue
        s = v["over_sfw"]
        lines.append(
            f"  L = {v['length_scale_m']:.4f} m: n {s['n']} (excluded {s['excluded']}), "
            f"min {s['min']:.3f}, q1 {s['q1']:.3f}, median {s['median']:.3f}, "
            f"q3 {s['q3']:.3f}, max {s['max']:.3f}, mean {s['mean']:.3f}; "
            f"sign contradicts the SFW at {v['sign_contradicts_sfw']} points, "
            f"direct path {v['direct_path_points']} points"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
