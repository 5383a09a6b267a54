"""``cdpr-ws workspace``: SFW, pinv, RSFW_k and release-safe volumes on a grid."""

from __future__ import annotations

import argparse
import sys

from .common import add_json_argument, add_robot_argument, parse_floats, print_json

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
        default=["0", "0", "0"],
        metavar=("ROLL", "PITCH", "YAW"),
        help="platform orientation at every point [rad] (default: 0 0 0)",
    )
    parser.add_argument(
        "--box",
        nargs=6,
        default=None,
        metavar=("X0", "X1", "Y0", "Y1", "Z0", "Z1"),
        help="grid box [m] (default: the exit-point footprint, from z = 0 up to the "
        "lowest exit point)",
    )
    parser.add_argument(
        "--kinds",
        nargs="+",
        default=["all"],
        metavar="KIND",
        help="sets to compute: all (default), sfw, pinv, rsfw (every cable), rsfw_K "
        "(cable K = 1..m), release_safe",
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
    add_json_argument(parser)


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None or value != value else format(value, spec)


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..robot import load_robot
    from ..workspace import Grid

    (step,) = parse_floats([args.step], "--step", 1)
    rpy = parse_floats(args.orientation, "--orientation", 3)
    robot = load_robot(args.robot)
    if args.box is None:
        grid = Grid.default(robot, step, rpy)
    else:
        grid = Grid.from_box(parse_floats(args.box, "--box", 6), step, rpy)
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    show_bar = not args.json and sys.stderr.isatty()
    refined = None
    if args.adaptive is not None:
        from ..refine import refine_workspace

        refined = refine_workspace(
            robot,
            grid,
            args.kinds,
            levels=args.adaptive,
            finest=args.adaptive_finest,
            method=args.method,
            workers=args.workers,
        )
        res = refined.result
    else:
        res = _compute(robot, grid, args, show_bar)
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
            f"adaptive: levels {refined.levels}, finest {args.adaptive_finest}: {n} of "
            f"{grid.n_points} points classified ({100 * n / grid.n_points:.1f} %), the "
            "others inferred"
        )
    if files is not None:
        print(f"saved {len(files)} files to {args.out}")
    return 0


def _warn_if_empty(res, robot, grid, args) -> None:
    """A default box that holds no feasible pose: say what to try (stderr, exit code 0)."""
    if "sfw" not in res.kinds or res.count("sfw") > 0:
        return
    box = " ".join(f"{v:g}" for pair in zip(grid.box_min, grid.box_max, strict=True) for v in pair)
    where = "the default box" if args.box is None else "the box"
    print(
        f"cdpr-ws workspace: warning: no pose of {where} [{box}] m is statically feasible "
        f"for robot {robot.name} at orientation {grid.orientation.tolist()} rad; try "
        "--box X0 X1 Y0 Y1 Z0 Z1 (or [workspace] box in the robot file), a smaller --step, "
        "another --orientation, or check the mass and the tension bounds (cdpr-ws info)",
        file=sys.stderr,
    )


def _compute(robot, grid, args, show_bar):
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
            margins=bool(args.out),
            method=args.method,
            progress=callback,
            workers=args.workers,
        )
    finally:  # also on Ctrl-C: leave the terminal clean
        if bar is not None:
            bar.close()


def _print_table(res, robot_name: str) -> None:
    g = res.grid
    nx, ny, nz = g.shape
    box = " ".join(f"{v:g}" for pair in zip(g.box_min, g.box_max, strict=True) for v in pair)
    rpy = " ".join(f"{v:g}" for v in g.orientation)
    print(
        f"robot {robot_name}: {g.n_points} points ({nx} x {ny} x {nz}), step {g.step:g} m, "
        f"box [{box}] m, orientation [{rpy}] rad, {res.compute_time:.2f} s ({res.method})"
    )
    print(f"{'kind':<14} {'points':>10} {'volume [m³]':>12} {'fraction of SFW':>16}")
    has_sfw = "sfw" in res.masks
    for kind in res.kinds:
        frac = res.fraction(kind) if has_sfw else None
        print(
            f"{kind:<14} {res.count(kind):>10d} {res.volume(kind):>12.4f} {_fmt(frac, '16.4f'):>16}"
        )
    if res.releasable is not None:
        hist = res.releasable_histogram()
        print(
            "points by number of releasable cables: "
            + ", ".join(f"{k}: {int(v)}" for k, v in enumerate(hist))
        )
