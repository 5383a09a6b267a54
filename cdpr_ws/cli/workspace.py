"""``cdpr-ws workspace``: SFW, pinv, RSFW_k and release-safe volumes on a grid."""

from __future__ import annotations

import argparse
import sys

from .common import (
    add_json_argument,
    add_load_arguments,
    add_robot_argument,
    loads_from_args,
    parse_floats,
    print_json,
)

NAME = "workspace"
HELP = "static feasible workspaces (SFW, pinv, RSFW_k, release-safe) on a grid"

BAR_DELAY = 1.0
"""The progress bar appears only on runs longer than this [s] (and only on a terminal)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_robot_argument(parser)
    parser.add_argument("--step", default="0.05", metavar="M", help="grid step [m] (default: 0.05)")
    parser.add_argument(
        "--orientation",
        nargs=3,
        default=None,
        metavar=("ROLL", "PITCH", "YAW"),
        help="platform orientation at every point [rad] (default: 0 0 0)",
    )
    parser.add_argument(
        "--orientation-box",
        nargs=6,
        default=None,
        metavar=("R0", "R1", "P0", "P1", "Y0", "Y1"),
        help="an orientation set [rad]: keep a point when it is feasible at every sampled "
        "orientation of this roll, pitch, yaw box (instead of --orientation)",
    )
    parser.add_argument(
        "--orientation-samples",
        type=int,
        default=None,
        metavar="N",
        help="with --orientation-box: samples per axis, corners included (default: 3)",
    )
    add_load_arguments(parser)
    parser.add_argument(
        "--box",
        nargs=6,
        default=None,
        metavar=("X0", "X1", "Y0", "Y1", "Z0", "Z1"),
        help="grid box [m] (default: the robot file's [workspace] box, else the platform "
        "origins from which the anchors reach the exit points' box, down to the ground)",
    )
    parser.add_argument(
        "--kinds",
        nargs="+",
        default=["all"],
        metavar="KIND",
        help="sets to compute: all (default: sfw, pinv, every rsfw_K, release_safe), sfw, "
        "pinv, rsfw (every cable), rsfw_K (cable K = 1..m), release_safe, "
        "interference_free, sfw_interference_free, capacity (the SFW with its capacity "
        "margin [N]), rescue_time (per pose and cable the time to free a caught hand [s]: "
        "slow, it plans retreats; docs/workspace.md); e.g. --kinds all capacity "
        "interference_free",
    )
    parser.add_argument(
        "--rescue-criterion",
        default="half_f_adm",
        choices=["half_f_adm", "release"],
        help="with rescue_time: when a hand is freed: half_f_adm (default: hand force under "
        "f_adm/2) or release (the cable slack)",
    )
    parser.add_argument(
        "--rescue-retreat",
        default="fastest",
        choices=["fastest", "needed", "none"],
        help="with rescue_time: where the retreat planner runs: fastest (default: wherever "
        "it could beat the in-place release), needed (only where the in-place release does "
        "not free the hand: faster), none (in place only)",
    )
    parser.add_argument(
        "--method",
        default="auto",
        choices=["auto", "polygon", "lp"],
        help="auto (default): exact polygon closed forms for 8 cables, else LP",
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="save workspace.npz, summary.json and STL meshes into DIR",
    )
    parser.add_argument(
        "--no-meshes", action="store_true", help="with --out: do not write the STL meshes"
    )
    parser.add_argument(
        "--workers", type=int, default=None, metavar="N", help="threads (default: up to 2)"
    )
    parser.add_argument(
        "--tol",
        default=None,
        metavar="N",
        help="feasibility tolerance [N]: a set holds a point when its margin is >= -tol "
        "(default: 1e-9)",
    )
    parser.add_argument(
        "--adaptive",
        type=int,
        default=None,
        metavar="LEVELS",
        help="adaptive refinement: classify a lattice of 2^LEVELS steps, then subdivide "
        "only the cells whose corners disagree (docs/workspace.md); no margins, no "
        "release map",
    )
    parser.add_argument(
        "--adaptive-finest",
        type=int,
        default=0,
        metavar="F",
        help="with --adaptive: stop at cells of 2^F steps and classify their other "
        "points by interpolated margins (default 0: exact at every classified point)",
    )
    parser.add_argument(
        "--adaptive-band",
        default=None,
        metavar="C",
        help="with --adaptive-finest F > 0: classify the points whose interpolated "
        "margin lies within C times the spread of their cell's corner margins of the "
        "boundary (default 0.1; 0: the interpolation alone)",
    )
    add_json_argument(parser)


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None or value != value else format(value, spec)


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..lambda_space import FEAS_TOL
    from ..robot import load_robot
    from ..sets import check_angles
    from ..workspace import ADAPTIVE_MAX_POINTS, MAX_POINTS, Grid

    (step,) = parse_floats([args.step], "--step", 1)
    if args.no_meshes and not args.out:
        raise InputError("--no-meshes only applies with --out DIR (nothing is saved without it)")
    rpy = [0.0, 0.0, 0.0] if args.orientation is None else args.orientation
    rpy = parse_floats(rpy, "--orientation", 3)
    check_angles(rpy, "--orientation")
    orientations = _orientation_set(args)
    tol = FEAS_TOL
    if args.tol is not None:
        (tol,) = parse_floats([args.tol], "--tol", 1)
        if tol < 0:
            raise InputError(f"--tol must be >= 0 [N], got {args.tol}")
    robot = load_robot(args.robot)
    loads = loads_from_args(args, robot)
    # an adaptive refinement classifies a fraction of the grid and keeps packed codes:
    # its fine grid may be larger than a uniform one (docs/workspace.md)
    limit = MAX_POINTS if args.adaptive is None else ADAPTIVE_MAX_POINTS
    if args.box is None:
        grid = Grid.default(robot, step, rpy, limit)
    else:
        grid = Grid.from_box(parse_floats(args.box, "--box", 6), step, rpy, limit)
    if args.out and grid.n_points > MAX_POINTS:
        raise InputError(
            f"--out saves one mask per kind and point: at most {MAX_POINTS:.3g} points, "
            f"this grid has {grid.n_points:.3g}; use a larger --step, or print the "
            "volumes without --out"
        )
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    sets = {"loads": loads, "orientations": orientations, "tol": tol}
    if args.method == "lp" or robot.m not in (6, 8):
        _print_lp_estimate(robot, grid, args, sets)
    show_bar = not args.json and sys.stderr.isatty()
    refined = None
    if args.adaptive is None and args.adaptive_band is not None:
        raise InputError("--adaptive-band needs --adaptive LEVELS --adaptive-finest F")
    if args.adaptive is not None:
        from ..refine import DEFAULT_BAND, refine_workspace

        if "rescue_time" in [str(k).strip().lower() for k in args.kinds]:
            raise InputError("--kinds rescue_time needs a uniform grid: drop --adaptive")

        band = DEFAULT_BAND
        if args.adaptive_band is not None:
            (band,) = parse_floats([args.adaptive_band], "--adaptive-band", 1)
            if band < 0:
                raise InputError(f"--adaptive-band must be >= 0, got {args.adaptive_band}")
            if args.adaptive_finest == 0:
                raise InputError(
                    "--adaptive-band needs --adaptive-finest F > 0 (F = 0 has no band)"
                )

        refined = refine_workspace(
            robot,
            grid,
            args.kinds,
            levels=args.adaptive,
            finest=args.adaptive_finest,
            band=band,
            method=args.method,
            tol=tol,
            workers=args.workers,
            loads=loads,
            orientations=orientations,
        )
        res = refined.result
    elif "rescue_time" in [str(k).strip().lower() for k in args.kinds]:
        res = _compute_rescue(robot, grid, args, show_bar, sets)
    else:
        res = _compute(robot, grid, args, show_bar, sets)
    _warn_if_empty(res, robot, grid, args)
    files = None
    if args.out:
        files = res.save(args.out, meshes=not args.no_meshes)
    if args.json:
        out = res.summary() if refined is None else refined.summary()
        if files is not None:
            out["out"] = {k: str(v) for k, v in files.items()}
        print_json(out)
        return 0
    _print_table(res, robot.name)
    if refined is not None:
        n = refined.evaluated_points
        print(
            f"adaptive: levels {refined.levels}, finest {refined.finest}"
            + (f", band {refined.band:g}" if refined.finest else "")
            + f": {n} of "
            f"{grid.n_points} points classified ({100 * n / grid.n_points:.1f} %), the "
            "others inferred"
        )
    if files is not None:
        print(f"saved {len(files)} files to {args.out}")
    return 0


def _orientation_set(args: argparse.Namespace):
    """The OrientationSet of ``--orientation-box``/``--orientation-samples``, or None."""
    from ..errors import InputError
    from ..sets import OrientationSet

    if args.orientation_box is None:
        if args.orientation_samples is not None:
            raise InputError("--orientation-samples needs --orientation-box")
        return None
    if args.orientation is not None:
        raise InputError("give --orientation or --orientation-box, not both")
    box = parse_floats(args.orientation_box, "--orientation-box", 6)
    samples = 3 if args.orientation_samples is None else args.orientation_samples
    return OrientationSet(box, samples)


LP_SAMPLE = 6
"""Grid points timed before an LP-path run to estimate its duration."""


def _print_lp_estimate(robot, grid, args, sets) -> None:
    """On the LP path, time a few points first and say how long the run will take
    (stderr; the estimate assumes the run's worker count and no other load)."""
    import time

    import numpy as np

    from ..feasibility import classify_set
    from ..workspace import _default_workers, expand_kinds

    n = grid.n_points
    idx = np.unique(np.linspace(0, n - 1, min(LP_SAMPLE, n)).astype(int))
    positions = np.concatenate([grid.positions(int(i), int(i) + 1) for i in idx])
    rpys = (
        grid.orientation[None]
        if sets["orientations"] is None
        else sets["orientations"].orientations()
    )
    # the LPs the run will solve (as compute_workspace chooses them)
    names = expand_kinds(args.kinds, robot.m)
    cols = [k for k in range(robot.m) if f"rsfw_{k + 1}" in names]
    release = len(cols) == robot.m
    if "release_safe" in names:
        cols = list(range(robot.m))
    t0 = time.perf_counter()
    classify_set(
        robot,
        positions,
        orientations=rpys,
        loads=sets["loads"],
        method="lp",
        tol=sets["tol"],
        release_map=release,
        sfw="sfw" in names,
        rsfw=cols,
    )
    per_point = (time.perf_counter() - t0) / len(idx)
    workers = args.workers or _default_workers()
    total = per_point * n / workers
    why = "--method lp" if args.method == "lp" else f"{robot.m} cables (closed forms: 6 or 8)"
    print(
        f"cdpr-ws workspace: LP path ({why}): about {_duration(total)} for {n} points "
        f"({per_point * 1e3:.0f} ms per point with the LPs of --kinds, timed on "
        f"{len(idx)} points, {workers} worker(s)); use a larger --step or fewer --kinds "
        "to shorten it",
        file=sys.stderr,
    )


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _warn_if_empty(res, robot, grid, args) -> None:
    """A default box that holds no feasible pose: say what to try (stderr, exit code 0)."""
    if "sfw" not in res.kinds or res.count("sfw") > 0:
        return
    box = " ".join(f"{v:g}" for pair in zip(grid.box_min, grid.box_max, strict=True) for v in pair)
    where = "the default box" if args.box is None else "the box"
    if res.orientation_set is None:
        at = f"at orientation {grid.orientation.tolist()} rad"
    else:
        at = f"at every one of {res.orientation_set['count']} orientations of the set"
    if res.loads is not None:
        at += f" under the {res.loads['vertices']}-vertex load set"
    print(
        f"cdpr-ws workspace: warning: no pose of {where} [{box}] m is statically feasible "
        f"for robot {robot.name} {at}; try "
        "--box X0 X1 Y0 Y1 Z0 Z1 (or [workspace] box in the robot file), a smaller --step, "
        "another --orientation, or check the mass and the tension bounds (cdpr-ws info)",
        file=sys.stderr,
    )


def _compute_rescue(robot, grid, args, show_bar, sets):
    """The workspace with the rescue-time map (cdpr_ws.rescue): refused with an
    orientation set, a load set or a robot that is not 8-cable (one line, exit 2)."""
    from ..errors import InputError
    from ..rescue import RescueSettings, compute_rescue_workspace

    if robot.m != 8:
        raise InputError(
            f"--kinds rescue_time needs the release and retreat planners, which need 8 "
            f"cables; robot {robot.name} has {robot.m}"
        )
    if sets["orientations"] is not None:
        raise InputError("--kinds rescue_time works at one --orientation, not --orientation-box")
    if sets["loads"] is not None and not sets["loads"].empty:
        if args.wrench or args.payload is not None:
            raise InputError(
                "--kinds rescue_time works under gravity alone: drop --wrench and --payload"
            )
        print(
            f"cdpr-ws workspace: note: rescue_time uses gravity alone, not the [loads] of "
            f"robot {robot.name}",
            file=sys.stderr,
        )
    settings = RescueSettings(criterion=args.rescue_criterion, retreat=args.rescue_retreat)
    return compute_rescue_workspace(
        robot,
        grid,
        args.kinds,
        settings=settings,
        method=args.method,
        tol=sets["tol"],
        workers=args.workers,
        progress_bar=show_bar,
    )


def _compute(robot, grid, args, show_bar, sets):
    from ..workspace import compute_workspace

    bar = None
    callback = None
    if show_bar:
        from tqdm import tqdm

        bar = tqdm(
            total=grid.n_points,
            unit="pose",
            unit_scale=True,
            desc="workspace",
            delay=BAR_DELAY,
            leave=False,
            file=sys.stderr,
        )

        def callback(fraction: float) -> None:
            bar.update(round(fraction * grid.n_points) - bar.n)

    try:
        return compute_workspace(
            robot,
            grid,
            args.kinds,
            method=args.method,
            progress=callback,
            workers=args.workers,
            loads=sets["loads"],
            orientations=sets["orientations"],
            tol=sets["tol"],
        )
    finally:  # also on Ctrl-C: leave the terminal clean
        if bar is not None:
            bar.close()


def _print_table(res, robot_name: str) -> None:
    from ..workspace import GRID_FRACTION_KINDS

    g = res.grid
    nx, ny, nz = g.shape
    box = " ".join(f"{v:g}" for pair in zip(g.box_min, g.box_max, strict=True) for v in pair)
    if res.orientation_set is None:
        rpy = "orientation [" + " ".join(f"{v:g}" for v in g.orientation) + "] rad"
    else:
        o = res.orientation_set
        rpy = (
            f"{o['count']} orientations ({o['samples']} per axis) of the box ["
            + " ".join(f"{v:g}" for v in o["box"])
            + "] rad"
        )
    print(
        f"robot {robot_name}: {g.n_points} points ({nx} x {ny} x {nz}), step {g.step:g} m, "
        f"box [{box}] m, {rpy}, {res.compute_time:.2f} s ({res.method})"
    )
    if res.loads is not None:
        ld = res.loads
        print(
            f"load set: {len(ld['wrenches'])} wrench(es), payload "
            f"{_payload_text(ld.get('payload'))}: "
            f"{ld['vertices']} vertices, every one held at every point kept"
        )
    print(f"{'kind':<14} {'points':>10} {'volume [m³]':>12} {'fraction of SFW':>16}")
    has_sfw = "sfw" in res.masks
    for kind in res.kinds:
        of_grid = kind in GRID_FRACTION_KINDS  # not a subset of the SFW
        frac = res.fraction(kind) if has_sfw or of_grid else None
        shown = f"{frac:.4f} of grid" if of_grid else _fmt(frac, "16.4f")
        print(f"{kind:<14} {res.count(kind):>10d} {res.volume(kind):>12.4f} {shown:>16}")
    summary = res.margin_summary("sfw")
    if summary is not None and summary["n"]:
        print(
            "SFW margin [N]: min {min:.3g}, quartiles {q1:.3g} / {median:.3g} / {q3:.3g}, "
            "max {max:.3g} over {n} points".format(**summary)
        )
    cap = res.margin_summary("capacity")
    if cap is not None and cap["n"]:
        print(
            "capacity margin [N]: min {min:.3g}, quartiles {q1:.3g} / {median:.3g} / "
            "{q3:.3g}, max {max:.3g} over {n} SFW points".format(**cap)
        )
    if res.releasable is not None and has_sfw:
        hist = res.releasable_histogram()
        print(
            "SFW points by number of releasable cables: "
            + ", ".join(f"{k}: {int(v)}" for k, v in enumerate(hist))
        )
    rescue = res.rescue_summary()
    if rescue is not None:
        w = rescue["worst"]
        info = rescue["settings"] or {}
        print(
            f"rescue time [s] ({info.get('criterion')}, retreat {info.get('retreat')}): worst "
            f"cable p50 {_fmt(w['p50'], '.3g')}, p90 {_fmt(w['p90'], '.3g')}, max "
            f"{_fmt(w['max'], '.3g')}; every cable freed within 0.5 s at {w['within_0.5s']}, "
            f"within 1 s at {w['within_1s']}, some cable never at {w['never']} of "
            f"{rescue['n']} SFW points ({info.get('retreat_plans')} retreat plans, "
            f"{_fmt(info.get('retreat_time'), '.1f')} s)"
        )


def _payload_text(payload) -> str:
    """``none`` or ``MIN-MAX kg``."""
    if payload is None:
        return "none"
    lo, hi = payload
    return f"{lo:g} kg" if lo == hi else f"{lo:g}-{hi:g} kg"
