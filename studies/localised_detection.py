"""The ``localised`` detector against the band and mid-point rules on the realistic plant
(issue 16 §3).

Every run uses the ``realistic`` mismatch preset (docs/simulation.md#mismatch: payload
+20 %, +/-1 N bias per cable, 2 ms delay, 0.05 N quantisation, ES +/-30 % per cable,
friction x2; the per-cable draws from each run's seed), the paper circle
(cdpr_ws.experiments.Bench: radius 0.5 m, period 10 s, 1.5 s ramps). Contact i is on cable
1 + i mod 8; blocks of 8 alternate between impacts (half-sine, 0.15-0.5 s) and slow
presses (:class:`cdpr_ws.sim.HandTrapezoid`: a smooth rise over 0.4-1.5 s, held 0.3 s,
released over 0.2 s); the peak hand force is drawn
uniformly in 0.2-2 f_adm, the contact fraction uniformly over the cable's
human-reachable band at the contact pose (z in 0.5-2.0 m), the start 0.3-1.5 s after the
end of the start ramp.

One plant run per contact feeds the three rules. The controller runs with the
``monitor`` reaction (a flag changes nothing), so up to the first flag every rule sees
exactly the signals it would see in its own closed loop: a rule's first flag is where its
own run would have stopped, and the signals after it are not used. ``localised`` runs in
the loop (``ControllerConfig(detector="localised")``); the band rule (``tolerant``,
thresholds of the worst position over the reachable band) and the mid-point rule
(``tolerant``, the paper's mid-point model) are replayed causally from the recorded
measured tensions and feed-forward tensions, each with its own model-error estimate
started from the run's first sample, as in its own loop
(:meth:`cdpr_ws.detection.CollisionDetector.run` steps a fresh copy). The replayed band
rule must equal the band detector inside ``localised``; each row records whether it does.

Shards (``--shard i --shards n``) run side by side, each writing ``shard<i>.json`` every
few runs, so an interrupted run keeps what it has. ``--report`` merges the shards and
writes ``summary.json``, ``table.md`` and ``roc.png`` (flag rate against the true peak
force per rule).

Usage::

    python3 studies/localised_detection.py --runs 1000 --shard 0 --shards 2 &
    python3 studies/localised_detection.py --runs 1000 --shard 1 --shards 2 &
    python3 studies/localised_detection.py --report
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from cdpr_ws.collision import contact_ranges
from cdpr_ws.detection import CollisionDetector
from cdpr_ws.experiments import Bench, BenchConfig
from cdpr_ws.io import atomic_open
from cdpr_ws.robot import load_robot
from cdpr_ws.sim import Contact, HalfSine, HandTrapezoid, PlantConfig, mismatch_preset, simulate

Z_BAND = (0.5, 2.0)
RULES = ("localised", "band", "mid")
PEAK_RANGE = (0.2, 2.0)  # peak hand force / f_adm


def _bench() -> Bench:
    plant = replace(PlantConfig(), **mismatch_preset("realistic"))
    return Bench(load_robot("craft"), BenchConfig(detector="localised", plant=plant))


def _progress(done: int, n: int, t0: float, label: str) -> None:
    bar = "#" * (30 * done // max(n, 1))
    eta = (time.time() - t0) / max(done, 1) * (n - done)
    print(f"\r{label} [{bar:<30}] {done}/{n} eta {eta:5.0f} s", end="", file=sys.stderr)
    if done == n:
        print(file=sys.stderr)


def _f(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def draw_contact(bench: Bench, i: int, seed: int) -> dict:
    """Contact i of the campaign (module docstring): its parameters, or the reason it is
    excluded."""
    robot = bench.robot
    circle = bench.circle
    cable = 1 + i % robot.m
    kind = "impact" if (i // robot.m) % 2 == 0 else "press"
    rng = np.random.default_rng([seed, 0x10C, i])
    t_c = float(circle.ramp + rng.uniform(0.3, 1.5))
    pose = circle.sample(t_c)[0]
    cr = contact_ranges(robot, pose, z_band=Z_BAND)
    k = cable - 1
    ratio = float(rng.uniform(*PEAK_RANGE))
    u_x = float(rng.uniform())
    shape = float(rng.uniform(0.15, 0.5) if kind == "impact" else rng.uniform(0.4, 1.5))
    out = {"i": i, "seed": seed, "cable": cable, "kind": kind, "t_contact_s": t_c}
    out["peak_ratio"] = ratio
    if not cr.reachable[k]:
        out["excluded"] = "cable not in the reachable band at the contact pose"
        return out
    x = float(cr.x_min[k] + u_x * (cr.x_max[k] - cr.x_min[k]))
    peak = ratio * bench.f_adm
    if kind == "impact":
        profile = HalfSine(peak, shape, t0=t_c)
    else:
        profile = HandTrapezoid(peak, t0=t_c, rise=shape, hold=0.3, fall=0.2)
    out.update(x=x, peak_N=peak, shape_s=shape, profile=profile)
    return out


def _rule_row(t_det: float, t: np.ndarray, f: np.ndarray, t_c: float, t_adm: float) -> dict:
    if not math.isfinite(t_det):
        return {"flagged": False}
    i = int(np.searchsorted(t, t_det - 1e-9))
    return {
        "flagged": True,
        "t_detect_s": float(t_det),
        "before_contact": bool(t_det < t_c),
        "hand_force_at_flag_N": float(f[min(i, f.size - 1)]),
        "after_contact_s": float(t_det - t_c),
        "after_f_adm_s": _f(t_det - t_adm),
    }


def run_contact(bench: Bench, mid: CollisionDetector, i: int, seed: int) -> dict:
    """One contact (module docstring), as a JSON row."""
    c = draw_contact(bench, i, seed)
    if "excluded" in c:
        return c
    profile = c.pop("profile")
    robot = bench.robot
    ctrl = bench.controller(bench.circle, "monitor", ("circle", "monitor"))
    contact = Contact(c["cable"], c["x"], profile, mode="force")
    res = simulate(
        robot,
        ctrl,
        profile.end + 0.3,
        plant=bench.plant(ctrl.winch),
        contacts=[contact],
        seed=seed,
    )
    k = c["cable"] - 1
    f = res.hand_force[:, k]
    f_adm = bench.f_adm
    above = np.flatnonzero(f > f_adm)
    t_adm = float(res.t[above[0]]) if above.size else math.nan
    c.update(
        max_hand_force_N=float(f.max()),
        true_ratio=float(f.max() / f_adm),
        t_cross_f_adm_s=_f(t_adm),
        time_above_f_adm_s=float(above.size * ctrl.config.dt),
        stop=res.stop_reason,
    )
    loc = ctrl.detector
    t_loc = math.nan if res.detection_time is None else float(res.detection_time)
    band = loc.band.run(res.tau_measured, res.tau_ff, res.t)
    midr = mid.run(res.tau_measured, res.tau_ff, res.t)
    c["rules"] = {
        "localised": _rule_row(t_loc, res.t, f, c["t_contact_s"], t_adm),
        "band": _rule_row(band.t_col, res.t, f, c["t_contact_s"], t_adm),
        "mid": _rule_row(midr.t_col, res.t, f, c["t_contact_s"], t_adm),
    }
    # the band detector inside localised saw the same samples as the replay
    inner, replay = float(loc.band.t_col), float(band.t_col)
    c["band_replay_equal"] = bool(inner == replay or (math.isnan(inner) and math.isnan(replay)))
    c["rebuilds"] = int(loc.rebuilds)
    st = res.step_times
    c["step_p99_us"] = float(np.percentile(st, 99) * 1e6)
    c["step_max_us"] = float(st.max() * 1e6)
    c["rtf"] = _f(res.real_time_factor)
    return c


def run_shard(out_dir: Path, runs: int, seed0: int, shard: int, shards: int) -> None:
    bench = _bench()
    robot = bench.robot
    mid = CollisionDetector.from_robot(
        robot, f_adm=bench.f_adm, es=bench.detector_es, filter="tolerant", contact="mid"
    )
    idx = list(range(shard, runs, shards))
    rows: list[dict] = []
    t0 = time.time()
    meta = {
        "mismatch": "realistic",
        "seed0": seed0,
        "runs": runs,
        "shard": shard,
        "shards": shards,
        "f_adm_N": bench.f_adm,
        "detector_es_N": bench.detector_es,
    }
    path = out_dir / f"shard{shard}.json"
    if path.exists():  # resume: keep the finished contacts of the same campaign
        old = json.loads(path.read_text())
        if old.get("meta") != meta:
            raise SystemExit(f"{path}: another campaign ({old.get('meta')}); use another --out")
        rows = old["rows"]
    done = len(rows)
    if rows and [r["i"] for r in rows] != idx[:done]:
        raise SystemExit(f"{path}: its contacts are not this shard's first {done}")
    for j, i in enumerate(idx[done:], start=done):
        rows.append(run_contact(bench, mid, i, seed0 + i))
        _progress(j + 1 - done, len(idx) - done, t0, f"shard {shard} (from {done})")
        if j % 5 == 4 or j == len(idx) - 1:
            with atomic_open(path, "w") as fh:
                fh.write(json.dumps({"meta": meta, "rows": rows}) + "\n")


# ------------------------------------------------------------------------- report
def _ms(v: list[float]) -> str:
    a = np.asarray(v, dtype=float) * 1e3
    if not a.size:
        return "–"
    return f"median {np.median(a):.0f}, p95 {np.percentile(a, 95):.0f}, max {a.max():.0f} ms"


def _spread(v: list[float]) -> str:
    a = np.asarray(v, dtype=float) * 1e3
    if not a.size:
        return "–"
    p5, p50, p95 = np.percentile(a, [5, 50, 95])
    return f"{p50:.0f} [{p5:.0f}, {p95:.0f}] ms ({a.size})"


def load_rows(out_dir: Path) -> tuple[list[dict], dict]:
    rows, meta = [], {}
    for p in sorted(out_dir.glob("shard*.json")):
        d = json.loads(p.read_text())
        rows += d["rows"]
        meta = d["meta"]
    rows.sort(key=lambda r: r["i"])
    return rows, meta


def release_start(r: dict) -> float:
    """When the hand starts to let go [s]: the half-sine's peak, the end of the hold."""
    if r["kind"] == "impact":
        return r["t_contact_s"] + 0.5 * r["shape_s"]
    return r["t_contact_s"] + r["shape_s"] + 0.3


def summarise(rows: list[dict]) -> dict:
    """The campaign's figures, per rule, each with its n and the exclusions."""
    ran = [r for r in rows if "excluded" not in r]
    excluded = {}
    for r in rows:
        if "excluded" in r:
            excluded[r["excluded"]] = excluded.get(r["excluded"], 0) + 1
    out: dict = {"contacts": len(rows), "ran": len(ran), "excluded": excluded, "rules": {}}
    for rule in RULES:
        early = [r for r in ran if r["rules"][rule].get("before_contact")]
        valid = [r for r in ran if not r["rules"][rule].get("before_contact")]
        danger = [r for r in valid if r["true_ratio"] > 1.0]
        light = [r for r in valid if r["true_ratio"] < 0.5]
        mid_band = [r for r in valid if 0.5 <= r["true_ratio"] <= 1.0]
        missed = [r for r in danger if not r["rules"][rule]["flagged"]]
        nuisance = [r for r in light if r["rules"][rule]["flagged"]]
        rt = [
            r["rules"][rule]["after_f_adm_s"]
            for r in danger
            if r["rules"][rule]["flagged"] and r["rules"][rule]["after_f_adm_s"] is not None
        ]
        late = [x for x in rt if x > 0]
        out["rules"][rule] = {
            "n": len(valid),
            "excluded_flag_before_contact": len(early),
            "dangerous": len(danger),
            "missed": len(missed),
            "missed_runs": [(r["i"], r["seed"]) for r in missed],
            "light": len(light),
            "light_flagged": len(nuisance),
            "between": len(mid_band),
            "between_flagged": sum(1 for r in mid_band if r["rules"][rule]["flagged"]),
            "reaction_after_f_adm_s": rt,
            "flagged_after_f_adm": len(late),
            "light_flagged_by_kind": {
                kind: [
                    sum(1 for r in nuisance if r["kind"] == kind),
                    sum(1 for r in light if r["kind"] == kind),
                ]
                for kind in ("impact", "press")
            },
            "light_flagged_while_letting_go": sum(
                1 for r in nuisance if r["rules"][rule]["t_detect_s"] >= release_start(r)
            ),
            "max_force_at_flag_dangerous_N": max(
                (
                    r["rules"][rule]["hand_force_at_flag_N"]
                    for r in danger
                    if r["rules"][rule]["flagged"]
                ),
                default=None,
            ),
        }
    return out


def table(summary: dict, meta: dict) -> str:
    s = summary
    ex = "; ".join(f"{n} {why}" for why, n in s["excluded"].items()) or "none"
    lines = [
        f"{s['contacts']} contacts drawn, {s['ran']} run (excluded: {ex}); realistic "
        f"mismatch, f_adm = {meta.get('f_adm_N', 0):.2f} N.",
        "",
        "| rule | n | misses, peak > f_adm | flags, peak < 0.5 f_adm (nuisance) | "
        "flags, peak 0.5–1 f_adm | flag after the force crossed f_adm (dangerous, flagged) | "
        "reaction t_flag − t(f > f_adm), dangerous: median [p5, p95] (n) | "
        "hand force at the flag, dangerous, max | excluded: flag before the contact |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for rule in RULES:
        r = s["rules"][rule]
        pct = 100.0 * r["light_flagged"] / r["light"] if r["light"] else math.nan
        fmax = r["max_force_at_flag_dangerous_N"]
        lines.append(
            f"| {rule} | {r['n']} | {r['missed']} of {r['dangerous']} | "
            f"{r['light_flagged']} of {r['light']} ({pct:.0f} %) | "
            f"{r['between_flagged']} of {r['between']} | "
            f"{r['flagged_after_f_adm']} of {len(r['reaction_after_f_adm_s'])}: "
            f"{_ms([v for v in r['reaction_after_f_adm_s'] if v > 0])} | "
            f"{_spread(r['reaction_after_f_adm_s'])} | "
            f"{'–' if fmax is None else f'{fmax:.1f} N'} | "
            f"{r['excluded_flag_before_contact']} |"
        )
    lines.append("")
    lines.append(
        "| rule | nuisance flags: impacts | nuisance flags: presses | nuisance flags once the "
        "hand lets go (after the peak) |"
    )
    lines.append("|---|---|---|---|")
    for rule in RULES:
        r = s["rules"][rule]
        by = r["light_flagged_by_kind"]
        lines.append(
            f"| {rule} | {by['impact'][0]} of {by['impact'][1]} | "
            f"{by['press'][0]} of {by['press'][1]} | "
            f"{r['light_flagged_while_letting_go']} of {r['light_flagged']} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> dict:
    """Flag rate against the true peak hand force / f_adm, per rule (the numbers it
    plots are returned)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.linspace(0.2, 2.2, 11)
    centres = 0.5 * (edges[:-1] + edges[1:])
    data: dict = {"edges": edges.tolist(), "rules": {}}
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    styles = {"localised": "o-", "band": "s--", "mid": "^:"}
    for rule in RULES:
        valid = [
            r for r in rows if "excluded" not in r and not r["rules"][rule].get("before_contact")
        ]
        ratio = np.array([r["true_ratio"] for r in valid])
        flag = np.array([r["rules"][rule]["flagged"] for r in valid])
        rate, n = [], []
        for lo, hi in itertools.pairwise(edges):
            sel = (ratio >= lo) & (ratio < hi)
            n.append(int(sel.sum()))
            rate.append(float(flag[sel].mean()) if sel.any() else math.nan)
        data["rules"][rule] = {"rate": rate, "n": n}
        ax.plot(centres, rate, styles[rule], label=rule)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.axvline(0.5, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("true peak hand force / f_adm")
    ax.set_ylabel("fraction of contacts flagged")
    ax.set_ylim(-0.03, 1.03)
    ax.legend(loc="lower right")
    ax.set_title("realistic plant: flag rate by peak force")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return data


def report(out_dir: Path) -> str:
    rows, meta = load_rows(out_dir)
    s = summarise(rows)
    s["roc"] = plot(rows, out_dir / "roc.png")
    ran = [r for r in rows if "excluded" not in r]
    s["band_replay_equal"] = sum(1 for r in ran if r["band_replay_equal"])
    s["step_p99_us_median"] = float(np.median([r["step_p99_us"] for r in ran])) if ran else None
    s["step_max_us_max"] = float(max(r["step_max_us"] for r in ran)) if ran else None
    text = table(s, meta)
    (out_dir / "summary.json").write_text(json.dumps({"meta": meta, "summary": s}, indent=1))
    (out_dir / "table.md").write_text(text + "\n")
    return text


def main(argv: list[str] | None = None) -> int:
    """Run one shard, or print the report; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--shard", type=int, default=0)
    parser.add_argument("--shards", type=int, default=1)
    parser.add_argument("--report", action="store_true")
    parser.add_argument("--out", default="out/localised_detection")
    args = parser.parse_args(argv)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.report:
        print(report(out_dir))
        return 0
    run_shard(out_dir, args.runs, args.seed, args.shard, args.shards)
    return 0


if __name__ == "__main__":
    sys.exit(main())
