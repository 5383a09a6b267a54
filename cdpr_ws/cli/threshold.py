"""``cdpr-ws threshold``: the admissible tension increase and threshold (paper Fig. 10, 18)."""

from __future__ import annotations

import argparse
from typing import Any

from ..collision import ES_MAX, ES_MIN, X_MIN
from .common import add_json_argument, add_robot_argument, parse_floats, print_json

NAME = "threshold"
HELP = "admissible tension increase dtau(tau) and threshold tau + dtau for a contact force"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_robot_argument(parser)
    parser.add_argument(
        "--es",
        metavar="ES",
        help="cable stiffness product ES [N] (default: the robot's calibrated ES, 625 N "
        "for CRAFT; the paper's Fig. 10 uses 1e4, Fig. 18 625)",
    )
    parser.add_argument(
        "--force",
        metavar="F",
        help="admissible contact force f_adm [N] (default: back of the hand, 190 N/cm^2 "
        "x 15 mm x cable diameter = 19.95 N)",
    )
    parser.add_argument(
        "--tensions",
        nargs="+",
        metavar="T",
        help="initial cable tensions [N], at most 1e6 (default: 0, 10, ..., the robot's "
        "largest t_max; 101 rows at most)",
    )
    parser.add_argument(
        "--contact",
        nargs="+",
        default=["mid"],
        metavar="X",
        help="'mid' (the paper's mid-point model, default) or X0 X1: contact fractions "
        "from the exit point (0) to the platform (1); the threshold is the smallest "
        "tension increase over [X0, X1] (exact model)",
    )
    add_json_argument(parser)
    parser.add_argument("--plot", metavar="FILE.png", help="write a plot of dtau and the threshold")


FORCE_MAX = 1.0e6
"""Largest --force and --tensions value [N]."""
MAX_ROWS = 101
"""Largest number of rows of the default table (0, 10, ... up to t_max)."""


def check_plot_path(path: str, option: str = "--plot") -> None:
    """Reject a plot file whose suffix matplotlib cannot write (before any work)."""
    from pathlib import Path

    from matplotlib.backend_bases import FigureCanvasBase

    from ..errors import InputError

    formats = sorted(FigureCanvasBase.get_supported_filetypes())
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix and suffix not in formats:
        raise InputError(
            f"{option} {path}: unsupported plot format {suffix!r} (supported: {', '.join(formats)})"
        )


def parse_contact(values: list[str]) -> Any:
    """'mid' or two fractions -> the ``contact`` argument of the collision functions."""
    from ..errors import InputError

    if len(values) == 1 and values[0] == "mid":
        return "mid"
    if len(values) != 2:
        raise InputError(f"--contact takes 'mid' or two fractions X0 X1, got {' '.join(values)}")
    x0, x1 = parse_floats(values, "--contact", 2)
    if not (0 < x0 <= x1 < 1):
        raise InputError(f"--contact: need 0 < X0 <= X1 < 1, got {x0:g} {x1:g}")
    if not (X_MIN <= x0 and x1 <= 1.0 - X_MIN):
        raise InputError(
            f"--contact: fractions must be in [{X_MIN:g}, 1 - {X_MIN:g}] (a contact at the "
            f"very end of a cable has no lateral deflection), got {x0:g} {x1:g}"
        )
    return (x0, x1)


def contact_label(contact: Any) -> str:
    if contact == "mid":
        return "mid-point contact (paper model, Eq. 4, 7, 10)"
    return f"contact anywhere in x = [{contact[0]:g}, {contact[1]:g}] (exact model, worst case)"


def plot_threshold(
    path: str,
    es: float,
    f_adm: float,
    contact: Any,
    tensions: Any,
    delta_tau: Any,
) -> None:
    """Plot dtau(tau) and tau + dtau over [0, max(tensions)], with the table points."""
    import numpy as np
    from matplotlib.figure import Figure

    from ..collision import admissible_tension_increase
    from ..plotting import save_figure

    tensions = np.asarray(tensions, dtype=float)
    top = max(float(np.max(tensions)), 1.0)
    tau = np.linspace(0.0, top, 401)
    dt = admissible_tension_increase(tau, f_adm, es, contact)
    fig = Figure(figsize=(9.5, 4.0), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(tau, dt, color="tab:blue", label=contact_label(contact).split(" (")[0])
    ax1.plot(tensions, delta_tau, "o", color="tab:blue", ms=4)
    if contact != "mid":
        ax1.plot(
            tau,
            admissible_tension_increase(tau, f_adm, es, "mid"),
            "--",
            color="gray",
            label="mid-point (paper)",
        )
    ax1.set_xlabel("cable tension tau [N]")
    ax1.set_ylabel("admissible tension increase dtau [N]")
    ax1.set_title(f"dtau, f_adm = {f_adm:.4g} N, ES = {es:.4g} N", fontsize=10)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    ax1.set_xlim(0, top)
    ax1.set_ylim(bottom=0)
    ax2.plot(tau, tau + dt, color="tab:red", label="threshold tau + dtau")
    ax2.plot(tau, tau, ":", color="gray", label="tau")
    ax2.plot(tensions, tensions + np.asarray(delta_tau), "o", color="tab:red", ms=4)
    ax2.set_xlabel("cable tension tau [N]")
    ax2.set_ylabel("admissible tension tau_adm [N]")
    ax2.set_title("threshold (Algorithm 1)", fontsize=10)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    ax2.set_xlim(0, top)
    save_figure(fig, path)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..collision import admissible_force, admissible_tension_increase
    from ..errors import InputError
    from ..robot import load_robot

    if args.plot:
        check_plot_path(args.plot)
    robot = load_robot(args.robot)
    es = robot.cable.es_calibrated if args.es is None else parse_floats([args.es], "--es")[0]
    if es <= 0:
        raise InputError(f"--es must be > 0 [N], got {es:g}")
    if not ES_MIN <= es <= ES_MAX:
        raise InputError(f"--es must be in [{ES_MIN:g}, {ES_MAX:g}] [N], got {es:g}")
    if args.force is None:
        f_adm = admissible_force(cable_diameter=robot.cable.diameter)
    else:
        f_adm = parse_floats([args.force], "--force")[0]
        if f_adm < 0:
            raise InputError(f"--force must be >= 0 [N], got {f_adm:g}")
        if f_adm > FORCE_MAX:
            raise InputError(f"--force must be <= {FORCE_MAX:g} [N], got {f_adm:g}")
    if args.tensions is None:
        t_top = robot.t_max[np.isfinite(robot.t_max)]
        top = min(float(t_top.max()) if t_top.size else 100.0, FORCE_MAX)
        if top <= 10.0 * (MAX_ROWS - 1):
            tensions = np.arange(0.0, top + 1e-9, 10.0)
        else:  # a huge t_max: MAX_ROWS evenly spaced rows up to min(t_max, FORCE_MAX)
            tensions = np.linspace(0.0, top, MAX_ROWS)
    else:
        tensions = np.array(parse_floats(args.tensions, "--tensions"))
        if np.any(tensions < 0):
            raise InputError(f"--tensions must be >= 0 [N], got {tensions[tensions < 0][0]:g}")
        if np.any(tensions > FORCE_MAX):
            big = tensions[tensions > FORCE_MAX][0]
            raise InputError(f"--tensions must be <= {FORCE_MAX:g} [N], got {big:g}")
    contact = parse_contact(args.contact)
    delta_tau = admissible_tension_increase(tensions, f_adm, es, contact)
    threshold = tensions + delta_tau
    if args.plot:
        try:
            plot_threshold(args.plot, es, f_adm, contact, tensions, delta_tau)
        except OSError as err:
            raise InputError(f"--plot {args.plot}: cannot write: {err.strerror or err}") from err
    if args.json:
        print_json(
            {
                "tension": tensions,
                "delta_tau": delta_tau,
                "threshold": threshold,
                "f_adm": f_adm,
            }
        )
        return 0
    print(f"ES = {es:g} N, f_adm = {f_adm:.4g} N, {contact_label(contact)}")
    print(f"{'tension [N]':>12} {'delta_tau [N]':>14} {'threshold [N]':>14}")
    for t, d, h in zip(tensions, delta_tau, threshold, strict=True):
        print(f"{t:12.2f} {d:14.4f} {h:14.4f}")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0
