"""``cdpr-ws calibrate``: fit the cable stiffness product ES to calibration samples."""

from __future__ import annotations

import argparse
from typing import Any

from .common import add_json_argument, print_json

NAME = "calibrate"
HELP = "fit ES (and optionally a tension offset) to samples tau, f_c, tau + dtau (CSV)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file",
        metavar="FILE.csv",
        help="CSV with columns tau, f_c, tau_total [N] (optional x); docs/collision.md",
    )
    parser.add_argument("--offset", action="store_true", help="also fit a tension offset [N]")
    parser.add_argument(
        "--confidence",
        type=float,
        default=0.95,
        help="confidence level of the intervals, in [0.5, 0.999999] (default 0.95)",
    )
    parser.add_argument(
        "--z-max",
        type=float,
        default=3.5,
        help="outlier limit (finite, > 0) on the modified z-score of the residuals (default 3.5)",
    )
    add_json_argument(parser)
    parser.add_argument("--plot", metavar="FILE.png", help="write a plot of the fit")


def plot_calibration(path: str, res: Any) -> None:
    """Measured and model dtau against tau for each force, and the residuals."""
    import numpy as np
    from matplotlib.figure import Figure

    from ..collision import delta_tau_paper
    from ..plotting import save_figure

    data = res.data
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    forces = np.unique(data.f_c)
    if forces.size > 6:
        forces = np.unique(np.quantile(data.f_c, [0.0, 0.25, 0.5, 0.75, 1.0]))
    tau = np.linspace(0.0, max(float(data.tau.max()), 1.0), 300)
    cmap = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    for k, f in enumerate(forces):
        c = cmap[k % len(cmap)]
        ax1.plot(tau, delta_tau_paper(tau, f, res.es) + res.offset, color=c, label=f"f_c = {f:g} N")
        sel = np.isclose(data.f_c, f) & res.inliers
        ax1.plot(data.tau[sel], data.delta_tau[sel], "o", color=c, ms=4)
    if data.x is not None:
        ax1.text(0.02, 0.02, "curves: mid-point; fit used the samples' x", transform=ax1.transAxes)
    out = ~res.inliers
    ax1.plot(data.tau[out], data.delta_tau[out], "kx", ms=7, label="outliers")
    ax1.set_xlabel("initial tension tau [N]")
    ax1.set_ylabel("tension increase dtau [N]")
    lo, hi = res.es_ci
    ax1.set_title(f"ES = {res.es:.4g} N  [{lo:.4g}, {hi:.4g}]", fontsize=10)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    ax2.axhline(0.0, color="gray", lw=0.8)
    ax2.plot(data.tau[res.inliers], res.residuals[res.inliers], "o", ms=4, label="inliers")
    ax2.plot(data.tau[out], res.residuals[out], "kx", ms=7, label="outliers")
    ax2.set_xlabel("initial tension tau [N]")
    ax2.set_ylabel("measured - model dtau [N]")
    ax2.set_title(
        f"mean rel. error {100 * res.mean_rel_error:.1f} %, max {100 * res.max_rel_error:.1f} %",
        fontsize=10,
    )
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    save_figure(fig, path)


def run(args: argparse.Namespace) -> int:
    from ..collision import calibrate_es, read_calibration_csv
    from ..errors import InputError
    from .threshold import check_plot_path

    if args.plot:
        check_plot_path(args.plot)
    data = read_calibration_csv(args.file)
    res = calibrate_es(data, fit_offset=args.offset, confidence=args.confidence, z_max=args.z_max)
    if args.plot:
        try:
            plot_calibration(args.plot, res)
        except OSError as err:
            raise InputError(f"--plot {args.plot}: cannot write: {err.strerror or err}") from err
    if args.json:
        print_json(res.to_dict())
        return 0
    pct = f"{100 * res.confidence:g} %"
    print(f"file        {res.source}")
    print(f"ES          {res.es:.6g} N   ({pct} interval [{res.es_ci[0]:.6g}, {res.es_ci[1]:.6g}])")
    if res.fit_offset:
        print(
            f"offset      {res.offset:.4g} N   ({pct} interval "
            f"[{res.offset_ci[0]:.4g}, {res.offset_ci[1]:.4g}])"
        )
    if res.exact_fit:
        print("note        the samples fit exactly: the interval has zero width and means nothing")
    n_used = int(res.inliers.sum())
    rows = ", ".join(str(int(r)) for r in res.outlier_rows) or "none"
    print(f"samples     {res.n_points} read, {n_used} used; outliers (file lines): {rows}")
    print(
        f"errors      rmse {res.rmse:.3g} N; relative |dtau_th - dtau_m| / dtau_th: "
        f"mean {100 * res.mean_rel_error:.1f} %, max {100 * res.max_rel_error:.1f} %"
    )
    if args.plot:
        print(f"plot        {args.plot}")
    return 0
