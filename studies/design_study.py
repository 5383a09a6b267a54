"""CRAFT's frame: where to put the exit points so that a caught cable can be released
(issue 12 §3, the study).

On CRAFT's footprint and posts (``studies/design_craft.toml``: the heights of the odd and
even exit points of every post, and their positions along the frame edges, moved
symmetrically, within the frame and at least 0.2 m apart), the study

1. sweeps ``--designs`` Sobol designs at ``--sweep-step`` (default 0.2 m), recording the
   release-safe volume and the volume where >= 6 (and 7) cables are releasable;
2. re-evaluates the sweep's ``--top`` best designs at ``--step`` (default 0.1 m);
3. maximises, at ``--step``, the release-safe volume with Optuna's TPE
   (``--budget`` designs, seed ``--seed``, started from the best of step 2), or, when no
   design of the sweep has any release-safe point, the volume where >= 6 cables are
   releasable;
4. reports the best design against the base robot at ``--step``, what it costs in SFW
   volume, and every release-safe volume seen; writes the comparison report (PNG).

Every figure carries its n (designs evaluated, designs failed). Writes into ``--out``
(default ``out/design_study/``) the sweep and optimisation folders and
``design_study.json``; copies the report's slices to ``--img`` (default docs/img/).
Usage::

    python3 studies/design_study.py [--designs 256] [--budget 96] [--sweep-step 0.2]
        [--step 0.1] [--seed 0] [--workers N] [--scheduler ADDRESS] [--out DIR] [--img DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path

from cdpr_ws import load_robot
from cdpr_ws.design import (
    evaluate_robot,
    load_spec,
    objective_value,
    read_results,
    run_sweep,
    sample_designs,
)
from cdpr_ws.design_optimize import optimize
from cdpr_ws.design_report import write_report
from cdpr_ws.executor import get_executor

SPEC = Path(__file__).with_name("design_craft.toml")


def _spec_at(step: float, folder: Path):
    text = SPEC.read_text(encoding="utf-8").replace("step = 0.1 ", f"step = {step!r} ")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"design_craft_{step:g}.toml"
    path.write_text(text, encoding="utf-8")
    return load_spec(path)


def _stats(rows: list[dict], key: str) -> dict:
    ok = [r for r in rows if r["status"] == "ok"]
    vals = [float(r[key]) for r in ok]
    return {
        "n": len(ok),
        "failed": len(rows) - len(ok),
        "max": max(vals) if vals else math.nan,
        "positive": sum(v > 0 for v in vals),
    }


def _evaluated(folder: Path) -> list[dict]:
    return [r for r in read_results(folder / "evaluations" / "results.csv") if r["status"] == "ok"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=256)
    parser.add_argument("--budget", type=int, default=96)
    parser.add_argument("--sweep-step", type=float, default=0.2)
    parser.add_argument("--step", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--top", type=int, default=16, help="sweep designs re-evaluated fine")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--out", default="out/design_study")
    parser.add_argument("--img", default="docs/img")
    args = parser.parse_args()
    out = Path(args.out)
    coarse = _spec_at(args.sweep_step, out)
    fine = _spec_at(args.step, out)
    report: dict = {"spec": str(SPEC), "sweep_step": args.sweep_step, "step": args.step}
    with get_executor(args.workers, args.scheduler) as ex:
        designs = sample_designs(coarse, "sobol", args.designs, seed=args.seed)
        sweep = run_sweep(coarse, designs, out / "sweep", executor=ex)
        report["sweep"] = {
            key: _stats(sweep.rows, key)
            for key in ("release_safe", "releasable_ge_6", "releasable_ge_7", "sfw")
        }
        print(f"sweep: {json.dumps(report['sweep'])}")
        objective = "release_safe"
        if report["sweep"]["release_safe"]["positive"] == 0:
            objective = "releasable_ge_6"
        # the sweep's best few, re-evaluated on the fine grid: the optimiser's start
        ranked = sorted(
            (r for r in sweep.rows if r["status"] == "ok"),
            key=lambda r: (r[objective], r["releasable_ge_6"], r["sfw"]),
            reverse=True,
        )[: args.top]
        top = run_sweep(
            fine, [{p: r[p] for p in fine.names} for r in ranked], out / "top", executor=ex
        )
        start = max(
            (r for r in top.rows if r["status"] == "ok"),
            key=lambda r: (objective_value(fine, objective, r), r["sfw"]),
        )
        report["top"] = {
            "n": len(top.rows),
            "best_id": start["id"],
            "best_objective": objective_value(fine, objective, start),
        }
        res = optimize(
            fine,
            objective,
            args.budget,
            out / f"optimize_{objective}",
            seed=args.seed,
            x0={p: start[p] for p in fine.names},
            executor=ex,
        )
        hist_rows = [h for h in res.history if math.isfinite(h[objective])]
        report["optimize"] = {
            "objective": objective,
            "sampler": "tpe",
            "evaluations": res.evaluations,
            "failed": res.evaluations - len(hist_rows),
            "best": res.best,
            "best_objective": res.best_value,
            "best_release_safe": res.best_row["release_safe"],
        }
    # every release-safe volume seen: the evidence when it stays empty
    seen = [float(r["release_safe"]) for r in sweep.rows if r["status"] == "ok"]
    seen += [float(r["release_safe"]) for r in top.rows if r["status"] == "ok"]
    seen += [float(h["release_safe"]) for h in _evaluated(res.out)]
    report["release_safe_max_seen"] = {
        "value": max(seen),
        "n": len(seen),
        "grids": f"{args.sweep_step:g} m (sweep), {args.step:g} m (top, optimisation)",
    }
    base, best = res.base_row, res.best_row
    keys = ["sfw", "pinv", "min_rsfw", "release_safe", "releasable_ge_6", "releasable_ge_7"]
    report["fine"] = {"base": {k: base[k] for k in keys}, "best": {k: best[k] for k in keys}}
    report["fine"]["sfw_cost"] = base["sfw"] - best["sfw"]
    report["fine"]["sfw_cost_fraction"] = (base["sfw"] - best["sfw"]) / base["sfw"]
    report["fine"]["objective"] = {
        "base": objective_value(fine, objective, base),
        "best": res.best_value,
        "best_from_best_toml": objective_value(
            fine, objective, evaluate_robot(fine, load_robot(res.out / "best.toml"))
        ),
    }
    write_report(fine, res, out / "report")
    img = Path(args.img)
    img.mkdir(parents=True, exist_ok=True)
    shutil.copy(out / "report" / "slices.png", img / "design_study_slices.png")
    shutil.copy(out / "report" / "volumes.png", img / "design_study_volumes.png")
    (out / "design_study.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
