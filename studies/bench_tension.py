"""Benchmark: tension distribution on CRAFT, four ways on the same poses.

Times, on the same N poses (default 10,000) of CRAFT:

1. ``polygon`` batched (``solve_tensions(..., codegen=True)``)
   (best of ``--repeat`` runs);
2. ``polygon`` one pose at a time: ``RealtimeSolver.solve`` (W(x) included; the same
   minimum-norm solution from one generated C function), with its p50 / p99 latency,
   and ``solve_tensions`` called with one pose (on the first 1,000 poses);
3. the cvxpy + Clarabel QP, the problem built once and reused (``method="qp"``);
4. scipy's ``linprog`` (HiGHS) feasibility test, one pose at a time.

It prints microseconds per pose and the ratios, all measured in this run, and writes
them to ``--out`` as JSON. Usage::

    python3 studies/bench_tension.py [--n 10000] [--qp-n N] [--out out/bench_tension]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linprog
from tqdm import tqdm

from cdpr_ws import io as cdpr_io
from cdpr_ws import load_robot, solve_tensions
from cdpr_ws.tension import build_problem, solve_problem
from cdpr_ws.tension.realtime import RealtimeSolver


def sample_poses(robot, n: int, seed: int = 0) -> np.ndarray:
    """Uniform poses in the exit-point box (z from 0.1 m to the lowest exit point - 0.2 m)
    with orientations uniform in [-0.15, 0.15] rad."""
    rng = np.random.default_rng(seed)
    lo = np.array([robot.a[:, 0].min(), robot.a[:, 1].min(), 0.1])
    hi = np.array([robot.a[:, 0].max(), robot.a[:, 1].max(), robot.a[:, 2].min() - 0.2])
    return np.hstack([rng.uniform(lo, hi, (n, 3)), rng.uniform(-0.15, 0.15, (n, 3))])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="number of poses")
    parser.add_argument(
        "--qp-n",
        type=int,
        default=None,
        help="poses for the QP and linprog baselines (default: all)",
    )
    parser.add_argument(
        "--repeat", type=int, default=5, help="repeats of the batched solve; the best is reported"
    )
    parser.add_argument("--out", default="out/bench_tension")
    args = parser.parse_args(argv)
    robot = load_robot("craft")
    poses = sample_poses(robot, args.n)
    nq = args.n if args.qp_n is None else min(args.qp_n, args.n)
    quiet = not os.isatty(1)

    solve_tensions(robot, poses[:10], codegen=True)  # warm-up: compile / load the library
    runs = []
    for _ in range(args.repeat):  # best of several: the machine is shared and noisy
        t0 = time.perf_counter()
        batched = solve_tensions(robot, poses, codegen=True)
        runs.append((time.perf_counter() - t0) / args.n)
    t_batch = min(runs)

    rt = RealtimeSolver(robot)
    rt.solve(poses[0])
    lat = np.empty(args.n)
    taus = np.empty((args.n, robot.m))
    for k in range(args.n):
        s = time.perf_counter()
        out = rt.solve(poses[k])
        lat[k] = time.perf_counter() - s
        taus[k] = out.tau
    t_single = lat.mean()

    # the batched API called with one pose at a time (same algorithm, per-call overhead)
    ns = min(args.n, 1000)
    solve_tensions(robot, poses[0], codegen=True)
    t0 = time.perf_counter()
    for k in range(ns):
        solve_tensions(robot, poses[k], codegen=True)
    t_api_single = (time.perf_counter() - t0) / ns

    prob = build_problem(robot, poses[:nq])
    solve_problem(build_problem(robot, poses[:2]), "qp")  # build the cvxpy problem once
    t0 = time.perf_counter()
    qp = solve_problem(prob, "qp")
    t_qp = (time.perf_counter() - t0) / nq

    t0 = time.perf_counter()
    lp_found = np.empty(nq, dtype=bool)
    for k in tqdm(range(nq), desc="linprog", disable=quiet):
        r = linprog(
            np.zeros(robot.m),
            A_eq=prob.W[k],
            b_eq=-prob.w_ext[k],
            bounds=list(zip(robot.t_min, robot.t_max, strict=True)),
            method="highs",
        )
        lp_found[k] = r.status == 0
    t_lp = (time.perf_counter() - t0) / nq

    f = batched.found[:nq]
    agree = {
        "polygon_vs_qp_max_abs_N": float(np.nanmax(np.abs(batched.tau[:nq][f] - qp.tau[f]))),
        "found_agree_qp": bool(np.array_equal(f, qp.found)),
        "found_agree_linprog": bool(np.array_equal(f, lp_found)),
        "single_vs_batch_max_abs_N": float(np.nanmax(np.abs(taus - batched.tau))),
    }
    us = 1e6
    result = {
        "poses": args.n,
        "batched_runs_us_per_pose": [r * 1e6 for r in runs],
        "baseline_poses": nq,
        "feasible_fraction": float(batched.found.mean()),
        "us_per_pose": {
            "polygon_batched": t_batch * us,
            "polygon_single_realtime": t_single * us,
            "polygon_single_solve_tensions": t_api_single * us,
            "qp_clarabel_reused": t_qp * us,
            "linprog_per_pose": t_lp * us,
        },
        "single_latency_us": {
            "p50": float(np.percentile(lat, 50) * us),
            "p99": float(np.percentile(lat, 99) * us),
            "max": float(lat.max() * us),
        },
        "ratios": {
            "qp_over_polygon_batched": t_qp / t_batch,
            "qp_over_polygon_single": t_qp / t_single,
            "linprog_over_polygon_batched": t_lp / t_batch,
            "polygon_single_over_batched": t_single / t_batch,
        },
        "agreement": agree,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
    }
    print(
        f"CRAFT, {args.n} poses ({nq} for the QP and linprog baselines), "
        f"{100 * result['feasible_fraction']:.1f} % feasible"
    )
    print(f"{'method':<28}{'us/pose':>12}{'QP / method':>14}")
    for name, v in result["us_per_pose"].items():
        print(f"{name:<28}{v:12.2f}{t_qp * us / v:14.1f}")
    lat_ = result["single_latency_us"]
    print(
        f"single-pose latency: p50 {lat_['p50']:.1f} us, p99 {lat_['p99']:.1f} us, "
        f"max {lat_['max']:.1f} us"
    )
    print("agreement:", json.dumps(agree))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cdpr_io.write_json(out / "bench_tension.json", result)
    return result


if __name__ == "__main__":
    main()
