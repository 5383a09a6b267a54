"""Helpers shared by the subcommands: robot option, JSON output, float parsing."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from ..errors import InputError


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    """``--robot NAME|PATH`` (default: the embedded ``craft``)."""
    parser.add_argument(
        "--robot",
        default="craft",
        metavar="NAME|PATH",
        help="embedded robot name or robot TOML file (default: craft)",
    )


def add_pose_argument(parser: argparse.ArgumentParser) -> None:
    """``--pose X Y Z ROLL PITCH YAW`` (required); parse it with :func:`parse_pose`."""
    parser.add_argument(
        "--pose",
        nargs="+",
        required=True,
        metavar="V",
        help="X Y Z ROLL PITCH YAW [m, m, m, rad, rad, rad]",
    )


def parse_pose(values: list[str]) -> list[float]:
    """The six numbers of ``--pose``, with an error naming the option and the bad value
    (also for roll or pitch beyond +-pi, yaw beyond +-2 pi: degrees typed for radians)."""
    from ..sets import check_angles

    pose = parse_floats(values, "--pose", 6)
    check_angles(pose[3:], "--pose")
    return pose


def add_json_argument(parser: argparse.ArgumentParser) -> None:
    """``--json``: print one JSON object instead of tables."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def parse_floats(values: list[str], name: str, count: int | None = None) -> list[float]:
    """Parse CLI numbers, with an error naming the option and the bad value."""
    if count is not None and len(values) != count:
        raise InputError(f"{name} takes {count} numbers, got {len(values)}: {' '.join(values)}")
    out = []
    for v in values:
        try:
            f = float(v)
        except ValueError as err:
            raise InputError(f"{name}: not a number: {v!r}") from err
        if not math.isfinite(f):
            raise InputError(f"{name}: not a finite number: {v!r}")
        out.append(f)
    return out


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (NaN and inf become null)."""
    from ..io import dumps_json

    sys.stdout.write(dumps_json(obj, indent=2))


def to_jsonable(obj: Any) -> Any:
    """The JSON-safe version of obj (see print_json): :func:`cdpr_ws.io.to_jsonable`."""
    from ..io import to_jsonable as sanitise

    return sanitise(obj)


def add_load_arguments(parser: argparse.ArgumentParser) -> None:
    """``--wrench`` (repeatable), ``--payload MIN MAX`` and ``--payload-point X Y Z``."""
    parser.add_argument(
        "--wrench",
        nargs=6,
        action="append",
        default=None,
        metavar=("FX", "FY", "FZ", "MX", "MY", "MZ"),
        help="an external wrench on the platform [N, N m] (force and moment at the "
        "platform origin, world frame), on top of gravity; repeat it for a load set "
        "(the convex hull of the wrenches; replaces the robot file's [loads] wrenches)",
    )
    parser.add_argument(
        "--payload",
        nargs=2,
        default=None,
        metavar=("MIN", "MAX"),
        help="payload mass range [kg] (replaces the robot file's [loads] payload)",
    )
    parser.add_argument(
        "--payload-point",
        nargs=3,
        default=None,
        metavar=("X", "Y", "Z"),
        help="where the payload acts, platform frame [m] (default: the robot file's, "
        "else the platform origin)",
    )


def loads_from_args(args: argparse.Namespace, robot: Any) -> Any:
    """The load set of ``--wrench``/``--payload``/``--payload-point`` over the robot
    file's ``[loads]`` (each option replaces its part of it); None for gravity alone."""
    from ..sets import LoadSet

    base = robot.loads
    if args.wrench is None and args.payload is None and args.payload_point is None:
        return base
    wrenches = base.wrenches if base is not None else []
    if args.wrench is not None:
        wrenches = [parse_floats(w, "--wrench", 6) for w in args.wrench]
    payload = base.payload if base is not None else None
    if args.payload is not None:
        payload = parse_floats(args.payload, "--payload", 2)
        if not 0.0 <= payload[0] <= payload[1]:
            raise InputError(f"--payload: expected 0 <= MIN <= MAX [kg], got {payload}")
    point = base.payload_point if base is not None else [0.0, 0.0, 0.0]
    if args.payload_point is not None:
        if payload is None:
            raise InputError(
                "--payload-point without a payload: give --payload MIN MAX (or a [loads] "
                "payload in the robot file)"
            )
        point = parse_floats(args.payload_point, "--payload-point", 3)
    return LoadSet(wrenches=wrenches, payload=payload, payload_point=point)
