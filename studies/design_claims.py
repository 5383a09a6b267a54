"""Check the CRAFT frame study's claims at fine steps (issue 23 §1).

docs/design.md concluded from 0.1 and 0.2 m grids that CRAFT-like frames have no
release-safe pose and no pose where 7 cables are releasable. A grid count of 0 is
sampling evidence only: a set thinner than the step falls between the points. This
script looks at the *margins* instead, whose sign decides membership (a point is in a
set when its margin is >= -tol, docs/workspace.md):

* release-safe: the least of the rsfw_k margins (every cable releasable);
* >= r releasable cables: the (m - r + 1)-th least rsfw_k margin (at most m - r
  cables not releasable), r = 7 and 6;

and reports, per robot and step, the largest margin over the grid, where it is, how
many points have each set, and the largest change of that margin between two
neighbouring points along z (the fastest axis of the grid's flat order; an estimate of
how much the margin can rise between samples, over the pairs with a margin within
``NEAR`` of 0: if the largest sampled margin is below
minus that change, no pose between the points reaches 0 either, unless the margin
has a narrow spike).

Robots: CRAFT, the study's best design (docs/design.md: ``z_odd`` = 1.73 m, ``z_even`` =
2.47 m, ``along_x`` = 1.11 m, ``along_y`` = -0.12 m), and ``--designs`` Sobol designs of
``studies/design_craft.toml`` at ``--design-step``. Every point is classified (uniform
grids, chunk by chunk: no per-point storage, so 0.01 m fits in memory). Usage::

    python3 studies/design_claims.py [--steps 0.04 0.02 0.01] [--designs 32]
        [--design-step 0.05] [--out out/design_claims.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws.design import load_spec, sample_designs
from cdpr_ws.feasibility import FEAS_TOL, classify_set
from cdpr_ws.model import use_parametric_model
from cdpr_ws.workspace import Grid

SPEC = Path(__file__).with_name("design_craft.toml")
BEST = {"z_odd": 1.73, "z_even": 2.47, "along_x": 1.11, "along_y": -0.12}
CHUNK = 1 << 15
NEAR = 10.0
"""Neighbour changes are taken over the pairs with a margin >= -NEAR [N]: near the
level 0, where they bound how far a margin can rise between two samples."""


def scan(robot, grid: Grid) -> dict:
    """Largest margins and set counts of the release sets over ``grid``."""
    m = robot.m
    names = {"release_safe": 0, "releasable_ge_7": 1, "releasable_ge_6": 2}
    best = {k: -np.inf for k in names}
    where = {k: None for k in names}
    jump = {k: 0.0 for k in names}
    counts = {k: 0 for k in (*names, "sfw")}
    nz = grid.shape[2]
    t0 = time.perf_counter()
    # whole z-columns per chunk, so consecutive points are z-neighbours
    chunk = max(nz, (CHUNK // nz) * nz)
    for start in range(0, grid.n_points, chunk):
        stop = min(start + chunk, grid.n_points)
        pos = grid.positions(start, stop)
        res = classify_set(robot, pos, release_map=False)
        ordered = np.sort(res.margin_rsfw, axis=1)  # rsfw_k margins, least first
        counts["sfw"] += int(np.count_nonzero(res.margin_sfw >= -FEAS_TOL))
        for name, q in names.items():
            v = ordered[:, q]
            counts[name] += int(np.count_nonzero(v >= -FEAS_TOL))
            i = int(np.argmax(v))
            if v[i] > best[name]:
                best[name], where[name] = float(v[i]), pos[i].round(4).tolist()
            col = v.reshape(-1, nz)
            with np.errstate(invalid="ignore"):
                d = np.abs(np.diff(col, axis=1))
                near = np.fmax(col[:, 1:], col[:, :-1]) >= -NEAR  # pairs near the level 0
            d = d[np.isfinite(d) & near]
            if d.size:
                jump[name] = max(jump[name], float(d.max()))
    return {
        "step": grid.step,
        "points": grid.n_points,
        "counts": counts,
        "max_margin": best,
        "argmax": where,
        "max_neighbour_change": jump,
        "seconds": time.perf_counter() - t0,
        "m": m,
    }


def zoom(robot, start, q: int, half: float = 0.08, rounds: int = 4) -> dict:
    """The largest q-th least rsfw margin near ``start`` [m]: a 41^3 grid in a cube of
    half-width ``half`` about the best point so far, shrunk 4x per round, then
    Nelder-Mead from the best point; returns the value and where."""
    from scipy.optimize import minimize

    def margins(pos: np.ndarray) -> np.ndarray:
        res = classify_set(robot, np.atleast_2d(pos), release_map=False)
        return np.sort(res.margin_rsfw, axis=1)[:, q]

    best = np.asarray(start, dtype=float)
    value = float(margins(best)[0])
    for _ in range(rounds):
        axes = [np.linspace(c - half, c + half, 41) for c in best]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        pts[:, 2] = np.maximum(pts[:, 2], 0.0)  # the box starts at the ground
        v = margins(pts)
        i = int(np.argmax(v))
        if v[i] > value:
            best, value = pts[i], float(v[i])
        half /= 4.0
    opt = minimize(
        lambda p: -float(margins(p)[0]),
        best,
        method="Nelder-Mead",
        options={"xatol": 1e-6, "fatol": 1e-9, "maxiter": 2000},
    )
    if -opt.fun > value:
        best, value = opt.x, float(-opt.fun)
    return {"max_margin": value, "at": np.round(best, 5).tolist()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=float, nargs="+", default=[0.04, 0.02, 0.01])
    parser.add_argument("--designs", type=int, default=32)
    parser.add_argument("--design-step", type=float, default=0.05)
    parser.add_argument("--out", default="out/design_claims.json")
    args = parser.parse_args()
    spec = load_spec(SPEC)
    craft = load_robot("craft")
    best = spec.robot(BEST)
    use_parametric_model(best)
    out: dict = {"load_average_start": os.getloadavg()[0], "robots": {}}
    for name, robot in (("craft", craft), ("best", best)):
        for step in args.steps:
            grid = Grid(spec.grid.box_min, spec.grid.box_max, step)
            r = scan(robot, grid)
            out["robots"].setdefault(name, []).append(r)
            print(name, json.dumps(r), flush=True)
    designs = sample_designs(spec, "sobol", args.designs, seed=5)
    rows = []
    for values in designs:
        robot = spec.robot(values)
        use_parametric_model(robot)
        grid = Grid(spec.grid.box_min, spec.grid.box_max, args.design_step)
        r = scan(robot, grid)
        r["values"] = values
        rows.append(r)
        print("design", json.dumps(r), flush=True)
    out["designs"] = rows
    out["load_average_end"] = os.getloadavg()[0]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1), encoding="utf-8")
    for name, runs in out["robots"].items():
        for r in runs:
            print(
                f"{name} step {r['step']:g} m ({r['points']:,} points, {r['seconds']:.0f} s): "
                + ", ".join(
                    f"{k}: {r['counts'][k]} points, max margin {r['max_margin'][k]:.3f} N "
                    f"(neighbour change <= {r['max_neighbour_change'][k]:.3f} N)"
                    for k in r["max_margin"]
                )
            )
    for k in ("release_safe", "releasable_ge_7", "releasable_ge_6"):
        vals = [r["max_margin"][k] for r in rows]
        pos = sum(r["counts"][k] > 0 for r in rows)
        print(
            f"{len(rows)} Sobol designs at {args.design_step:g} m, {k}: {pos} with a point; "
            f"largest max margin {max(vals):.3f} N"
        )


if __name__ == "__main__":
    main()
