"""``cdpr-ws view``: the 3-D browser viewer (viser), served until Ctrl-C."""

from __future__ import annotations

import argparse
import signal
import sys

from .common import add_robot_argument, parse_floats

NAME = "view"
HELP = "3-D browser viewer: robot, cable tensions, workspaces, cable release"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_robot_argument(parser)
    parser.add_argument(
        "--workspace",
        metavar="DIR",
        default=None,
        help="load a workspace saved by 'cdpr-ws workspace --out DIR' "
        "(default: compute one from the Workspace tab)",
    )
    parser.add_argument(
        "--design",
        nargs=2,
        metavar=("DIR", "ID"),
        default=None,
        help="open design ID (an id of DIR's results.csv or history.csv, or an index / trial "
        "number) of the sweep or optimisation in DIR: its robot and workspace, compared "
        "with the base robot's (computed once, kept in DIR/view/)",
    )
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to listen on (default: 127.0.0.1, this machine only; "
        "see docs/viewer.md for SSH tunnels)",
    )
    parser.add_argument(
        "--port", type=int, default=8080, help="TCP port (default: 8080; 0 picks a free one)"
    )
    parser.add_argument(
        "--pose",
        nargs=6,
        metavar="V",
        default=None,
        help="initial pose X Y Z ROLL PITCH YAW [m, m, m, rad, rad, rad]",
    )


def _raise_interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..extras import require

    for module in ("viser", "plotly", "matplotlib"):  # matplotlib: the viridis colour map
        require(module, "the viewer", extra="viewer")  # MissingExtraError, one line
    from cdpr_ws_viz.app import ViewerApp
    from cdpr_ws_viz.panels.pose import check_pose

    from ..errors import InputError
    from ..robot import load_robot

    if not 0 <= args.port <= 65535:
        raise InputError(f"--port must be in 0..65535, got {args.port}")
    workspace, compare = args.workspace, None
    if args.design is not None:
        from ..design import design_workspaces

        if args.workspace is not None or args.robot != "craft":
            raise InputError(
                "--design brings its own robot and workspace: drop --robot/--workspace"
            )
        view = design_workspaces(*args.design)
        robot, workspace, compare = view.robot, view.design_dir, view.base_dir
        print(
            f"cdpr-ws view: design {view.row['id']} (SFW {view.row['sfw']:.4g} m³) against "
            f"the base robot {view.base.name!r}: Workspace tab, Files and designs",
            flush=True,
        )
    else:
        robot = load_robot(args.robot)
    pose = None
    if args.pose is not None:
        pose = np.array(parse_floats(args.pose, "--pose", 6))
        why = check_pose(robot, pose)
        if why is not None:
            raise InputError(f"--pose: {why}")
    app = ViewerApp(
        robot,
        workspace_dir=workspace,
        host=args.host,
        port=args.port,
        initial_pose=pose,
        compare_dir=compare,
    )
    # Ctrl-C (even when started with SIGINT ignored, as a shell does for background
    # jobs) and SIGTERM both stop the viewer cleanly.
    prev_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    prev_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        try:
            print(f"cdpr-ws view: robot {robot.name} at {app.url} (Ctrl-C to stop)", flush=True)
            app.serve_forever()
        except KeyboardInterrupt:
            # Ctrl-C as soon as the line above is out, before serve_forever's own loop
            # began (it then never stopped the server), or while it was stopping: a
            # clean stop all the same
            app.stop()
    finally:
        signal.signal(signal.SIGTERM, prev_term)
        signal.signal(signal.SIGINT, prev_int)
    print("cdpr-ws view: stopped", file=sys.stderr, flush=True)
    return 0
