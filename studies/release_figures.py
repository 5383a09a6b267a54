"""Paper Fig. 23 and Fig. 24: releasing cable 1 of CRAFT at p = [2.5, 3, 0.5, 0, 0, 0].

Writes into ``--out`` (default ``out/release_figures/``):

* ``fig23_tensions.png``: the eight tensions during a trapezoidal release of cable 1
  (tension distribution of paper Eq. 19, bound t_max,1(t) = 80 - 80 s(t) N), with the
  instants t1, t2, t3 at which t_max,1 = 80, 9 and 3 N;
* ``fig24_polygons.png``: the feasibility polygons at those three bounds (Fig. 24 a, b,
  c), lines paired by colour (solid max, dotted min), the polygon in green, lambda* in
  blue;
* ``fig24_released.png``: the polygon with cable 1 fully released (a segment, paper end
  of section 6.3);
* ``release_polygon.gif``: the polygon during the rise (paper footnote 9's animation);
* ``release_figures.json``: every number the figures show (tensions at t1..t3,
  vertices, areas, lambda*, active constraints), the load transfer by frame corner
  (section 6.2), and a sweep of the continuity constant over RSFW poses.

Usage::

    python3 studies/release_figures.py [--out DIR] [--rise S] [--dt S] [--sweep N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cdpr_ws import io as cdpr_io
from cdpr_ws import load_robot
from cdpr_ws.plotting import (
    animate_release,
    plot_polygon,
    plot_polygons,
    plot_release_tensions,
    save_figure,
)
from cdpr_ws.release import release_trajectory, tension_lipschitz_bound, trapezoid

PAPER_POSE = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])
FIG24_BOUNDS = (80.0, 9.0, 3.0)  # t_max,1 of Fig. 24 a, b, c [N]


def corner_analysis(robot, tau_start: np.ndarray, tau_end: np.ndarray, cable: int) -> dict:
    """Group cables by frame corner (from the exit points) and report the load change."""
    xy = robot.a[:, :2]
    centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    quadrant = np.sign(xy - centre)
    q = quadrant[cable - 1]
    relation = []
    for i in range(robot.m):
        differ = int(np.sum(quadrant[i] != q))
        relation.append({0: "same corner", 1: "neighbouring corner", 2: "opposite corner"}[differ])
    opposite = int(np.argmin(np.linalg.norm(xy - (2 * centre - xy[cable - 1]), axis=1)))
    return {
        "frame_centre_xy": centre.tolist(),
        "opposite_cable": opposite + 1,
        "cables": [
            {
                "cable": i + 1,
                "corner": relation[i],
                "exit_point_xy": xy[i].tolist(),
                "tau_start": float(tau_start[i]),
                "tau_released": float(tau_end[i]),
                "change": float(tau_end[i] - tau_start[i]),
            }
            for i in range(robot.m)
        ],
    }


def continuity_sweep(robot, n: int, seed: int = 0) -> dict:
    """Realised max |d tau|_2 / |d t_max,k| against the derived bound, over poses inside
    RSFW_k (random poses, every cable)."""
    rng = np.random.default_rng(seed)
    lo = np.array([0.6, 0.6, 0.2])
    hi = np.array([3.1, 3.6, 1.6])
    profile = trapezoid(0.05, 0.01, 0.05)
    ratios, bounds = [], []
    poses = np.hstack([rng.uniform(lo, hi, (n, 3)), rng.uniform(-0.15, 0.15, (n, 3))])
    for pose in tqdm(poses, desc="continuity sweep", disable=not sys.stderr.isatty()):
        for k in range(1, robot.m + 1):
            tr = release_trajectory(robot, pose, k, profile, 0.0005)
            if not tr.inside_rsfw:
                continue
            db = np.abs(np.diff(tr.t_max_k))
            dt = np.linalg.norm(np.diff(tr.tau, axis=0), axis=1)
            ratios.append(float(np.max(dt[db > 0] / db[db > 0])))
            bounds.append(tension_lipschitz_bound(tr.N, k))
    r, b = np.array(ratios), np.array(bounds)
    pct = [50, 90, 99, 100]
    return {
        "poses": n,
        "releases_inside_rsfw": int(r.size),
        "realised_ratio_percentiles": dict(
            zip(map(str, pct), np.percentile(r, pct).tolist(), strict=True)
        ),
        "derived_bound_percentiles": dict(
            zip(map(str, pct), np.percentile(b, pct).tolist(), strict=True)
        ),
        "max_realised_over_bound": float(np.max(r / b)),
        "realised_over_bound_percentiles": dict(
            zip(map(str, pct), np.percentile(r / b, pct).tolist(), strict=True)
        ),
    }


def sweep_table(sweep: dict) -> str:
    """The docs/release-evidence.md table of a continuity sweep (printed; pasted, never
    edited)."""
    rows = [
        ("realised max_i \\|Δτ\\|₂ / \\|Δt_max,k\\|", sweep["realised_ratio_percentiles"]),
        ("derived bound C(x)", sweep["derived_bound_percentiles"]),
        ("realised / C(x)", sweep["realised_over_bound_percentiles"]),
    ]
    lines = [
        f"{sweep['releases_inside_rsfw']} releases inside RSFW_k at {sweep['poses']} random "
        "poses (CRAFT, every cable):",
        "",
        "| | p50 | p90 | p99 | max |",
        "|---|---|---|---|---|",
    ]
    for name, pct in rows:
        vals = " | ".join(f"{pct[q]:.3g}" for q in ("50", "90", "99", "100"))
        lines.append(f"| {name} | {vals} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/release_figures", help="output folder")
    parser.add_argument("--rise", type=float, default=0.2, help="rise time [s]")
    parser.add_argument("--hold", type=float, default=0.1, help="hold time [s]")
    parser.add_argument("--fall", type=float, default=0.2, help="fall time [s]")
    parser.add_argument("--dt", type=float, default=0.0005, help="time step [s]")
    parser.add_argument("--frames", type=int, default=50, help="GIF frames")
    parser.add_argument("--sweep", type=int, default=60, help="poses of the continuity sweep")
    parser.add_argument(
        "--sweep-only", action="store_true", help="only the continuity sweep and its table"
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    robot = load_robot("craft")
    if args.sweep_only:
        sweep = continuity_sweep(robot, args.sweep)
        cdpr_io.write_json(out / "continuity_sweep.json", sweep)
        print(sweep_table(sweep))
        return sweep
    profile = trapezoid(args.rise, args.hold, args.fall)
    traj = release_trajectory(robot, PAPER_POSE, 1, profile, args.dt)
    t_max1 = robot.t_max[0]
    span = t_max1 - robot.t_min[0]
    instants = [profile.time_at((t_max1 - b) / span) for b in FIG24_BOUNDS]
    labels = ["t1", "t2", "t3"]

    ax = plot_release_tensions(traj, instants=instants, labels=labels)
    save_figure(ax.figure, out / "fig23_tensions.png")

    polys = [traj.polygon_at_bound(b) for b in FIG24_BOUNDS]
    titles = [f"({c}) $t_{{max,1}}$ = {b:g} N" for c, b in zip("abc", FIG24_BOUNDS, strict=True)]
    save_figure(plot_polygons(polys, titles, released=1), out / "fig24_polygons.png")
    released = traj.polygon_at_bound(robot.t_min[0])
    ax = plot_polygon(released, released=1, title="cable 1 released: $t_{max,1}$ = 0 N")
    save_figure(ax.figure, out / "fig24_released.png")
    animate_release(traj, out / "release_polygon.gif", frames=args.frames)

    held = np.nonzero(traj.s == 1.0)[0][0]
    data = {
        "robot": robot.name,
        "pose": PAPER_POSE.tolist(),
        "cable": 1,
        "profile": profile.to_dict(),
        "dt": args.dt,
        "summary": traj.summary(),
        "tau_lambda0": traj.tau_p.tolist(),
        "fig24": [
            {
                "panel": c,
                "t_max_1": b,
                "t": t,
                "sample_t": float(traj.t[traj.sample_at(t)]),
                "tensions_at_sample": traj.tau[traj.sample_at(t)].tolist(),
                **p.summary(),
            }
            for c, b, t, p in zip("abc", FIG24_BOUNDS, instants, polys, strict=True)
        ],
        "released": released.summary(),
        "corners": corner_analysis(robot, traj.tau[0], traj.tau[held], 1),
        "lipschitz_bound_paper_pose": tension_lipschitz_bound(traj.N, 1),
        "realised_ratio_paper_pose": float(
            np.max(
                np.linalg.norm(np.diff(traj.tau, axis=0), axis=1)[np.diff(traj.t_max_k) != 0]
                / np.abs(np.diff(traj.t_max_k)[np.diff(traj.t_max_k) != 0])
            )
        ),
    }
    if args.sweep > 0:
        data["continuity_sweep"] = continuity_sweep(robot, args.sweep)
        print(sweep_table(data["continuity_sweep"]))
    cdpr_io.write_json(out / "release_figures.json", data)
    for c, b, p in zip("abc", FIG24_BOUNDS, polys, strict=True):
        print(
            f"Fig. 24{c}: t_max,1 = {b:4.1f} N  area {p.area:8.2f} N^2  lambda* = "
            f"[{p.lam[0]:.3f}, {p.lam[1]:.3f}] N  active {p.active_constraints()}"
        )
    print(f"released: dimension {released.dimension}, vertices {released.vertices.tolist()}")
    print(
        f"wrote {out}/fig23_tensions.png, fig24_polygons.png, fig24_released.png, "
        "release_polygon.gif, release_figures.json"
    )
    return data


if __name__ == "__main__":
    main()
