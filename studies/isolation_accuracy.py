"""Cable isolation accuracy: the wrench rule against the largest-residual rule.

Closed loop on the simulated CRAFT (cdpr_ws.sim): the platform held at five poses, a hand
ramps its force on one cable (every cable, contact fractions drawn in the cable's
human-reachable band, peak forces in f_adm..2 f_adm, 5-20 N/s), the "tolerant" detector
(it estimates the model error: the paper filter flags the realistic plant before any
contact) with the reachable thresholds, reaction "monitor" (so both rules see the same
run). At
the first detection each rule is applied to what the controller had in that period: the
20 ms low-pass of tau_m - tau_ff (the controller's isolation residual, recomputed from
the recorded samples), the drum angles and the tension sample. Counted over contacts
that were detected; the others are reported as excluded. Both plants: the model's own
and the realistic mismatch preset (docs/simulation.md#mismatch).

    python3 studies/isolation_accuracy.py [--draws 3] [--out out/isolation_accuracy]

Writes isolation_accuracy.json.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws.collision import contact_ranges
from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.sim import Contact, Plant, PlantConfig, Ramp, mismatch_preset, simulate
from cdpr_ws.trajectory import Hold

POSES = [
    (2.5, 3.0, 0.5, 0.0, 0.0, 0.0),
    (1.0, 1.0, 0.5, 0.0, 0.0, 0.0),
    (1.75, 2.0, 1.3, 0.0, 0.0, 0.0),
    (2.6, 1.2, 1.0, 0.0, 0.0, 0.0),
    (1.2, 3.0, 0.8, 0.0, 0.0, 0.0),
]
T_CONTACT = 0.5  # [s] the ramp starts (the detector and the residuals settled)


def _residual_at(res, i: int, gain: float) -> np.ndarray:
    """The controller's isolation residual at period i: the low-pass of tau_m - tau_ff."""
    r = np.zeros(res.tau.shape[1])
    for j in range(i + 1):
        r += gain * (res.tau_measured[j] - res.tau_ff[j] - r)
    return r


def run(
    draws: int, seed0: int = 0, isolation_time: float = 0.02, detector: str = "tolerant"
) -> dict:
    robot = load_robot("craft")
    plants = {
        "model": PlantConfig(),
        "realistic": replace(PlantConfig(), **mismatch_preset("realistic")),
    }
    rng = np.random.default_rng([seed0, 27])
    rows = []
    for pose in POSES:
        traj = Hold(pose)
        ctrl = Controller(robot, traj, ControllerConfig(reaction="monitor", detector=detector))
        rules = {
            rule: Controller(robot, traj, ControllerConfig(isolation=rule))
            for rule in ("wrench", "residual")
        }
        gain = 1.0 - math.exp(-ctrl.config.dt / isolation_time)
        band = contact_ranges(robot, np.array(pose), z_band=ctrl.config.z_band)
        for name, pcfg in plants.items():
            plant = Plant(robot, ctrl.winch, pcfg)
            for k in range(robot.m):
                if not band.reachable[k]:
                    rows.append(
                        {"pose": pose, "plant": name, "cable": k + 1, "excluded": "unreachable"}
                    )
                    continue
                for _ in range(draws):
                    x = float(rng.uniform(band.x_min[k], band.x_max[k]))
                    peak = float(rng.uniform(1.0, 2.0) * ctrl.f_adm)
                    rate = float(rng.uniform(5.0, 20.0))
                    seed = int(rng.integers(2**31))
                    contact = Contact(
                        k + 1, x, Ramp(rate, peak, t0=T_CONTACT, hold=0.3), mode="force"
                    )
                    ctrl.reset()
                    res = simulate(
                        robot, ctrl, T_CONTACT + peak / rate + 0.3, plant=plant,
                        contacts=[contact], seed=seed,
                    )  # fmt: skip
                    row = {"pose": pose, "plant": name, "cable": k + 1, "x": x, "peak": peak}
                    row["rate"] = rate
                    hits = np.flatnonzero(res.detected.any(axis=1) & (res.t >= T_CONTACT))
                    early = np.flatnonzero(res.detected.any(axis=1) & (res.t < T_CONTACT))
                    if early.size:
                        row["excluded"] = "flag before the contact"
                    elif not hits.size:
                        row["excluded"] = "not detected"
                    else:
                        i = int(hits[0])
                        tau_hat = res.tau_ff[i] + _residual_at(res, i, gain)
                        for rule, iso in rules.items():
                            row[rule] = iso.isolate(
                                res.x_d[i], tau_hat, res.q_measured[i], res.tau_measured[i]
                            )
                        row["first_flag"] = int(np.flatnonzero(res.detected[i])[0]) + 1
                        row["t_detect"] = float(res.t[i])
                    rows.append(row)
    return {"rows": rows, "summary": summarise(rows)}


def summarise(rows: list[dict]) -> dict:
    out = {}
    for plant in ("model", "realistic", "all"):
        sel = [r for r in rows if plant in ("all", r["plant"])]
        used = [r for r in sel if "excluded" not in r]
        reasons: dict[str, int] = {}
        for r in sel:
            if "excluded" in r:
                reasons[r["excluded"]] = reasons.get(r["excluded"], 0) + 1
        entry = {"n": len(used), "excluded": reasons}
        for rule in ("wrench", "residual", "first_flag"):
            ok = sum(r[rule] == r["cable"] for r in used)
            entry[rule] = {"correct": ok, "fraction": ok / len(used) if used else math.nan}
        entry["wrench_wrong"] = [
            {"pose": r["pose"], "cable": r["cable"], "picked": r["wrench"], "x": r["x"]}
            for r in used
            if r["wrench"] != r["cable"]
        ]
        out[plant] = entry
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=3, help="contacts per cable, pose, plant")
    parser.add_argument("--isolation-time", type=float, default=0.02, help="residual low-pass [s]")
    parser.add_argument("--detector", default="tolerant")
    parser.add_argument("--out", default="out/isolation_accuracy")
    args = parser.parse_args(argv)
    result = run(args.draws, isolation_time=args.isolation_time, detector=args.detector)
    result["settings"] = vars(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "isolation_accuracy.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result["summary"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
