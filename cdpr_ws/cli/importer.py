"""``cdpr-ws import caspr BODIES.xml CABLES.xml [--cable-set ID] --out robot.toml``."""

from __future__ import annotations

import argparse

from .common import add_json_argument, print_json

NAME = "import"
HELP = "convert another tool's robot model to a robot file (CASPR's XML)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="format", metavar="FORMAT", parser_class=type(parser))
    caspr = sub.add_parser(
        "caspr",
        help="a CASPR spatial single-link model: bodies and cables XML",
        description="a CASPR spatial single-link model (bodies and cables XML) as a robot "
        "file (docs/robot-file.md#importing-caspr-models)",
    )
    caspr.add_argument("bodies", metavar="BODIES.xml", help="CASPR's *_bodies.xml")
    caspr.add_argument("cables", metavar="CABLES.xml", help="CASPR's *_cables.xml")
    caspr.add_argument(
        "--cable-set", default=None, metavar="ID", help="cable set id (default: the file's)"
    )
    caspr.add_argument("--out", required=True, metavar="robot.toml", help="robot file to write")
    add_json_argument(caspr)


def run(args: argparse.Namespace) -> int:
    from ..caspr import caspr_to_toml, robot_from_caspr
    from ..errors import InputError
    from ..io import atomic_open

    if getattr(args, "format", None) != "caspr":
        raise InputError("give the format: cdpr-ws import caspr BODIES.xml CABLES.xml --out FILE")
    robot, info = robot_from_caspr(args.bodies, args.cables, args.cable_set)
    try:
        with atomic_open(args.out, "w") as fh:
            fh.write(caspr_to_toml(robot, info))
    except OSError as err:
        raise InputError(f"--out {args.out}: cannot write: {err.strerror or err}") from err
    if args.json:
        print_json({**info, "out": str(args.out), "cables_count": robot.m, "mass": robot.mass})
    else:
        print(
            f"robot {robot.name}: {robot.m} cables, {robot.mass:g} kg, from {info['cables']} "
            f"(cable set {info['cable_set']!r}) and {info['bodies']} -> {args.out}"
        )
    return 0
