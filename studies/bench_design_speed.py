"""Benchmark (issue 23 §6): one design at 0.1 m on a warm worker, and the 10,000-design
sweep from the command line, each against its baseline in the same run.

1. **One design**, ``studies/design_craft.toml``'s mid design at ``--step`` (0.1 m:
   44,548 points, every kind and the release map, the error bars), one thread, warm:
   ``evaluate_design`` as it is (the statics by the C kernel of
   :mod:`cdpr_ws.statics_kernel`) against the baseline of the same call with the statics
   by the CasADi graph (``Model._fast = False``), round-robin, ``--repeat`` rounds; with
   the classification alone (``classify_decomposed`` on the precomputed statics) for
   reference. Wall and CPU (thread) times: under load the CPU time is what the code
   costs, the wall time what the machine gave.
2. **A sweep from the command line** with an empty compiled-code cache
   (``CDPR_WS_CACHE`` a new folder: the model and both kernels compiled in the run):
   ``cdpr-ws design sweep`` of ``--designs`` Sobol designs with ``--workers 2``, timed
   end to end, and extrapolated to 10,000 designs as start-up + 10,000 x the per-design
   time of the second half of its rows (their ``eval_time``, the rate once every worker
   is warm), unless ``--designs`` is already 10,000.
3. With ``--adaptive``: the mid design evaluated with ``[grid] adaptive`` on a 0.02 m
   fine grid (``ADAPTIVE_CASES``), its CPU time against the 0.1 m uniform evaluation and
   its volumes against the 0.02 m uniform grid's.
4. With ``--rescue``: the mid design with ``rescue_time`` added to the kinds (the
   ``rescue_volume`` metric, in-place times, ``rescue_within`` 0.5 s) against the same
   design without it, round-robin in the same run (CPU per call, thread time); and the
   retreat plans ``rescue_retreat = "needed"`` would add (counted, not run).

Prints the figures and the load average before and after. Usage::

    python3 studies/bench_design_speed.py [--step 0.1] [--repeat 7] [--designs 400]
        [--adaptive] [--rescue] [--no-sweep]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cdpr_ws import statics_kernel
from cdpr_ws.design import evaluate_design, load_spec, read_results
from cdpr_ws.feasibility import classify_decomposed, decomposed_statics
from cdpr_ws.model import compile_c_source, use_parametric_model

SPEC = Path(__file__).with_name("design_craft.toml")


def _spec(step: float, folder: Path):
    text = SPEC.read_text(encoding="utf-8").replace("step = 0.1 ", f"step = {step!r} ")
    path = folder / "design.toml"
    path.write_text(text, encoding="utf-8")
    return load_spec(path), path


def _timed(fun) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.thread_time()
    fun()
    return time.perf_counter() - w0, time.thread_time() - c0


def one_design(spec, repeat: int) -> dict:
    values = spec.midpoint()
    robot = spec.robot(values)
    model = use_parametric_model(robot)
    kernel_fun = statics_kernel.load(compile_c_source)  # compiled once, before timing
    if kernel_fun is None:
        raise SystemExit("no C compiler: the statics kernel cannot be measured")

    def run(kernel: bool) -> None:
        # every design binds a new model, which asks load() for the kernel
        statics_kernel._STATE["fun"] = kernel_fun if kernel else None
        try:
            evaluate_design(spec, values)
        finally:
            statics_kernel._STATE["fun"] = kernel_fun

    run(True)  # warm both
    run(False)
    times: dict[str, list] = {"kernel": [], "casadi": [], "classification": []}
    poses = np.hstack([spec.grid.positions(), np.zeros((spec.grid.n_points, 3))])
    model._fast_tda()
    statics = decomposed_statics(robot, poses)
    for _ in range(repeat):  # round-robin
        times["kernel"].append(_timed(lambda: run(True)))
        times["casadi"].append(_timed(lambda: run(False)))
        times["classification"].append(
            _timed(lambda: classify_decomposed(*statics, robot.t_min, robot.t_max))
        )
    out = {"points": spec.grid.n_points, "n": repeat}
    for key, pairs in times.items():
        out[key] = {
            "wall_median": statistics.median(w for w, _ in pairs),
            "wall_best": min(w for w, _ in pairs),
            "cpu_median": statistics.median(c for _, c in pairs),
        }
    return out


ADAPTIVE_CASES = ((3, 1, 0.1), (3, 2, 0.1), (3, 2, 0.0), (4, 2, 0.0), (4, 3, 0.0))
"""(levels, finest, band) of the adaptive design evaluations measured at 0.02 m."""


def adaptive_designs(spec_uniform, folder: Path, repeat: int) -> list[dict]:
    """Each ADAPTIVE_CASES evaluation of the mid design on a 0.02 m fine grid: CPU time
    against the 0.1 m uniform evaluation (median of ``repeat``, round-robin), and its
    volumes against the 0.02 m uniform grid's."""
    text = SPEC.read_text(encoding="utf-8")
    specs = {}
    for case in (None, *ADAPTIVE_CASES):
        extra = (
            ""
            if case is None
            else (f"adaptive = {case[0]}\nadaptive_finest = {case[1]}\nadaptive_band = {case[2]}\n")
        )
        path = folder / f"adaptive_{case}.toml".replace(" ", "")
        path.write_text(text.replace("step = 0.1 ", f"{extra}step = 0.02 "), encoding="utf-8")
        specs[case] = load_spec(path)
    values = spec_uniform.midpoint()
    fine = evaluate_design(specs[None], values)  # the 0.02 m uniform reference
    cpu: dict = {case: [] for case in ADAPTIVE_CASES}
    cpu["uniform_0.1"] = []
    rows = {}
    for case in ADAPTIVE_CASES:
        rows[case] = evaluate_design(specs[case], values)  # warm
    for _ in range(repeat):
        cpu["uniform_0.1"].append(_timed(lambda: evaluate_design(spec_uniform, values))[1])
        for case in ADAPTIVE_CASES:
            cpu[case].append(_timed(lambda c=case: evaluate_design(specs[c], values))[1])
    base = statistics.median(cpu["uniform_0.1"])
    kinds = [k for k in specs[None].kinds if k != "release_safe"]
    out = []
    for case in ADAPTIVE_CASES:
        row = rows[case]
        errors = [abs(row[k] / fine[k] - 1) for k in kinds if fine[k] > 0]
        out.append(
            {
                "levels": case[0],
                "finest": case[1],
                "band": case[2],
                "cpu": statistics.median(cpu[case]),
                "ratio": statistics.median(cpu[case]) / base,
                "max_volume_error": max(errors),
                "sfw": row["sfw"],
                "sfw_err": row["sfw_err"],
                "fine_sfw": fine["sfw"],
                "fine_sfw_err": fine["sfw_err"],
                "base_cpu": base,
            }
        )
    return out


def rescue_cost(spec, folder: Path, repeat: int) -> dict:
    """The mid design with and without the rescue_volume metric, round-robin: CPU
    medians, their ratio, the metric, and the retreat plans of ``needed`` (counted)."""
    from cdpr_ws.rescue import in_place_times
    from cdpr_ws.workspace import compute_workspace

    text = SPEC.read_text(encoding="utf-8").replace(
        'kinds = "all"', 'kinds = ["all", "rescue_time"]\nrescue_within = 0.5'
    )
    step = spec.grid.step
    path = folder / "rescue.toml"
    path.write_text(text.replace("step = 0.1 ", f"step = {step!r} "), encoding="utf-8")
    with_rescue = load_spec(path)
    assert with_rescue.rescue is not None and spec.rescue is None
    values = spec.midpoint()
    rows = {"plain": evaluate_design(spec, values), "rescue": evaluate_design(with_rescue, values)}
    cpu: dict[str, list[float]] = {"plain": [], "rescue": []}
    for _ in range(repeat):
        cpu["plain"].append(_timed(lambda: evaluate_design(spec, values))[1])
        cpu["rescue"].append(_timed(lambda: evaluate_design(with_rescue, values))[1])
    robot = spec.robot(values)
    use_parametric_model(robot)
    res = compute_workspace(robot, spec.grid, ["sfw", "rsfw"], workers=1)
    idx = np.flatnonzero(res.mask("sfw").reshape(-1))
    low = res.min_tension.reshape(robot.m, -1)[:, idx].T.astype(float)
    inplace, _, _ = in_place_times(
        robot, spec.grid.poses()[idx], low, with_rescue.rescue.settings()
    )
    plain, rescue = statistics.median(cpu["plain"]), statistics.median(cpu["rescue"])
    return {
        "n": repeat,
        "plain_cpu": plain,
        "rescue_cpu": rescue,
        "ratio": rescue / plain,
        "sfw_points": int(idx.size),
        "rescue_volume": rows["rescue"]["rescue_volume"],
        "rescue_volume_err": rows["rescue"]["rescue_volume_err"],
        "sfw": rows["rescue"]["sfw"],
        "same_sfw": rows["rescue"]["sfw"] == rows["plain"]["sfw"],
        "needed_plans": int(np.isinf(inplace).sum()),
    }


def cli_sweep(path: Path, n: int, tmp: Path) -> dict:
    cache = tmp / "cache"
    out = tmp / "sweep"
    shutil.rmtree(out, ignore_errors=True)
    env = {**os.environ, "CDPR_WS_CACHE": str(cache)}
    cmd = [sys.executable, "-m", "cdpr_ws", "design", "sweep", str(path), "-n", str(n)]
    cmd += ["--workers", "2", "--out", str(out), "--json"]
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    total = time.perf_counter() - t0
    rows = read_results(out / "results.csv")
    ok = [r for r in rows if r["status"] == "ok"]
    late = sorted(ok, key=lambda r: r["index"])[len(ok) // 2 :]
    per_design = statistics.median(r["eval_time"] for r in late) / 2  # 2 workers
    cpu = statistics.median(r["eval_cpu"] for r in late)
    startup = max(0.0, total - per_design * n)
    return {
        "designs": n,
        "ok": len(ok),
        "failed": len(rows) - len(ok),
        "total": total,
        "per_design_2_workers": per_design,
        "cpu_per_design": cpu,
        "startup": startup,
        "estimate_10000": startup + 10_000 * per_design,
        "estimate_10000_free_cores": startup + 10_000 * cpu / 2,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.1)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--designs", type=int, default=400)
    parser.add_argument("--no-sweep", action="store_true", help="the one-design figures only")
    parser.add_argument(
        "--adaptive", action="store_true", help="also the adaptive design evaluations"
    )
    parser.add_argument(
        "--rescue", action="store_true", help="also the cost of the rescue_volume metric"
    )
    args = parser.parse_args()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        spec, path = _spec(args.step, tmp)
        one = one_design(spec, args.repeat)
        k, c, cl = one["kernel"], one["casadi"], one["classification"]
        print(
            f"one design at {args.step:g} m ({one['points']} points, every kind, release map, "
            f"error bars, 1 thread, warm, n = {one['n']}): {k['wall_median']:.3f} s wall "
            f"median ({k['wall_best']:.3f} best), {k['cpu_median']:.3f} s CPU; baseline "
            f"(CasADi statics) {c['wall_median']:.3f} s wall ({c['wall_best']:.3f} best), "
            f"{c['cpu_median']:.3f} s CPU; ratio {k['cpu_median'] / c['cpu_median']:.2f} "
            f"(CPU); the classification alone {cl['wall_median']:.3f} s wall, "
            f"{cl['cpu_median']:.3f} s CPU"
        )
        if args.adaptive:
            cases = adaptive_designs(spec, tmp, max(3, args.repeat // 2))
            print(
                f"adaptive designs, 0.02 m fine grid, mid design, against the 0.1 m uniform "
                f"evaluation ({cases[0]['base_cpu']:.3f} s CPU) and the 0.02 m uniform volumes "
                f"(sfw {cases[0]['fine_sfw']:.3f} +- {cases[0]['fine_sfw_err']:.3f} m^3):"
            )
            print("| levels | finest | band | CPU [s] | / 0.1 m uniform | max volume error |")
            print("|---:|---:|---:|---:|---:|---:|")
            for c in cases:
                print(
                    f"| {c['levels']} | {c['finest']} | {c['band']:g} | {c['cpu']:.3f} | "
                    f"{c['ratio']:.2f} | {100 * c['max_volume_error']:.2f} % |"
                )
        if args.rescue:
            r = rescue_cost(spec, tmp, args.repeat)
            print(
                f"rescue_volume (in place, within 0.5 s), mid design at {args.step:g} m "
                f"({r['sfw_points']} SFW points), n = {r['n']} round-robin: "
                f"{r['rescue_cpu']:.3f} s CPU median against {r['plain_cpu']:.3f} s without "
                f"it, ratio {r['ratio']:.2f}; rescue_volume {r['rescue_volume']:.3f} +- "
                f"{r['rescue_volume_err']:.3f} m^3 of the SFW's {r['sfw']:.3f} m^3 (same sfw "
                f'with and without: {r["same_sfw"]}); rescue_retreat = "needed" would plan '
                f"{r['needed_plans']} retreats (not run)"
            )
        if args.no_sweep:
            print(f"load average {load0[0]:.1f} at start, {os.getloadavg()[0]:.1f} at end")
            return
        s = cli_sweep(path, args.designs, tmp)
        print(
            f"cdpr-ws design sweep -n {s['designs']} --workers 2, empty cache: "
            f"{s['total']:.1f} s ({s['ok']} ok, {s['failed']} failed); second half: "
            f"{s['per_design_2_workers']:.3f} s per design on 2 workers, "
            f"{s['cpu_per_design']:.3f} s CPU per design; start-up {s['startup']:.1f} s"
        )
        print(
            f"10,000 designs (extrapolated): {s['estimate_10000'] / 60:.1f} min at this "
            f"run's rate, {s['estimate_10000_free_cores'] / 60:.1f} min on 2 free cores "
            "(CPU per design / 2)"
        )
    print(f"load average {load0[0]:.1f} at start, {os.getloadavg()[0]:.1f} at end (2 cores)")


if __name__ == "__main__":
    main()
