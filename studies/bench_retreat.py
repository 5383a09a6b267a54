"""Benchmark: planning time of a retreat per (pose, cable), p50 and p99 (issue 14 §5).

Plans a seeded random set of ``--n`` (pose, cable) pairs of CRAFT with the pose in the
SFW (0.1 m grid) and outside RSFW_k, at the controller's period dt = 1 ms and at the
study's 10 ms, after one warm-up plan per cable (the target grid is classified once per
robot, orientation and step, and cached; its cold cost is reported separately). The
baselines are measured in the same run: one ``solve_tensions`` call at one pose, and one
``release_trajectory`` in place (0.6 s at 1 ms, 601 samples).

Usage::

    python3 studies/bench_retreat.py [--n 200] [--seed 1] [--out out/bench_retreat]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cdpr_ws import load_robot
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.release import release_trajectory, trapezoid
from cdpr_ws.retreat import RetreatLimits, plan_retreat
from cdpr_ws.tension import solve_tensions
from cdpr_ws.workspace import Grid


def _percentiles(times: list[float]) -> dict:
    t = np.asarray(times) * 1e3
    return {
        "n": int(t.size),
        "p50_ms": float(np.percentile(t, 50)),
        "p99_ms": float(np.percentile(t, 99)),
        "max_ms": float(t.max()),
    }


def _repeat(fun, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fun()
        out.append(time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="out/bench_retreat")
    args = parser.parse_args(argv)
    robot = load_robot("craft")
    poses = Grid.default(robot, 0.1).poses()
    feas = classify_poses(robot, poses)
    pairs = np.argwhere(feas.sfw[:, None] & (feas.min_tension > robot.t_min[None, :]))
    rng = np.random.default_rng(args.seed)
    chosen = pairs[rng.choice(pairs.shape[0], size=min(args.n, pairs.shape[0]), replace=False)]
    # cold: the first plan classifies the target grid
    t0 = time.perf_counter()
    plan_retreat(robot, poses[chosen[0, 0]], int(chosen[0, 1]) + 1, RetreatLimits(dt=0.01))
    cold = time.perf_counter() - t0
    for k in range(robot.m):  # warm the per-cable target lists
        plan_retreat(robot, [2.5, 3.0, 0.5, 0, 0, 0], k + 1, RetreatLimits(dt=0.01))
    pose0 = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])
    base_solve = _repeat(lambda: solve_tensions(robot, pose0, method="polygon"), 200)
    prof = trapezoid(0.2, 0.2, 0.2)
    base_release = _repeat(lambda: release_trajectory(robot, pose0, 1, prof, 0.001), 20)
    results = {}
    for dt in (0.001, 0.01):
        lim = RetreatLimits(dt=dt)
        times, samples, found = [], [], 0
        for i, k in tqdm(chosen, desc=f"dt {dt:g} s", disable=None):
            t0 = time.perf_counter()
            plan = plan_retreat(robot, poses[i], int(k) + 1, lim)
            times.append(time.perf_counter() - t0)
            samples.append(plan.samples)
            found += plan.found
        results[f"dt={dt:g}"] = {
            **_percentiles(times),
            "found": found,
            "samples_p50": float(np.median(samples)),
        }
    out = {
        "pairs_outside_rsfw": int(pairs.shape[0]),
        "cold_first_plan_s": cold,
        "baseline_solve_tensions_one_pose": _percentiles(base_solve),
        "baseline_release_trajectory_601_samples": _percentiles(base_release),
        "plan_retreat": results,
    }
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "bench_retreat.json").write_text(json.dumps(out, indent=1) + "\n")
    b1, b2 = out["baseline_solve_tensions_one_pose"], out["baseline_release_trajectory_601_samples"]
    print(f"cold first plan (target grid, 0.05 m): {cold:.2f} s")
    print(
        f"baseline solve_tensions, one pose: p50 {b1['p50_ms']:.3f} ms, p99 {b1['p99_ms']:.3f} ms"
    )
    print(
        f"baseline release_trajectory, 601 samples: p50 {b2['p50_ms']:.1f} ms, "
        f"p99 {b2['p99_ms']:.1f} ms"
    )
    for name, r in results.items():
        print(
            f"plan_retreat {name} s: p50 {r['p50_ms']:.1f} ms, p99 {r['p99_ms']:.1f} ms, max "
            f"{r['max_ms']:.1f} ms over n = {r['n']} pairs ({r['found']} found, median "
            f"{r['samples_p50']:.0f} samples)"
        )
    return out


if __name__ == "__main__":
    main()
    sys.exit(0)
