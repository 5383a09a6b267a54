"""The model-error-tolerant detector on the realistic plant (issue 13 §2 targets).

Every run uses the ``realistic`` mismatch preset (docs/simulation.md#mismatch: payload
+20 %, +/-1 N bias per cable, 2 ms delay, 0.05 N quantisation, ES +/-30 % per cable,
friction x2; the per-cable draws from each run's seed), the paper circle
(cdpr_ws.experiments.Bench: radius 0.5 m, period 10 s, 1.5 s ramps) and the ``stop``
reaction. Three parts, each its own process (``--part``) so that they can run side by
side; each writes ``<part>.json`` into --out (default out/model_error_detection/) every
few runs, so an interrupted run keeps what it has:

* ``nominal``: seeded one-circle runs (12 s each) with no contact. A detection is a false
  alarm; any other stop (a fault) is reported with its reason.
* ``contacts``: impacts (half-sine, 0.15-0.5 s), crushing ramps (5-20 N/s, held
  0.5 s) and obstacle crushings (a hand of ISO/TS 15066 stiffness against a fixed
  surface, placed in the cable's path: the circle crushes it, its force is the robot's
  doing), in turn, on cables 1..8 in turn; every impact and ramp peak above f_adm
  (1.1-2.5 f_adm) and every obstacle crushed until the robot reacts, so every contact is
  dangerous; the contact fraction drawn uniformly over the cable's human-reachable band
  at the contact pose (z in 0.5-2.0 m), the contact starting 0.5-3.0 s after the end of
  the start ramp. A missed contact is one never detected.
* ``contacts_late``: the same, starting 3-8 s after the ramp (the rest of the circle).
* ``squeeze``: the adversarial slow squeeze of issue 13 §2, a hand force ramp of
  0.5 N/s from 0 to 1.5 f_adm on each cable, starting at 2 s (the platform holds the
  start pose of the circle: a 60 s circle would leave it), the contact fraction at the
  worst point of the band.

``--report`` reads the JSON files and prints the markdown table of docs/detection-evidence.md
("Measured on the realistic plant").

Usage::

    python3 studies/model_error_detection.py --part nominal --runs 300
    python3 studies/model_error_detection.py --part contacts --runs 1000
    python3 studies/model_error_detection.py --part contacts_late --runs 1000 --seed 1000
    python3 studies/model_error_detection.py --part squeeze
    python3 studies/model_error_detection.py --report
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from cdpr_ws.collision import admissible_force, contact_ranges
from cdpr_ws.experiments import Bench, BenchConfig, run_one
from cdpr_ws.robot import load_robot
from cdpr_ws.sim import Contact, HalfSine, HandAt, PlantConfig, Ramp, mismatch_preset, simulate
from cdpr_ws.trajectory import Hold

DETECTOR = "tolerant"
Z_BAND = (0.5, 2.0)


def _bench(detector: str = DETECTOR) -> Bench:
    plant = replace(PlantConfig(), **mismatch_preset("realistic"))
    return Bench(load_robot("craft"), BenchConfig(detector=detector, plant=plant))


def _progress(i: int, n: int, t0: float, label: str) -> None:
    done = i + 1
    bar = "#" * (30 * done // n)
    eta = (time.time() - t0) / done * (n - done)
    print(f"\r{label} [{bar:<30}] {done}/{n} eta {eta:5.0f} s", end="", file=sys.stderr)
    if done == n:
        print(file=sys.stderr)


def _write(out_dir: Path, part: str, rows: list[dict], meta: dict) -> None:
    data = {"meta": meta, "rows": rows}
    (out_dir / f"{part}.json").write_text(json.dumps(data, indent=0) + "\n")


def _f(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def run_nominal(out_dir: Path, runs: int, seed0: int) -> None:
    bench = _bench()
    rows: list[dict] = []
    t0 = time.time()
    meta = {"detector": DETECTOR, "mismatch": "realistic", "seed0": seed0}
    for i in range(runs):
        o = run_one(bench, "nominal", seed0 + i)
        rows.append(
            {
                "seed": seed0 + i,
                "duration_s": 12.0,
                "false_alarm": bool(o.false_alarm),
                "flagged": o.flagged,
                "stop": o.stop_reason,
                "max_tension_error_N": _f(o.max_tension_error),
                "rtf": _f(o.real_time_factor),
            }
        )
        _progress(i, runs, t0, "nominal")
        if i % 10 == 9 or i == runs - 1:
            _write(out_dir, "nominal", rows, meta)


# contact start after the end of the start ramp [s]: the first quarter of the circle, and
# the rest of it (up to 2 s before the end of the circle)
WINDOWS = {"contacts": (0.5, 3.0), "contacts_late": (3.0, 8.0)}


def _contact_run(bench: Bench, i: int, seed: int, window=WINDOWS["contacts"]) -> dict:
    """One dangerous contact (see the module docstring), as a row."""
    robot = bench.robot
    cfg = bench.config
    name = KINDS[i % len(KINDS)]
    cable = 1 + (i // len(KINDS)) % robot.m
    rng = np.random.default_rng([seed, 0xC0, i])
    circle = bench.circle
    ctrl = bench.controller(circle, "stop", ("circle",))
    t_c = float(rng.uniform(circle.ramp + window[0], circle.ramp + window[1]))
    pose = circle.sample(t_c)[0]
    cr = contact_ranges(robot, pose, z_band=Z_BAND)
    k = cable - 1
    x = float(rng.uniform(cr.x_min[k], cr.x_max[k])) if cr.reachable[k] else 0.5
    peak = float(rng.uniform(cfg.above_min, cfg.above_max) * bench.f_adm)
    if name == "impacts":
        profile = HalfSine(peak, float(rng.uniform(0.15, 0.5)), t0=t_c)
    elif name == "crushing":
        profile = Ramp(float(rng.uniform(5.0, 20.0)), peak, t0=t_c, hold=0.5)
    else:  # the obstacle: crushed until the robot reacts, for at most 4 s
        profile = HandAt(0.0, t0=t_c)
        return _run_contact(
            bench, ctrl, name, seed, cable, x, math.nan, profile, t_c + 4.0, "obstacle"
        )
    return _run_contact(bench, ctrl, name, seed, cable, x, peak, profile, profile.end + 0.6)


KINDS = ("impacts", "crushing", "obstacle")


def _run_contact(bench, ctrl, name, seed, cable, x, peak, profile, duration, mode="force"):
    contact = Contact(cable, x, profile, mode=mode)
    res = simulate(
        bench.robot,
        ctrl,
        duration,
        plant=bench.plant(ctrl.winch),
        contacts=[contact],
        seed=seed,
        stop_after=bench.config.stop_after,
    )
    k = cable - 1
    f = res.hand_force[:, k]
    f_adm = bench.f_adm
    above = np.flatnonzero(f > f_adm)
    t_force = float(res.t[above[0]]) if above.size else math.nan
    det_t = res.detection_time
    row = {
        "experiment": name,
        "seed": seed,
        "cable": cable,
        "x": x,
        "peak_N": _f(peak),
        "t_contact_s": float(profile.t0),
        "detected": det_t is not None,
        "stop": res.stop_reason,
        "max_hand_force_N": float(f.max()),
        "time_above_f_adm_s": float(above.size * ctrl.config.dt),
        "t_cross_f_adm_s": _f(t_force),
    }
    if det_t is not None:
        i = round((det_t - res.t[0]) / ctrl.config.dt)
        flagged = [int(c) + 1 for c in np.flatnonzero(res.detected[i])]
        row.update(
            t_detect_s=float(det_t),
            flagged=flagged,
            wrong_cable=cable not in flagged,
            hand_force_at_detection_N=float(f[i]),
            reaction_after_f_adm_s=_f(det_t - t_force),
            reaction_after_contact_s=float(det_t - profile.t0),
        )
    return row


def run_contacts(out_dir: Path, runs: int, seed0: int, part: str = "contacts") -> None:
    bench = _bench()
    rows: list[dict] = []
    t0 = time.time()
    meta = {"detector": DETECTOR, "mismatch": "realistic", "seed0": seed0}
    for i in range(runs):
        rows.append(_contact_run(bench, i, seed0 + i, WINDOWS[part]))
        _progress(i, runs, t0, "contacts")
        if i % 10 == 9 or i == runs - 1:
            _write(out_dir, part, rows, meta)


def run_squeeze(out_dir: Path, seed0: int, rate: float = 0.5) -> None:
    bench = _bench()
    robot = bench.robot
    pose = np.asarray(bench.circle.sample(0.0)[0], dtype=float)
    ctrl = bench.controller(Hold(pose), "stop", ("hold",))
    cr = contact_ranges(robot, pose, z_band=Z_BAND)
    rows = []
    t0 = time.time()
    meta = {"detector": DETECTOR, "mismatch": "realistic", "rate_N_per_s": rate}
    peak = 1.5 * bench.f_adm
    for i in range(robot.m):
        k = i
        x = float(cr.x_worst[k]) if cr.reachable[k] else 0.5
        profile = Ramp(rate, peak, t0=2.0, hold=0.5)
        row = _run_contact(
            bench, ctrl, "squeeze", seed0 + i, k + 1, x, peak, profile, profile.end + 0.6
        )
        rows.append(row)
        _progress(i, robot.m, t0, "squeeze")
        _write(out_dir, "squeeze", rows, meta)


def _stats(v: list[float]) -> str:
    a = np.asarray(v, dtype=float) * 1e3
    if not a.size:
        return "–"
    return f"{a.mean():.1f} ± {a.std():.1f} ms (p95 {np.percentile(a, 95):.1f}, max {a.max():.1f})"


def _contact_lines(out_dir: Path, part: str, w0: float, w1: float) -> list[str]:
    lines = []
    every = json.loads((out_dir / f"{part}.json").read_text())["rows"]
    # a run stopped by a false alarm before its contact began has no contact to count
    con = [r for r in every if not (r["detected"] and r["t_detect_s"] < r["t_contact_s"])]
    for name in (*KINDS, "all"):
        rows = [r for r in con if name == "all" or r["experiment"] == name]
        if not rows:
            continue
        n_out = sum(1 for r in every if name in ("all", r["experiment"])) - len(rows)
        missed = [r for r in rows if not r["detected"]]
        wrong = [r for r in rows if r["detected"] and r["wrong_cable"]]
        cables = sorted({r["cable"] for r in rows})
        what = (
            "crushed until the robot reacts"
            if name == "obstacle"
            else "peak 1.1–2.5 f_adm"
            if name != "all"
            else "every contact"
        )
        lines.append(
            f"| {name}, dangerous ({what}), cables {cables[0]}–{cables[-1]} | "
            f"{len(rows)}"
            + (f" ({n_out} excluded: stopped before the contact)" if n_out else "")
            + f" | {len(missed)} missed, {len(wrong)} first flag on another cable |"
        )
        after_contact = [r["reaction_after_contact_s"] for r in rows if r["detected"]]
        lines.append(
            f"| {name}: detection after the contact's start | {len(after_contact)} | "
            f"{_stats(after_contact)} |"
        )
        rt = [
            r["reaction_after_f_adm_s"] for r in rows if r.get("reaction_after_f_adm_s") is not None
        ]
        before = sum(1 for r in rows if r["detected"] and r.get("reaction_after_f_adm_s") is None)
        lines.append(
            f"| {name}: detection after the hand force crossed f_adm (< 0: before) | "
            f"{len(rt)} (+{before} whose hand force never exceeded f_adm) | {_stats(rt)} |"
        )
        fd = [r["hand_force_at_detection_N"] for r in rows if r["detected"]]
        if fd:
            lines.append(
                f"| {name}: hand force at the detection | {len(fd)} | "
                f"mean {np.mean(fd):.1f} N, max {np.max(fd):.1f} N |"
            )
    return [
        line.replace(f"| {n}", f"| {n} ({w0:g}–{w1:g} s after the ramp)", 1)
        if line.startswith(f"| {n}")
        else line
        for line in lines
        for n in [line.split(",")[0].split(":")[0][2:]]
    ]


def report(out_dir: Path) -> str:
    lines = []
    nom = json.loads((out_dir / "nominal.json").read_text())["rows"]
    hours = sum(r["duration_s"] for r in nom) / 3600.0
    fa = sum(r["false_alarm"] for r in nom)
    other = [r for r in nom if r["stop"] and not r["false_alarm"]]
    lines.append("| measure | n | result |")
    lines.append("|---|---|---|")
    lines.append(
        f"| nominal motion, false alarms | {len(nom)} runs, {hours:.2f} h | "
        f"{fa} false alarms; {len(other)} other stops |"
    )
    # the motion before each contact is nominal motion too: a flag there is a false alarm
    pre, pre_h, early = 0, 0.0, []
    for part in WINDOWS:
        if (out_dir / f"{part}.json").exists():
            rows = json.loads((out_dir / f"{part}.json").read_text())["rows"]
            pre += len(rows)
            pre_h += sum(r["t_contact_s"] for r in rows) / 3600.0
            early += [r for r in rows if r["detected"] and r["t_detect_s"] < r["t_contact_s"]]
    if pre:
        where = ", ".join(f"seed {r['seed']} at t = {r['t_detect_s']:.3f} s" for r in early)
        lines.append(
            f"| nominal motion before the contacts (from t = 0), false alarms | {pre} runs, "
            f"{pre_h:.2f} h | {len(early)} false alarms" + (f" ({where})" if where else "") + " |"
        )
    for part, (w0, w1) in WINDOWS.items():
        if (out_dir / f"{part}.json").exists():
            lines.extend(_contact_lines(out_dir, part, w0, w1))
    sq_file = out_dir / "squeeze.json"
    if sq_file.exists():
        sq = json.loads(sq_file.read_text())
        rows = sq["rows"]
        det = [r for r in rows if r["detected"]]
        wrong = sum(1 for r in det if r["wrong_cable"])
        fd = [r["hand_force_at_detection_N"] for r in det]
        f_adm = admissible_force(cable_diameter=load_robot("craft").cable.diameter)
        lines.append(
            f"| squeeze {sq['meta']['rate_N_per_s']} N/s, worst point, one per cable | "
            f"{len(rows)} | {len(det)} detected ({wrong} first on another cable); hand "
            "force at the detection "
            + (
                f"{min(fd):.1f}–{max(fd):.1f} N, at most {max(fd) / f_adm:.2f} f_adm |"
                if fd
                else "– |"
            )
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run one part, or print the report; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("nominal", "contacts", "contacts_late", "squeeze"))
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--report", action="store_true")
    parser.add_argument("--out", default="out/model_error_detection")
    args = parser.parse_args(argv)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.report:
        print(report(out_dir))
        return 0
    if args.part == "nominal":
        run_nominal(out_dir, args.runs, args.seed)
    elif args.part == "contacts":
        run_contacts(out_dir, args.runs, args.seed)
    elif args.part == "contacts_late":
        run_contacts(out_dir, args.runs, args.seed, "contacts_late")
    elif args.part == "squeeze":
        run_squeeze(out_dir, args.seed)
    else:
        parser.error("give --part or --report")
    return 0


if __name__ == "__main__":
    sys.exit(main())
