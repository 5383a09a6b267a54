"""Benchmark: the real-time solver at poses where its fast decomposition is inaccurate.

At such poses (err >= DECOMP_TOL: the first six columns of W near-singular) the
RealtimeSolver used to redo the solve by its numpy/QR path (0.9-1.8 ms in
docs/benchmarks.md); it now calls a second compiled function with a Householder QR of
W^T (:func:`cdpr_ws.tension.realtime.householder_tda`). This script finds such poses
among --scan random poses (uniform in the exit-point box, orientations in +/-0.5 rad),
times ``RealtimeSolver.solve`` on them --repeat times each, and, in the same run, the
numpy path (``RealtimeSolver._slow``) on the same poses and the solve at ordinary
poses. Prints and writes JSON to --out. Usage::

    python3 studies/bench_realtime_robust.py [--scan 100000] [--repeat 200] [--out DIR]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws.lambda_space import DECOMP_TOL
from cdpr_ws.model import get_model
from cdpr_ws.tension.realtime import RealtimeSolver


def _pct(ts: list[float]) -> dict[str, float]:
    us = np.asarray(ts) * 1e6
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "calls": int(us.size),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scan", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=200)
    parser.add_argument("--out", default="out/bench_realtime_robust")
    args = parser.parse_args(argv)
    robot = load_robot("craft")
    rng = np.random.default_rng(1)
    lo = np.array([robot.a[:, 0].min(), robot.a[:, 1].min(), 0.1])
    hi = np.array([robot.a[:, 0].max(), robot.a[:, 1].max(), robot.a[:, 2].min() - 0.2])
    poses = np.hstack([rng.uniform(lo, hi, (args.scan, 3)), rng.uniform(-0.5, 0.5, (args.scan, 3))])
    err = get_model(robot).tda(poses)[-1]
    hard = poses[~(err < DECOMP_TOL)]
    easy = poses[err < DECOMP_TOL][: max(hard.shape[0], 1) * 4]
    solver = RealtimeSolver(robot)
    for p in hard[:3]:
        solver.solve(p)  # warm-up
    t_hard, t_numpy, t_easy = [], [], []
    # the thread's CPU time of the same calls: leaves out the time the process waits
    # for a core (a shared machine's scheduling), which the wall time includes
    c_hard, c_easy = [], []
    wall, cpu = time.perf_counter, time.thread_time
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        # each path in its own loop: interleaving the numpy path's calls between the
        # compiled ones evicted the compiled path's data and code from the caches and
        # tripled its time (p50 48 against 18 us), which a control loop never sees
        for _ in range(args.repeat):
            for p in hard:
                c0, t0 = cpu(), wall()
                solver.solve(p)
                t1, c1 = wall(), cpu()
                t_hard.append(t1 - t0)
                c_hard.append(c1 - c0)
        for _ in range(args.repeat):
            for p in hard:
                solver.solve(p)  # sets the inputs of the numpy path to this pose
                t0 = wall()
                solver._slow(None)
                t_numpy.append(wall() - t0)
        for _ in range(args.repeat):
            for p in easy:
                c0, t0 = cpu(), wall()
                solver.solve(p)
                t1, c1 = wall(), cpu()
                t_easy.append(t1 - t0)
                c_easy.append(c1 - c0)
    finally:
        gc.enable()
        gc.unfreeze()
    result = {
        "title": "real-time solver at poses where the fast decomposition is inaccurate",
        "command": f"python3 studies/bench_realtime_robust.py --scan {args.scan} "
        f"--repeat {args.repeat}",
        "load_average": os.getloadavg(),
        "hard_poses": int(hard.shape[0]),
        "scanned": int(args.scan),
        "solve_at_hard_poses": _pct(t_hard),
        "numpy_path_at_hard_poses": _pct(t_numpy),
        "solve_at_ordinary_poses": _pct(t_easy),
        "solve_at_hard_poses_thread_cpu": _pct(c_hard),
        "solve_at_ordinary_poses_thread_cpu": _pct(c_easy),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_realtime_robust.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
