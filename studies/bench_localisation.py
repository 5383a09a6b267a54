"""Benchmark: the streaming contact localiser - cost per update for a 1 kHz loop.

CRAFT (m = 8), the frame centre at z = 1.3 m, a contact on cable 4 at x = 0.9 with
f = 10 N, measurements with the paper's +/-2 N noise (a fresh noisy sample for every
call, drawn beforehand). Reports the median and 99th percentile of single
``ContactLocaliser.update`` calls [us] beside baselines measured in the same run:

* one numpy (9 x 8) matrix-vector product (the only numpy call of an update);
* ``CollisionDetector.update`` (the "fast" preset), the detector it will sit beside;
* the batch ``estimate_contact`` on one sample (what the streaming class avoids);

and the one-off cost of building the localiser (per pose and cable).

Usage::

    python3 studies/bench_localisation.py [--n 20000]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws.detection import CollisionDetector
from cdpr_ws.localisation import ContactLocaliser, contact_state, estimate_contact


def percentiles(fn, n: int) -> tuple[float, float]:
    """Median and 99th percentile of n single calls fn(i) [us] (timer cost included)."""
    clock = time.perf_counter_ns
    ts = np.empty(n)
    for i in range(n):
        t0 = clock()
        fn(i)
        ts[i] = clock() - t0
    return float(np.median(ts) / 1e3), float(np.percentile(ts, 99) / 1e3)


def main(n: int) -> None:
    robot = load_robot("craft")
    cx, cy = robot.a[:, 0].mean(), robot.a[:, 1].mean()
    pose = np.array([cx, cy, 1.3, 0.0, 0.0, 0.0])
    state = contact_state(robot, pose, 4, 0.9, 10.0)
    rng = np.random.default_rng(0)
    taus = state.tau + rng.uniform(-2.0, 2.0, (n, robot.m))
    lengths = np.ascontiguousarray(np.broadcast_to(state.lengths, (n, robot.m)))
    ContactLocaliser(robot, pose, 4)  # first call: imports, model build
    t0 = time.perf_counter()
    reps = 20
    for _ in range(reps):
        loc = ContactLocaliser(robot, pose, 4)
    build_ms = (time.perf_counter() - t0) / reps * 1e3
    mat = np.random.default_rng(1).normal(size=(9, robot.m))
    vec = np.zeros(9)
    det = CollisionDetector.from_robot(robot, filter="fast")
    tau_ff = state.tau0.copy()
    for i in range(2000):  # warm up
        loc.update(taus[i], lengths[i])
    rows = [
        ("ContactLocaliser.update", percentiles(lambda i: loc.update(taus[i], lengths[i]), n)),
        ("numpy (9 x 8) @ (8,) + (9,)", percentiles(lambda i: mat @ taus[i] + vec, n)),
        (
            "CollisionDetector.update (fast)",
            percentiles(lambda i: det.update(taus[i], tau_ff, i * 1e-3), n),
        ),
        (
            "estimate_contact, one sample",
            percentiles(lambda i: estimate_contact(robot, pose, taus[i], lengths[i], 4), n // 20),
        ),
    ]
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(
        f"{n} calls each (estimate_contact: {n // 20}); building the localiser: {build_ms:.2f} ms"
    )
    print()
    print("| call | p50 [us] | p99 [us] |")
    print("|---|---|---|")
    for name, (p50, p99) in rows:
        print(f"| {name} | {p50:.1f} | {p99:.1f} |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="calls per measurement")
    main(parser.parse_args().n)
