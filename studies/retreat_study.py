"""Release outside RSFW_k on CRAFT: how long the planned retreat takes (issue 14 §3).

Over CRAFT's SFW at 0.1 m (zero orientation), every (pose, cable k) pair with the pose
outside RSFW_k is a case for :func:`cdpr_ws.retreat.plan_retreat`. The study plans

* a random subsample of ``--sample`` pairs over every cable (seed ``--seed``; ``--all``
  plans every pair), for the statistics: ``time_to_release``, ``time_to_half_f_adm``,
  the share freed within 0.5 s (the ISO/TS 15066 transient) and 1 s, and the
  comparison with a partial release in place (the residual tension min tau_k at the
  pose, and the hand force it leaves);
* every pair of the ``--map-cables`` (default all) on the z-slices ``--map-z``, for the
  map ``retreat_time_map.png`` (time to release per pose and cable) and a second,
  complete (not subsampled) set of statistics over those slices.

Every statistic is given with its n; pairs that could not be planned are counted as
excluded, with the reason. Writes into ``--out`` (default ``out/retreat_study/``):
``retreat_study.json``, ``retreat_table.md`` (the table of docs/release-evidence.md, printed too)
and ``retreat_time_map.png`` (also copied to ``--img``, default docs/img/). Ctrl-C stops
cleanly: the pairs done so far are written, marked ``interrupted``.

Usage::

    python3 studies/retreat_study.py [--sample 2000] [--all] [--dt 0.01] [--seed 0]
        [--map-cables 1 .. 8] [--map-z 0.5 1.0 1.5] [--vmax V --amax A --jmax J]
        [--out DIR] [--img DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cdpr_ws import load_robot
from cdpr_ws.errors import CdprError
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.plotting import save_figure
from cdpr_ws.retreat import RetreatLimits, plan_retreat
from cdpr_ws.workspace import Grid

STEP = 0.1  # grid of start poses [m]


def plan_pairs(robot, poses, pairs, lim, desc) -> tuple[list[dict], bool]:
    """Plan every (pose index, cable index) pair; returns (records, interrupted)."""
    out: list[dict] = []
    try:
        for i, k in tqdm(pairs, desc=desc, disable=None):
            rec = {"pose": poses[i].tolist(), "cable": int(k) + 1}
            try:
                plan = plan_retreat(robot, poses[i], int(k) + 1, lim)
            except CdprError as err:
                rec.update(status="excluded", reason=str(err))
                out.append(rec)
                continue
            rec.update(
                status="found" if plan.found else "not found",
                reason=plan.reason,
                time_to_release=plan.time_to_release if plan.found else None,
                time_to_half_f_adm=plan.time_to_half_f_adm if plan.found else None,
                path_length=plan.path_length,
                motion_time=plan.motion_time,
                residual_in_place=plan.min_tau_k_start,
                tau_adm=plan.tau_adm,
                accel_scale=plan.accel_scale,
                plan_time=plan.plan_time,
            )
            out.append(rec)
    except KeyboardInterrupt:
        return out, True
    return out, False


def quantiles(values: list[float]) -> dict:
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"n": 0}
    q = np.quantile(v, [0.1, 0.5, 0.9])
    return {"n": int(v.size), "p10": q[0], "p50": q[1], "p90": q[2], "max": float(v.max())}


def statistics(records: list[dict]) -> dict:
    found = [r for r in records if r["status"] == "found"]
    not_found = [r for r in records if r["status"] == "not found"]
    excluded = [r for r in records if r["status"] == "excluded"]
    planned = found + not_found
    ttr = [r["time_to_release"] for r in found]
    tth = [r["time_to_half_f_adm"] for r in found]
    n = len(planned)

    def share(limit: float, key: str) -> dict:
        hits = sum(1 for r in found if r[key] <= limit + 1e-12)
        return {"n": n, "freed": hits, "share": hits / n if n else math.nan}

    resid = [r["residual_in_place"] for r in planned]
    ratio = [r["residual_in_place"] / r["tau_adm"] for r in planned if r["tau_adm"] > 0]
    below_half = sum(1 for x in ratio if x <= 0.5)
    reasons: dict[str, int] = {}
    for r in not_found + excluded:
        key = r["reason"].split(";")[0].split(" among")[0].split(" within")[0]
        key = key.split(" (margin")[0].split(" at orientation")[0]
        reasons[key] = reasons.get(key, 0) + 1
    return {
        "pairs": len(records),
        "planned": n,
        "found": len(found),
        "not_found": len(not_found),
        "excluded": len(excluded),
        "reasons": reasons,
        "time_to_release": quantiles(ttr),
        "time_to_half_f_adm": quantiles(tth),
        "released_within_0.5s": share(0.5, "time_to_release"),
        "released_within_1s": share(1.0, "time_to_release"),
        "half_f_adm_within_0.5s": share(0.5, "time_to_half_f_adm"),
        "half_f_adm_within_1s": share(1.0, "time_to_half_f_adm"),
        "path_length": quantiles([r["path_length"] for r in found]),
        "accel_scale_below_1": sum(1 for r in found if r["accel_scale"] < 1),
        "partial_in_place": {
            "residual_tension": quantiles(resid),
            "hand_force_fraction_of_f_adm": quantiles(ratio),
            "under_half_f_adm": {"n": len(ratio), "count": below_half},
        },
        "plan_time": quantiles([r["plan_time"] for r in planned]),
    }


def table(stats: dict, total_pairs: int, lim: RetreatLimits, sample_note: str) -> str:
    def q(d: dict, unit: str, fmt: str = ".2f") -> str:
        if d["n"] == 0:
            return "n = 0"
        return (
            f"{d['p10']:{fmt}} / {d['p50']:{fmt}} / {d['p90']:{fmt}} / {d['max']:{fmt}} {unit} "
            f"(n = {d['n']})"
        )

    def s(d: dict) -> str:
        return f"{100 * d['share']:.1f} % ({d['freed']} of {d['n']})"

    p = stats["partial_in_place"]
    lines = [
        f"CRAFT, SFW at {STEP} m, zero orientation: {total_pairs} (pose, cable) pairs "
        f"outside RSFW_k; {sample_note}. Limits v_max = {lim.v_max:g} m/s, a_max = "
        f"{lim.a_max:g} m/s², j_max = {lim.j_max:g} m/s³, dt = {lim.dt:g} s, trapezoid "
        "rise 0.2 s.",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| pairs planned | {stats['planned']} (found {stats['found']}, not found "
        f"{stats['not_found']}; excluded {stats['excluded']}) |",
        f"| time_to_release p10 / p50 / p90 / max | {q(stats['time_to_release'], 's')} |",
        f"| time_to_half_f_adm p10 / p50 / p90 / max | {q(stats['time_to_half_f_adm'], 's')} |",
        f"| released within 0.5 s | {s(stats['released_within_0.5s'])} |",
        f"| released within 1 s | {s(stats['released_within_1s'])} |",
        f"| hand force under f_adm/2 within 0.5 s | {s(stats['half_f_adm_within_0.5s'])} |",
        f"| hand force under f_adm/2 within 1 s | {s(stats['half_f_adm_within_1s'])} |",
        f"| path length p10 / p50 / p90 / max | {q(stats['path_length'], 'm')} |",
        f"| plans with reduced acceleration | {stats['accel_scale_below_1']} of {stats['found']} |",
        f"| partial release in place: residual tension p10 / p50 / p90 / max | "
        f"{q(p['residual_tension'], 'N', '.1f')} |",
        f"| partial release in place: hand force / f_adm | "
        f"{q(p['hand_force_fraction_of_f_adm'], '', '.2f')} |",
        f"| partial release in place under f_adm/2 | {p['under_half_f_adm']['count']} of "
        f"{p['under_half_f_adm']['n']} |",
        f"| planning time p50 / p90 | {stats['plan_time'].get('p50', math.nan) * 1e3:.1f} / "
        f"{stats['plan_time'].get('p90', math.nan) * 1e3:.1f} ms (n = "
        f"{stats['plan_time']['n']}) |",
    ]
    if stats["reasons"]:
        lines.append("")
        lines.append("Not found or excluded, by reason:")
        for reason, count in sorted(stats["reasons"].items(), key=lambda kv: -kv[1]):
            lines.append(f"- {count}: {reason}")
    return "\n".join(lines) + "\n"


def plot_map(records: list[dict], cables: list[int], zs: list[float], grid: Grid, path: Path):
    """Rows: z-slices; columns: cables. Colour: time to release [s]; x: no plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nr, nc = len(zs), len(cables)
    fig, axes = plt.subplots(
        nr, nc, figsize=(2.3 * nc + 1.2, 2.5 * nr + 0.6), squeeze=False, sharex=True, sharey=True
    )
    counts: dict = {}
    times = [r["time_to_release"] for r in records if r["status"] == "found"]
    vmax = max(times) if times else 1.0
    sc = None
    for row, z in enumerate(zs):
        for col, cable in enumerate(cables):
            ax = axes[row][col]
            rec = [r for r in records if abs(r["pose"][2] - z) < 1e-6 and r["cable"] == cable]
            ok = [r for r in rec if r["status"] == "found"]
            bad = [r for r in rec if r["status"] != "found"]
            counts[f"cable {cable}, z = {z:g}"] = {"found": len(ok), "no_plan": len(bad)}
            if ok:
                xy = np.array([r["pose"][:2] for r in ok])
                t = np.array([r["time_to_release"] for r in ok])
                sc = ax.scatter(xy[:, 0], xy[:, 1], c=t, s=5, marker="s", vmin=0, vmax=vmax)
            if bad:
                xy = np.array([r["pose"][:2] for r in bad])
                ax.scatter(xy[:, 0], xy[:, 1], c="r", s=12, marker="x")
            ax.set_title(
                f"cable {cable}, z = {z:g} m\nn = {len(rec)}, no plan {len(bad)}", fontsize=8
            )
            ax.set_xlim(grid.box_min[0] - 0.1, grid.box_max[0] + 0.1)
            ax.set_ylim(grid.box_min[1] - 0.1, grid.box_max[1] + 0.1)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            if row == nr - 1:
                ax.set_xlabel("x [m]", fontsize=8)
            if col == 0:
                ax.set_ylabel("y [m]", fontsize=8)
    if sc is not None:
        fig.colorbar(sc, ax=axes.ravel().tolist(), label="time to release [s]", shrink=0.8)
    fig.suptitle(
        "Retreat from poses outside RSFW_k: time until the caught cable is slack (red x: no plan)"
    )
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", type=int, default=2000, help="pairs for the statistics")
    parser.add_argument("--all", action="store_true", help="plan every pair")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dt", type=float, default=0.01, help="plan sample period [s]")
    parser.add_argument("--map-cables", type=int, nargs="+", default=list(range(1, 9)))
    parser.add_argument("--vmax", type=float, default=None, help="v_max [m/s]")
    parser.add_argument("--amax", type=float, default=None, help="a_max [m/s^2]")
    parser.add_argument("--jmax", type=float, default=None, help="j_max [m/s^3]")
    parser.add_argument("--map-z", type=float, nargs="*", default=[0.5, 1.0, 1.5])
    parser.add_argument("--out", default="out/retreat_study")
    parser.add_argument("--img", default="docs/img")
    args = parser.parse_args(argv)
    robot = load_robot("craft")
    given = {"v_max": args.vmax, "a_max": args.amax, "j_max": args.jmax}
    lim = RetreatLimits(dt=args.dt, **{k: v for k, v in given.items() if v is not None})
    grid = Grid.default(robot, STEP)
    poses = grid.poses()
    feas = classify_poses(robot, poses)
    sfw = feas.sfw
    outside = sfw[:, None] & (feas.min_tension > robot.t_min[None, :])
    pairs = np.argwhere(outside)  # (pose index, cable index)
    total = int(pairs.shape[0])
    rng = np.random.default_rng(args.seed)
    if args.all or args.sample >= total:
        chosen = pairs
        note = f"all {total} planned"
    else:
        chosen = pairs[np.sort(rng.choice(total, size=args.sample, replace=False))]
        note = f"a uniform random subsample of {args.sample} (seed {args.seed}) planned"
    t0 = time.perf_counter()
    records, stopped = plan_pairs(robot, poses, chosen, lim, "statistics")
    on_slice = np.isin(np.round(poses[pairs[:, 0], 2], 6), np.round(args.map_z, 6))
    map_pairs = pairs[on_slice & np.isin(pairs[:, 1], np.array(args.map_cables) - 1)]
    map_records: list[dict] = []
    if not stopped and args.map_z:
        map_records, stopped = plan_pairs(robot, poses, map_pairs, lim, "map")
    wall = time.perf_counter() - t0
    stats = statistics(records)
    text = table(stats, total, lim, note + (" (INTERRUPTED)" if stopped else ""))
    if map_records:
        zs = ", ".join(f"{z:g}" for z in args.map_z)
        cables = ", ".join(str(c) for c in args.map_cables)
        text += "\n" + table(
            statistics(map_records),
            int(map_pairs.shape[0]),
            lim,
            f"the map: every pair on the slices z = {zs} m for cables {cables}, "
            f"{len(map_records)} planned" + (" (INTERRUPTED)" if stopped else ""),
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    counts = {}
    if map_records:
        png = out / "retreat_time_map.png"
        counts = plot_map(map_records, args.map_cables, args.map_z, grid, png)
        if args.img:
            Path(args.img).mkdir(parents=True, exist_ok=True)
            shutil.copyfile(png, Path(args.img) / png.name)
    (out / "retreat_table.md").write_text(text)
    result = {
        "interrupted": stopped,
        "robot": robot.name,
        "grid": grid.to_dict(),
        "sfw_points": int(sfw.sum()),
        "pairs_outside_rsfw": total,
        "pairs_per_cable": np.bincount(pairs[:, 1], minlength=robot.m).tolist(),
        "sample": note,
        "limits": lim.to_dict(),
        "statistics": stats,
        "map": {
            "cables": args.map_cables,
            "z": args.map_z,
            "counts": counts,
            "statistics": statistics(map_records),
        },
        "wall_time": wall,
        "records": records,
        "map_records": map_records,
    }
    (out / "retreat_study.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    print(text)
    print(f"wrote {out / 'retreat_study.json'} ({wall:.0f} s)")
    return 130 if stopped else 0


if __name__ == "__main__":
    sys.exit(main())
