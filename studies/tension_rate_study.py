"""Retreat plans a tension loop can follow: the tension rate limit on CRAFT (issue 22 §4).

A random sample of (pose, cable k) pairs over CRAFT's SFW at 0.1 m (zero orientation),
each pose outside RSFW_k, is planned twice at the controller's 1 ms period: with the
rate limit off (``tau_rate`` = 1e6 N/s, the per-sample optimum of paper Eq. 19) and at
the default 2000 N/s. The study reports, with n and the pairs excluded:

* the largest tension step of any cable in one period, p50 / p90 / max, before and after;
* the plans that keep 2 N per period, and those that say where they cannot
  (``rate_violation_t``);
* the time to release before and after (the limit must not slow the release);
* how far the released tension tau_k climbs back up (``tau_k_rise``: a hand pressed
  again; issue 22 §3 makes it 0 to 1e-6 N), and the plans that say they cannot keep it
  non-increasing (``relief_monotone``);
* the time for tau_k to come down to its relief level (the lowest tension a
  non-increasing tau_k can have at the start, ``t_min_k`` after the flag);
* the plans that keep the 1 N margin to every other cable's bounds along the path;
* with ``--before FILE`` (the ``tension_rate.json`` of a run of an earlier planner, on
  the same pairs), tau_k's rise and the time to release before and after;
* the planning time of the limited plan over the unlimited one, in the same run.

Writes ``tension_rate.json`` and ``tension_rate_table.md`` (the table of docs/release.md,
printed too) into ``--out`` (default ``out/tension_rate/``). Ctrl-C stops cleanly with
the pairs done so far, marked ``interrupted``.

Usage::

    python3 studies/tension_rate_study.py [--sample 40] [--seed 0] [--out DIR]
        [--before OLD/tension_rate.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cdpr_ws import load_robot
from cdpr_ws.errors import CdprError
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.io import write_json, write_text
from cdpr_ws.retreat import RetreatLimits, plan_retreat
from cdpr_ws.workspace import Grid

STEP = 0.1  # grid of start poses [m]
OFF = 1.0e6  # a rate limit that never binds [N/s]


def _pairs(robot, sample: int, seed: int) -> tuple[np.ndarray, list[tuple[int, int]]]:
    poses = Grid.default(robot, STEP).poses()
    feas = classify_poses(robot, poses)
    outside = feas.sfw[:, None] & (feas.min_tension > robot.t_min[None, :])
    pairs = np.argwhere(outside)  # (pose index, cable index), the pose outside RSFW_k
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(pairs.shape[0], size=min(sample, pairs.shape[0]), replace=False))
    return poses, [(int(i), int(k)) for i, k in pairs[pick]]


def _record(robot, pose, cable) -> dict:
    rec: dict = {"pose": pose.tolist(), "cable": cable}
    plans = {}
    for name, rate in (("off", OFF), ("on", 2000.0)):
        t0 = time.thread_time()
        try:
            plan = plan_retreat(robot, pose, cable, RetreatLimits(tau_rate=rate))
        except CdprError as err:
            return {**rec, "status": "excluded", "reason": str(err)}
        rec[f"cpu_{name}"] = time.thread_time() - t0
        if not plan.found:
            return {**rec, "status": "excluded", "reason": plan.reason}
        plans[name] = plan
    for name, plan in plans.items():
        s = plan.summary()
        rec[f"max_step_{name}"] = s["max_step_change"]
        rec[f"release_{name}"] = s["time_to_release"]
        rec[f"rise_{name}"] = s["tau_k_rise"]
    on = plans["on"]
    rec["violation_t"] = on.rate_violation_t
    rec["monotone"] = bool(on.relief_monotone)
    rec["margin_short_t"] = on.margin_short_t
    k = on.index
    level = float(on.t_min_k[1]) if on.samples > 1 else float(on.tau[0, k])
    down = np.nonzero(on.tau[:, k] <= level + 1e-3)[0]
    rec["relief_level"] = level
    rec["time_to_relief"] = float(on.t[down[0]]) if down.size else None
    rec["status"] = "planned"
    return rec


def _q(values, q) -> float:
    return float(np.quantile(np.asarray(values, dtype=float), q))


def _key(r: dict) -> tuple:
    return (tuple(round(v, 9) for v in r["pose"]), r["cable"])


def summarise(records: list[dict], interrupted: bool, before: list[dict] | None = None) -> dict:
    ok = [r for r in records if r["status"] == "planned"]
    out = {"n": len(ok), "excluded": [r for r in records if r["status"] != "planned"]}
    out["interrupted"] = interrupted
    if not ok:
        return out
    out["rise_over_1e_6_on"] = sum(r["rise_on"] > 1e-6 for r in ok)
    out["rise_max_on"] = max(r["rise_on"] for r in ok)
    out["not_monotone"] = sum(not r["monotone"] for r in ok)
    out["margin_short"] = sum(r["margin_short_t"] is not None for r in ok)
    relief = [r["time_to_relief"] for r in ok if r["time_to_relief"] is not None]
    out["time_to_relief"] = {"n": len(relief), "p50": _q(relief, 0.5), "max": max(relief)}
    release = [r["release_on"] for r in ok]
    out["release_on"] = {"p50": _q(release, 0.5), "max": max(release)}
    if before is not None:
        old = {_key(r): r for r in before if r["status"] == "planned"}
        pairs = [(old[_key(r)], r) for r in ok if _key(r) in old]
        out["before"] = {"n": len(pairs), "missing": len(ok) - len(pairs)}
        if pairs:
            rise = [b["rise_on"] for b, _ in pairs]
            rel = [b["release_on"] for b, _ in pairs]
            delta = [a["release_on"] - b["release_on"] for b, a in pairs]
            out["before"].update(
                rise_over_0_05N=sum(v > 0.05 for v in rise),
                rise_over_1e_6=sum(v > 1e-6 for v in rise),
                rise={"min": min(rise), "p50": _q(rise, 0.5), "max": max(rise)},
                release={"p50": _q(rel, 0.5), "max": max(rel)},
                release_delta={"min": min(delta), "p50": _q(delta, 0.5), "max": max(delta)},
            )
    for name in ("off", "on"):
        steps = [r[f"max_step_{name}"] for r in ok]
        out[f"step_{name}"] = {q: _q(steps, p) for q, p in (("p50", 0.5), ("p90", 0.9))}
        out[f"step_{name}"]["max"] = max(steps)
        out[f"over_2N_{name}"] = sum(s > 2.0 + 1e-6 for s in steps)
        out[f"rise_over_0_05N_{name}"] = sum(r[f"rise_{name}"] > 0.05 for r in ok)
    out["violations"] = sum(r["violation_t"] is not None for r in ok)
    delta = [r["release_on"] - r["release_off"] for r in ok]
    out["release_delta"] = {"p50": _q(delta, 0.5), "max": max(delta), "min": min(delta)}
    ratio = [r["cpu_on"] / r["cpu_off"] for r in ok]
    out["cpu_ratio"] = {"p50": _q(ratio, 0.5), "p90": _q(ratio, 0.9), "max": max(ratio)}
    return out


def table(s: dict) -> str:
    n = s["n"]
    rows = [
        "| retreat plans (CRAFT, 1 ms) | rate limit off | 2000 N/s (default) |",
        "|---|---|---|",
        "| largest step of any tension in one period, p50 / p90 / max [N] | "
        + " | ".join(
            f"{s[f'step_{k}']['p50']:.2f} / {s[f'step_{k}']['p90']:.2f} / "
            f"{s[f'step_{k}']['max']:.2f}"
            for k in ("off", "on")
        )
        + " |",
        f"| plans with a step over 2 N (n = {n}) | {s['over_2N_off']} | {s['over_2N_on']} |",
        f"| plans that say where they cannot keep the rate | - | {s['violations']} |",
        f"| plans where tau_k climbs back by > 0.05 N | {s['rise_over_0_05N_off']} | "
        f"{s['rise_over_0_05N_on']} |",
        "| time to release, limited minus unlimited, min / p50 / max [s] | 0 | "
        f"{s['release_delta']['min']:.3f} / {s['release_delta']['p50']:.3f} / "
        f"{s['release_delta']['max']:.3f} |",
        "| planning CPU, limited / unlimited, p50 / p90 / max | 1 | "
        f"{s['cpu_ratio']['p50']:.2f} / {s['cpu_ratio']['p90']:.2f} / "
        f"{s['cpu_ratio']['max']:.2f} |",
    ]
    rows += [
        "",
        "| relief (2000 N/s, issue 22 §3) | before (previous planner) | after |",
        "|---|---|---|",
    ]
    b = s.get("before")
    have = b is not None and b["n"] > 0

    def old(text: str) -> str:
        return text if have else "-"

    rows += [
        f"| plans where tau_k climbs back by > 1e-6 N (n = {n}) | "
        + old(f"{b['rise_over_1e_6']}" if have else "")
        + f" | {s['rise_over_1e_6_on']} |",
        "| tau_k's largest climb back, min / p50 / max [N] | "
        + old(
            f"{b['rise']['min']:.2f} / {b['rise']['p50']:.2f} / {b['rise']['max']:.2f}"
            if have
            else ""
        )
        + f" | max {s['rise_max_on']:.1e} |",
        f"| plans that say tau_k cannot stay non-increasing | - | {s['not_monotone']} |",
        "| time to release, p50 / max [s] | "
        + old(f"{b['release']['p50']:.3f} / {b['release']['max']:.3f}" if have else "")
        + f" | {s['release_on']['p50']:.3f} / {s['release_on']['max']:.3f} |",
        "| time to release, after minus before, min / p50 / max [s] | - | "
        + old(
            f"{b['release_delta']['min']:.3f} / {b['release_delta']['p50']:.3f} / "
            f"{b['release_delta']['max']:.3f}"
            if have
            else ""
        )
        + " |",
        f"| time until tau_k is at its relief level, p50 / max [ms] (n = "
        f"{s['time_to_relief']['n']}) | - | {1000 * s['time_to_relief']['p50']:.0f} / "
        f"{1000 * s['time_to_relief']['max']:.0f} |",
        f"| plans that lose the 1 N margin somewhere (and say where) | - | {s['margin_short']} |",
    ]
    ex = len(s["excluded"])
    rows.append("")
    rows.append(
        f"n = {n} planned pairs; {ex} excluded (no retreat found, or the start outside the "
        "SFW at 1 ms sampling), each listed with its reason in tension_rate.json."
        + (" Interrupted: partial." if s["interrupted"] else "")
        + (
            f" Before: the same pairs planned by the previous planner ({b['n']} matched, "
            f"{b['missing']} missing)."
            if b is not None
            else ""
        )
    )
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", type=int, default=40, help="(pose, cable) pairs (default 40)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/tension_rate")
    ap.add_argument(
        "--before",
        metavar="JSON",
        help="tension_rate.json of an earlier planner's run on the same pairs (the before column)",
    )
    args = ap.parse_args(argv)
    robot = load_robot("craft")
    poses, pairs = _pairs(robot, args.sample, args.seed)
    records: list[dict] = []
    interrupted = False
    try:
        for i, k in tqdm(pairs, desc="retreat plans", disable=None):
            records.append(_record(robot, poses[i], k + 1))
    except KeyboardInterrupt:
        interrupted = True
    before = None
    if args.before is not None:
        before = json.loads(Path(args.before).read_text())["records"]
    s = summarise(records, interrupted, before)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "tension_rate.json", {"summary": s, "records": records, "seed": args.seed})
    text = table(s) if s["n"] else "no pair planned\n"
    write_text(out / "tension_rate_table.md", text)
    print(text)
    return 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
