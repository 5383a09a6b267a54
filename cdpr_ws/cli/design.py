"""``cdpr-ws design``: sweeps over a family of frames described in a design.toml."""

from __future__ import annotations

import argparse
import sys

from .common import add_json_argument, print_json

NAME = "design"
HELP = "frame design: sweep or optimise a design space (design.toml), locally or on Dask"


def _add_executor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local processes (default: every core; 1 runs in this process)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on the Dask distributed cluster of this scheduler (tcp://HOST:PORT; "
        "default: $DASK_SCHEDULER_ADDRESS, else local processes)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="design_command", metavar="ACTION")
    sw = sub.add_parser(
        "sweep",
        help="evaluate N quasi-random designs (or a grid) into DIR/results.csv",
        description="Evaluate designs of SPEC into DIR/results.csv and DIR/summary.json, "
        "one row per design; re-running the same command skips the designs done.",
    )
    sw.add_argument("spec", metavar="SPEC", help="design.toml (docs/design.md)")
    sw.add_argument("--out", required=True, metavar="DIR", help="results folder")
    sw.add_argument(
        "--sampler",
        default="sobol",
        choices=["sobol", "lhs", "grid"],
        help="sobol (default, scrambled), lhs (Latin hypercube), grid (each parameter's levels)",
    )
    sw.add_argument(
        "-n", "--designs", type=int, default=64, metavar="N", help="designs (default 64)"
    )
    sw.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    _add_executor_arguments(sw)
    add_json_argument(sw)
    op = sub.add_parser(
        "optimize",
        help="maximise an objective over SPEC (differential evolution), write best.toml",
        description="Maximise an objective over SPEC under its constraints by scipy's "
        "differential evolution, each generation evaluated in parallel; writes best.toml, "
        "history.csv, optimize.json and a comparison report (PNG) into DIR.",
    )
    op.add_argument("spec", metavar="SPEC", help="design.toml (docs/design.md)")
    op.add_argument(
        "--objective",
        required=True,
        metavar="NAME",
        help="release_safe, releasable_ge_R (R in the spec's releasable_at_least), "
        "min_rsfw, sfw_rsfw_floor (with --floor)",
    )
    op.add_argument("--budget", type=int, required=True, metavar="N", help="most designs")
    op.add_argument("--out", required=True, metavar="DIR", help="results folder")
    op.add_argument(
        "--floor",
        type=float,
        default=0.5,
        metavar="F",
        help="sfw_rsfw_floor: every rsfw_k / sfw >= F (default 0.5)",
    )
    op.add_argument("--seed", type=int, default=0, help="optimiser seed (default 0)")
    op.add_argument("--popsize", type=int, default=None, metavar="P", help="population size")
    op.add_argument(
        "--no-report", action="store_true", help="skip the PNG report (no matplotlib needed)"
    )
    _add_executor_arguments(op)
    add_json_argument(op)


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError

    if getattr(args, "design_command", None) is None:
        raise InputError("give an action: cdpr-ws design sweep|optimize SPEC --out DIR")
    if args.design_command == "optimize":
        return _optimize(args)
    return _sweep(args)


def _optimize(args: argparse.Namespace) -> int:
    from ..design import load_spec, objective_value, optimize
    from ..errors import InputError
    from ..executor import get_executor

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    spec = load_spec(args.spec)
    objective_value(spec, args.objective, {"status": "error"})  # the name, before any work
    if not args.no_report:
        from ..extras import require

        require("matplotlib", "the design report (or give --no-report)")
    executor = get_executor(args.workers, args.scheduler)
    try:
        res = optimize(
            spec,
            args.objective,
            args.budget,
            args.out,
            seed=args.seed,
            floor=args.floor,
            popsize=args.popsize,
            executor=executor,
        )
    finally:
        executor.close()
    if not args.no_report:
        from ..design_report import write_report

        write_report(spec, res, args.out)
    base_value = objective_value(spec, args.objective, res.base_row, args.floor)
    out = {
        "out": str(res.out),
        "objective": args.objective,
        "best": res.best,
        "best_id": res.best_row["id"],
        "best_objective": res.best_value,
        "base_objective": base_value,
        "best_sfw": res.best_row["sfw"],
        "base_sfw": res.base_row["sfw"],
        "evaluations": res.evaluations,
    }
    if args.json:
        print_json(out)
        return 0
    values = ", ".join(f"{k} = {v:.4g}" for k, v in res.best.items())
    print(
        f"design optimize {spec.name}: {args.objective} = {res.best_value:.4g} m³ (base "
        f"{base_value:.4g}) at {values}; SFW {res.best_row['sfw']:.4g} m³ (base "
        f"{res.base_row['sfw']:.4g}); {res.evaluations} designs; best.toml in {res.out}"
    )
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from ..design import load_spec, run_sweep, sample_designs
    from ..errors import InputError
    from ..executor import get_executor

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    spec = load_spec(args.spec)
    designs = sample_designs(spec, args.sampler, args.designs, seed=args.seed)
    bar = None
    progress = None
    if not args.json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=0, unit="design", desc="design sweep", leave=False, file=sys.stderr)

        def progress(done: int, total: int) -> None:
            if bar.total != total:
                bar.reset(total=total)
            bar.update(done - bar.n)

    executor = get_executor(args.workers, args.scheduler)
    meta = {
        "sampler": args.sampler,
        "seed": args.seed,
        "requested": len(designs),
        "executor": executor.describe(),
    }
    try:
        res = run_sweep(spec, designs, args.out, executor=executor, progress=progress, meta=meta)
    finally:
        executor.close()
        if bar is not None:
            bar.close()
    rate = res.evaluated / res.elapsed if res.elapsed > 0 else 0.0
    if args.json:
        print_json(
            {
                "out": str(res.out),
                "designs": len(res.rows),
                "evaluated": res.evaluated,
                "skipped": res.skipped,
                "failed": res.failed,
                "elapsed": res.elapsed,
                "designs_per_second": rate,
                "executor": executor.describe(),
            }
        )
        return 0
    print(
        f"design sweep {spec.name}: {res.evaluated} designs evaluated, {res.skipped} already "
        f"done, {res.failed} failed, {res.elapsed:.1f} s ({rate:.2f} designs/s, "
        f"{executor.describe()['kind']} x {executor.workers}); results in {res.out}"
    )
    return 0
