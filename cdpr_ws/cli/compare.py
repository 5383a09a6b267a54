"""``cdpr-ws compare DIR1 DIR2``: two saved workspaces' volumes side by side."""

from __future__ import annotations

import argparse

from .common import add_json_argument, print_json

NAME = "compare"
HELP = "two saved workspaces (cdpr-ws workspace --out DIR) side by side: volumes, differences"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir_a", metavar="DIR1", help="a folder written by cdpr-ws workspace --out")
    parser.add_argument("dir_b", metavar="DIR2", help="another one")
    parser.add_argument(
        "--kinds",
        nargs="+",
        default=None,
        metavar="KIND",
        help="the sets to compare (default: every set of either folder)",
    )
    add_json_argument(parser)


def _num(value: float | None, spec: str) -> str:
    return "-" if value is None or value != value else format(value, spec)


def _describe(name: str, res) -> str:
    g = res.grid
    box = " ".join(f"{v:g}" for pair in zip(g.box_min, g.box_max, strict=True) for v in pair)
    loads = "gravity alone"
    if res.loads is not None:
        loads = f"a load set of {res.loads['vertices']} vertices"
    return (
        f"{name}: robot {res.robot_name} ({res.robot_digest[:12]}), {g.n_points} points, "
        f"step {g.step:g} m, box [{box}] m, {loads}"
    )


def run(args: argparse.Namespace) -> int:
    from ..compare import compare_workspaces
    from ..workspace import load_workspace

    res_a, res_b = load_workspace(args.dir_a), load_workspace(args.dir_b)
    comp = compare_workspaces(res_a, res_b, args.kinds, name_a=args.dir_a, name_b=args.dir_b)
    if args.json:
        print_json(
            {
                "a": {"folder": args.dir_a, "robot": res_a.robot_name, "step": res_a.grid.step},
                "b": {"folder": args.dir_b, "robot": res_b.robot_name, "step": res_b.grid.step},
                "pointwise": comp.pointwise,
                "rows": [r.to_dict() for r in comp.rows],
            }
        )
        return 0
    print(_describe(f"A {args.dir_a}", res_a))
    print(_describe(f"B {args.dir_b}", res_b))
    print(
        f"{'kind':<14} {'A [m³]':>9} {'B [m³]':>9} {'B-A [m³]':>9} {'B/A':>7} "
        f"{'A/SFW':>7} {'B/SFW':>7} {'only A':>9} {'only B':>9} {'both':>9}"
    )
    for r in comp.rows:
        print(
            f"{r.kind:<14} {_num(r.volume_a, '9.4f'):>9} {_num(r.volume_b, '9.4f'):>9} "
            f"{_num(r.difference, '+9.4f'):>9} {_num(r.ratio, '7.3f'):>7} "
            f"{_num(r.fraction_a, '7.3f'):>7} {_num(r.fraction_b, '7.3f'):>7} "
            f"{_num(r.only_a, '9.4f'):>9} {_num(r.only_b, '9.4f'):>9} {_num(r.both, '9.4f'):>9}"
        )
    print("only A, only B, both: volumes [m³] of the points in one set and not the other")
    if comp.pointwise is not None:
        print(f"no point-wise parts: {comp.pointwise}")
    return 0
