"""Locating the contact: the Cramer-Rao bound on (x, f) over CRAFT's reachable band.

For every cable of CRAFT, at the centre of the paper's circular trajectory and at 12 poses
on the circle (z = 1.3 m, radius 0.5 m), over the human-reachable part of the cable
(heights 0.5-2.0 m, 0.1 m end margin: :func:`cdpr_ws.collision.contact_ranges`), at the
contact force f = f_adm / 2, with the paper's tension noise (+/-2 N uniform, variance
4/3 N^2) and the documented encoder (:data:`cdpr_ws.localisation.ENCODER_STEP`):

* the bound on std(x) from one 1 kHz sample;
* where the position is observable to +/-0.1 of the cable length (95 %: 1.96 std <= 0.1);
* the number of averaged samples (ms at 1 kHz) that makes it so, and the tension noise
  that would make it so from one sample;
* the same with the axial ES = 1e4 N instead of the calibrated 625 N;
* a Monte Carlo campaign of the confidence flag over ordinary and degenerate cases
  (ends of the cable, a 9th cable parallel to cable 1, poses 0.01 m inside the SFW
  boundary): how many confident estimates are off by more than their tolerances, for
  z = 3, 4, 5.

Writes ``--out`` (default docs/img/) ``contact_localisation.png`` and
``contact_localisation.json`` (every number quoted in docs/collision.md).

Usage::

    python3 studies/contact_localisation.py [--out docs/img]
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cdpr_ws import io as cdpr_io
from cdpr_ws import load_robot
from cdpr_ws.collision import admissible_force, contact_ranges
from cdpr_ws.localisation import SensorNoise, contact_crb, contact_state, estimate_contact
from cdpr_ws.plotting import save_figure

X_TOL = 0.1
Z95 = 1.96
N_GRID = 41


def circle_poses(robot, n: int = 12, radius: float = 0.5, z: float = 1.3) -> np.ndarray:
    """The centre of the frame and n poses on the paper's circle [m, rad]."""
    cx, cy = robot.a[:, 0].mean(), robot.a[:, 1].mean()
    ang = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ring = np.stack([cx + radius * np.cos(ang), cy + radius * np.sin(ang)], 1)
    pts = np.vstack([[cx, cy], ring])
    return np.hstack([pts, np.full((len(pts), 1), z), np.zeros((len(pts), 3))])


def band_bounds(robot, pose, noise, f, es=None, n_grid=N_GRID) -> list[dict]:
    """Per cable: the x grid over the band and the bounds on std(x), std(f)."""
    cr = contact_ranges(robot, pose, z_band=(0.5, 2.0), end_margin=0.1)
    out = []
    for i in range(robot.m):
        if not cr.reachable[i]:
            out.append({"cable": i + 1, "reachable": False})
            continue
        x = np.linspace(cr.x_min[i], cr.x_max[i], n_grid)
        crb = contact_crb(robot, pose, i + 1, x, f, noise=noise, es=es)
        out.append(
            {
                "cable": i + 1,
                "reachable": True,
                "x": x,
                "std_x": crb.std_x,
                "std_f": crb.std_f,
                "tau": crb.state.tau[:, i],
            }
        )
    return out


def summarise(rows: list[dict]) -> dict:
    """Worst case over the band and fraction observable from one sample."""
    target = X_TOL / Z95
    sx = np.concatenate([r["std_x"] for r in rows if r["reachable"]])
    sf = np.concatenate([r["std_f"] for r in rows if r["reachable"]])
    return {
        "std_x_min": float(sx.min()),
        "std_x_median": float(np.median(sx)),
        "std_x_max": float(sx.max()),
        "std_f_min": float(sf.min()),
        "std_f_median": float(np.median(sf)),
        "std_f_max": float(sf.max()),
        "fraction_observable_one_sample": float(np.mean(sx <= target)),
        "samples_needed_max": math.ceil((sx.max() / target) ** 2),
        "samples_needed_median": math.ceil((np.median(sx) / target) ** 2),
        "n_points": int(sx.size),
    }


def confidence_campaign(robot, n: int = 1000) -> dict:
    """Confident-but-wrong estimates over ordinary and degenerate cases, per z.

    Cases: CRAFT at the centre (cables 1, 4, 6); a 9th cable 3.6 cm from cable 1 and
    parallel to it (cable 1); 0.01 m inside the SFW boundary along +x (cables 1, 5: two
    cables near 0 N) and below its top (cable 3: one cable at 80 N); x in {0.002, 0.3,
    0.6, 0.8, 0.9, 0.95, 0.999}, f in {2, 5, 10, 20, 30} N, 1 or 16 averaged samples;
    n draws each, uniform tension noise, Gaussian path-length noise. "Wrong": |x - x_true|
    > 0.1 or |f - f_true| > f_adm / 4.
    """
    centre = np.array([1.9, 2.1, 1.3, 0.0, 0.0, 0.0])
    a = np.vstack([robot.a, robot.a[0] + [0.03, 0.02, 0.0]])
    b = np.vstack([robot.b, robot.b[0] + [0.03, 0.02, 0.0]])
    par = replace(robot, a=a, b=b, drive=None, name="craft-parallel", t_min=0.0, t_max=80.0)
    edge_x = np.array([3.36, 2.1, 1.3, 0.0, 0.0, 0.0])
    edge_top = np.array([1.9, 2.1, 2.37, 0.0, 0.0, 0.0])
    groups = (
        ("ordinary", robot, centre, (1, 4, 6)),
        ("parallel cable", par, centre, (1,)),
        ("SFW boundary, slack side", robot, edge_x, (1, 5)),
        ("SFW boundary, top", robot, edge_top, (3,)),
    )
    zs = (3.0, 4.0, 5.0)
    out = {"n_per_case": n, "z": list(zs), "groups": []}
    for name, rob, pose, cables in groups:
        counts = {z: [0, 0] for z in zs}
        draws = 0
        for c in cables:
            for x in (0.002, 0.3, 0.6, 0.8, 0.9, 0.95, 0.999):
                for f in (2.0, 5.0, 10.0, 20.0, 30.0):
                    for avg in (1, 16):
                        noise = SensorNoise.for_robot(rob).averaged(avg)
                        state = contact_state(rob, pose, c, x, f)
                        rng = np.random.default_rng(1)
                        s = float(noise.tension_std)
                        tau = state.tau + rng.uniform(-s * 3**0.5, s * 3**0.5, (n, rob.m))
                        sig_l = float(noise.length_std(state.path_length, s))
                        lengths = np.repeat(state.lengths[None], n, 0)
                        lengths[:, c - 1] += rng.normal(0, sig_l, n)
                        draws += n
                        for z in zs:
                            est = estimate_contact(rob, pose, tau, lengths, c, noise=noise, z=z)
                            wrong = ~(np.abs(est.x - x) <= est.x_tol) | ~(
                                np.abs(est.f - f) <= est.f_tol
                            )
                            counts[z][0] += int(est.confident.sum())
                            counts[z][1] += int((est.confident & wrong).sum())
        out["groups"].append(
            {
                "name": name,
                "draws": draws,
                "confident": [counts[z][0] for z in zs],
                "confident_wrong": [counts[z][1] for z in zs],
            }
        )
    return out


def main(out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot("craft")
    f_adm = admissible_force(cable_diameter=robot.cable.diameter)
    f = 0.5 * f_adm
    noise = SensorNoise.for_robot(robot)
    poses = circle_poses(robot)
    target = X_TOL / Z95

    centre = band_bounds(robot, poses[0], noise, f)
    per_pose = [summarise(band_bounds(robot, p, noise, f)) for p in poses]
    ring = summarise([r for p in poses for r in band_bounds(robot, p, noise, f)])
    worst = max(s["std_x_max"] for s in per_pose)
    # the tension noise that makes every point observable from one sample: the bound is
    # proportional to sigma_tau (the quantisation term is negligible; checked below)
    factor = worst / target
    better = SensorNoise.for_robot(robot, tension_std=noise.tension_std / factor)
    check = summarise([r for p in poses for r in band_bounds(robot, p, better, f)])
    stiff_noise = SensorNoise.for_robot(robot, es=robot.cable.es_axial)
    stiff = summarise(
        [r for p in poses for r in band_bounds(robot, p, stiff_noise, f, es=robot.cable.es_axial)]
    )

    fig = Figure(figsize=(12, 4.2), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(1, 3)
    for r in centre:
        if not r["reachable"]:
            continue
        color = f"C{r['cable'] - 1}"
        ax1.semilogy(r["x"], r["std_x"], color=color, label=f"cable {r['cable']}")
        ax2.semilogy(r["x"], np.maximum((r["std_x"] / target) ** 2, 1.0), color=color)
        ax3.plot(r["x"], r["std_f"], color=color)
    ax1.axhline(target, color="k", ls="--", lw=1, label="0.1 / 1.96")
    ax1.set_xlabel("contact fraction x (0: exit point, 1: platform anchor)")
    ax1.set_ylabel("bound on std(x), one sample [-]")
    ax1.set_title(f"position, f = f_adm/2 = {f:.2f} N")
    ax1.legend(fontsize=7, ncol=2)
    ax2.set_xlabel("contact fraction x")
    ax2.set_ylabel("samples averaged for +/-0.1 at 95 % [ms at 1 kHz]")
    ax2.set_title("window needed")
    ax3.axhline(0.25 * f_adm / 3, color="k", ls="--", lw=1, label="f_adm/4 at 3 std")
    ax3.set_xlabel("contact fraction x")
    ax3.set_ylabel("bound on std(f), one sample [N]")
    ax3.set_title("force")
    ax3.legend(fontsize=7)
    fig.suptitle(
        "CRAFT, centre pose, reachable band 0.5-2.0 m; tension noise +/-2 N uniform, ES = 625 N"
    )
    save_figure(fig, out / "contact_localisation.png")

    result = {
        "f_adm": f_adm,
        "force": f,
        "tension_std": float(noise.tension_std),
        "encoder_step": noise.encoder_step,
        "es": noise.es,
        "target_std_x": target,
        "poses": poses.tolist(),
        "centre": {
            "summary": summarise(centre),
            "per_cable": [
                {
                    "cable": r["cable"],
                    "x_range": [float(r["x"][0]), float(r["x"][-1])],
                    "std_x_at_ends": [float(r["std_x"][0]), float(r["std_x"][-1])],
                    "std_x_max": float(r["std_x"].max()),
                    "std_f_max": float(r["std_f"].max()),
                    "samples_needed_max": math.ceil((r["std_x"].max() / target) ** 2),
                    "tension_range": [float(r["tau"].min()), float(r["tau"].max())],
                }
                for r in centre
                if r["reachable"]
            ],
        },
        "per_pose": per_pose,
        "all_poses": ring,
        "single_sample_tension_std_needed": float(better.tension_std),
        "single_sample_check": check,
        "es_axial_1e4": stiff,
        "confidence_campaign": confidence_campaign(robot),
    }
    cdpr_io.write_json(out / "contact_localisation.json", result)
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    res = main(parser.parse_args().out)
    keys = ("all_poses", "single_sample_tension_std_needed", "single_sample_check", "es_axial_1e4")
    keys += ("confidence_campaign",)
    print(json.dumps({k: res[k] for k in keys}, indent=1))
    print(json.dumps(res["centre"], indent=1))
