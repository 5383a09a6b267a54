"""Benchmark: the streaming collision detector - cost per update, and latency vs false alarms.

Part 1, cost (CRAFT, m = 8): microseconds per ``CollisionDetector.update`` for every
filter preset, beside two baselines measured in the same run: a straightforward
implementation (``scipy.signal.sosfilt`` called once per sample with its ``zi``, plus the
closed-form threshold, Eq. 4/7/10) and one numpy ufunc call on 8 numbers. Also the cost
of ``configure`` (rebuilding the exact-model threshold table for new contact ranges).

Part 2, detection (CRAFT, the paper's circular trajectory at z = 1.3 m): false-alarm
rate on collision-free runs and reaction time (true threshold crossing -> flag) on
crushing ramps and short impacts, per filter preset, with white and coloured sensor
noise at the paper's level (+-2 N, sigma = 0.7 N) and above. ASSUMPTIONS (not in the
paper): circle radius 0.5 m, period 8 s, quasi-static tau_ff from the tension
distribution, a model error of about 1 N, force ramps of 40 N/s, impacts 100 ms long.

Writes ``bench_detection.json`` into ``--out`` and prints Markdown tables. Usage::

    python3 studies/bench_detection.py [--quick] [--out out/bench_detection]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal
from tqdm import tqdm

from cdpr_ws import collision as col
from cdpr_ws import io as cdpr_io
from cdpr_ws import load_robot, solve_tensions
from cdpr_ws.detection import FILTERS, CollisionDetector, evaluate_detection, filter_spec

FS = 1000.0
PRESETS = ("paper", "residual", "matched", "fast", "none")


# ------------------------------------------------------------------------- cost
class NaiveDetector:
    """Baseline: sosfilt per sample (with zi) and the closed-form threshold each call."""

    def __init__(self, m: int, f_adm: float, es: float) -> None:
        self.sos = filter_spec("paper").sos()
        self.zi = np.zeros((self.sos.shape[0], 2, m))
        self.f_adm, self.es = f_adm, es
        self.flags = np.zeros(m, dtype=bool)

    def update(self, tau_m: np.ndarray, tau_ff: np.ndarray, t: float) -> np.ndarray:
        y, self.zi = signal.sosfilt(self.sos, tau_m[None, :], axis=0, zi=self.zi)
        thr = tau_ff + col.delta_tau_paper(tau_ff, self.f_adm, self.es)
        self.flags |= y[0] > thr
        return self.flags.copy()


def best_of(fn: Any, n: int, repeat: int) -> float:
    """Best mean time per call over ``repeat`` batches of ``n`` calls [us]."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def per_call_percentiles(fn: Any, n: int) -> tuple[float, float]:
    """Median and 99th percentile of single calls [us] (includes ~0.1 us timer cost)."""
    ts = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        fn()
        ts[k] = clock() - t0
    return float(np.median(ts) / 1e3), float(np.percentile(ts, 99) / 1e3)


def bench_cost(robot: Any, n: int, repeat: int) -> dict:
    m = robot.m
    rng = np.random.default_rng(0)
    tau_ff = rng.uniform(10, 60, m)
    tau_m = tau_ff + rng.normal(0, 0.7, m)
    res: dict[str, Any] = {"m": m, "calls": n, "repeat": repeat}
    a, b, c = rng.random(m), rng.random(m), np.empty(m)
    res["baseline_ufunc_us"] = best_of(lambda: np.add(a, b, out=c), n, repeat)
    naive = NaiveDetector(m, 19.95, robot.cable.es_calibrated)
    naive.update(tau_m, tau_ff, 0.0)
    res["baseline_naive_us"] = best_of(lambda: naive.update(tau_m, tau_ff, 0.0), n, repeat)
    res["presets"] = {}
    cr = col.contact_ranges(robot, np.array([1.87, 2.13, 1.3, 0, 0, 0]))
    for name in PRESETS:
        for contact_name, contact in (("mid", "mid"), ("band", cr)):
            det = CollisionDetector.from_robot(robot, filter=name, contact=contact)
            det.update(tau_m, tau_ff, 0.0)
            us = best_of(lambda det=det: det.update(tau_m, tau_ff, 0.0), n, repeat)
            p50, p99 = per_call_percentiles(lambda det=det: det.update(tau_m, tau_ff, 0.0), 10 * n)
            res["presets"][f"{name}/{contact_name}"] = {
                "us": us,
                "p50_us": p50,
                "p99_us": p99,
                "vs_naive": res["baseline_naive_us"] / us,
                "in_ufunc_calls": us / res["baseline_ufunc_us"],
            }
    det = CollisionDetector.from_robot(robot, filter="fast")
    t0 = time.perf_counter()
    reps = 5
    for _ in range(reps):
        det.configure(contact=cr)
    res["configure_exact_ms"] = (time.perf_counter() - t0) / reps * 1e3
    return res


# -------------------------------------------------------------------- detection
def circle_tensions(robot: Any, period: float = 8.0, radius: float = 0.5) -> np.ndarray:
    """Quasi-static tau_ff over one period of the circle at z = 1.3 m, (P, m) [N]."""
    n = int(period * FS)
    c = 0.5 * (robot.a[:, :2].min(axis=0) + robot.a[:, :2].max(axis=0))
    th = 2 * np.pi * np.arange(n) / n
    poses = np.column_stack(
        [c[0] + radius * np.cos(th), c[1] + radius * np.sin(th), np.full(n, 1.3), np.zeros((n, 3))]
    )
    sol = solve_tensions(robot, poses)
    if not np.all(sol.found):
        raise RuntimeError("circle leaves the feasible workspace")
    return sol.tau, poses


def sensor_noise(rng: Any, shape: tuple[int, int], sigma: float, kind: str) -> np.ndarray:
    """White Gaussian, or coloured: first-order low-pass (5 ms) noise, both of std sigma."""
    w = rng.normal(0.0, 1.0, shape)
    if kind == "white":
        return sigma * w
    a = math.exp(-1.0 / (0.005 * FS))
    y = signal.lfilter([1.0 - a], [1.0, -a], w, axis=0)
    return sigma * y / math.sqrt((1.0 - a) / (1.0 + a))


def model_error(t: np.ndarray, m: int, rng: Any, period: float) -> np.ndarray:
    """tau_true - tau_ff without contact: about 1 N, slow (ASSUMPTION)."""
    ph = rng.uniform(0, 2 * np.pi, (2, m))
    w = 2 * np.pi / period
    return 0.8 * np.sin(w * t[:, None] + ph[0]) + 0.4 * np.sin(3 * w * t[:, None] + ph[1])


def false_alarms(robot, det_kw, tau_cycle, duration, sigma, kind, seed) -> dict:
    rng = np.random.default_rng(seed)
    n = int(duration * FS)
    t = np.arange(n) / FS
    p = tau_cycle.shape[0]
    tau_ff = tau_cycle[np.arange(n) % p]
    tau_true = tau_ff + model_error(t, robot.m, rng, p / FS)
    tau_m = tau_true + sensor_noise(rng, tau_ff.shape, sigma, kind)
    out = {}
    for name in PRESETS:
        det = CollisionDetector.from_robot(robot, filter=name, **det_kw)
        ev = evaluate_detection(t, tau_true, tau_m, tau_ff, det)
        out[name] = {
            "events": int(ev.false_alarm_events.sum()),
            "per_hour": float(ev.false_alarm_events.sum()) / duration * 3600.0,
            "true_crossings": int(np.isfinite(ev.t_cross_true).sum()),
        }
    return out


def collisions(robot, det_kw, x_contact, tau_cycle, trials, sigma, kind, seed, es, f_adm) -> dict:
    """Crushing ramps (force 0 -> 2 f_adm at 40 N/s) and 100 ms impacts (peak 1.5 f_adm)."""
    rng = np.random.default_rng(seed)
    n = int(3.0 * FS)
    t = np.arange(n) / FS
    p = tau_cycle.shape[0]
    res: dict[str, dict[str, list]] = {
        name: {"ramp": [], "ramp_missed": 0, "impact": [], "impact_missed": 0, "early": 0}
        for name in PRESETS
    }
    for _ in range(trials):
        start = int(rng.integers(0, p))
        tau_ff = tau_cycle[(start + np.arange(n)) % p]
        base = tau_ff + model_error(t, robot.m, rng, p / FS)
        cable = int(rng.integers(0, robot.m))
        t0 = 1.0 + rng.uniform(0, 0.5)
        x = x_contact[cable] if np.ndim(x_contact) else x_contact
        for kind_c in ("ramp", "impact"):
            if kind_c == "ramp":
                force = np.clip(40.0 * (t - t0), 0.0, 2.0 * f_adm)
            else:
                ph = np.clip((t - t0) / 0.1, 0.0, 1.0)
                force = 1.5 * f_adm * np.sin(np.pi * ph)
            tau_true = base.copy()
            tau_true[:, cable] += col.delta_tau_exact(base[:, cable], force, es, x)
            tau_m = tau_true + sensor_noise(rng, tau_ff.shape, sigma, kind)
            for name in PRESETS:
                det = CollisionDetector.from_robot(robot, filter=name, **det_kw)
                ev = evaluate_detection(t, tau_true, tau_m, tau_ff, det)
                r = res[name]
                if not np.isfinite(ev.t_cross_true[cable]):
                    continue
                if ev.missed[cable]:
                    r[f"{kind_c}_missed"] += 1
                else:
                    r[kind_c].append(float(ev.reaction_time[cable]))
                    r["early"] += int(ev.reaction_time[cable] < 0)
    summary = {}
    for name, r in res.items():
        ramp = np.array(r["ramp"]) * 1e3
        imp = np.array(r["impact"]) * 1e3
        summary[name] = {
            "ramp_mean_ms": float(ramp.mean()) if ramp.size else None,
            "ramp_std_ms": float(ramp.std()) if ramp.size else None,
            "ramp_max_ms": float(ramp.max()) if ramp.size else None,
            "ramp_missed": r["ramp_missed"],
            "impact_mean_ms": float(imp.mean()) if imp.size else None,
            "impact_detected": int(imp.size),
            "impact_missed": r["impact_missed"],
            "early_flags": r["early"],
        }
    return summary


def bench_detection(robot: Any, quick: bool) -> dict:
    es = robot.cable.es_calibrated
    f_adm = col.admissible_force(cable_diameter=robot.cable.diameter)
    tau_cycle, poses = circle_tensions(robot)
    cr = col.contact_ranges(robot, poses).union()
    duration = 60.0 if quick else 900.0
    trials = 8 if quick else 40
    setups = {
        "mid": ({"contact": "mid"}, 0.5),
        "band": ({"contact": cr}, cr.x_worst),
    }
    noises = [(0.7, "white"), (0.7, "coloured"), (1.5, "white"), (3.0, "white")]
    out: dict[str, Any] = {
        "es": es,
        "f_adm": f_adm,
        "duration_s": duration,
        "trials": trials,
        "tau_ff_range": [float(tau_cycle.min()), float(tau_cycle.max())],
        "band_x_worst": cr.x_worst,
        "filters": {
            name: {
                "description": FILTERS[name].description,
                "dc_delay_ms": 1e3 * FILTERS[name].dc_group_delay(),
                "noise_gain": FILTERS[name].noise_gain(),
                "persistence": FILTERS[name].persistence,
            }
            for name in PRESETS
        },
        "runs": {},
    }
    jobs = [(s, sg, kd) for s in setups for sg, kd in noises]
    for k, (setup, sigma, kind) in enumerate(tqdm(jobs, desc="scenarios", disable=None)):
        det_kw, x_contact = setups[setup]
        key = f"{setup}/sigma={sigma:g}/{kind}"
        out["runs"][key] = {
            "false_alarms": false_alarms(robot, det_kw, tau_cycle, duration, sigma, kind, 10 + k),
            "collisions": collisions(
                robot, det_kw, x_contact, tau_cycle, trials, sigma, kind, 100 + k, es, f_adm
            ),
        }
    return out


def markdown(cost: dict, det: dict) -> str:
    lines = [
        f"update() cost, m = {cost['m']}, best mean of {cost['repeat']} batches of "
        f"{cost['calls']} calls; p50 and p99 of {10 * cost['calls']} single calls:",
        "",
        "| detector | us/call | p50 | p99 | naive / this | numpy calls |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, v in cost["presets"].items():
        lines.append(
            f"| {name} | {v['us']:.2f} | {v['p50_us']:.2f} | {v['p99_us']:.2f} | "
            f"{v['vs_naive']:.1f} | {v['in_ufunc_calls']:.1f} |"
        )
    lines += [
        f"| baseline: naive sosfilt + closed form | {cost['baseline_naive_us']:.2f} | | | 1.0 | "
        f"{cost['baseline_naive_us'] / cost['baseline_ufunc_us']:.1f} |",
        f"| baseline: one np.add on 8 floats | {cost['baseline_ufunc_us']:.2f} | | | | 1.0 |",
        "",
        "configure(contact=ranges), exact-model table rebuild: "
        f"{cost['configure_exact_ms']:.1f} ms",
        "",
    ]
    if det:
        lines += [
            f"Detection on the CRAFT circle, ES = {det['es']:g} N, f_adm = {det['f_adm']:.4g} N; "
            f"false alarms over {det['duration_s']:g} s x 8 cables; reaction = true crossing "
            f"to flag, {det['trials']} ramps and impacts:",
            "",
            "| setup | detector | FA / h | ramp reaction mean +- std (max) [ms] | ramp missed "
            "| impacts detected / missed | early flags |",
            "|---|---|---:|---|---:|---|---:|",
        ]
        for key, run in det["runs"].items():
            for name in PRESETS:
                fa = run["false_alarms"][name]
                c = run["collisions"][name]
                ramp = (
                    f"{c['ramp_mean_ms']:.1f} +- {c['ramp_std_ms']:.1f} ({c['ramp_max_ms']:.0f})"
                    if c["ramp_mean_ms"] is not None
                    else "-"
                )
                lines.append(
                    f"| {key} | {name} | {fa['per_hour']:.1f} | {ramp} | {c['ramp_missed']} | "
                    f"{c['impact_detected']} / {c['impact_missed']} | {c['early_flags']} |"
                )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="60 s runs, 8 collision trials")
    parser.add_argument("--calls", type=int, default=2000, help="update() calls per batch")
    parser.add_argument("--repeat", type=int, default=50, help="batches; the best is reported")
    parser.add_argument("--cost-only", action="store_true", help="skip part 2")
    parser.add_argument("--out", default="out/bench_detection")
    args = parser.parse_args(argv)
    robot = load_robot("craft")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "load_avg": os.getloadavg(),
        },
        "cost": bench_cost(robot, args.calls, args.repeat),
    }
    result["detection"] = {} if args.cost_only else bench_detection(robot, args.quick)
    cdpr_io.write_json(out / "bench_detection.json", result)
    print(markdown(result["cost"], result["detection"]))
    print(f"\nwrote {out / 'bench_detection.json'}")
    return result


if __name__ == "__main__":
    main()
