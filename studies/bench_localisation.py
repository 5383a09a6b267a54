"""Benchmark: the streaming contact localiser - cost per update for a 1 kHz loop.

CRAFT (m = 8), the frame centre at z = 1.3 m, a contact on cable 4 at x = 0.9 with
f = 10 N, measurements with the paper's +/-2 N noise (a fresh noisy sample for every
call, drawn beforehand). Reports the median and 99th percentile of single
``ContactLocaliser.update`` calls [us] beside baselines measured in the same run:

* one numpy (9 x 8) matrix-vector product (the only numpy call of an update);
* ``CollisionDetector.update`` (the "fast" preset), the detector it will sit beside;
* the batch ``estimate_contact`` on one sample (what the streaming class avoids);

and the one-off cost of building the localiser (per pose and cable).

The ``localised`` detector mode (:class:`cdpr_ws.localisation.LocalisedDetector`, the
whole per-period work: the tolerant band detector, the sliding window, the path lengths,
and, with a candidate open, the estimate) is timed in two states: quiet (no contact:
every period of normal motion) and with the contact above (one cable's candidate open,
the pose held, so no localiser is rebuilt); a rebuild (a new pose while a candidate is
open) is timed on its own.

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
from cdpr_ws.drive import WinchModel
from cdpr_ws.localisation import (
    ContactLocaliser,
    LocalisedDetector,
    contact_state,
    estimate_contact,
)
from cdpr_ws.model import get_model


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
    rows += localised_rows(robot, pose, state, taus, n)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(
        f"{n} calls each (estimate_contact: {n // 20}); building the localiser: {build_ms:.2f} ms"
    )
    print()
    print("| call | p50 [us] | p99 [us] |")
    print("|---|---|---|")
    for name, (p50, p99) in rows:
        print(f"| {name} | {p50:.1f} | {p99:.1f} |")


def localised_rows(robot, pose, state, taus, n: int) -> list:
    """The localised mode per period, quiet and with a candidate open; one rebuild."""
    winch = WinchModel.from_robot(robot)
    k = state.cable - 1
    straight = get_model(robot).cable_lengths(pose)[0]  # the held pose, no contact
    q_quiet = winch.angles(straight, state.tau0)
    q_contact = winch.angles(state.lengths, state.tau)
    rng = np.random.default_rng(2)
    quiet = state.tau0 + rng.uniform(-2.0, 2.0, (n, robot.m))
    tau_ff = state.tau0.copy()

    def detector():
        band = CollisionDetector.from_robot(robot, filter="tolerant", contact=(0.5, 0.97))
        det = LocalisedDetector(robot, band, winch)
        for i in range(1500):  # the model-error estimate settles on quiet samples
            det.observe(pose, q_quiet)
            det.update(quiet[i % n], tau_ff, i * 1e-3)
        return det

    det = detector()

    def quiet_step(i):
        det.observe(pose, q_quiet)
        det.update(quiet[i], tau_ff, (1500 + i) * 1e-3)

    out = [("LocalisedDetector.update, quiet", percentiles(quiet_step, n))]
    det2 = detector()
    for i in range(200):  # the candidate opens; its localiser is built
        det2.observe(pose, q_contact)
        det2.update(taus[i], tau_ff, (1500 + i) * 1e-3)
    active = det2.candidate[k]

    def contact_step(i):
        det2.observe(pose, q_contact)
        det2.update(taus[i], tau_ff, (1700 + i) * 1e-3)

    rows = percentiles(contact_step, n)
    label = "LocalisedDetector.update, candidate open" + ("" if active else " (NOT OPEN)")
    out.append((label, rows))
    b0 = det2.rebuilds
    t0 = time.perf_counter()
    reps = 20
    for r in range(reps):
        det2._loc[k] = None  # force the rebuild a new pose would cause
        det2.observe(pose, q_contact)
        det2.update(taus[r], tau_ff, (1700 + n + r) * 1e-3)
    rebuild_us = (time.perf_counter() - t0) / reps * 1e6
    out.append(
        (f"... with a localiser rebuild ({det2.rebuilds - b0} of {reps})", (rebuild_us, rebuild_us))
    )
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="calls per measurement")
    main(parser.parse_args().n)
