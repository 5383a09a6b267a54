"""Baseline: the current collision detector on a plant that is not the model (issue 13).

The paper circle (cdpr_ws.trajectory.paper_circle, one turn, 12 s with the ramps and
0.5 s of rest) without any contact, in ``monitor`` mode (flags only, the run goes on),
on plants with the plant-model mismatch of docs/simulation.md#mismatch: none, the
``realistic`` preset, and each of the preset's fields alone. For each run and detector
(the paper's filter and the fast one), offline on the recorded signals
(CollisionDetector.run): the cables flagged (each is a false alarm: there is no
contact), the first flag, the share of samples above the threshold, the smallest margin
dtau_adm - filtered residual (< 0: above) and the largest |tau - tau_ff|. The fault
checks of the controller run too: a stop would show in ``stop``.

Writes mismatch_baseline.json into --out (default out/mismatch_baseline/). Usage::

    python3 studies/mismatch_baseline.py [--seeds 3] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.robot import load_robot
from cdpr_ws.sim import Plant, PlantConfig, mismatch_preset, simulate
from cdpr_ws.trajectory import paper_circle


def main(argv: list[str] | None = None) -> int:
    """Run the baseline; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="runs of none and realistic")
    parser.add_argument("--out", default="out/mismatch_baseline")
    args = parser.parse_args(argv)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    robot = load_robot("craft")
    circle = paper_circle(robot)
    realistic = mismatch_preset("realistic")
    cases = {"none": {}, "realistic": realistic, **{k: {k: v} for k, v in realistic.items()}}
    ctrls = {
        d: Controller(robot, circle, ControllerConfig(detector=d, reaction="monitor"))
        for d in ("paper", "fast")
    }
    result: dict[str, list[dict]] = {}
    for name, fields in cases.items():
        plant = Plant(robot, ctrls["paper"].winch, replace(PlantConfig(), **fields))
        seeds = range(args.seeds) if name in ("none", "realistic") else range(1)
        for det, ctrl in ctrls.items():
            rows = []
            for seed in seeds:
                res = simulate(robot, ctrl, circle.duration + 0.5, plant=plant, seed=seed)
                trace = ctrl.detector.run(res.tau_measured, res.tau_ff, res.t)
                fired = np.isfinite(trace.t_detect)
                rows.append(
                    {
                        "seed": seed,
                        "duration_s": res.duration,
                        "cables_flagged": [int(i) + 1 for i in np.nonzero(fired)[0]],
                        "first_flag_s": float(np.nanmin(trace.t_detect)) if fired.any() else None,
                        "share_above": float(trace.above.mean()),
                        "min_margin_N": float(np.nanmin(trace.delta_tau_adm - trace.value)),
                        "max_model_error_N": float(np.nanmax(np.abs(res.tau - res.tau_ff))),
                        "stop": res.stop_reason,
                        "draws": res.config.get("mismatch_draws", {}),
                    }
                )
            result[f"{name}/{det}"] = rows
            flagged = [len(r["cables_flagged"]) for r in rows]
            margins = [round(r["min_margin_N"], 2) for r in rows]
            print(f"{name:>20} {det:>5}: cables flagged {flagged}, min margin {margins} N")
    (out_dir / "mismatch_baseline.json").write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
