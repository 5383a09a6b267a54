"""Campaign of the closed-loop experiments (paper sections 4.2, 5 and 6.2; Table 2).

For each detector (the paper's 5th-order Butterworth at 10 Hz and our fast detector)
and each threshold contact model (the worst fraction over the human-reachable part of
the cable, and the paper's mid-point), run >= 50 seeded runs of every experiment:

* nominal: the circular translation without contact (false alarms in motion);
* impacts: a half-sine hand force, peaks alternately above and below f_adm, contact
  fraction uniform over the reachable part of a random cable;
* crushing: a slow force ramp to such a peak;
* release: a hand pressing cable 1 at p = [2.5, 3, 0.5, 0, 0, 0] until the release.

Also runs the section 4.4 calibration on the simulated plant (the apparent ES).
Writes ``campaign.json``, ``table.md`` and figures into --out (default
out/control_experiments/). Usage::

    python3 studies/control_experiments.py [--runs 50] [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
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

DETECTORS = ("paper", "fast")
CONTACTS = ("reachable", "mid")


def _ms(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{1000 * v:.0f}"


def _row(s: dict) -> str:
    cats = s["categories"]
    rt = s["reaction_times"]
    rtf = s["reaction_times_force"]
    rt_txt = (
        f"{_ms(s['reaction_time_mean'])} ± {_ms(s['reaction_time_std'])} "
        f"[{_ms(s['reaction_time_min'])}, {_ms(s['reaction_time_max'])}]"
        if rt
        else "-"
    )
    rtf_txt = f"{_ms(float(np.median(rtf)))}" if rtf else "-"
    rel = s.get("release_time_max")
    return (
        f"| {s['experiment']} | {s['detector']} | {s['detector_contact']} | {s['runs']} | "
        f"{cats['above']}/{cats['below']}/{cats['clear_below']} | {s['missed']} | "
        f"{s['false_alarms']} | {s['early_detections_below']} | {s['wrong_cable']} | "
        f"{s['releases']}/{s['wrong_release']} | "
        f"{rt_txt} | {rtf_txt} | {s['max_hand_force']:.1f} | "
        f"{'-' if rel is None else f'{1000 * rel:.0f}'} | {1000 * s['max_pose_error']:.1f} | "
        f"{s['real_time_factor']:.1f} |"
    )


HEADER = (
    "| experiment | detector | thresholds | runs | above/below/clearly below | missed "
    "| false alarms | early (below f_adm) | first flag on another cable "
    "| releases / of another cable | t_r [ms] mean ± std [min, max] "
    "| t_r from f_adm, median [ms] | max hand force [N] | release: time above f_adm max [ms] "
    "| max pose error [mm] | real-time factor |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def _figures(out: Path, summaries: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, contact in zip(axes, CONTACTS, strict=True):
        for det, color in zip(DETECTORS, ("tab:blue", "tab:orange"), strict=True):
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
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), sharex="col")
    for row, contact in enumerate(CONTACTS):
        for col, det in enumerate(DETECTORS):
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


def main(argv: list[str] | None = None) -> int:
    """Run the campaign; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50, help="runs per experiment (50)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/control_experiments")
    parser.add_argument("--quick", action="store_true", help="3 runs each (a smoke test)")
    parser.add_argument(
        "--only",
        default=None,
        metavar="NAME",
        help="rerun one experiment and merge it into the --out folder's campaign.json",
    )
    parser.add_argument(
        "--table-from",
        default=None,
        metavar="JSON",
        help="only rewrite table.md and the figures from a campaign.json",
    )
    args = parser.parse_args(argv)
    runs = 3 if args.quick else args.runs
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.table_from is not None:
        done = json.loads(Path(args.table_from).read_text())
        table = HEADER + "\n" + "\n".join(_row(s) for s in done["summaries"]) + "\n"
        (out / "table.md").write_text(table)
        _figures(out, done["summaries"])
        print(table)
        return 0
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
    summaries = []
    names = EXPERIMENTS if args.only is None else (args.only,)
    if args.only is not None:
        previous = json.loads((out / "campaign.json").read_text())
        summaries = [s for s in previous["summaries"] if s["experiment"] != args.only]
    try:
        from tqdm import tqdm

        total = len(DETECTORS) * len(CONTACTS) * len(names) * runs
        bar = tqdm(total=total, unit="run", disable=not sys.stderr.isatty())
        for det in DETECTORS:
            for contact in CONTACTS:
                bench = Bench(robot, BenchConfig(detector=det, detector_contact=contact))
                for name in names:
                    outcomes = run_experiment(
                        bench,
                        name,
                        runs,
                        args.seed,
                        keep_first=True,
                        progress=lambda i: bar.update(1),
                    )
                    s = summarise(bench, name, outcomes, args.seed)
                    summaries.append(s)
                    plot_run(bench, outcomes[0], out / f"{name}_{det}_{contact}.png")
                    print(_row(s), flush=True)
        bar.close()
        order = {
            (d, c, e): i
            for i, (d, c, e) in enumerate(
                (d, c, e) for d in DETECTORS for c in CONTACTS for e in EXPERIMENTS
            )
        }
        summaries.sort(key=lambda s: order[(s["detector"], s["detector_contact"], s["experiment"])])
    except KeyboardInterrupt:
        print("interrupted: writing what was run", file=sys.stderr)
    result = {
        "title": "closed-loop experiment campaign",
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
    table = HEADER + "\n" + "\n".join(_row(s) for s in summaries) + "\n"
    (out / "table.md").write_text(table)
    if summaries:
        _figures(out, summaries)
    print(table)
    print(f"wrote {out}/campaign.json, table.md and figures in {result['wall_time']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
