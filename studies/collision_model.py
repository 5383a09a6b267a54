"""Collision model: paper Fig. 6, Fig. 8-style maps, Fig. 10, Fig. 18, and where the worst case is.

Writes into ``--out`` (default ``out/collision_model/``):

* ``fig06_elongation.png``: Eq. 6 at the fixed mid-point displacement of the paper's Fig. 6
  (tau = 30 N, f_c = 20 N, ES = 1.8e4 N), beside the tension increase at a fixed contact
  FORCE from the exact model (the detection question);
* ``fig08_maps.png``: dtau over tau in [1, 140] N x f_c in [0, 10] N (ES = 1e4 N, Fig. 8),
  and the relative error of the paper's small-deflection model against the exact one;
* ``fig10_threshold.png`` (ES = 1e4 N) and ``fig18_calibration.png`` (ES = 625 N),
  f_adm = 20 N;
* ``contact_position.png``: dtau(x) / dtau(1/2) at fixed force, the force that the
  paper's mid-point threshold lets through at x, and the CRAFT worst case along the
  paper's circular trajectory with the human-reachable band 0.5-2.0 m;
* ``collision_model.json``: every number quoted in docs/collision.md.

Usage::

    python3 studies/collision_model.py [--out out/collision_model]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from cdpr_ws import collision as col
from cdpr_ws import io as cdpr_io
from cdpr_ws import load_robot, solve_tensions
from cdpr_ws.cli.common import to_jsonable
from cdpr_ws.plotting import save_figure


# ------------------------------------------------------------------------- Fig. 6
def fig06(out: Path) -> dict:
    tau, f_c, es = 30.0, 20.0, 1.8e4
    x = np.linspace(0.0, 1.0, 401)
    d_mid = float(col.deflection_paper(tau / es, f_c / es))
    elong = col.elongation_at_deflection(d_mid, x)  # Eq. 6, displacement held fixed
    xi = np.linspace(0.005, 0.995, 397)
    dt_force = col.delta_tau_exact(tau, f_c, es, xi)  # force held fixed
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(x, elong * 1e3, color="tab:blue")
    ax1.set_xlabel("contact position x = |AI| / l")
    ax1.set_ylabel("relative elongation dl_R [1e-3]")
    ax1.set_title(f"Fig. 6: fixed displacement delta_CR = {d_mid:.4f} (Eq. 6)", fontsize=10)
    ax1.grid(alpha=0.3)
    ax2.plot(xi, dt_force, color="tab:red")
    ax2.set_xlabel("contact position x = |AI| / l")
    ax2.set_ylabel("tension increase dtau [N]")
    ax2.set_title(f"fixed force f_c = {f_c:g} N (exact model)", fontsize=10)
    ax2.grid(alpha=0.3)
    fig.suptitle(f"tau = {tau:g} N, ES = {es:g} N", fontsize=10)
    save_figure(fig, out / "fig06_elongation.png")
    return {
        "tau": tau,
        "f_c": f_c,
        "es": es,
        "delta_CR_mid": d_mid,
        "elongation_fixed_displacement": {
            "x=0.5": float(col.elongation_at_deflection(d_mid, 0.5)),
            "x=0.1": float(col.elongation_at_deflection(d_mid, 0.1)),
            "x=0": float(col.elongation_at_deflection(d_mid, 0.0)),
        },
        "delta_tau_fixed_force": {
            f"x={v:g}": float(col.delta_tau_exact(tau, f_c, es, v))
            for v in (0.5, 0.25, 0.1, 0.05, 0.01)
        },
    }


# ------------------------------------------------------------------------- Fig. 8
def fig08(out: Path) -> dict:
    es = 1e4
    tau = np.linspace(1.0, 140.0, 140)
    f = np.linspace(0.0, 10.0, 101)
    tt, ff = np.meshgrid(tau, f)
    dt = col.delta_tau_paper(tt, ff, es)
    ex = col.delta_tau_exact(tt, ff, es, 0.5)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(ex > 0, (ex - dt) / ex, 0.0)
    # small-deflection validity over a wide range, both ES of the paper
    validity = {}
    for es_v in (625.0, 1e4):
        t2, f2 = np.meshgrid(np.linspace(0, 200, 201), np.linspace(0.5, 50, 100))
        d = col.deflection_paper(t2 / es_v, f2 / es_v)
        pa = col.delta_tau_paper(t2, f2, es_v)
        exv = col.delta_tau_exact(t2, f2, es_v, 0.5)
        r = (exv - pa) / exv
        validity[f"{es_v:g}"] = {
            "max_rel_error": float(r.max()),
            "at_tau": float(t2.flat[np.argmax(r)]),
            "at_f_c": float(f2.flat[np.argmax(r)]),
            "max_delta_CR": float(d.max()),
            "max_rel_error_over_delta_CR_sq": float(np.max(r / d**2)),
            "craft_box_max_rel_error": float(
                r[(f2 <= 20.0) & (t2 <= 80.0)].max()
            ),  # f_c <= 20 N, tau <= 80 N
        }
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    m1 = ax1.pcolormesh(tt, ff, dt, shading="auto", cmap="viridis")
    cs = ax1.contour(tt, ff, dt, levels=[1, 2, 5, 10, 20, 30], colors="w", linewidths=0.7)
    ax1.clabel(cs, fmt="%g N", fontsize=7)
    fig.colorbar(m1, ax=ax1, label="dtau [N]")
    ax1.set_xlabel("initial tension tau [N]")
    ax1.set_ylabel("contact force f_c [N]")
    ax1.set_title("Fig. 8 (model): dtau, mid-point, ES = 1e4 N", fontsize=10)
    m2 = ax2.pcolormesh(tt, ff, 100 * rel, shading="auto", cmap="magma")
    fig.colorbar(m2, ax=ax2, label="(exact - paper) / exact [%]")
    ax2.set_xlabel("initial tension tau [N]")
    ax2.set_ylabel("contact force f_c [N]")
    ax2.set_title("small-deflection error of the paper's model at x = 1/2", fontsize=10)
    save_figure(fig, out / "fig08_maps.png")
    return {"es": es, "max_rel_error_in_map": float(rel.max()), "validity": validity}


# ------------------------------------------------------------------- Fig. 10 / 18
def threshold_figure(out: Path, name: str, es: float, title: str) -> dict:
    f_adm = 20.0
    tau = np.linspace(0.0, 100.0, 501)
    dt = col.delta_tau_paper(tau, f_adm, es)
    ex = col.delta_tau_exact(tau, f_adm, es, 0.5)
    fig = Figure(figsize=(9.5, 4), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(tau, dt, label="paper model (Eq. 4, 7, 10)")
    ax1.plot(tau, ex, "--", label="exact model, x = 1/2")
    ax1.set_xlabel("cable tension tau [N]")
    ax1.set_ylabel("dtau threshold [N]")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    ax1.set_title(f"{title}: dtau, f_adm = 20 N, ES = {es:g} N", fontsize=10)
    ax2.plot(tau, tau + dt, color="tab:red", label="tau + dtau")
    ax2.plot(tau, tau, ":", color="gray")
    ax2.set_xlabel("cable tension tau [N]")
    ax2.set_ylabel("admissible tension [N]")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    save_figure(fig, out / name)
    table_tau = np.arange(0.0, 101.0, 10.0)
    return {
        "es": es,
        "f_adm": f_adm,
        "tension": table_tau,
        "delta_tau": col.delta_tau_paper(table_tau, f_adm, es),
        "delta_tau_exact_mid": col.delta_tau_exact(table_tau, f_adm, es, 0.5),
    }


# ------------------------------------------------------------ contact position
def circle_poses(n: int = 400, radius: float = 0.5, z: float = 1.3) -> np.ndarray:
    """The paper's experiment (section 5.1): a horizontal circle at 1.3 m around the centre
    of CRAFT's workspace. ASSUMPTION: radius 0.5 m (not published)."""
    robot = load_robot("craft")
    c = 0.5 * (robot.a[:, :2].min(axis=0) + robot.a[:, :2].max(axis=0))
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack(
        [c[0] + radius * np.cos(th), c[1] + radius * np.sin(th), np.full(n, z), np.zeros((n, 3))]
    )


def contact_position(out: Path) -> dict:
    x = np.linspace(0.005, 0.5, 200)
    f_adm = 20.0
    res: dict[str, Any] = {"ratio_to_mid": {}, "force_admitted_by_mid_threshold": {}}
    fig = Figure(figsize=(14, 4.2), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(1, 3)
    for es, ls in ((625.0, "-"), (1e4, "--")):
        for tau, c in ((0.0, "tab:blue"), (10.0, "tab:orange"), (30.0, "tab:green"),
                       (80.0, "tab:red")):  # fmt: skip
            dt = col.delta_tau_exact(tau, f_adm, es, x)
            mid = float(col.delta_tau_exact(tau, f_adm, es, 0.5))
            ax1.plot(x, dt / mid, ls, color=c, label=f"tau={tau:g} N, ES={es:g} N")
            paper_mid = col.delta_tau_paper(tau, f_adm, es)
            f_pass = col.contact_force_exact(tau, paper_mid, es, x)
            ax2.plot(x, f_pass, ls, color=c)
            key = f"tau={tau:g},ES={es:g}"
            res["ratio_to_mid"][key] = {
                f"x={v:g}": float(col.delta_tau_exact(tau, f_adm, es, v)) / mid
                for v in (0.25, 0.1, 0.05, 0.02)
            }
            res["force_admitted_by_mid_threshold"][key] = {
                f"x={v:g}": float(col.contact_force_exact(tau, paper_mid, es, v))
                for v in (0.5, 0.25, 0.1, 0.05, 0.02)
            }
    ax1.set_xlabel("contact position x (symmetric about 1/2)")
    ax1.set_ylabel("dtau(x) / dtau(1/2) at f_c = 20 N")
    ax1.set_title("fixed force: the mid-point is the EASIEST case", fontsize=10)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7)
    ax2.axhline(f_adm, color="k", lw=0.8)
    ax2.set_xlabel("contact position x")
    ax2.set_ylabel("force reaching the paper's mid threshold [N]")
    ax2.set_title("force let through by the mid-point threshold", fontsize=10)
    ax2.set_ylim(0, 150)
    ax2.grid(alpha=0.3)

    # CRAFT along the paper's circle, human band 0.5-2.0 m, ES calibrated, f_adm 19.95 N
    robot = load_robot("craft")
    poses = circle_poses()
    sol = solve_tensions(robot, poses)
    tau = sol.tau  # (N, m)
    es = robot.cable.es_calibrated
    f19 = col.admissible_force(cable_diameter=robot.cable.diameter)
    cr = col.contact_ranges(robot, poses, z_band=(0.5, 2.0), end_margin=0.1)
    dt_mid = col.admissible_tension_increase(tau, f19, es, "mid")
    dt_worst = col.admissible_tension_increase(tau, f19, es, cr)
    f_pass = col.contact_force_exact(tau, dt_mid, es, cr.x_worst)
    for i in range(robot.m):
        ax3.plot(np.degrees(np.linspace(0, 2 * np.pi, len(poses), endpoint=False)),
                 f_pass[:, i], lw=1, label=f"cable {i + 1}")  # fmt: skip
    ax3.axhline(f19, color="k", lw=0.8)
    ax3.set_xlabel("angle along the circle [deg]")
    ax3.set_ylabel("force at the worst reachable point [N]")
    ax3.set_title("CRAFT circle z = 1.3 m: force the mid threshold lets through", fontsize=10)
    ax3.grid(alpha=0.3)
    ax3.legend(fontsize=6, ncol=2)
    save_figure(fig, out / "contact_position.png")

    # the same for margins of 0.05, 0.1, 0.2 m
    margins = {}
    for em in (0.05, 0.1, 0.2):
        crm = col.contact_ranges(robot, poses, z_band=(0.5, 2.0), end_margin=em)
        dtw = col.admissible_tension_increase(tau, f19, es, crm)
        margins[f"{em:g}"] = {
            "x_worst_range": [float(np.nanmin(crm.x_worst)), float(np.nanmax(crm.x_worst))],
            "delta_tau_worst_min": float(np.min(dtw)),
            "delta_tau_worst_median": float(np.median(dtw)),
            "force_let_through_by_mid_max": float(
                np.max(col.contact_force_exact(tau, dt_mid, es, crm.x_worst))
            ),
            "force_let_through_by_mid_median": float(
                np.median(col.contact_force_exact(tau, dt_mid, es, crm.x_worst))
            ),
        }
    res["craft_circle"] = {
        "poses": "circle r = 0.5 m (ASSUMPTION) at z = 1.3 m around the frame centre",
        "f_adm": f19,
        "es": es,
        "tension_range": [float(tau.min()), float(tau.max())],
        "x_min_range": [float(np.nanmin(cr.x_min)), float(np.nanmax(cr.x_min))],
        "x_max_range": [float(np.nanmin(cr.x_max)), float(np.nanmax(cr.x_max))],
        "delta_tau_mid": [float(dt_mid.min()), float(np.median(dt_mid)), float(dt_mid.max())],
        "delta_tau_worst": [
            float(dt_worst.min()),
            float(np.median(dt_worst)),
            float(dt_worst.max()),
        ],
        "ratio_worst_to_mid": [
            float((dt_worst / dt_mid).min()),
            float(np.median(dt_worst / dt_mid)),
            float((dt_worst / dt_mid).max()),
        ],
        "force_let_through_by_mid": [
            float(f_pass.min()),
            float(np.median(f_pass)),
            float(f_pass.max()),
        ],
        "end_margins": margins,
    }
    return res


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/collision_model", help="output folder")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "fig06": fig06(out),
        "fig08": fig08(out),
        "fig10": threshold_figure(out, "fig10_threshold.png", 1e4, "Fig. 10"),
        "fig18": threshold_figure(out, "fig18_calibration.png", 625.0, "Fig. 18"),
        "contact_position": contact_position(out),
        "eq11_example": {
            "tau": 30.0,
            "f_c": 20.0,
            "es": 1e4,
            "composition": float(col.delta_tau_paper(30.0, 20.0, 1e4)),
            "corrected_eq11": float(col.eq11_corrected(30.0, 20.0, 1e4)),
            "printed_eq11": str(complex(col.eq11_printed(30.0, 20.0, 1e4))),
        },
    }
    cdpr_io.write_json(out / "collision_model.json", result)
    print(json.dumps(to_jsonable(result["contact_position"]["craft_circle"]), indent=2))
    print(f"wrote {out}/")
    return result


if __name__ == "__main__":
    main()
