"""``cdpr-ws release``: plan the safe release of one cable at a pose (paper section 6.2).

Exit codes: 0 when the full release is feasible (every sample, and the exact release
limit is not crossed); 1 when the release becomes infeasible (cable k cannot reach
t_min,k at this pose: rerun with ``--retreat`` to move into RSFW_k on the way, or with
``--partial`` to stop the bound at the smallest reachable tension; ``--out`` writes
nothing then, so no file holds rows without tensions); 3 with ``--partial`` when only a
partial release is possible (every sample feasible, the bound floored above t_min,k:
``outcome`` "partial", ``found_all`` false, ``released_fraction`` < 1); 2 on bad input.

With ``--retreat`` (docs/release.md, "Release outside RSFW_k"): 0 when the release is
reached, in place inside RSFW_k or after a planned retreat; 1 when no retreat exists
(``--json`` prints ``found_all`` false and the retreat's ``found`` false and ``reason``;
one line on stderr names the reason; nothing written), like the in-place release's
"infeasible"; 2 on bad input.

Warnings on stderr (the plan is still written): a time to release over the ISO/TS 15066
transient limit of 0.5 s, and a released tension tau_k that rises again before the
release (a caught hand pressed again).
"""

from __future__ import annotations

import argparse
import sys

from .common import (
    add_json_argument,
    add_pose_argument,
    add_robot_argument,
    parse_floats,
    parse_pose,
    print_json,
)

NAME = "release"
HELP = "plan the release of a collided cable at a pose: tensions, polygons, torques"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_pose_argument(parser)
    parser.add_argument(
        "--cable", required=True, metavar="K", help="the released (collided) cable, 1..m"
    )
    add_robot_argument(parser)
    parser.add_argument(
        "--profile",
        default="trapezoid",
        choices=["trapezoid", "smooth"],
        help="release profile s(t): trapezoid (paper) or smooth (C2 smootherstep)",
    )
    parser.add_argument("--rise", default="0.2", metavar="S", help="rise time [s] (default 0.2)")
    parser.add_argument("--hold", default="0.2", metavar="S", help="hold time [s] (default 0.2)")
    parser.add_argument("--fall", default="0.2", metavar="S", help="fall time [s] (default 0.2)")
    parser.add_argument("--dt", default="0.001", metavar="S", help="time step [s] (default 0.001)")
    parser.add_argument(
        "--tau-rate",
        default="2000",
        metavar="R",
        help="largest rate of any cable's tension in the plan [N/s] (default 2000: 2 N per "
        "1 ms period, what a winch's tension loop follows)",
    )
    parser.add_argument(
        "--partial",
        action="store_true",
        help="outside RSFW_k, stop the bound at the smallest reachable tension instead of failing",
    )
    parser.add_argument(
        "--uniform",
        action="store_true",
        help="sample on the grid t_i = i dt only (one row per controller period), without "
        "the profile's breakpoints and the exact release limit",
    )
    parser.add_argument(
        "--retreat",
        action="store_true",
        help="outside RSFW_k, plan a retreat into RSFW_k and release on the way "
        "(docs/release.md, 'Release outside RSFW_k')",
    )
    parser.add_argument("--vmax", metavar="V", help="retreat speed limit [m/s] (default 0.5)")
    parser.add_argument(
        "--amax", metavar="A", help="retreat acceleration limit [m/s^2] (default 2)"
    )
    parser.add_argument("--jmax", metavar="J", help="retreat jerk limit [m/s^3] (default 20)")
    parser.add_argument(
        "--margin",
        metavar="N",
        help="slack every other cable keeps to its bounds along a retreat [N] (default 1)",
    )
    parser.add_argument(
        "--out", metavar="FILE", help="write the samples to FILE (.csv, .json or .npz)"
    )
    parser.add_argument(
        "--plot",
        metavar="DIR",
        help="write tensions.png (Fig. 23) and polygons.png (Fig. 24) into DIR",
    )
    add_json_argument(parser)


def _cable_number(text: str, m: int, robot_name: str) -> int:
    from ..errors import InputError

    try:
        k = int(text)
    except ValueError as err:
        raise InputError(f"--cable: expected a cable number 1..{m}, got {text!r}") from err
    if not 1 <= k <= m:
        raise InputError(f"--cable: no cable {k} on robot {robot_name!r}; cables are 1..{m}")
    return k


def _plot_instants(traj) -> tuple[list[int], list[str]]:
    """Samples for the Fig. 24 panels: the start, the first sample where the released
    cable's max bound is active, and the end of the rise (or the last feasible sample)."""
    import numpy as np

    k = traj.index
    idx = [0]
    with np.errstate(invalid="ignore"):
        act = np.nonzero(traj.found & (np.abs(traj.tau[:, k] - traj.t_max_k) <= 1e-7))[0]
    act = act[traj.t[act] <= traj.profile.rise + 1e-12]
    if act.size and act[0] != 0:
        idx.append(int(act[0]))
    end = traj.sample_at(traj.profile.rise)
    if not traj.found[end]:
        ok = np.nonzero(traj.found[: end + 1])[0]
        end = int(ok[-1]) if ok.size else end
    if end not in idx:
        idx.append(end)
    labels = [f"t{j + 1}" for j in range(len(idx))]
    return idx, labels


def _write_plots(traj, folder) -> list[str]:
    from pathlib import Path

    from .. import plotting
    from ..errors import InputError

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--plot {folder}: exists and is not a folder")
    idx, labels = _plot_instants(traj)
    ax = plotting.plot_release_tensions(traj, instants=[traj.t[i] for i in idx], labels=labels)
    polys = [traj.polygon(i) for i in idx]
    titles = [
        f"{lab}: t = {traj.t[i] * 1000:.0f} ms, t_max,{traj.cable} = {traj.t_max_k[i]:.2f} N"
        for lab, i in zip(labels, idx, strict=True)
    ]
    fig2 = plotting.plot_polygons(polys, titles, released=traj.cable)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        p1 = plotting.save_figure(ax.figure, folder / "tensions.png")
        p2 = plotting.save_figure(fig2, folder / "polygons.png")
    except OSError as err:
        raise InputError(f"--plot {folder}: cannot write: {err.strerror or err}") from err
    return [str(p1), str(p2)]


def run(args: argparse.Namespace) -> int:
    import warnings

    import numpy as np

    from ..errors import InputError
    from ..release import IsoTransientWarning, make_profile, release_trajectory
    from ..robot import load_robot

    pose = parse_pose(args.pose)
    rise, hold, fall, dt = (
        parse_floats([getattr(args, n)], f"--{n}", 1)[0] for n in ("rise", "hold", "fall", "dt")
    )
    robot = load_robot(args.robot)
    cable = _cable_number(args.cable, robot.m, robot.name)
    if args.out is not None and not args.out.lower().endswith((".csv", ".json", ".npz")):
        raise InputError(f"--out {args.out}: use a .csv, .json or .npz file name")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IsoTransientWarning)
        profile = make_profile(args.profile, rise, hold, fall)
    for w in caught:
        print(f"cdpr-ws release: warning: {w.message}", file=sys.stderr)
    tau_rate = parse_floats([args.tau_rate], "--tau-rate", 1)[0]
    if not (tau_rate > 0 and tau_rate < float("inf")):
        raise InputError(f"--tau-rate: must be a finite rate > 0 [N/s], got {args.tau_rate!r}")
    if args.retreat:
        return _run_retreat(args, robot, pose, cable, profile, dt, tau_rate)
    for name in ("vmax", "amax", "jmax", "margin"):
        if getattr(args, name) is not None:
            raise InputError(f"--{name} needs --retreat")
    traj = release_trajectory(
        robot,
        np.array(pose),
        cable,
        profile,
        dt,
        partial=args.partial,
        uniform=args.uniform,
        tau_rate=tau_rate,
    )
    outputs = []
    writable = traj.found_all or traj.outcome == "partial"
    if args.out is not None and writable:
        outputs.append(str(traj.save(args.out)))
    if args.plot is not None:
        outputs += _write_plots(traj, args.plot)
    summary = traj.summary()
    if args.json:
        print_json({**summary, "outputs": outputs})
    else:
        _print_text(traj, outputs)
    if traj.outcome == "partial":
        print(
            f"cdpr-ws release: partial release only: cable {cable} stops at "
            f"{traj.min_tau_k:.4g} N, not t_min,{cable} = {traj.t_min[cable - 1]:g} N "
            f"({100 * traj.released_fraction:.1f} % of its tension relieved)",
            file=sys.stderr,
        )
        return 3
    if not traj.found_all:
        print(
            f"cdpr-ws release: release infeasible from t = {traj.first_infeasible_t:g} s: "
            + (
                f"cable {cable} cannot go below {traj.min_tau_k:.4g} N at this pose "
                f"(the full release to t_min,{cable} = {traj.t_min[cable - 1]:g} N is "
                "infeasible); use --retreat to move into RSFW_"
                f"{cable} while releasing, or --partial to stop at that tension"
                if np.isfinite(traj.min_tau_k)
                else "the pose is not statically feasible with the nominal bounds"
            ),
            file=sys.stderr,
        )
        if args.out is not None:
            print(
                f"cdpr-ws release: nothing written to {args.out}: the plan has samples "
                "without feasible tensions",
                file=sys.stderr,
            )
        return 1
    _warn_plan(cable, None, traj.tau_k_rise)
    if traj.rate_violation_t is not None:
        print(
            f"cdpr-ws release: warning: the tensions cannot keep {tau_rate:g} N/s from t = "
            f"{traj.rate_violation_t:.4g} s (the feasible set moves faster there)",
            file=sys.stderr,
        )
    return 0


def _warn_plan(
    cable: int, time_to_release: float | None, rise: float, rise_t: float | None = None
) -> None:
    """Warn on stderr about a slow release and about tau_k rising again (by more than
    RISE_WARN [N]; a retreat names the first time it rises by more than MONO_TOL)."""
    from ..release import ISO_TRANSIENT_LIMIT
    from ..tension.rate import MONO_TOL

    if time_to_release is not None and time_to_release > ISO_TRANSIENT_LIMIT:
        print(
            f"cdpr-ws release: warning: cable {cable} is released after "
            f"{time_to_release:.3f} s, over the {ISO_TRANSIENT_LIMIT:g} s ISO/TS 15066 "
            "transient limit: a caught hand stays pressed longer than a transient contact",
            file=sys.stderr,
        )
    if rise_t is not None and rise > MONO_TOL:
        print(
            f"cdpr-ws release: warning: tau_{cable} is not non-increasing: it rises again "
            f"from t = {rise_t:.4g} s, by up to {rise:.3g} N before the release (no "
            "non-increasing relief exists along this retreat): a caught hand is pressed "
            "again",
            file=sys.stderr,
        )
    elif rise > RISE_WARN:
        print(
            f"cdpr-ws release: warning: tau_{cable} rises again by {rise:.3g} N before the "
            "release: a caught hand is pressed again",
            file=sys.stderr,
        )


RISE_WARN = 0.05
"""A rise of tau_k above its lowest value so far that earns a warning [N]: above the
tension solver's rounding, below what a hand can feel."""


def _print_text(traj, outputs: list[str]) -> None:
    import numpy as np

    s = traj.summary()
    k = traj.cable
    print(
        f"robot {traj.robot_name}, pose {traj.pose.tolist()}, release of cable {k}, "
        f"{traj.profile.name} profile (rise {traj.profile.rise:g} s, hold "
        f"{traj.profile.hold:g} s, fall {traj.profile.fall:g} s), dt {traj.dt:g} s"
    )
    print(
        f"samples: {s['samples']}, all feasible: {'yes' if s['samples_feasible'] else 'no'}, "
        f"outcome: {s['outcome']}"
    )
    mt = "-" if s["min_tau_k"] is None else f"{s['min_tau_k']:.4f} N"
    print(
        f"smallest reachable tension of cable {k}: {mt} (full release to "
        f"t_min,{k} = {traj.t_min[k - 1]:g} N "
        f"{'feasible' if traj.full_release_feasible else 'infeasible'}; "
        f"{'inside' if traj.inside_rsfw else 'outside'} RSFW_{k}: tau_{k} = 0 "
        f"{'reachable' if traj.inside_rsfw else 'unreachable'})"
    )
    if traj.release_limit_t is not None:
        print(f"bound reaches that tension at t = {traj.release_limit_t:.6g} s")
    if not traj.found.any():
        print("no sample is feasible: the pose is outside the static feasible workspace")
    elif traj.partial and not traj.full_release_feasible:
        frac = traj.released_fraction
        relieved = "-" if frac != frac else f"{100 * frac:.1f} %"
        print(
            f"partial release: t_max,{k} floored at {traj.t_max_k.min():.4f} N; "
            f"tension relieved: {relieved}"
        )
    step = s["max_step_change"]
    print(
        "largest per-step tension change: "
        + ("-" if step is None or step != step else f"{step:.4g} N")
    )
    rows = [0, traj.sample_at(traj.profile.rise), traj.samples - 1]
    head = " ".join(f"{f'tau_{i + 1}':>8}" for i in range(traj.m))
    print(f"{'t [s]':>8} {'s':>6} {f't_max_{k}':>8} {head}")
    for i in dict.fromkeys(rows):
        vals = " ".join(
            "       -" if np.isnan(v) else f"{0.0 if abs(v) < 5e-4 else v:8.3f}"
            for v in traj.tau[i]
        )
        print(f"{traj.t[i]:8.3f} {traj.s[i]:6.3f} {traj.t_max_k[i]:8.3f} {vals}")
    for p in outputs:
        print(f"wrote {p}")


def _run_retreat(args, robot, pose, cable, profile, dt, tau_rate) -> int:
    """``--retreat``: exit 0 when the release is reached (in place or after a retreat);
    1 when no retreat exists (the JSON with ``found`` false and the reason, or one line
    on stderr; nothing written)."""
    from ..errors import InputError
    from ..retreat import RetreatLimits, plan_retreat

    if args.partial:
        raise InputError("--partial and --retreat exclude each other")
    if args.plot is not None:
        raise InputError("--plot is not available with --retreat")
    if args.out is not None and not args.out.lower().endswith((".csv", ".json")):
        raise InputError(f"--out {args.out}: a retreat is written as .csv or .json")
    given = {
        key: parse_floats([getattr(args, name)], f"--{name}", 1)[0]
        for key, name in (
            ("v_max", "vmax"),
            ("a_max", "amax"),
            ("j_max", "jmax"),
            ("margin", "margin"),
        )
        if getattr(args, name) is not None
    }
    limits = RetreatLimits(dt=dt, tau_rate=tau_rate, **given)
    plan = plan_retreat(robot, pose, cable, limits, profile=profile)
    outputs = [] if args.out is None or not plan.found else [str(plan.save(args.out))]
    r = plan.summary()
    if not plan.found:
        if args.json:
            print_json(
                {
                    "robot": robot.name,
                    "pose": list(pose),
                    "cable": cable,
                    "found_all": False,
                    "inside_rsfw": False,
                    "min_tau_k": plan.min_tau_k_start,
                    "retreat": r,
                    "outputs": [],
                }
            )
        print(f"cdpr-ws release: no retreat: cable {cable}: {plan.reason}", file=sys.stderr)
        return 1
    _warn_plan(cable, plan.time_to_release, plan.tau_k_rise, plan.tau_k_rise_t)
    if plan.margin_short_t is not None:
        print(
            f"cdpr-ws release: warning: the other cables cannot keep {limits.margin:g} N to "
            f"their bounds from t = {plan.margin_short_t:.4g} s (they use the nominal "
            "bounds there)",
            file=sys.stderr,
        )
    if plan.rate_violation_t is not None:
        print(
            f"cdpr-ws release: warning: the tensions cannot keep {tau_rate:g} N/s from t = "
            f"{plan.rate_violation_t:.4g} s (the feasible set moves faster there)",
            file=sys.stderr,
        )
    if args.json:
        print_json(
            {
                "robot": robot.name,
                "pose": list(pose),
                "cable": cable,
                "found_all": plan.found,
                "inside_rsfw": not plan.moved,
                "min_tau_k": plan.min_tau_k_start,
                "retreat": r,
                "outputs": outputs,
            }
        )
        return 0
    where = "in place (the pose is in RSFW)" if not plan.moved else "after a retreat"
    print(
        f"robot {robot.name}, pose {list(pose)}, cable {cable}: released {where}; "
        f"in place it could only go down to {plan.min_tau_k_start:.4g} N"
    )
    if plan.moved:
        tgt = ", ".join(f"{v:.3f}" for v in plan.target_pose[:3])
        print(
            f"target [{tgt}] m, path {plan.path_length:.3f} m in "
            f"{len(plan.waypoints) - 1} segment(s), motion {plan.motion_time:.3f} s"
        )
    half = "-" if plan.time_to_half_f_adm is None else f"{plan.time_to_half_f_adm:.3f} s"
    print(
        f"time to release (tau_{cable} <= t_min + {limits.release_tol:g} N): "
        f"{plan.time_to_release:.3f} s; largest tension {r['max_tension']:.2f} N, largest "
        f"step {r['max_step_change']:.3g} N"
    )
    print(
        f"hand force under f_adm/2 = {plan.f_adm / 2:.3g} N after {half}: once tau_{cable} "
        f"<= {plan.tau_half:.2f} N, half the collision threshold tau_adm = "
        f"{plan.tau_adm:.2f} N at the start (the tension at which a hand on the cable "
        "feels f_adm; docs/release.md)"
    )
    for p in outputs:
        print(f"wrote {p}")
    return 0
