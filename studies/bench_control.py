"""Benchmark: controller step latency and closed-loop simulation speed.

* ``Controller.step`` for m = 8 (the paper's 5th-order Butterworth detector, reaction
  stop), measured inside a closed-loop run of the circular trajectory: p50 / p99 /
  max latency over --calls calls (default 100,000 = 100 s at 1 kHz), against baselines
  measured in the same run: an empty Python call and the RealtimeSolver alone (the core
  piece of every step), both on the same poses.
* The full loop (1 kHz controller, plant at 0.25 ms inner steps, sensors, recording):
  simulated time / wall time, and / process CPU time (less sensitive to other load).
* Release starts (issue 13 section 4): ``Controller.step`` with ``reaction="release"``
  at the paper's release pose, a detector that flags cable 1 every 1.5 s (so a release,
  its hold, its fall and the wait for the residuals to settle, then the next), over
  --release-steps steps (default 10^6) of synthetic measurements: p50 / p99 / max over
  every step and over the steps that start a release.

The loop runs with Python's garbage collector frozen and disabled, as a real-time loop
should (docs/control.md#real-time). Writes bench_control.json into --out (default
out/bench_control/). Usage::

    python3 studies/bench_control.py [--calls 100000] [--release-steps 1000000] [--out DIR]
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


class _EveryFewSeconds:
    """A detector stub: flags cable 1 for one period every ``every`` seconds."""

    def __init__(self, m: int, every: float = 1.5, t_on: float = 0.2) -> None:
        self.m, self.every, self.t_on = m, every, t_on
        self._none = np.zeros(m, dtype=bool)
        self._one = self._none.copy()
        self._one[0] = True

    def update(self, tau_measured, tau_ff, t):
        return self._one if abs(t % self.every - self.t_on) < 5e-4 else self._none

    def reset(self) -> None:
        pass

    def rearm(self) -> None:
        pass


def release_starts(robot, n: int) -> dict:
    """Step latencies over n synthetic periods with a release every 1.5 s."""
    from cdpr_ws.experiments import RELEASE_POSE
    from cdpr_ws.tension import solve_tensions
    from cdpr_ws.trajectory import Hold

    pose = np.array(RELEASE_POSE)
    cfg = ControllerConfig(reaction="release", saturation_samples=0)
    ctrl = Controller(robot, Hold(pose), cfg, detector=_EveryFewSeconds(robot.m))
    q = ctrl.initial_angles()
    qd = np.zeros(robot.m)
    tau = solve_tensions(robot, pose).tau[0]
    tau[0] += 30.0  # cable 1 carries more than planned: the isolation picks it
    noise = np.random.default_rng(0).normal(0.0, 0.5, (4096, robot.m))
    samples = tau + noise
    times = np.empty(n)
    start = np.zeros(n, dtype=bool)
    modes = np.empty(n, dtype=np.int8)
    code = {"nominal": 0, "release": 1, "stop": 2}
    prev = "nominal"
    for i in range(n):
        t = i * 1e-3
        sample = samples[i & 4095]
        t0 = time.perf_counter()
        _, status = ctrl.step(t, q, qd, sample)
        times[i] = time.perf_counter() - t0
        mode = status.mode
        start[i] = mode == "release" and prev != "release"
        modes[i] = code[mode]
        prev = mode
    return {
        "all_steps": _pct(times),
        "release_start_steps": _pct(times[start]) if start.any() else None,
        "releases": int(start.sum()),
        "stopped": bool((modes == 2).any()),
        "stop_reason": status.reason if (modes == 2).any() else "",
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--release-steps", type=int, default=1_000_000)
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
        releases = release_starts(robot, int(args.release_steps))
    finally:
        gc.enable()
        gc.unfreeze()
    load1 = os.getloadavg()
    step = _pct(res.step_times)
    solve = _pct(t_solve)
    result = {
        "title": "controller step latency and closed-loop simulation speed",
        "command": f"python3 studies/bench_control.py --calls {n} "
        f"--release-steps {args.release_steps}",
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
        "release": releases,
    }
    (out / "bench_control.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
