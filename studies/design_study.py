"""CRAFT's frame: where to put the exit points so that a caught cable can be released
(issue 12 §3, the study).

On CRAFT's footprint and posts (``studies/design_craft.toml``: the heights of the odd and
even exit points of every post, and their positions along the frame edges, moved
symmetrically, within the frame and at least 0.2 m apart), the study

1. sweeps ``--designs`` Sobol designs at ``--sweep-step`` (default 0.2 m), recording the
   release-safe volume and the volume where >= 6 (and 7) cables are releasable;
2. maximises the release-safe volume by differential evolution (``--budget`` designs,
   seed ``--seed``), or, when no design of the sweep or of the optimisation has any
   release-safe point, the volume where >= 6 cables are releasable;
3. re-evaluates the best design and the base robot at ``--step`` (default 0.1 m) and
   reports what the best costs in SFW volume; writes the comparison report (PNG).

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

from cdpr_ws.design import (
    evaluate_robot,
    load_spec,
    objective_value,
    optimize,
    run_sweep,
    sample_designs,
)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=256)
    parser.add_argument("--budget", type=int, default=96)
    parser.add_argument("--sweep-step", type=float, default=0.2)
    parser.add_argument("--step", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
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
        res = optimize(
            coarse,
            objective,
            args.budget,
            out / f"optimize_{objective}",
            seed=args.seed,
            executor=ex,
        )
        if objective == "release_safe" and res.best_value <= 0:  # empty everywhere: fall back
            objective = "releasable_ge_6"
            res = optimize(
                coarse,
                objective,
                args.budget,
                out / f"optimize_{objective}",
                seed=args.seed,
                executor=ex,
            )
        hist_rows = [h for h in res.history if math.isfinite(h["objective"])]
        report["optimize"] = {
            "objective": objective,
            "evaluations": res.evaluations,
            "failed": res.evaluations - len(hist_rows),
            "best": res.best,
            "best_objective": res.best_value,
            "best_release_safe": res.best_row["release_safe"],
        }
    # every release-safe volume seen: the evidence when it stays empty
    seen = [float(r["release_safe"]) for r in sweep.rows if r["status"] == "ok"]
    seen += [float(res.best_row["release_safe"])]
    report["release_safe_max_seen"] = {"value": max(seen), "n": len(sweep.rows) + res.evaluations}
    base = evaluate_robot(fine, fine.base)
    best = evaluate_robot(fine, fine.robot(res.best))
    keys = ["sfw", "pinv", "min_rsfw", "release_safe", "releasable_ge_6", "releasable_ge_7"]
    report["fine"] = {"base": {k: base[k] for k in keys}, "best": {k: best[k] for k in keys}}
    report["fine"]["sfw_cost"] = base["sfw"] - best["sfw"]
    report["fine"]["sfw_cost_fraction"] = (base["sfw"] - best["sfw"]) / base["sfw"]
    report["fine"]["objective"] = {
        "base": objective_value(fine, objective, base),
        "best": objective_value(fine, objective, best),
    }
    fine_res = res.__class__(
        best=res.best,
        best_row={**best, "id": res.best_row["id"]},
        best_value=report["fine"]["objective"]["best"],
        base_row=base,
        history=res.history,
        evaluations=res.evaluations,
        out=res.out,
    )
    write_report(fine, fine_res, out / "report")
    img = Path(args.img)
    img.mkdir(parents=True, exist_ok=True)
    shutil.copy(out / "report" / "slices.png", img / "design_study_slices.png")
    shutil.copy(out / "report" / "volumes.png", img / "design_study_volumes.png")
    (out / "design_study.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
