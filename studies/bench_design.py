"""Benchmark: design evaluation on the parametric model, local and Dask sweeps.

Measured in one run (issue 12 §5), on the spec ``studies/design_craft.toml`` (CRAFT's
footprint and posts, exit-point heights and positions along the frame) at ``--step``
(default 0.1 m, every kind and the release map):

1. one design evaluated by a warm process on one core (one thread): the parametric model
   bound to the design robot, against the baseline of the same computation on CRAFT's
   own fixed model (``compute_workspace(craft)``, codegen, 1 thread); best and median of
   ``--repeat`` rounds, run round-robin;
2. a sweep of ``--designs`` Sobol designs with 1 and 2 local processes (pool start-up and
   model load included, and the steady rate from the second design on), and the
   parallel efficiency T1 / (2 T2);
3. the same sweep on a ``distributed.LocalCluster`` (127.0.0.1) with 1 and 2 worker
   processes: the efficiency, and the Dask path's per-design overhead against the local
   path with one worker, (T_dask,1 - T_local,1) / N;
4. the time a 1,000-design sweep takes at the measured 2-worker rate (extrapolated, plus
   the measured start-up), unless ``--full`` runs it.

Each design's row carries its CPU time (``eval_cpu``) beside its wall time, so the CPU
share a worker got shows how loaded the machine was. Prints the figures and writes them
to ``--out`` as JSON. Usage::

    python3 studies/bench_design.py [--step 0.1] [--repeat 5] [--designs 24] [--full]
        [--out out/bench_design]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from cdpr_ws import load_robot
from cdpr_ws.design import evaluate_design, load_spec, run_sweep, sample_designs
from cdpr_ws.executor import DaskExecutor, LocalExecutor
from cdpr_ws.model import get_model, use_parametric_model
from cdpr_ws.workspace import compute_workspace

SPEC = Path(__file__).with_name("design_craft.toml")


def _spec(step: float, folder: Path):
    text = SPEC.read_text(encoding="utf-8").replace("step = 0.1 ", f"step = {step!r} ")
    path = folder / "design.toml"
    path.write_text(text, encoding="utf-8")
    return load_spec(path)


def _best_median(fun, repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fun()
        times.append(time.perf_counter() - t0)
    return times


def one_design(spec, repeat: int) -> dict:
    """Warm single-design evaluation on one core: the parametric model against a fixed
    Model of the same robot, for the spec's mid design and for CRAFT itself."""
    out: dict = {"points": spec.grid.n_points, "n": repeat}
    craft = load_robot("craft")
    cases = {"mid_design": spec.robot(spec.midpoint()), "craft": craft}
    for case, robot in cases.items():
        fixed_robot = replace(robot, name=f"{robot.name}-fixed")  # its own fixed Model
        get_model(fixed_robot, codegen=True)  # build and compile once (not timed)

        def run(r=robot, parametric=True):
            if parametric:
                use_parametric_model(r, codegen=True)
            return compute_workspace(r, spec.grid, "all", margins=False, workers=1)

        run()
        run(fixed_robot, False)  # warm both
        param, fixed = [], []
        for _ in range(repeat):  # round-robin
            param += _best_median(run, 1)
            fixed += _best_median(lambda fr=fixed_robot: run(fr, False), 1)
        out[case] = {
            "parametric_best": min(param),
            "parametric_median": statistics.median(param),
            "fixed_best": min(fixed),
            "fixed_median": statistics.median(fixed),
            "ratio_best": min(param) / min(fixed),
            "lp_points": run().lp_points,
        }
    row_times = _best_median(lambda: evaluate_design(spec, spec.midpoint()), repeat)
    out["evaluate_design_best"] = min(row_times)
    out["evaluate_design_median"] = statistics.median(row_times)
    return out


def _worker_cpu() -> float:
    """This process's CPU time [s] (run on each Dask worker by ``client.run``)."""
    return time.process_time()


def _sweep(spec, designs, executor, folder: Path, worker_cpu=None) -> dict:
    """One sweep: wall times, the CPU per design on its worker, and the CPU of this
    process (the parent: the table; with a LocalCluster also the client and the
    scheduler, which run in it) and, for Dask, of the worker processes in total
    (``worker_cpu()``: the sum over them; local workers are counted by the caller)."""
    stamps: list[float] = []
    w0 = worker_cpu() if worker_cpu is not None else None
    p0 = time.process_time()
    t0 = time.perf_counter()
    res = run_sweep(
        spec,
        designs,
        folder,
        executor=executor,
        progress=lambda d, t: stamps.append(time.perf_counter()),
    )
    total = time.perf_counter() - t0
    parent = time.process_time() - p0
    workers = worker_cpu() - w0 if worker_cpu is not None else None
    assert res.failed == 0 and res.evaluated == len(designs)
    steady = (stamps[-1] - stamps[1]) / max(1, len(designs) - 1)  # stamps[0] is the start
    cpu = [r["eval_cpu"] for r in res.rows]
    eval_cpu_sum = sum(cpu)
    wall = [r["eval_time"] for r in res.rows]
    return {
        "total": total,
        "per_design_steady": steady,
        "cpu_per_design_median": statistics.median(cpu),
        "wall_per_design_median": statistics.median(wall),
        "parent_cpu": parent,
        "_eval_cpu_sum": eval_cpu_sum,
        "workers_cpu": workers,
        "n": len(designs),
    }


def sweeps(spec, n: int, tmp: Path) -> dict:
    designs = sample_designs(spec, "sobol", n, seed=1)
    out: dict = {"designs": n}
    for w in (1, 2):
        c0 = os.times()
        with LocalExecutor(w) as ex:
            out[f"local_{w}"] = _sweep(spec, designs, ex, tmp / f"local{w}")
        c1 = os.times()  # the pool's processes, collected at its shutdown (start-up in)
        if w > 1:
            run = out[f"local_{w}"]
            run.pop("_eval_cpu_sum")
            run["workers_cpu"] = (c1.children_user - c0.children_user) + (
                c1.children_system - c0.children_system
            )
        else:  # one worker runs in this process: its designs are in the parent's CPU
            run = out[f"local_{w}"]
            run["workers_cpu"] = run.pop("_eval_cpu_sum")
            run["parent_cpu"] -= run["workers_cpu"]
    import distributed

    for w in (1, 2):
        with (
            distributed.LocalCluster(
                n_workers=w,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            ) as cluster,
            distributed.Client(cluster) as client,
        ):
            # the cluster's start is not in the total (it is there before a sweep starts)
            out[f"dask_{w}"] = _sweep(
                spec,
                designs,
                DaskExecutor(client=client),
                tmp / f"dask{w}",
                worker_cpu=lambda c=client: sum(c.run(_worker_cpu).values()),
            )
            out[f"dask_{w}"].pop("_eval_cpu_sum")
    for kind in ("local", "dask"):
        one, two = out[f"{kind}_1"], out[f"{kind}_2"]
        # CPU-based: the work (workers' and parent's CPU) per design at 1 and 2 workers,
        # and the efficiency 2 free cores would give: one worker's run takes
        # max(its workers' CPU, the parent's) (parent on the other core), two workers'
        # (their CPU + the parent's) / 2 (every process shares the 2 cores)
        w1, p1 = one["workers_cpu"], one["parent_cpu"]
        w2, p2 = two["workers_cpu"], two["parent_cpu"]
        out[f"{kind}_cpu_work_ratio"] = (w1 + p1) / (w2 + p2)
        out[f"{kind}_parent_share_2"] = p2 / (w2 + p2)
        out[f"{kind}_efficiency_cpu_projected"] = max(w1, p1) / (w2 + p2)
        t1, t2 = out[f"{kind}_1"]["total"], out[f"{kind}_2"]["total"]
        s1, s2 = out[f"{kind}_1"]["per_design_steady"], out[f"{kind}_2"]["per_design_steady"]
        out[f"{kind}_efficiency_total"] = t1 / (2 * t2)
        out[f"{kind}_efficiency_steady"] = s1 / (2 * s2)
    out["dask_overhead_per_design"] = (out["dask_1"]["total"] - out["local_1"]["total"]) / n
    out["dask_overhead_per_design_steady"] = (
        out["dask_1"]["per_design_steady"] - out["local_1"]["per_design_steady"]
    )
    out["cpu_share_local_2"] = (
        out["local_2"]["cpu_per_design_median"] / out["local_2"]["wall_per_design_median"]
    )
    rate2 = out["local_2"]["per_design_steady"]
    startup = out["local_2"]["total"] - rate2 * n
    out["sweep_1000_estimate"] = startup + 1000 * rate2
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.1)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--designs", type=int, default=24)
    parser.add_argument("--full", action="store_true", help="run the 1,000-design sweep")
    parser.add_argument("--out", default="out/bench_design")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        spec = _spec(args.step, tmp)
        figures = {
            "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
            "step": args.step,
            "one_design": one_design(spec, args.repeat),
        }
        one = figures["one_design"]
        for case in ("mid_design", "craft"):
            c = one[case]
            print(
                f"one design ({case}) at {args.step:g} m ({one['points']} points, every kind, "
                f"release map, 1 core, warm): parametric {c['parametric_best']:.3f} s best / "
                f"{c['parametric_median']:.3f} s median; fixed model of the same robot "
                f"{c['fixed_best']:.3f} / {c['fixed_median']:.3f} s (ratio "
                f"{c['ratio_best']:.2f}, {c['lp_points']} LP points, n = {one['n']})"
            )
        print(
            f"evaluate_design (robot, bind, classify, row): {one['evaluate_design_best']:.3f} s "
            f"best / {one['evaluate_design_median']:.3f} s median"
        )
        figures["sweeps"] = s = sweeps(spec, args.designs, tmp)
        for key in ("local_1", "local_2", "dask_1", "dask_2"):
            print(
                f"sweep {key}: {s[key]['total']:.2f} s for {s['designs']} designs "
                f"(start-up included), {s[key]['per_design_steady']:.3f} s/design steady; per "
                f"design on its worker: {s[key]['cpu_per_design_median']:.3f} s CPU, "
                f"{s[key]['wall_per_design_median']:.3f} s wall (medians)"
            )
        print(
            f"parallel efficiency 1 -> 2 workers: local {s['local_efficiency_total']:.2f} "
            f"(steady {s['local_efficiency_steady']:.2f}), LocalCluster "
            f"{s['dask_efficiency_total']:.2f} (steady {s['dask_efficiency_steady']:.2f})"
        )
        for kind, name in (("local", "local"), ("dask", "LocalCluster")):
            one, two = s[f"{kind}_1"], s[f"{kind}_2"]
            print(
                f"CPU ({name}): workers {one['workers_cpu']:.2f} / {two['workers_cpu']:.2f} s, "
                f"parent {one['parent_cpu']:.2f} / {two['parent_cpu']:.2f} s at 1 / 2 "
                f"workers; work ratio {s[f'{kind}_cpu_work_ratio']:.2f}, parent's share at "
                f"2 workers {s[f'{kind}_parent_share_2']:.3f}; projected efficiency on 2 "
                f"free cores {s[f'{kind}_efficiency_cpu_projected']:.2f}"
            )
        print(
            f"Dask overhead per design vs local, 1 worker: {s['dask_overhead_per_design']:.4f} s "
            f"(steady {s['dask_overhead_per_design_steady']:.4f} s)"
        )
        print(
            f"1,000-design sweep, 2 local workers (estimate): {s['sweep_1000_estimate']:.0f} s; "
            f"CPU share of a 2-worker evaluation (CPU / wall): {s['cpu_share_local_2']:.2f}; "
            f"on 2 free cores: {1000 * s['local_1']['cpu_per_design_median'] / 2:.0f} s + start-up"
        )
        if args.full:
            designs = sample_designs(spec, "sobol", 1000, seed=2)
            t0 = time.perf_counter()
            with LocalExecutor(2) as ex:
                run_sweep(spec, designs, tmp / "full", executor=ex)
            figures["sweep_1000"] = time.perf_counter() - t0
            print(f"1,000-design sweep, 2 local workers: {figures['sweep_1000']:.0f} s")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_design.json").write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
