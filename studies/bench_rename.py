"""Benchmark: what the retreat's rename costs in the periods that decelerate to the hold
pose (docs/control.md#rename).

A release controller with ``release_mode="retreat"`` on a 1 s quintic from [1.6, 1.6,
0.5] m into the region outside RSFW_1 ([1, 1, 0.5] m), the default isolation rule, and a
detector stub that flags cable 1 at 0.7 s. Synthetic inputs: the drums at their initial
angles (the rule's pick is then meaningless; its cost is not), the tensions the
distribution at the flag pose with cable 1 30 N above it, 0.5 N noise. Every
deceleration period runs the isolation, the rename's whole cost, whatever it names (the
renames are counted). The thread CPU time of each ``Controller.step`` from 0.701 s to
0.999 s in state ``retreat`` (the deceleration: at most 298 periods; a rename in place
ends them), with ``rename_samples`` = 20 and 0 (the default, no rename: the baseline),
alternating over --runs runs of each, with Python's garbage collector frozen. Prints
p50 / p99 / max of each and the ratio of the p50s::

    python3 studies/bench_rename.py [--runs 4]
"""

from __future__ import annotations

import argparse
import gc
import json
import time

import numpy as np

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.robot import load_robot
from cdpr_ws.tension import solve_tensions
from cdpr_ws.trajectory import Quintic

START = np.array([1.6, 1.6, 0.5, 0.0, 0.0, 0.0])
OUTSIDE = np.array([1.0, 1.0, 0.5, 0.0, 0.0, 0.0])
T_FLAG = 0.7


class _FlagAt:
    """Flags cable 1 from T_FLAG on."""

    def update(self, tau_measured, tau_ff, t):
        flags = np.zeros(8, dtype=bool)
        flags[0] = t >= T_FLAG - 1e-9
        return flags

    def reset(self) -> None:
        pass

    def rearm(self) -> None:
        pass


def run_once(robot, rename_samples: int, seed: int) -> tuple[np.ndarray, int]:
    """(thread CPU times [us] of the deceleration periods, renames) of one run."""
    traj = Quintic(START, OUTSIDE, 1.0)
    cfg = ControllerConfig(reaction="release", release_mode="retreat", saturation_samples=0,
                           disagreement_samples=0, rename_samples=rename_samples)  # fmt: skip
    ctrl = Controller(robot, traj, cfg, detector=_FlagAt())
    q = ctrl.initial_angles()
    base = solve_tensions(robot, traj.sample(T_FLAG)[0]).tau[0]
    base[0] += 30.0
    rng = np.random.default_rng(seed)
    qd = np.zeros(8)
    out = []
    for i in range(1000):
        t = i * 1e-3
        tm = base + rng.normal(0.0, 0.5, 8)
        a = time.thread_time_ns()
        _, status = ctrl.step(t, q, qd, tm)
        b = time.thread_time_ns()
        if T_FLAG + 1e-3 - 1e-9 <= t < 1.0 - 1e-9 and status.state == "retreat":
            out.append((b - a) / 1e3)  # (a rename in place ends the retreat's periods)
    return np.array(out), len(ctrl._release.renamed)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4)
    args = parser.parse_args(argv)
    robot = load_robot("craft")
    times: dict[int, list[np.ndarray]] = {20: [], 0: []}
    renames = 0
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        for r in range(args.runs):
            for rs in (20, 0):
                ts, n_renamed = run_once(robot, rs, r)
                times[rs].append(ts)
                renames += n_renamed
    finally:
        gc.enable()
        gc.unfreeze()
    rows = {}
    for rs, ts in times.items():
        t = np.concatenate(ts)
        rows[rs] = {"n": int(t.size), "p50": float(np.percentile(t, 50)),
                    "p99": float(np.percentile(t, 99)), "max": float(t.max())}  # fmt: skip
    print("| rename_samples | n periods | p50 µs | p99 µs | max µs |")
    print("|---|---|---|---|---|")
    for rs, r in rows.items():
        print(f"| {rs} | {r['n']} | {r['p50']:.1f} | {r['p99']:.1f} | {r['max']:.1f} |")
    print(f"p50 ratio (rename / none): {rows[20]['p50'] / rows[0]['p50']:.2f}; renames: {renames}")
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
