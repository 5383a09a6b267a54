"""Campaign of the closed-loop experiments (paper sections 4.2, 5 and 6.2; Table 2).

For each detector (by default the paper's 5th-order Butterworth at 10 Hz and our fast
detector) and each threshold contact model (the worst fraction over the human-reachable
part of the cable, and the paper's mid-point), run seeded runs of every experiment
(cdpr_ws.experiments, docs/simulation.md#experiments):

* nominal: the circular translation without contact (false alarms in motion);
* impacts: a half-sine hand force, peaks alternately above and below f_adm, contact
  fraction uniform over the reachable part of a random cable, until the impact is over;
* crushing: a hand of ISO/TS 15066 stiffness against a fixed surface, in the path of a
  random cable: the circle crushes it, the controller releases the cable, the run lasts
  until the hand force has decayed;
* release: a hand pressing cable 1 at p = [2.5, 3, 0.5, 0, 0, 0] until the release.

``--mismatch realistic`` runs the same on the realistic plant (docs/simulation.md#mismatch;
per-run draws from each seed); there the paper's and the fast detector false-alarm in
every run, so use ``--detectors tolerant``.

Also runs the section 4.4 calibration on the simulated plant (the apparent ES).
Writes ``campaign.json``, ``table.md`` (the markdown block of docs/simulation-evidence.md
"Campaign", with every statistic's n) and figures into --out (default
out/control_experiments/). Usage::

    python3 studies/control_experiments.py [--runs 50] [--out DIR] [--quick]
    python3 studies/control_experiments.py --mismatch realistic --detectors tolerant \\
        --contacts reachable --out out/control_experiments_realistic
    python3 studies/control_experiments.py --table-from A/campaign.json B/campaign.json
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

from cdpr_ws.experiments import (
    EXPERIMENTS,
    Bench,
    BenchConfig,
    calibrate_plant,
    plot_run,
    run_experiment,
    summarise,
)
from cdpr_ws.robot import load_robot
from cdpr_ws.sim import MISMATCH_PRESETS, PlantConfig, mismatch_preset

DETECTORS = ("paper", "fast")
CONTACTS = ("reachable", "mid")


def _at_start(s: dict) -> str:
    """'; k at the start' when k of the stops over t_max were over it at their first
    period already (the detection's delay, not the stop's doing)."""
    k = s.get("stops_over_t_max_at_start", 0)
    return f"; {k} at the start" if k else ""


def _nuisance(s: dict) -> int:
    """Flagged light touches (<= 0.5 f_adm): nuisance stops, not false alarms (a summary
    from before they were split counted them in ``false_alarms``)."""
    if "nuisance_stops" in s:
        return s["nuisance_stops"]
    return sum(o["detected"] and o["category"] == "clear_below" for o in s["outcomes"])


def _ms(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{1000 * v:.0f}"


def _row(s: dict) -> str:
    """One table row of a summary: every figure with the n it was computed over."""
    cats = s["categories"]
    rt = s["reaction_times"]
    rtf = s["reaction_times_force"]
    ex = s["reaction_time_excluded"]
    excl = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in ex.items() if v)
    rt_txt = (
        f"{_ms(s['reaction_time_mean'])} ± {_ms(s['reaction_time_std'])} "
        f"[{_ms(s['reaction_time_min'])}, {_ms(s['reaction_time_max'])}]"
        if rt
        else "-"
    )
    rt_txt += f" (n = {s['reaction_time_n']} of {s['n_above']}" + (
        f"; left out: {excl})" if excl else ")"
    )
    rtf_txt = (f"{_ms(float(np.median(rtf)))}" if rtf else "-") + f" (n = {len(rtf)})"
    n = s["n"]
    above = (
        f"{_ms(s['time_above_f_adm'])} ({s['above_f_adm_runs']} / {s['over_500ms_runs']})"
        if n["time_above_f_adm"]
        else "-"
    )
    hand = f"{s['max_hand_force']:.1f}" if n["max_hand_force"] else "-"
    rtf_min = s.get("real_time_factor_min")
    speed = (
        f"{s['real_time_factor']:.1f} ({rtf_min:.1f})" if s["real_time_factor"] is not None else "-"
    )
    if s.get("stops"):
        free_n = s["n"].get("stop_free", 0)
        if free_n:
            free = (
                f"{s['stop_free_tension_excess']:+.1f} ({s['stops_free_over_t_max']}); "
                f"{s['stop_free_sfw_margin']:.1f} ({s['stops_free_outside_sfw']}); "
                f"n = {free_n}"
            )
        else:
            free = "- (n = 0)"
        stop_txt = (
            f"{s['stops']} | {s['stop_tension_excess']:+.1f} ({s['stops_over_t_max']}"
            f"{_at_start(s)}) | "
            f"{s['stop_sfw_margin']:.1f} ({s['stops_outside_sfw']}) | {free} | "
            f"{1000 * s['stop_overshoot']:.0f}"
        )
    else:
        stop_txt = "0 | - | - | - | -"
    return (
        f"| {s.get('mismatch', 'none')} | {s['experiment']} | {s['detector']} | "
        f"{s['detector_contact']} | {s['runs']} | "
        f"{cats['above']}/{cats['below']}/{cats['clear_below']} | {s['missed']} | "
        f"{s['false_alarms']} | {_nuisance(s)} | {s['early_detections_below']} | "
        f"{s['wrong_cable']} | "
        f"{s['releases']}/{s['wrong_release']} | "
        f"{rt_txt} | {rtf_txt} | {hand} | {above} | {s.get('trapped', 0)} | "
        f"{1000 * s['max_pose_error']:.1f} | {stop_txt} | {speed} |"
    )


HEADER = (
    "| plant | experiment | detector | thresholds | runs | contacts above/below/clearly "
    "below f_adm | missed | false alarms (no contact) | nuisance stops (flagged ≤ 0.5 "
    "f_adm) | early (below f_adm) | first flag on another "
    "cable | releases / of another cable | t_r [ms] mean ± std [min, max] (n of the "
    "contacts above f_adm; left out, why) | t_r from f_adm, median [ms] (n) | max hand "
    "force [N] | time above f_adm: max [ms] (runs > 0 / > 500 ms) | hand still crushed "
    "at the end | max pose error [mm] | runs that stopped | in the stops: max tension "
    "- t_max [N] (stops above t_max) | in the stops: least SFW margin [N] (stops "
    "outside the SFW) | the same while no hand touches a cable: max tension - t_max "
    "(above); least SFW margin (outside); n | in the stops: max pose error [mm] | "
    "real-time factor, median (min) |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    "---|"
)


def markdown(summaries: list[dict], command: str) -> str:
    """The markdown block of docs/simulation-evidence.md "Campaign": how it was made, and the
    table."""
    lines = [
        f"<!-- generated by studies/control_experiments.py: {command} -->",
        "",
        HEADER,
        *(_row(s) for s in summaries),
        "",
    ]
    return "\n".join(lines)


def _figures(out: Path, summaries: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dets = list(dict.fromkeys(s["detector"] for s in summaries))
    cons = list(dict.fromkeys(s["detector_contact"] for s in summaries))
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
    fig, axes = plt.subplots(1, len(cons), figsize=(5.5 * len(cons), 4), squeeze=False)
    for ax, contact in zip(axes[0], cons, strict=True):
        for det, color in zip(dets, colors, strict=False):
            rts = []
            for s in summaries:
                if s["detector"] == det and s["detector_contact"] == contact:
                    if s["experiment"] in ("impacts", "crushing"):
                        rts += s["reaction_times"]
            if rts:
                ax.hist(1000 * np.array(rts), bins=30, alpha=0.6, color=color, label=det)
        ax.axvline(52, color="k", ls="--", label="paper: 52 ms")
        ax.set_title(f"reaction times, {contact} thresholds")
        ax.set_xlabel("t_detect - t_cross [ms]")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "reaction_times.png", dpi=110)
    plt.close(fig)
    # detection against peak force and contact fraction
    fig, axes = plt.subplots(
        len(cons), len(dets), figsize=(5.5 * len(dets), 4 * len(cons)), sharex="col", squeeze=False
    )
    for row, contact in enumerate(cons):
        for col, det in enumerate(dets):
            ax = axes[row, col]
            for s in summaries:
                if (s["detector"], s["detector_contact"]) != (det, contact):
                    continue
                if s["experiment"] not in ("impacts", "crushing"):
                    continue
                for o in s["outcomes"]:
                    ax.scatter(
                        o["x"],
                        o["max_hand_force"] / s["f_adm"],
                        c="tab:red" if o["detected"] else "tab:green",
                        marker="o" if s["experiment"] == "impacts" else "^",
                        s=14,
                    )
            ax.axhline(1.0, color="k", ls="--")
            ax.axhline(0.5, color="0.5", ls=":")
            ax.set_title(f"{det} detector, {contact} thresholds (red: detected)")
            ax.set_ylabel("peak hand force / f_adm")
    for ax in axes[-1]:
        ax.set_xlabel("contact fraction x (0: exit point, 1: platform)")
    fig.tight_layout()
    fig.savefig(out / "detection_map.png", dpi=110)
    plt.close(fig)


def _order(detectors, contacts):
    return {
        (m, d, c, e): i
        for i, (m, d, c, e) in enumerate(
            (m, d, c, e)
            for m in MISMATCH_PRESETS
            for d in detectors
            for c in contacts
            for e in EXPERIMENTS
        )
    }


def main(argv: list[str] | None = None) -> int:
    """Run the campaign; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50, help="runs per experiment (50)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/control_experiments")
    parser.add_argument("--quick", action="store_true", help="3 runs each (a smoke test)")
    parser.add_argument(
        "--mismatch", choices=MISMATCH_PRESETS, default="none", help="plant mismatch preset"
    )
    parser.add_argument(
        "--detectors", default=",".join(DETECTORS), help="comma-separated (paper,fast)"
    )
    parser.add_argument(
        "--contacts", default=",".join(CONTACTS), help="comma-separated (reachable,mid)"
    )
    parser.add_argument(
        "--only",
        default=None,
        metavar="NAME",
        help="rerun one experiment and merge it into the --out folder's campaign.json",
    )
    parser.add_argument(
        "--table-from",
        default=None,
        nargs="+",
        metavar="JSON",
        help="only rewrite table.md (and the figures of the first) from campaign.json files",
    )
    args = parser.parse_args(argv)
    runs = 3 if args.quick else args.runs
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    detectors = tuple(d for d in args.detectors.split(",") if d)
    contacts = tuple(c for c in args.contacts.split(",") if c)
    if args.table_from is not None:
        done = [json.loads(Path(p).read_text()) for p in args.table_from]
        summaries = [s for d in done for s in d["summaries"]]
        command = "; ".join(d.get("command", "?") for d in done)
        table = markdown(summaries, command)
        (out / "table.md").write_text(table)
        _figures(out, done[0]["summaries"])
        print(table)
        return 0
    command = "python3 studies/control_experiments.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    robot = load_robot("craft")
    t0 = time.perf_counter()
    cal = calibrate_plant(robot)
    print(
        f"plant calibration (section 4.4): apparent ES fit {cal.es_fit:.0f} N, "
        f"5 % quantile {cal.es_q05:.0f} N, min {cal.es_min:.0f} N, median "
        f"{np.nanmedian(cal.es):.0f} N; largest cross-talk {np.nanmax(cal.cross_talk):.1f} N "
        f"(pushed cable: median rise {np.nanmedian(cal.delta_tau):.1f} N)",
        flush=True,
    )
    plant = replace(PlantConfig(), **mismatch_preset(args.mismatch))
    summaries = []
    names = EXPERIMENTS if args.only is None else (args.only,)
    if args.only is not None:
        previous = json.loads((out / "campaign.json").read_text())
        summaries = [s for s in previous["summaries"] if s["experiment"] != args.only]
    total = len(detectors) * len(contacts) * len(names) * runs
    done_runs = [0]
    t_start = time.time()

    def progress(_i: int) -> None:
        done_runs[0] += 1
        k = done_runs[0]
        eta = (time.time() - t_start) / k * (total - k)
        bar = "#" * (30 * k // total)
        print(f"\r[{bar:<30}] {k}/{total} runs, eta {eta:5.0f} s", end="", file=sys.stderr)

    try:
        for det in detectors:
            for contact in contacts:
                bench = Bench(
                    robot, BenchConfig(detector=det, detector_contact=contact, plant=plant)
                )
                for name in names:
                    outcomes = run_experiment(
                        bench, name, runs, args.seed, keep_first=True, progress=progress
                    )
                    s = summarise(bench, name, outcomes, args.seed)
                    s["mismatch"] = args.mismatch
                    summaries.append(s)
                    plot_run(bench, outcomes[0], out / f"{name}_{det}_{contact}.png")
                    print("\n" + _row(s), flush=True)
        order = _order(detectors, contacts)
        summaries.sort(
            key=lambda s: order.get(
                (s.get("mismatch", "none"), s["detector"], s["detector_contact"], s["experiment"]),
                len(order),
            )
        )
    except KeyboardInterrupt:
        print("interrupted: writing what was run", file=sys.stderr)
    result = {
        "title": "closed-loop experiment campaign",
        "command": command,
        "mismatch": args.mismatch,
        "runs_per_experiment": runs,
        "seed": args.seed,
        "wall_time": time.perf_counter() - t0,
        "calibration": cal.to_dict(),
        "summaries": summaries,
    }
    from cdpr_ws.cli.common import to_jsonable

    tmp = out / ".campaign.json.tmp"
    tmp.write_text(json.dumps(to_jsonable(result), indent=1, allow_nan=False) + "\n")
    tmp.replace(out / "campaign.json")
    table = markdown(summaries, command)
    (out / "table.md").write_text(table)
    if summaries:
        _figures(out, summaries)
    print(table)
    print(f"wrote {out}/campaign.json, table.md and figures in {result['wall_time']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
