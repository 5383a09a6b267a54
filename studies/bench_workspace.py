"""Benchmark: CRAFT's workspace classification against a scipy-linprog-per-pose baseline.

Measured in one run, on the default box of CRAFT (exit-point footprint, z from 0 to the
lowest exit point) at ``--step`` (default 0.05 m, 347,480 points):

1. ``compute_workspace`` with every kind (sfw, pinv, rsfw_1..8, release_safe), margins
   and the release map, with 2 threads and with 1, and the classification alone (no
   margins kept, no release map), and on 1 thread with the numpy polygon kernel (the
   kernel before the compiled one): best of ``--repeat`` rounds, run round-robin;
2. where the single-thread time goes, in a staged pass over the same chunks (so the
   parts are disjoint and add up to its total, never negative): grid poses, CasADi
   model + decomposition, the classification (of which the polygon closed forms,
   compiled and numpy, timed again on their own), masks, margins and copies; beside it
   the single-thread ``compute_workspace`` CPU of step 1;
3. the baseline on ``--lp-sample`` random points of the same grid: scipy ``linprog``
   (HiGHS), one feasibility LP per pose and set (sfw and rsfw_1..8: 9 LPs; pinv needs
   none), and the agreement of its answers with ours;
4. in a child process (so its peak RSS and page faults are its own, and its heap is
   fresh, as a user's first run is), the same computation at ``--rss-step`` (default
   0.02 m, about 5.4 million points) with its CPU and system time and minor page
   faults, then saving it: the npz alone, then npz and meshes; then again in a second
   child with the numpy polygon kernel (the compute before, in the same run).

Prints the figures and the ratios and writes them to ``--out`` as JSON. Usage::

    python3 studies/bench_workspace.py [--step 0.05] [--repeat 5] [--lp-sample 300]
        [--rss-step 0.02] [--out out/bench_workspace]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from cdpr_ws import feasibility, load_robot
from cdpr_ws import io as cdpr_io
from cdpr_ws.feasibility import (
    classify_decomposed,
    decomposed_statics,
    polygon_margins,
)
from cdpr_ws.lambda_space import FEAS_TOL
from cdpr_ws.workspace import (
    Grid,
    _WorkspaceArrays,
    closed_form_chunk,
    compute_workspace,
    expand_kinds,
)


def timed(fun, repeat: int) -> tuple[float, float, object]:
    """Best wall time and the CPU time of that run [s], and the last result."""
    best = (np.inf, np.inf)
    out = None
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fun()
        best = min(best, (time.perf_counter() - w0, time.process_time() - c0))
    return best[0], best[1], out


def staged_profile(robot, grid: Grid, repeat: int) -> dict[str, float]:
    """Single-thread CPU [s] of the stages of ``compute_workspace`` (every kind, margins,
    release map), timed one after the other on the same chunks it uses, so the parts are
    disjoint and add up to ``total_cpu_s`` (best of ``repeat`` passes). The polygon
    closed forms run inside the classification; they are timed again on their own, with
    the compiled and the numpy kernel, as ``of_which_...`` (not parts of the sum)."""
    names = expand_kinds("all", robot.m)
    chunk = closed_form_chunk()
    best: dict[str, float] | None = None
    for _ in range(repeat):
        parts = dict.fromkeys(
            (
                "grid_poses_cpu_s",
                "model_and_decomposition_cpu_s",
                "classification_cpu_s",
                "masks_margins_copies_cpu_s",
            ),
            0.0,
        )
        arrays = _WorkspaceArrays(names, robot.m, grid.n_points, margins=True, release_map=True)
        for start in range(0, grid.n_points, chunk):
            stop = min(start + chunk, grid.n_points)
            c0 = time.process_time()
            x = grid.poses(start, stop)
            c1 = time.process_time()
            W, w, tau_p, nb, ok = decomposed_statics(robot, x)
            c2 = time.process_time()
            res = classify_decomposed(W, w, tau_p, nb, ok, robot.t_min, robot.t_max)
            c3 = time.process_time()
            arrays.store(slice(start, stop), res, FEAS_TOL)
            c4 = time.process_time()
            for key, dt in zip(parts, (c1 - c0, c2 - c1, c3 - c2, c4 - c3), strict=True):
                parts[key] += dt
        parts["total_cpu_s"] = sum(parts.values())
        if best is None or parts["total_cpu_s"] < best["total_cpu_s"]:
            best = parts
    assert best is not None
    x = grid.poses()
    _, _, tau_p, nb, _ = decomposed_statics(robot, x)
    _, c_kernel, _ = timed(lambda: polygon_margins(tau_p, nb, robot.t_min, robot.t_max), repeat)
    _, c_numpy, _ = timed(
        lambda: polygon_margins(tau_p, nb, robot.t_min, robot.t_max, kernel="numpy"), repeat
    )
    best["of_which_polygon_closed_forms_cpu_s"] = c_kernel
    best["polygon_closed_forms_numpy_kernel_cpu_s"] = c_numpy
    return best


def lp_classify(W: np.ndarray, w: np.ndarray, t_min: np.ndarray, t_max: np.ndarray) -> np.ndarray:
    """Baseline: (1 + m) feasibility LPs, sfw then each cable released; (m + 1,) bool."""
    m = W.shape[1]
    out = np.empty(m + 1, dtype=bool)
    bounds = [(float(lo), float(hi)) for lo, hi in zip(t_min, t_max, strict=True)]
    for q in range(m + 1):
        b = list(bounds)
        if q > 0:
            b[q - 1] = (0.0, 0.0)
        res = linprog(np.zeros(m), A_eq=W, b_eq=-w, bounds=b, method="highs")
        out[q] = res.status == 0
    return out


def child(step: float, kernel: str) -> None:
    """In a fresh process: load the model, compute (all kinds, margins, release map) at
    ``step`` with 2 threads and the polygon ``kernel`` (``auto``: compiled C; ``numpy``:
    the kernel before), save without and with meshes, and time ``np.savez_compressed``
    of the same arrays (the save before issue 11); print times, page faults and peak
    RSS."""
    from cdpr_ws import feasibility
    from cdpr_ws.model import get_model

    feasibility.DEFAULT_KERNEL = kernel

    robot = load_robot("craft")
    t0 = time.perf_counter()
    get_model(robot, codegen=True)  # CasADi build + generated C (cached on disk)
    t_model = time.perf_counter() - t0
    grid = Grid.default(robot, step)
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0, c0 = time.perf_counter(), time.process_time()
    res = compute_workspace(robot, grid)
    t_compute, c_compute = time.perf_counter() - t0, time.process_time() - c0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    rss_compute = r1.ru_maxrss / 1024
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res.save(Path(tmp) / "npz", meshes=False)
        t_npz = time.perf_counter() - t0
        t0 = time.perf_counter()
        res.save(Path(tmp) / "all")
        t_save = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (Path(tmp) / "all").iterdir()) / 2**20
        with np.load(Path(tmp) / "npz" / "workspace.npz") as z:
            arrays = {k: z[k] for k in z.files}
        t0 = time.perf_counter()
        with open(Path(tmp) / "old.npz", "wb") as f:
            np.savez_compressed(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        t_old = time.perf_counter() - t0
    rss_save = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        json.dumps(
            {
                "step": step,
                "kernel": kernel,
                "threads": 2,
                "poses": grid.n_points,
                "model_load_s": t_model,
                "compute_s": t_compute,
                "compute_cpu_s": c_compute,
                "compute_sys_s": r1.ru_stime - r0.ru_stime,
                "minor_page_faults_per_pose": (r1.ru_minflt - r0.ru_minflt) / grid.n_points,
                "peak_rss_after_compute_MiB": rss_compute,
                "save_npz_only_s": t_npz,
                "savez_compressed_baseline_s": t_old,
                "save_s": t_save,
                "saved_MiB": size,
                "peak_rss_after_save_MiB": rss_save,
                "sfw_volume": res.volume("sfw"),
            }
        )
    )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.05, help="grid step [m]")
    parser.add_argument("--repeat", type=int, default=5, help="runs; the best is reported")
    parser.add_argument("--lp-sample", type=int, default=300, help="poses of the baseline")
    parser.add_argument("--rss-step", type=float, default=0.02, help="step of the RSS run [m]")
    parser.add_argument("--out", default="out/bench_workspace")
    parser.add_argument("--child", type=float, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--kernel", default="auto", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        child(args.child, args.kernel)
        return {}
    load0 = os.getloadavg()
    robot = load_robot("craft")
    grid = Grid.default(robot, args.step)
    n = grid.n_points
    compute_workspace(robot, Grid.default(robot, 0.3))  # warm-up: load the generated C

    configs = {
        "all kinds + margins + release map, 2 threads": {"workers": 2},
        "all kinds + margins + release map, 1 thread": {"workers": 1},
        "classification only, 2 threads": {"workers": 2, "margins": False, "release_map": False},
        "classification only, 1 thread": {"workers": 1, "margins": False, "release_map": False},
        "all kinds + margins + release map, 1 thread, numpy kernel": {"workers": 1},
    }
    rows = {name: {"wall_s": np.inf, "cpu_s": np.inf} for name in configs}
    for _ in range(args.repeat):  # round robin, so a busy spell of the machine hits all
        for name, kwargs in configs.items():
            feasibility.DEFAULT_KERNEL = "numpy" if "numpy kernel" in name else "auto"
            wall, cpu, _ = timed(lambda kw=kwargs: compute_workspace(robot, grid, **kw), 1)
            feasibility.DEFAULT_KERNEL = "auto"
            if wall < rows[name]["wall_s"]:
                rows[name] = {"wall_s": wall, "cpu_s": cpu}
    for v in rows.values():
        v["us_per_pose"] = 1e6 * v["wall_s"] / n
    full = compute_workspace(robot, grid, workers=2)

    # where the (CPU) time goes, one thread, the same poses
    profile = staged_profile(robot, grid, args.repeat)
    profile["compute_workspace_1_thread_cpu_s"] = rows[
        "all kinds + margins + release map, 1 thread"
    ]["cpu_s"]
    x = grid.poses()
    W, w = decomposed_statics(robot, x)[:2]

    # baseline on a sample of the same points
    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(n, min(args.lp_sample, n), replace=False))
    t0 = time.perf_counter()
    lp = np.array([lp_classify(W[i], w[i], robot.t_min, robot.t_max) for i in idx])
    t_lp = (time.perf_counter() - t0) / len(idx)
    t0 = time.perf_counter()
    for i in idx:
        linprog(
            np.zeros(robot.m),
            A_eq=W[i],
            b_eq=-w[i],
            bounds=list(zip(robot.t_min, robot.t_max, strict=True)),
            method="highs",
        )
    t_lp1 = (time.perf_counter() - t0) / len(idx)
    flat = {k: v.reshape(-1)[idx] for k, v in full.masks.items()}
    mar = {k: v.reshape(-1)[idx] for k, v in full.margins.items()}
    names = ["sfw", *[f"rsfw_{k}" for k in range(1, robot.m + 1)]]
    disagree = 0
    near = 0
    for q, k in enumerate(names):
        clear = np.abs(mar[k]) > 1e-6
        near += int(np.count_nonzero(~clear))
        disagree += int(np.count_nonzero(clear & (flat[k] != lp[:, q])))

    ours = rows["all kinds + margins + release map, 2 threads"]["wall_s"] / n
    ours1 = rows["all kinds + margins + release map, 1 thread"]["wall_s"] / n
    report = {
        "command": "python3 studies/bench_workspace.py " + " ".join(sys.argv[1:]),
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "load_average_start": load0,
            "load_average_end": os.getloadavg(),
        },
        "grid": grid.to_dict() | {"poses": n},
        "runs": rows,
        "profile_1_thread": profile,
        "baseline": {
            "sample": len(idx),
            "linprog_9_lps_us_per_pose": 1e6 * t_lp,
            "linprog_1_lp_us_per_pose": 1e6 * t_lp1,
            "disagreements_on_clear_poses": disagree,
            "near_boundary_tests_skipped": near,
        },
        "ratios": {
            "linprog_9_lps / ours_2_threads": t_lp / ours,
            "linprog_9_lps / ours_1_thread": t_lp / ours1,
            "linprog_1_lp / ours_2_threads": t_lp1 / ours,
        },
        "volumes": full.volumes(),
    }
    one = rows["all kinds + margins + release map, 1 thread"]["cpu_s"]
    report["ratios"]["1-thread CPU, numpy kernel / C kernel"] = (
        rows["all kinds + margins + release map, 1 thread, numpy kernel"]["cpu_s"] / one
    )
    report["ratios"]["closed forms CPU, numpy / C"] = (
        profile["polygon_closed_forms_numpy_kernel_cpu_s"]
        / profile["of_which_polygon_closed_forms_cpu_s"]
    )
    if args.rss_step > 0:  # the fine grid now, then with the numpy kernel (before)
        report["rss"], report["rss_numpy_kernel"] = (
            _child(args.rss_step, k) for k in ("auto", "numpy")
        )
    print(format_report(report))
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "bench_workspace.json"
    cdpr_io.write_json(path, report)
    return report


def _child(step: float, kernel: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(step), "--kernel", kernel],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def format_report(r: dict) -> str:
    g = r["grid"]
    lines = [
        f"CRAFT, default box, step {g['step']} m: {g['poses']:,} poses "
        f"(load average {r['machine']['load_average_start'][0]:.2f} at start, "
        f"{r['machine']['load_average_end'][0]:.2f} at end, {r['machine']['cpus']} CPUs)",
        f"{'run':<48} {'wall [s]':>9} {'cpu [s]':>9} {'us/pose':>9}",
    ]
    for name, v in r["runs"].items():
        lines.append(f"{name:<48} {v['wall_s']:9.3f} {v['cpu_s']:9.3f} {v['us_per_pose']:9.2f}")
    b = r["baseline"]
    lines.append(
        f"scipy linprog per pose ({b['sample']} poses): 9 LPs (sfw + rsfw_1..8) "
        f"{b['linprog_9_lps_us_per_pose']:.0f} us/pose, 1 LP (sfw) "
        f"{b['linprog_1_lp_us_per_pose']:.0f} us/pose; disagreements on clear poses: "
        f"{b['disagreements_on_clear_poses']} (near-boundary tests skipped: "
        f"{b['near_boundary_tests_skipped']})"
    )
    for name, v in r["ratios"].items():
        lines.append(f"ratio {name}: {v:,.0f}x" if v >= 100 else f"ratio {name}: {v:.2f}x")
    lines.append(
        "single-thread CPU profile [s]: "
        + ", ".join(f"{k} {v:.3f}" for k, v in r["profile_1_thread"].items())
    )
    for key in ("rss", "rss_numpy_kernel"):
        if key not in r:
            continue
        s = r[key]
        lines.append(
            f"{s['kernel']} kernel, {s['threads']} threads: step {s['step']} m, "
            f"{s['poses']:,} poses, "
            f"fresh process (model load "
            f"{s['model_load_s']:.1f} s, not counted): compute {s['compute_s']:.1f} s wall, "
            f"{s['compute_cpu_s']:.1f} s CPU ({s['compute_sys_s']:.1f} s system, "
            f"{s['minor_page_faults_per_pose']:.2f} page faults per pose), "
            f"peak RSS {s['peak_rss_after_compute_MiB']:.0f} MiB; save npz only "
            f"{s['save_npz_only_s']:.1f} s, npz + meshes {s['save_s']:.1f} s "
            f"({s['saved_MiB']:.0f} MiB on disk), peak RSS {s['peak_rss_after_save_MiB']:.0f} MiB; "
            f"np.savez_compressed of the same arrays {s['savez_compressed_baseline_s']:.1f} s"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
