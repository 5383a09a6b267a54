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

Robots: CRAFT, the study's best design (docs/design-evidence.md, after the TPE run:
``z_odd`` = 1.80 m, ``z_even`` = 2.53 m, ``along_x`` = 1.09 m, ``along_y`` = -0.28 m, as
printed there, to 2 decimals), and ``--designs`` Sobol designs of
``studies/design_craft.toml`` at ``--design-step``. Every point is classified (uniform
grids, chunk by chunk: no per-point storage, so 0.01 m fits in memory). At the finest
step, a local search (``zoom``) from each set's best grid point gives the largest margin
near it between the grid points.

``--docs`` writes the tables into docs/design-evidence.md between the
``design-claims`` markers (from this run, or with ``--from-json`` from a saved run's
JSON, without recomputing). Usage::

    python3 studies/design_claims.py [--steps 0.04 0.02 0.01] [--designs 32]
        [--design-step 0.05] [--out out/design_claims.json] [--docs] [--from-json PATH]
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
BEST = {"z_odd": 1.80, "z_even": 2.53, "along_x": 1.09, "along_y": -0.28}
DOCS = Path(__file__).resolve().parent.parent / "docs" / "design-evidence.md"
START, END = "<!-- design-claims:start -->", "<!-- design-claims:end -->"
SETS = {"release_safe": 0, "releasable_ge_7": 1, "releasable_ge_6": 2}
"""Each set and the index q of the rsfw_k margin (least first) that decides it."""
CHUNK = 1 << 15
NEAR = 10.0
"""Neighbour changes are taken over the pairs with a margin >= -NEAR [N]: near the
level 0, where they bound how far a margin can rise between two samples."""


def scan(robot, grid: Grid) -> dict:
    """Largest margins and set counts of the release sets over ``grid``."""
    m = robot.m
    names = SETS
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


def _lp(W, w, lo, hi, shrink) -> float:
    """max s: W tau = -w, lo + shrink s <= tau <= hi - shrink s (-inf if infeasible)."""
    from scipy.optimize import linprog

    m = W.shape[1]
    res = linprog(
        np.r_[np.zeros(m), -1.0],
        A_ub=np.block([[np.eye(m), shrink[:, None]], [-np.eye(m), shrink[:, None]]]),
        b_ub=np.r_[hi, -lo],
        A_eq=np.hstack([W, np.zeros((6, 1))]),
        b_eq=-w,
        bounds=[(None, None)] * m + [(None, float(hi.max()))],
        method="highs",
    )
    return -res.fun if res.status == 0 else -np.inf


def lp_margin(robot, p, q: int) -> float:
    """The q-th least rsfw_k margin [N] at the level pose ``p`` by LPs built from the
    definition (W from the exit and anchor points, gravity at the centre of mass), not
    through the code's statics: the independent check of ``zoom``'s value."""
    p = np.asarray(p, dtype=float)
    rel = robot.a - (p + robot.b)
    u = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    W = np.vstack([u.T, np.cross(robot.b, u).T])
    f = np.array([0.0, 0.0, -robot.mass * robot.gravity])
    w = np.concatenate([f, np.cross(robot.com, f)])
    lo, hi = np.asarray(robot.t_min, float), np.asarray(robot.t_max, float)
    sfw = _lp(W, w, lo, hi, np.ones(robot.m))
    margins = []
    for k in range(robot.m):
        lk, hk, sk = lo.copy(), hi.copy(), np.ones(robot.m)
        lk[k] = hk[k] = sk[k] = 0.0
        margins.append(min(_lp(W, w, lk, hk, sk), sfw))
    return float(np.sort(margins)[q])


def add_lp(out: dict) -> None:
    """Each local search's point checked by ``lp_margin`` (where the JSON lacks it)."""
    spec = load_spec(SPEC)
    robots = {"craft": load_robot("craft"), "best": spec.robot(out["best_values"])}
    cases = [(robots[n], r) for n, runs in out["robots"].items() for r in runs]
    cases += [(spec.robot(r["values"]), r) for r in out["designs"]]
    for robot, r in cases:
        for k, z in r.get("zoom", {}).items():
            if "lp" not in z:
                z["lp"] = lp_margin(robot, z["at"], SETS[k])


LABELS = {
    "release_safe": "release-safe",
    "releasable_ge_7": "≥ 7 releasable",
    "releasable_ge_6": "≥ 6 releasable",
}


def run(args) -> dict:
    spec = load_spec(SPEC)
    craft = load_robot("craft")
    best = spec.robot(BEST)
    use_parametric_model(best)
    out: dict = {"load_average_start": os.getloadavg()[0], "robots": {}, "best_values": BEST}
    finest = min(args.steps)
    for name, robot in (("craft", craft), ("best", best)):
        for step in args.steps:
            grid = Grid(spec.grid.box_min, spec.grid.box_max, step)
            r = scan(robot, grid)
            if step == finest:  # between the grid points, near each set's best one
                r["zoom"] = {k: zoom(robot, r["argmax"][k], q) for k, q in SETS.items()}
            out["robots"].setdefault(name, []).append(r)
            print(name, json.dumps(r), flush=True)
    designs = sample_designs(spec, "sobol", args.designs, seed=5)
    rows = []
    for values in designs:
        robot = spec.robot(values)
        use_parametric_model(robot)
        grid = Grid(spec.grid.box_min, spec.grid.box_max, args.design_step)
        r = scan(robot, grid)
        r["zoom"] = {k: zoom(robot, r["argmax"][k], q) for k, q in SETS.items()}
        r["values"] = values
        rows.append(r)
        print("design", json.dumps(r), flush=True)
    out["designs"] = rows
    out["design_step"] = args.design_step
    out["load_average_end"] = os.getloadavg()[0]
    return out


def _vol(count: int, step: float) -> str:
    return f"{count:,} ({count * step**3:.4g} m³)" if count else "0"


def markdown(out: dict, command: str) -> str:
    """The block of docs/design-evidence.md between the design-claims markers."""
    lines = [
        START,
        f"<!-- generated by studies/design_claims.py: {command} -->",
        "",
        "| robot | step [m] | grid points | set | points in the set (volume) | "
        "largest margin on the grid [N] | where [m] | largest neighbour change near 0 [N] |",
        "|---|---:|---:|---|---:|---:|---|---:|",
    ]
    names = {"craft": "CRAFT", "best": "best design"}
    for name, runs in out["robots"].items():
        for r in runs:
            lines.append(
                f"| {names[name]} | {r['step']:g} | {r['points']:,} | SFW | "
                f"{_vol(r['counts']['sfw'], r['step'])} | | | |"
            )
            for k in SETS:
                lines.append(
                    f"| {names[name]} | {r['step']:g} | {r['points']:,} | {LABELS[k]} | "
                    f"{_vol(r['counts'][k], r['step'])} | {r['max_margin'][k]:.3f} | "
                    f"{r['argmax'][k]} | {r['max_neighbour_change'][k]:.3f} |"
                )
    lines += [
        "",
        "The local search between the grid points at the finest step (41³ points about the "
        "best grid point, shrunk 4× per round for 4 rounds, then Nelder–Mead):",
        "",
        "| robot | step [m] | set | largest margin found [N] | the same by an LP [N] | "
        "at [m] (rounded to 10 µm, the LP's point) |",
        "|---|---:|---|---:|---:|---|",
    ]
    for name, runs in out["robots"].items():
        for r in runs:
            for k, z in r.get("zoom", {}).items():
                lines.append(
                    f"| {names[name]} | {r['step']:g} | {LABELS[k]} | {z['max_margin']:.4f} | "
                    f"{z['lp']:.4f} | {z['at']} |"
                )
    rows = out["designs"]
    if rows:
        lines += [
            "",
            f"{len(rows)} Sobol designs of `studies/design_craft.toml` (seed 5) at "
            f"{out['design_step']:g} m:",
            "",
            "| set | designs with a grid point in it | largest margin on the grids [N] | "
            "points in the set, largest over the designs | designs whose local search "
            "finds a margin >= 0 (by the LP) | largest margin found [N] (by the LP) |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for k in SETS:
            found = [r["zoom"][k]["max_margin"] for r in rows]
            lp = [r["zoom"][k]["lp"] for r in rows]
            lines.append(
                f"| {LABELS[k]} | {sum(r['counts'][k] > 0 for r in rows)} of {len(rows)} | "
                f"{max(r['max_margin'][k] for r in rows):.3f} | "
                f"{max(r['counts'][k] for r in rows):,} | "
                f"{sum(v >= 0 for v in found)} ({sum(v >= 0 for v in lp)}) of {len(rows)} | "
                f"{max(found):.4f} ({max(lp):.4f}) |"
            )
    cases = [r for runs in out["robots"].values() for r in runs] + rows
    zooms = [z for r in cases for z in r.get("zoom", {}).values()]
    if zooms:
        diff = max(abs(z["max_margin"] - z["lp"]) for z in zooms)
        lines += [
            "",
            f"The LP against the code at the {len(zooms)} points of the local searches: "
            f"largest difference {diff:.4f} N (the points are rounded to 10 µm before the LP).",
        ]
    lines += [
        "",
        f"(Load average {out['load_average_start']:.1f} at the start, "
        f"{out['load_average_end']:.1f} at the end, 2 cores; the best design's values: "
        + ", ".join(f"`{k}` = {v:g} m" for k, v in out["best_values"].items())
        + ".)",
        END,
    ]
    return "\n".join(lines)


def write_docs(block: str, path: Path = DOCS) -> None:
    """Replace the text between the markers of ``path`` by ``block`` (temp file, rename)."""
    text = path.read_text(encoding="utf-8")
    if START not in text or END not in text:
        raise SystemExit(f"{path}: no {START} ... {END} markers")
    head, rest = text.split(START, 1)
    tail = rest.split(END, 1)[1]
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(head + block + tail, encoding="utf-8")
    os.replace(tmp, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=float, nargs="+", default=[0.04, 0.02, 0.01])
    parser.add_argument("--designs", type=int, default=32)
    parser.add_argument("--design-step", type=float, default=0.05)
    parser.add_argument("--out", default="out/design_claims.json")
    parser.add_argument("--docs", action="store_true", help="write docs/design-evidence.md")
    parser.add_argument("--from-json", help="a saved run's JSON (--out) instead of running")
    args = parser.parse_args()
    if args.from_json:
        out = json.loads(Path(args.from_json).read_text(encoding="utf-8"))
        command = out.get("command", "python3 studies/design_claims.py") + (
            f"; rendered by --from-json {args.from_json}"
        )
    else:
        out = run(args)
        steps = " ".join(f"{s:g}" for s in args.steps)
        command = (
            f"python3 studies/design_claims.py --steps {steps} --designs {args.designs} "
            f"--design-step {args.design_step:g}"
        )
        out["command"] = command
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(args.out).with_suffix(".json.tmp")
        tmp.write_text(json.dumps(out, indent=1), encoding="utf-8")
        os.replace(tmp, args.out)
    add_lp(out)
    print(markdown(out, command))
    if args.docs:
        write_docs(markdown(out, command))


if __name__ == "__main__":
    main()
