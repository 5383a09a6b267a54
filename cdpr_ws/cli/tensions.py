"""``cdpr-ws tensions``: tension distribution at one pose.

Exit codes: 0 when the method answered (feasible or infeasible: both are results),
3 when the solver stopped without an answer (status ``solver_stopped``, e.g. the QP's
iteration limit), 2 for malformed input (every command).
"""

from __future__ import annotations

import argparse

from .common import (
    add_json_argument,
    add_load_arguments,
    add_pose_argument,
    add_robot_argument,
    loads_from_args,
    parse_pose,
    print_json,
)

EXIT_SOLVER_STOPPED = 3
"""Exit code when the solver gave up at the pose (neither feasible nor infeasible)."""

SOLVER_REASONS = {
    "user_limit": "iteration limit",
    "solver_error": "numerical error",
    "infeasible_inaccurate": "inaccurate infeasibility certificate",
    "unbounded_inaccurate": "inaccurate unboundedness certificate",
    "optimal_inaccurate": "inaccurate solution outside the bounds",
    "optimal": "solution outside the bounds",
}
"""Plain words for the QP backend's solver statuses (cvxpy's names)."""

NAME = "tensions"
HELP = "tension distribution at one pose (paper Eq. 18-19)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_pose_argument(parser)
    add_robot_argument(parser)
    parser.add_argument(
        "--method",
        default="auto",
        choices=["auto", "polygon", "qp", "pinv"],
        help="tension distribution method (default: auto)",
    )
    add_load_arguments(parser)
    add_json_argument(parser)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..robot import load_robot
    from ..tension import SOLVER_STOPPED, solve_tensions

    pose = parse_pose(args.pose)
    robot = load_robot(args.robot)
    loads = loads_from_args(args, robot)
    if loads is not None and not loads.empty:
        return _run_load_set(args, robot, pose, loads)
    res = solve_tensions(robot, np.array(pose), method=args.method)
    found = bool(res.found[0])
    status = str(res.status[0])
    solver_status = str(res.solver_status[0])
    code = EXIT_SOLVER_STOPPED if status == SOLVER_STOPPED else 0
    tau = res.tau[0]
    if args.json:
        print_json(
            {
                "robot": robot.name,
                "pose": pose,
                "method": res.method,
                "found": found,
                "status": status,
                "solver_status": solver_status,
                "tensions": tau,
                "lambda": res.lam[0],
                "residual": float(res.residual[0]),
                "t_min": robot.t_min,
                "t_max": robot.t_max,
                "active": [{"cable": c, "bound": b} for c, b in res.active_constraints(0)],
            }
        )
        return code
    print(f"robot {robot.name}, pose {pose}, method {res.method}")
    print(f"{'cable':>5} {'tension [N]':>12} {'t_min [N]':>10} {'t_max [N]':>10}  active")
    active = dict((c, b) for c, b in res.active_constraints(0))
    for i in range(robot.m):
        t = "-" if np.isnan(tau[i]) else f"{tau[i]:.4f}"
        print(
            f"{i + 1:>5} {t:>12} {robot.t_min[i]:10.2f} {robot.t_max[i]:10.2f}  "
            f"{active.get(i + 1, '')}"
        )
    lam = ", ".join("-" if np.isnan(v) else f"{v:.4f}" for v in res.lam[0])
    print(f"lambda = [{lam}] N, residual |W tau + w_ext| = {res.residual[0]:.2e}")
    if found:
        print("feasible: yes")
    elif status == SOLVER_STOPPED:
        reason = SOLVER_REASONS.get(solver_status, solver_status or "unknown reason")
        print(f"solver stopped: {reason} (status {solver_status!r}); feasibility unknown")
    elif res.method == "pinv":
        print("feasible: no (the lambda = 0 tensions above violate a bound)")
    else:
        print("feasible: no (no tensions within bounds balance the platform at this pose)")
    return code


def _run_load_set(args: argparse.Namespace, robot, pose: list[float], loads) -> int:
    """One tension distribution per vertex wrench of the load set (gravity included);
    feasible for the set when feasible at every vertex."""
    import numpy as np

    from ..tension import SOLVER_STOPPED, solve_tensions

    vertices = loads.vertices(robot, pose[3:])
    res = solve_tensions(robot, np.tile(pose, (len(vertices), 1)), vertices, method=args.method)
    stopped = bool(np.any(res.status == SOLVER_STOPPED))
    code = EXIT_SOLVER_STOPPED if stopped else 0
    rows = [
        {
            "vertex": v + 1,
            "w_ext": vertices[v],
            "found": bool(res.found[v]),
            "status": str(res.status[v]),
            "solver_status": str(res.solver_status[v]),
            "tensions": res.tau[v],
            "lambda": res.lam[v],
            "residual": float(res.residual[v]),
            "active": [{"cable": c, "bound": b} for c, b in res.active_constraints(v)],
        }
        for v in range(len(vertices))
    ]
    found = bool(np.all(res.found))
    if args.json:
        print_json(
            {
                "robot": robot.name,
                "pose": pose,
                "method": res.method,
                "loads": loads.describe(),
                "found": found,
                "t_min": robot.t_min,
                "t_max": robot.t_max,
                "vertices": rows,
            }
        )
        return code
    print(
        f"robot {robot.name}, pose {pose}, method {res.method}, load set of "
        f"{len(vertices)} vertex wrench(es) (gravity included)"
    )
    print(f"{'vertex':>6} {'w_ext [N, N m]':<44} {'found':>5}  tensions [N]")
    for row in rows:
        w = " ".join(f"{x:.3g}" for x in row["w_ext"])
        tau = " ".join("-" if np.isnan(t) else f"{t:.2f}" for t in row["tensions"])
        print(f"{row['vertex']:>6} {w:<44} {'yes' if row['found'] else 'no':>5}  {tau}")
    if found:
        print("feasible for the load set: yes (at every vertex, so for every wrench between)")
    elif stopped:
        print("feasible for the load set: unknown (the solver stopped at a vertex)")
    else:
        bad = ", ".join(str(r["vertex"]) for r in rows if not r["found"])
        print(f"feasible for the load set: no (vertices {bad})")
    return code
