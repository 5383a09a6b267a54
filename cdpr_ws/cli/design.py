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
    p.add_argument(
        "--scheduler-timeout",
        type=float,
        default=20.0,
        metavar="S",
        help="longest wait for the scheduler to answer [s] (default 20)",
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
        choices=["sobol", "lhs", "grid", "saltelli"],
        help="sobol (default, scrambled), lhs (Latin hypercube), grid (each parameter's "
        "levels), saltelli (Sobol indices: N (d + 2) designs over the whole box, "
        "sensitivity.csv)",
    )
    sw.add_argument(
        "-n",
        "--designs",
        type=int,
        default=64,
        metavar="N",
        help="designs (default 64; saltelli: base samples, N (d + 2) designs)",
    )
    sw.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    sw.add_argument(
        "--no-report",
        action="store_true",
        help="skip report.html and the plots (no plotly or matplotlib needed)",
    )
    _add_executor_arguments(sw)
    add_json_argument(sw)
    op = sub.add_parser(
        "optimize",
        help="optimise one or several objectives over SPEC (Optuna), write the Pareto front",
        description="Optimise one or several objectives over SPEC under its constraints with "
        "an Optuna study (sqlite:///DIR/study.db by default, resumable), each batch evaluated "
        "in parallel; writes history.csv, pareto.csv, pareto/<id>.toml, best.toml (one "
        "objective), optimize.json and the report into DIR.",
    )
    op.add_argument("spec", metavar="SPEC", help="design.toml (docs/design.md)")
    op.add_argument(
        "--objective",
        required=True,
        action="append",
        metavar="NAME[:min|max]",
        help="an objective (repeat for several; maximised unless :min): sfw, release_safe, "
        "releasable_ge_R, min_rsfw, mean_releasable, sfw_rsfw_floor (with --floor), "
        "capacity_min|q1|median|q3, interference kinds, task_box_outside",
    )
    op.add_argument(
        "--sampler",
        default="tpe",
        choices=["tpe", "cmaes", "nsga2", "gp"],
        help="Optuna sampler (default tpe; cmaes: one objective, no task_box; gp needs torch)",
    )
    op.add_argument(
        "--budget",
        type=int,
        required=True,
        metavar="N",
        help="designs evaluated in the whole study (a resumed study counts those it holds)",
    )
    op.add_argument("--out", required=True, metavar="DIR", help="results folder")
    op.add_argument(
        "--storage",
        default=None,
        metavar="URL",
        help="Optuna storage (default sqlite:///DIR/study.db; any URL Optuna takes, "
        "e.g. postgresql://..., so several machines share one study)",
    )
    op.add_argument("--study", default=None, metavar="NAME", help="study name (default: spec)")
    op.add_argument(
        "--floor",
        type=float,
        default=0.5,
        metavar="F",
        help="sfw_rsfw_floor: every rsfw_k / sfw >= F (default 0.5)",
    )
    op.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    op.add_argument(
        "--population",
        "--popsize",
        type=int,
        default=None,
        metavar="P",
        help="NSGA-II population, CMA-ES popsize (default max(8, 2 d), at most budget/3)",
    )
    op.add_argument(
        "--batch",
        type=int,
        default=None,
        metavar="B",
        help="designs proposed and evaluated at once (default: the workers); the study "
        "depends on it",
    )
    op.add_argument(
        "--no-report", action="store_true", help="skip the report (no matplotlib, plotly needed)"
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
    from ..design_optimize import optimize, parse_objective
    from ..executor import get_executor
    from ..extras import require

    _check_workers(args)
    spec = _load(args.spec)
    objectives = [parse_objective(o, spec) for o in args.objective]  # before any work
    require("optuna", "cdpr-ws design optimize", "design")
    if not args.no_report:
        _require_report()
    executor = get_executor(args.workers, args.scheduler, timeout=args.scheduler_timeout)
    try:
        res = optimize(
            spec,
            objectives,
            args.budget,
            args.out,
            sampler=args.sampler,
            seed=args.seed,
            floor=args.floor,
            population=args.population,
            batch=args.batch,
            storage=args.storage,
            study_name=args.study,
            executor=executor,
            progress=_progress_bar(args, "design optimize"),
        )
    finally:
        executor.close()
    for line in res.warnings:
        print(f"cdpr-ws design: warning: {line}", file=sys.stderr)
    if not args.no_report:
        from ..design_report import write_report

        write_report(spec, res, args.out)
    first = res.objectives[0]
    base_value = _base_value(spec, res, first.name, args.floor)
    out = {
        "out": str(res.out),
        "objectives": [o.label for o in res.objectives],
        "sampler": args.sampler,
        "evaluations": res.evaluations,
        "failed": sum(r["status"] != "ok" for r in res.history),
        "pruned": res.pruned,
        "pareto": [r["id"] for r in res.pareto],
        "best": res.best,
        "best_id": res.best_row["id"],
        "best_objective": res.best_value,
        "base_objective": base_value,
        "best_sfw": res.best_row["sfw"],
        "base_sfw": res.base_row["sfw"],
        "storage": res.storage,
        "warnings": list(res.warnings),
    }
    if args.json:
        print_json(out)
        return 0
    from ..design import metric_unit

    unit = metric_unit(first.name)
    values = ", ".join(f"{k} = {v:.4g}" for k, v in res.best.items())
    if len(res.objectives) == 1:
        head = (
            f"{first.name} = {res.best_value:.4g} {unit} (base {base_value:.4g}) at {values}; "
            f"SFW {res.best_row['sfw']:.4g} m³ (base {res.base_row['sfw']:.4g})"
        )
    else:
        head = f"{len(res.pareto)} Pareto designs for {', '.join(o.label for o in res.objectives)}"
    print(
        f"design optimize {spec.name}: {head}; {res.evaluations} designs ({out['failed']} "
        f"failed, {res.pruned} proposals outside the constraints not evaluated); "
        f"pareto.csv in {res.out}"
    )
    return 0


def _base_value(spec, res, name: str, floor: float) -> float:
    """The base robot's value of objective ``name``."""
    from ..design import objective_value

    return objective_value(spec, name, res.base_row, floor)


def _check_workers(args: argparse.Namespace) -> None:
    from ..errors import InputError

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler_timeout <= 0:
        raise InputError(f"--scheduler-timeout must be > 0 s, got {args.scheduler_timeout:g}")


def _load(path: str):
    """The spec; a spec without ``[design] base`` says which robot it runs on."""
    from ..design import load_spec

    spec = load_spec(path)
    if not spec.base_given:
        print(
            f"cdpr-ws design: note: {path} names no [design] base; the base robot is the "
            f"embedded {spec.base.name!r}",
            file=sys.stderr,
        )
    return spec


def _require_report() -> None:
    from ..extras import require

    require("matplotlib", "the design report (or give --no-report)")
    require("plotly", "the design report (or give --no-report)", "design")


def _progress_bar(args: argparse.Namespace, desc: str):
    """A tqdm bar on a terminal (not with --json), as a progress(done, total) callback."""
    if args.json or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    bar = tqdm(total=0, unit="design", desc=desc, leave=False, file=sys.stderr)

    def progress(done: int, total: int) -> None:
        if bar.total != total:
            bar.reset(total=total)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    return progress


def _sweep(args: argparse.Namespace) -> int:
    from ..design import run_sweep, sample_designs
    from ..executor import get_executor

    _check_workers(args)
    spec = _load(args.spec)
    if not args.no_report:
        _require_report()
    designs = sample_designs(spec, args.sampler, args.designs, seed=args.seed)
    if args.sampler == "saltelli":
        outside = sum(not spec.satisfies(v) for v in designs)
        print(
            f"cdpr-ws design: note: saltelli: {args.designs} base samples, {len(designs)} "
            f"designs over the parameters' whole box, {outside} of them outside the "
            "constraints (evaluated all the same: Sobol indices need every block)",
            file=sys.stderr,
        )
    executor = get_executor(args.workers, args.scheduler, timeout=args.scheduler_timeout)
    meta = {
        "sampler": args.sampler,
        "seed": args.seed,
        "n": args.designs,
        "requested": len(designs),
        "executor": executor.describe(),
    }
    try:
        res = run_sweep(
            spec,
            designs,
            args.out,
            executor=executor,
            progress=_progress_bar(args, "design sweep"),
            meta=meta,
        )
    finally:
        executor.close()
    extra: dict = {}
    if args.sampler == "saltelli":
        from ..sensitivity import write_sensitivity

        sens = write_sensitivity(spec, res.rows, args.out)
        if not args.no_report:
            from ..design_report import plot_sensitivity

            plot_sensitivity(sens, res.out / "sensitivity.png")
        extra["sensitivity"] = {"n": sens.n, "excluded": sens.excluded, "file": str(sens.path)}
    if not args.no_report:
        from ..design_report import write_sweep_report

        extra["report"] = str(write_sweep_report(spec, res.rows, args.out))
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
                **extra,
            }
        )
        return 0
    print(
        f"design sweep {spec.name}: {res.evaluated} designs evaluated, {res.skipped} already "
        f"done, {res.failed} failed, {res.elapsed:.1f} s ({rate:.2f} designs/s, "
        f"{executor.describe()['kind']} x {executor.workers}); results in {res.out}"
    )
    return 0
