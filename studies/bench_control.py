"""Benchmark: controller step latency and closed-loop simulation speed.

* ``Controller.step`` for m = 8 (the paper's 5th-order Butterworth detector, reaction
  stop), measured inside a closed-loop run of the circular trajectory: p50 / p99 /
  max latency over --calls calls (default 100,000 = 100 s at 1 kHz), against baselines
  measured in the same run: an empty Python call and the RealtimeSolver alone (the core
  piece of every step), both on the same poses.
* The full loop (1 kHz controller, plant at 0.25 ms inner steps, sensors, recording):
  simulated time / wall time, and / process CPU time (less sensitive to other load).

The loop runs with Python's garbage collector frozen and disabled, as a real-time loop
should (docs/control.md#real-time). Writes bench_control.json into --out (default
out/bench_control/). Usage::

    python3 studies/bench_control.py [--calls 100000] [--out DIR]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.robot import load_robot
from cdpr_ws.sim import Plant, PlantConfig, simulate
from cdpr_ws.tension.realtime import RealtimeSolver
from cdpr_ws.trajectory import paper_circle


def _pct(ts: np.ndarray) -> dict[str, float]:
    us = ts * 1e6
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "p999_us": float(np.percentile(us, 99.9)),
        "max_us": float(us.max()),
        "calls": int(us.size),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--out", default="out/bench_control")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot("craft")
    n = int(args.calls)
    traj = paper_circle(robot, radius=0.5, period=10.0, turns=float("inf"))
    ctrl = Controller(robot, traj, ControllerConfig(detector="paper"))
    plant = Plant(robot, ctrl.winch, PlantConfig())
    simulate(robot, ctrl, 0.2, plant=plant)  # warm-up (JIT-free, but caches and buffers)
    load0 = os.getloadavg()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        cpu0 = time.process_time()
        res = simulate(robot, ctrl, n * 1e-3, plant=plant, seed=1)
        cpu = time.process_time() - cpu0
        # baselines on the same poses
        solver = RealtimeSolver(robot)
        poses = res.x_d
        t_solve = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            solver.solve(poses[i])
            t_solve[i] = time.perf_counter() - t0
        t_empty = np.empty(n)

        def empty(*a):
            return None

        for i in range(n):
            t0 = time.perf_counter()
            empty(i, poses, poses, poses)
            t_empty[i] = time.perf_counter() - t0
    finally:
        gc.enable()
        gc.unfreeze()
    load1 = os.getloadavg()
    step = _pct(res.step_times)
    solve = _pct(t_solve)
    result = {
        "title": "controller step latency and closed-loop simulation speed",
        "command": "python3 studies/bench_control.py --calls " + str(n),
        "machine": {
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average_before": load0,
            "load_average_after": load1,
        },
        "step": step,
        "baseline_realtime_solver": solve,
        "baseline_empty_call": _pct(t_empty),
        "step_over_solver_p50": step["p50_us"] / solve["p50_us"],
        "stopped": res.stop_time is not None,
        "stop_reason": res.stop_reason,
        "simulated_s": res.duration,
        "wall_s": res.wall_time,
        "cpu_s": cpu,
        "real_time_factor_wall": res.real_time_factor,
        "real_time_factor_cpu": res.duration / cpu,
        "plant_substeps": plant.config.substeps,
        "plant_codegen": plant.codegen_used,
    }
    (out / "bench_control.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
