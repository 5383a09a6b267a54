"""``cdpr-ws info``: a robot summary."""

from __future__ import annotations

import argparse

from .common import add_json_argument, add_robot_argument, print_json

NAME = "info"
HELP = "summarise a robot: cables, exit and anchor points, mass, bounds"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_robot_argument(parser)
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    from ..robot import load_robot

    robot = load_robot(args.robot)
    if args.json:
        summary = robot.summary()
        summary["shared_exit_points"] = [[i + 1 for i in g] for g in robot.shared_exit_points()]
        summary["rank_deficiency"] = robot.rank_deficiency()
        print_json(summary)
        return 0
    print(f"robot      {robot.name}  ({robot.source})")
    print(f"cables     m = {robot.m}, dof n = {robot.n}, redundancy r = {robot.redundancy}")
    print(f"platform   mass {robot.mass:g} kg, com {robot.com.tolist()} m (platform frame)")
    print(f"gravity    {robot.gravity:g} m/s^2")
    print(
        f"cable      diameter {robot.cable.diameter * 1e3:g} mm, ES bench "
        f"{robot.cable.es_bench:g} N, ES calibrated {robot.cable.es_calibrated:g} N"
    )
    if robot.drive is not None:
        print(f"drive      drum radius {robot.drive.drum_radius.tolist()} m")
    if robot.pulleys is not None:
        pul = robot.pulleys
        with_pulley = ", ".join(str(i + 1) for i in range(robot.m) if pul.active[i])
        radii = ", ".join(f"{r * 1e3:g}" for r in sorted(set(pul.radius[pul.active].tolist())))
        print(
            f"pulleys    cables {with_pulley}: radius {radii} mm, swivelling "
            "(docs/workspace.md#pulleys)"
        )
    for group in robot.shared_exit_points():
        cables = ", ".join(str(i + 1) for i in group)
        print(f"note       cables {cables} leave from the same exit point")
    deficiency = robot.rank_deficiency()
    if deficiency is not None:
        print(f"warning    {deficiency}")
    print()
    print(
        f"{'cable':>5} {'A_x':>9} {'A_y':>9} {'A_z':>9} {'b_x':>9} {'b_y':>9} {'b_z':>9}"
        f" {'t_min':>7} {'t_max':>7}"
    )
    print(
        f"{'':>5} {'[m]':>9} {'[m]':>9} {'[m]':>9} {'[m]':>9} {'[m]':>9} {'[m]':>9}"
        f" {'[N]':>7} {'[N]':>7}"
    )
    for i in range(robot.m):
        a, b = robot.a[i], robot.b[i]
        print(
            f"{i + 1:>5} {a[0]:9.4f} {a[1]:9.4f} {a[2]:9.4f} {b[0]:9.4f} {b[1]:9.4f} "
            f"{b[2]:9.4f} {robot.t_min[i]:7.2f} {robot.t_max[i]:7.2f}"
        )
    return 0
