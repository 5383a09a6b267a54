"""The stop campaign: the stop criterion, the default detector, one continuous hour.

Issue 21 §2, §3 and §9 (docs/simulation.md#stop-criterion, docs/detection.md#default).
Two parts, run on ``--jobs`` processes:

* ``contact`` runs, ``--contacts`` per plant (the realistic plant and the model): a
  half-sine hand force (0.15-0.5 s) of 0.2-3 f_adm (a golden-ratio sequence over the
  range; every 20th run at 2.5 f_adm and every 20th at 3 f_adm), on cables 1..8 in turn,
  at a fraction drawn over the cable's reachable band, 0.5-2 s after the start ramp of
  the paper circle started at one of 8 phases; reaction ``stop`` with the default
  detector (:func:`cdpr_ws.experiments.stop_contact_run`). A run that stopped is run
  again with the same seed and no detector (no reaction), until the hand has left.
  Every detector of ``--detectors`` is replayed on the run without reaction.
* ``hour``: one continuous run of ``--hours`` (1 h) of the endless paper circle on the
  realistic plant, no contact, every detector stepped beside the controller, re-armed
  after each flag (:func:`cdpr_ws.experiments.nominal_hour`).

Each finished run is appended to ``runs.jsonl`` in --out at once: an interrupted
campaign (Ctrl-C) keeps every finished run and the same command resumes it. The report
(``report.md``, ``summary.json``) is written at the end, or alone with ``--report``;
its wall time is the sum over the sessions that ran runs, each recorded in
``sessions.json`` when it ends (interrupted or not), so a report rebuilt with
``--report`` gives the campaign's own figure, and none when no session was recorded;
``--docs`` also writes its two blocks into docs/simulation.md and docs/detection.md
(between their ``stop-campaign`` markers). The one command::

    python3 studies/stop_campaign.py --jobs 2 --docs
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import re
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ws.io import atomic_open

DETECTORS = ("paper", "fast", "residual", "matched", "tolerant", "localised")
PLANTS = ("realistic", "none")
GOLDEN = 0.6180339887498949
"""Peaks of the contacts: the golden-ratio sequence i * GOLDEN mod 1 over [0.2, 3] f_adm,
evenly spread for any number of runs."""
FIXED_PEAKS = {0: 2.5, 10: 3.0}
"""Run i with i mod 20 in this table has this peak [f_adm] (the impacts of issue 21 §3)."""
DOCS = {
    "simulation": ("docs/simulation.md", "stop-campaign"),
    "detection": ("docs/detection.md", "stop-campaign-detectors"),
}
TOL = 1e-6
"""[N]: a tension over a bound by more than this counts as over it."""
SESSIONS_NAME = "sessions.json"
"""The campaign's sessions that ran runs, in --out: ``[{"wall_time": s, "jobs": n,
"runs": n}, ...]`` (the report's wall time)."""


def contact_plan(i: int) -> dict[str, Any]:
    """Peak fraction [f_adm], cable 1..8 and phase of contact run i."""
    peak = FIXED_PEAKS.get(i % 20, 0.2 + 2.8 * ((i * GOLDEN) % 1.0))
    return {"peak_fraction": peak, "cable": 1 + i % 8, "phase": (i // 8) % 8}


# ---------------------------------------------------------------------------- workers
_CACHE: dict[str, Any] = {}


def _benches(plant_name: str, default: str, detectors: tuple[str, ...], overrides: tuple = ()):
    key = f"{plant_name}:{default}:{','.join(detectors)}:{overrides}"
    if key not in _CACHE:
        from cdpr_ws.experiments import Bench, BenchConfig, detector_of
        from cdpr_ws.robot import load_robot
        from cdpr_ws.sim import PlantConfig, mismatch_preset

        robot = load_robot("craft")
        plant = replace(PlantConfig(), **mismatch_preset(plant_name))
        # --controller KEY=VALUE: the reaction run's ControllerConfig fields (an ablation)
        bench = Bench(
            robot,
            BenchConfig(detector=default, plant=plant, controller=dict(overrides) or None),
        )
        # no reaction: no detector, and no tension/encoder disagreement stop (a hand
        # that the robot keeps pushing can slacken a cable, which the check takes for a
        # sensor fault: that stop would be a reaction too)
        cf = Bench(
            robot,
            BenchConfig(detector="none", plant=plant, controller={"disagreement_samples": 0}),
        )
        dets = {k: detector_of(bench, k) for k in detectors}
        _CACHE[key] = (bench, cf, dets)
    return _CACHE[key]


def _work(task: tuple) -> tuple[tuple, dict]:
    from cdpr_ws.experiments import nominal_hour, stop_contact_run

    kind, plant_name, i, seed0, default, detectors, overrides = task
    t0, c0 = time.perf_counter(), time.process_time()
    if kind == "hour":  # i: its length [h]
        bench = _benches(plant_name, default, (), overrides)[0]
        out = nominal_hour(bench, detectors, i)
    else:
        bench, cf, dets = _benches(plant_name, default, detectors, overrides)
        out = stop_contact_run(bench, cf, seed0 + i, detectors=dets, **contact_plan(i))
    out["task_wall"] = time.perf_counter() - t0
    out["task_cpu"] = time.process_time() - c0  # the worker's CPU: a figure of the load
    return task[:3], _jsonable(out)


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def _load(path: Path) -> dict[tuple, dict]:
    """The finished runs of runs.jsonl (a line cut by an interruption is dropped)."""
    done: dict[tuple, dict] = {}
    if not path.is_file():
        return done
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        done[tuple(row["task"])] = row["result"]
    return done


def run(args: argparse.Namespace, out: Path) -> int:
    """Run the tasks not yet in runs.jsonl, appending each as it finishes; the number of
    tasks it had to run (0: the campaign was complete)."""
    path = out / "runs.jsonl"
    done = _load(path)
    dets = tuple(args.detectors.split(","))
    common = (args.seed, args.default, dets, args.overrides)
    tasks = []
    if args.hours > 0:
        hour_dets = tuple(args.hour_detectors.split(","))
        tasks.append(
            ("hour", "realistic", args.hours, args.seed, args.default, hour_dets, args.overrides)
        )
    for i in range(args.contacts):  # the plants in turn: an interrupted run has both
        for plant in args.plants.split(","):
            tasks.append(("contact", plant, i, *common))
    todo = [t for t in tasks if tuple(t[:3]) not in done]
    print(f"{len(tasks)} runs, {len(tasks) - len(todo)} done already, {len(todo)} to run")
    if not todo:
        return 0
    run_pool(path, todo, _work, args.jobs, "run")
    return len(todo)


def run_pool(path: Path, todo: list, work: Any, jobs: int, unit: str) -> None:
    """Run ``work`` over ``todo`` on ``jobs`` forked processes, appending each finished
    ``(key, result)`` to the JSON-lines file ``path`` at once (a tqdm bar counts them
    in ``unit``s). Ctrl-C stops the pool and re-raises; every finished run is kept."""
    from tqdm import tqdm

    pool = mp.get_context("fork").Pool(jobs, initializer=os.nice, initargs=(0,))
    try:
        with path.open("a") as fh, tqdm(total=len(todo), unit=unit, smoothing=0.05) as bar:
            for key, result in pool.imap_unordered(work, todo):
                fh.write(json.dumps({"task": list(key), "result": result}) + "\n")
                fh.flush()
                bar.update(1)
        pool.close()
    except KeyboardInterrupt:
        pool.terminate()
        print(f"\ninterrupted: the finished {unit}s are kept; the same command resumes", flush=True)
        raise
    finally:
        pool.join()


def sessions(out: Path) -> list[dict]:
    """The recorded sessions of the campaign in ``out`` ([] when none was recorded)."""
    path = out / SESSIONS_NAME
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text())
    except ValueError as err:
        raise SystemExit(f"{path}: not JSON ({err}); delete it to drop the wall time") from err
    if not isinstance(data, list) or not all(
        isinstance(d, dict) and isinstance(d.get("wall_time"), (int, float)) for d in data
    ):
        raise SystemExit(f"{path}: expected a list of {{wall_time, jobs, runs}} objects")
    return data


def record_session(out: Path, wall: float, jobs: int, runs: int) -> None:
    """Append one session (its wall time [s], processes, runs to do) to sessions.json,
    rewritten atomically."""
    data = [*sessions(out), {"wall_time": float(wall), "jobs": int(jobs), "runs": int(runs)}]
    with atomic_open(out / SESSIONS_NAME) as fh:
        fh.write(json.dumps(data, indent=1) + "\n")


def wall_of(out: Path) -> tuple[float | None, str | None]:
    """(the campaign's wall time [s], its processes as text) from its recorded sessions;
    (None, None) when none was recorded."""
    data = sessions(out)
    if not data:
        return None, None
    jobs = sorted({int(d.get("jobs", 0)) for d in data})
    return sum(float(d["wall_time"]) for d in data), "/".join(str(j) for j in jobs)


# ----------------------------------------------------------------------------- report
def _worst(values: list[float], fmt: str = "{:+.1f}") -> str:
    return fmt.format(max(values)) if values else "-"


def _least(values: list[float], fmt: str = "{:.1f}") -> str:
    return fmt.format(min(values)) if values else "-"


def _counts(rows: list[dict], key: str) -> str:
    c: dict[str, int] = {}
    for r in rows:
        c[r[key]] = c.get(r[key], 0) + 1
    return ", ".join(f"{v} {k}" for k, v in sorted(c.items())) or "none"


def _cat(rows: list[dict]) -> dict[str, int]:
    return {c: sum(r["category"] == c for r in rows) for c in ("above", "below", "clear_below")}


def criterion_rows(rows: list[dict], default: str) -> dict[str, Any]:
    """The figures of §3 (a), (b), (c) over one plant's contact runs, with n and the
    runs left out, by reason."""
    stops = [r for r in rows if r["stopped"]]
    collision = [r for r in stops if r["stop_fault"] == "collision"]
    a_n = [r for r in stops if r["free_excess"] is not None]
    a_over = [r for r in a_n if r["free_excess"] > TOL]
    a_out = [r for r in a_n if r["free_sfw_margin"] is not None and r["free_sfw_margin"] < -TOL]
    cf_bad = [r for r in stops if r["counterfactual"] and r["counterfactual"]["stopped"]]
    b_rows = [r for r in stops if r.get("hand_periods")]
    b_none = [r for r in stops if r not in cf_bad and not r.get("hand_periods")]
    b_over = [r for r in b_rows if r["b_excess"] > TOL]
    unpaid = [r for r in b_rows if r["unpaid"] > 0]
    unpaid_true = [r for r in b_rows if r["unpaid_true"] > 0]
    timeout = [r for r in stops if r["braked_at"] is None or r["braked_at"] - r["stop_time"] > 5.2]
    flagged = [r for r in rows if r["detected"]]
    c_over = [r for r in flagged if r["flag_excess"] > TOL]
    return {
        "n": len(rows),
        "categories": _cat(rows),
        "stops": len(stops),
        "stop_faults": _counts(stops, "stop_fault"),
        "collision_stops": len(collision),
        "braked_at_timeout": len(timeout),
        "counterfactual_differs_before_stop": max(
            (r["counterfactual"]["same_before_stop"] for r in stops if r["counterfactual"]),
            default=None,
        ),
        "run_wall": sum(r["task_wall"] for r in rows),
        "run_cpu": sum(r.get("task_cpu", math.nan) for r in rows),
        "a": {
            "n": len(a_n),
            "excluded": {"no period without a hand in the stop": len(stops) - len(a_n)},
            "over_t_max": [r["seed"] for r in a_over],
            "max_excess": max((r["free_excess"] for r in a_n), default=None),
            "outside_sfw": [r["seed"] for r in a_out],
            "least_margin": min(
                (r["free_sfw_margin"] for r in a_n if r["free_sfw_margin"] is not None),
                default=None,
            ),
        },
        "b": {
            "n": len(b_rows),
            "excluded": {
                "the run without reaction stopped (a fault)": len(cf_bad),
                "no hand on a cable during the stop (flagged after the hand left)": len(b_none),
            },
            "over_counterfactual": [r["seed"] for r in b_over],
            "max_gap": max((r["b_excess"] for r in b_rows), default=None),
            "over_on_the_pressed_cable": sum(r["b_cable"] == r["cable"] for r in b_over),
            "max_tension_over": max(
                (r["stop_excess"] for r in b_over if r["stop_excess"] is not None),
                default=None,
            ),
            "not_paid_out": [r["seed"] for r in unpaid],
            "not_paid_out_periods": sum(r["unpaid"] for r in b_rows),
            "not_paid_out_true": [r["seed"] for r in unpaid_true],
            "not_paid_out_true_periods": sum(r["unpaid_true"] for r in b_rows),
            "examples": [
                {"seed": r["seed"], "first": r["unpaid_first"], "reason": r["stop_reason"]}
                for r in unpaid[:5]
            ],
        },
        "c": {
            "detector": default,
            "n": len(flagged),
            "excluded": {
                f"not flagged ({k})": v
                for k, v in _cat([r for r in rows if not r["detected"]]).items()
                if v
            },
            "over": [r["seed"] for r in c_over],
            "max_excess": max((r["flag_excess"] for r in flagged), default=None),
        },
    }


def detector_rows(rows: list[dict], hour: dict | None, dets: tuple[str, ...]) -> list[dict]:
    """§2 and §3 (c) per detector, from the replays on the runs without reaction."""
    out = []
    replayed = [r for r in rows if r.get("replays")]
    for d in dets:
        reps = [(r, r["replays"][d]) for r in replayed if d in r["replays"]]
        early = [r for r, p in reps if p["t_flag"] is not None and p["before_contact"]]
        valid = [(r, p) for r, p in reps if not (p["t_flag"] is not None and p["before_contact"])]
        above = [(r, p) for r, p in valid if r["category"] == "above"]
        missed = [r for r, p in above if p["t_flag"] is None or p["hand_left"]]
        late = [
            r
            for r, p in above
            if p["t_flag"] is not None
            and r["t_cross_force"] is not None
            and p["t_flag"] > r["t_cross_force"]
        ]
        clear = [(r, p) for r, p in valid if r["category"] == "clear_below"]
        nuis = [r for r, p in clear if p["t_flag"] is not None]
        below = [(r, p) for r, p in valid if r["category"] == "below"]
        fl = [p for _, p in valid if p["t_flag"] is not None]
        over = [p for p in fl if p["excess"] > TOL]
        fa_hour = None if hour is None else hour["false_alarms"].get(d)
        out.append(
            {
                "detector": d,
                "hour_false_alarms": fa_hour,
                "hour_motion": None if hour is None else hour["motion"],
                "startup_n": len(reps),
                "startup_false_alarms": len(early),
                "n_above": len(above),
                "missed": len(missed),
                "late": len(late),
                "n_clear": len(clear),
                "nuisance": len(nuis),
                "n_below": len(below),
                "flagged_below": sum(p["t_flag"] is not None for _, p in below),
                "flag_n": len(fl),
                "flag_over": len(over),
                "flag_max_excess": max((p["excess"] for p in fl), default=None),
                "flag_max_hand_force": max(
                    (p["hand_force"] for r, p in above if p["t_flag"] is not None), default=None
                ),
                "not_replayed": len(rows) - len(reps),
            }
        )
    return out


def _fmt(v: Any, spec: str = "+.1f") -> str:
    return "-" if v is None else format(v, spec)


def _seeds(seeds: list[int]) -> str:
    if not seeds:
        return "0"
    shown = ", ".join(map(str, seeds[:8])) + (" ..." if len(seeds) > 8 else "")
    return f"{len(seeds)} (seeds {shown})"


def _excl(d: dict[str, int]) -> str:
    items = [f"{v} {k}" for k, v in d.items() if v]
    return "; ".join(items) if items else "none"


def markdown(summary: dict) -> dict[str, str]:
    """The two docs blocks: the stop criterion (simulation.md) and the detectors
    (detection.md)."""
    meta = summary["meta"]
    head = f"<!-- generated by studies/stop_campaign.py: {meta['command']} -->\n"
    lines = [head]
    done = ", ".join(f"{s['n']} on {plant}" for plant, s in summary["criterion"].items())
    lines.append(
        f"Contacts run: {done}, of the {meta['contacts']} per plant planned (seeds "
        f"{meta['seed']}–{meta['seed'] + meta['contacts'] - 1}; a run not finished is "
        f"not in the table); default detector `{meta['default']}`, "
        "reaction `stop`; "
        + (
            ""
            if meta["wall_time"] is None
            else f"wall time {meta['wall_time'] / 60:.1f} min on {meta['jobs']} processes "
        )
        + f"(load average {meta['load']:.1f} at the end).\n"
    )
    cpu = [
        f"{plant} {s['run_cpu'] / s['n']:.1f} s"
        for plant, s in summary["criterion"].items()
        if math.isfinite(s["run_cpu"])
    ]
    if cpu:
        lines.append(f"CPU per contact (both runs and the replays), mean: {', '.join(cpu)}.\n")
    lines.append(
        "| plant | contacts above / 0.5–1 / ≤ 0.5 f_adm | stops (by fault) | (a) no hand: "
        "stops over t_max; max τ − t_max [N] | (a) no hand: stops outside the SFW; least "
        "margin [N] | (a) n; left out | (b) hand on: stops above the run without reaction; "
        "max gap [N] | (b) stops with a cable above t_max − 8 N not paid out (measured "
        "τ; cable-periods) | (b) the same, true τ | (b) n; left out | (c) default: flags "
        "above t_max − 8 N; max τ − (t_max − 8 N) [N] | (c) n; left out |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for plant, s in summary["criterion"].items():
        cats = s["categories"]
        a, b, c = s["a"], s["b"], s["c"]
        lines.append(
            f"| {plant} | {cats['above']} / {cats['below']} / {cats['clear_below']} | "
            f"{s['stops']} ({s['stop_faults']}; {s['braked_at_timeout']} braked at the "
            f"timeout) | {_seeds(a['over_t_max'])}; "
            f"{_fmt(a['max_excess'])} | {_seeds(a['outside_sfw'])}; "
            f"{_fmt(a['least_margin'], '.1f')} | {a['n']}; {_excl(a['excluded'])} | "
            f"{_seeds(b['over_counterfactual'])}; {_fmt(b['max_gap'])} "
            f"({b['over_on_the_pressed_cable']} on the pressed cable) | "
            f"{_seeds(b['not_paid_out'])}; {b['not_paid_out_periods']} | "
            f"{_seeds(b['not_paid_out_true'])}; {b['not_paid_out_true_periods']} | "
            f"{b['n']}; {_excl(b['excluded'])} | {_seeds(c['over'])}; "
            f"{_fmt(c['max_excess'])} | {c['n']}; {_excl(c['excluded'])} |"
        )
    sim = "\n".join(lines) + "\n"
    lines = [head]
    hour = summary.get("hour")
    if hour is not None:
        lines.append(
            f"One continuous run of {hour['motion'] / 3600:.2f} h of the endless circle on "
            f"the realistic plant (real-time factor {hour['real_time_factor']:.1f}; "
            f"{'no stop' if not hour['stop_reason'] else 'stopped: ' + hour['stop_reason']})"
            f", and the start-ups of the contact runs (1.5 s ramp + 0.5–2 s before the "
            f"contact).\n"
        )
    lines.append(
        "| plant | detector | false alarms, continuous hour (per h) | false alarms in the "
        "start-ups (n) | missed, > f_adm (n) | flagged after the hand force passed f_adm | "
        "nuisance: flagged ≤ 0.5 f_adm (n) | flagged 0.5–1 f_adm (n) | flags above t_max − "
        "8 N (n flagged); max τ − (t_max − 8 N) [N] | max hand force at a flag > f_adm [N] "
        "| meets 0 false alarms, 0 misses |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for plant, drows in summary["detectors"].items():
        for d in drows:
            fa = d["hour_false_alarms"] if plant == "realistic" else None
            rate = "-" if fa is None else f"{fa} ({fa / (d['hour_motion'] / 3600):.0f})"
            ok = d["missed"] == 0 and d["startup_false_alarms"] == 0 and (fa in (0, None))
            if plant == "realistic" and fa is None:
                ok = False
            lines.append(
                f"| {plant} | {d['detector']} | {rate} | {d['startup_false_alarms']} "
                f"({d['startup_n']}) | {d['missed']} ({d['n_above']}) | {d['late']} | "
                f"{d['nuisance']} ({d['n_clear']}) | {d['flagged_below']} ({d['n_below']}) | "
                f"{d['flag_over']} ({d['flag_n']}); {_fmt(d['flag_max_excess'])} | "
                f"{_fmt(d['flag_max_hand_force'], '.1f')} | {'yes' if ok else 'no'} |"
            )
    det = "\n".join(lines) + "\n"
    return {"simulation": sim, "detection": det}


def report(args: argparse.Namespace, out: Path) -> dict:
    """Write summary.json and report.md from runs.jsonl (and the docs blocks); the wall
    time is the recorded sessions' (:func:`wall_of`), None when none was recorded."""
    done = _load(out / "runs.jsonl")
    wall, jobs = wall_of(out)
    dets = tuple(args.detectors.split(","))
    hour = done.get(("hour", "realistic", args.hours))
    summary: dict[str, Any] = {
        "meta": {
            "command": "python3 studies/stop_campaign.py " + " ".join(args.argv),
            "contacts": args.contacts,
            "seed": args.seed,
            "default": args.default,
            "controller": dict(args.overrides),
            "jobs": jobs,
            "wall_time": wall,
            "load": os.getloadavg()[0],
        },
        "hour": hour,
        "criterion": {},
        "detectors": {},
        "replay_agrees": {},
    }
    for plant in args.plants.split(","):
        rows = [
            done[("contact", plant, i)]
            for i in range(args.contacts)
            if ("contact", plant, i) in done
        ]
        if not rows:
            continue
        summary["criterion"][plant] = criterion_rows(rows, args.default)
        summary["detectors"][plant] = detector_rows(rows, hour, dets)
        same = [
            r for r in rows if r.get("replays") and args.default in r["replays"] and r["detected"]
        ]
        agree = sum(
            r["replays"][args.default]["t_flag"] is not None
            and abs(r["replays"][args.default]["t_flag"] - r["t_detect"]) < 1e-9
            for r in same
        )
        summary["replay_agrees"][plant] = {"n": len(same), "same_flag_time": agree}
    blocks = markdown(summary)
    with atomic_open(out / "summary.json") as fh:  # never half-written
        fh.write(json.dumps(summary, indent=1) + "\n")
    text = blocks["simulation"] + "\n" + blocks["detection"]
    text += "\nreplay of the default detector against the loop: " + json.dumps(
        summary["replay_agrees"]
    )
    with atomic_open(out / "report.md") as fh:
        fh.write(text + "\n")
    print(text)
    if args.docs:
        for key, (doc, marker) in DOCS.items():
            _write_block(Path(doc), marker, blocks[key])
    return summary


def _write_block(doc: Path, marker: str, block: str) -> None:
    """Replace the text between <!-- marker:begin --> and <!-- marker:end --> in doc."""
    text = doc.read_text()
    pat = re.compile(
        rf"(<!-- {re.escape(marker)}:begin -->\n).*?(<!-- {re.escape(marker)}:end -->)", re.S
    )
    if not pat.search(text):
        raise SystemExit(f"{doc}: no <!-- {marker}:begin --> ... :end --> markers")
    tmp = doc.with_suffix(".md.tmp")
    tmp.write_text(pat.sub(lambda m: m.group(1) + block + m.group(2), text))
    tmp.replace(doc)


def _override(text: str, parser: argparse.ArgumentParser) -> tuple[str, Any]:
    """KEY=VALUE of --controller as (key, int, float or str value)."""
    from cdpr_ws.control import ControllerConfig

    key, sep, value = text.partition("=")
    if not sep or key not in ControllerConfig.__dataclass_fields__:
        parser.error(f"--controller {text!r}: expected KEY=VALUE with a ControllerConfig field")
    for kind in (int, float):
        try:
            return key, kind(value)
        except ValueError:
            pass
    return key, value


def main(argv: list[str] | None = None) -> int:
    """Run the campaign (resuming one in --out) and write its report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contacts", type=int, default=500, help="contacts per plant (500)")
    parser.add_argument("--plants", default=",".join(PLANTS), help="realistic,none")
    parser.add_argument("--detectors", default=",".join(DETECTORS), help="replayed detectors")
    parser.add_argument("--default", default="tolerant", help="the detector in the loop")
    parser.add_argument("--hours", type=float, default=1.0, help="continuous run [h] (0: none)")
    parser.add_argument(
        "--hour-detectors",
        default=",".join(d for d in DETECTORS if d != "localised"),
        help="detectors stepped in the continuous run (localised alone makes it 4x slower)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="out/stop_campaign")
    parser.add_argument(
        "--controller",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a ControllerConfig field of the reaction run (repeatable; an ablation, "
        "e.g. yield_confirm_samples=1000000000); use another --out",
    )
    parser.add_argument("--report", action="store_true", help="only write the report")
    parser.add_argument("--docs", action="store_true", help="write the docs blocks")
    args = parser.parse_args(argv)
    args.overrides = tuple(_override(text, parser) for text in args.controller)
    if args.overrides and args.docs:
        parser.error("--controller is an ablation: its tables do not go into the docs")
    args.argv = sys.argv[1:] if argv is None else list(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report:
        t0, ran = time.perf_counter(), None
        try:
            ran = run(args, out)
        except KeyboardInterrupt:
            ran = -1
            return 130
        finally:  # an interrupted session ran too: its finished runs are kept
            if ran != 0:
                record_session(out, time.perf_counter() - t0, args.jobs, max(ran or 0, 0))
    report(args, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
