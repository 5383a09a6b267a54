"""Where the step that starts a controlled stop spends its time (issue 21 §7).

Runs the moving-circle loop of ``studies/bench_control.py --kinds`` (the default
controller, a forced collision flag after --between nominal periods, 20 stopping
periods, reset) with thread-time probes around the controller's methods and its two
compiled calls of a stop period (the fused nominal call and ``_StopLaw``'s C code):
p50 / p99 [us] of each over the steps that start a stop and over the stopping periods.
The probes add about 1 us each; the whole step's time is printed too. gc frozen and
disabled. Usage::

    python3 studies/probe_stop_start.py [--starts 100] [--between 200]
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_control as bc

from cdpr_ws.control import Controller
from cdpr_ws.control import controller as cmod
from cdpr_ws.control import period as pmod
from cdpr_ws.control import release as rmod
from cdpr_ws.control import stop as smod
from cdpr_ws.detection import CollisionDetector
from cdpr_ws.robot import load_robot

PROBED = (
    (cmod.Controller, ("_step", "_on_stop", "_status")),
    (pmod.Running, ("period", "detect", "fused")),
    (rmod.ReleaseReaction, ("react",)),
    (smod.ControlledStop, ("enter", "flagged_offsets", "period", "sequence", "fast_law")),
    (CollisionDetector, ("update", "threshold_at")),
)
"""(class, method names) with a probe."""


def main(argv: list[str] | None = None) -> int:
    """Run the probes; print a table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=100)
    parser.add_argument("--between", type=int, default=200)
    args = parser.parse_args(argv)
    times: dict[tuple[str, str], list[int]] = collections.defaultdict(list)
    kind = {"now": ""}

    def probe(name, f):
        def wrapped(*a, **k):
            if not kind["now"]:
                return f(*a, **k)
            t0 = time.thread_time_ns()
            try:
                return f(*a, **k)
            finally:
                times[(kind["now"], name)].append(time.thread_time_ns() - t0)

        return wrapped

    for cls, names in PROBED:
        for n in names:
            setattr(cls, n, probe(f"{cls.__name__}.{n}", getattr(cls, n)))
    init = Controller.__init__

    def probed_init(self, *a, **k):
        init(self, *a, **k)
        self._fused._trigger = probe("fused nominal call, C", self._fused._trigger)
        self._stop_law._trigger = probe("_StopLaw call, C", self._stop_law._trigger)

    Controller.__init__ = probed_init
    timed = bc._timed

    def _timed(ctrl, t, q, qd, tau):
        state = ctrl.fsm.state.name
        if state == "nominal" and ctrl.detector.fire:
            kind["now"] = "stop start"
        elif ctrl.fsm.state.kind == "stopping":
            kind["now"] = "stopping"
        cpu, status = timed(ctrl, t, q, qd, tau)
        if kind["now"]:
            times[(kind["now"], "the whole step")].append(int(cpu * 1e9))
        kind["now"] = ""
        return cpu, status

    bc._timed = _timed
    robot = load_robot("craft")
    load0 = os.getloadavg()
    out: dict[str, list[float]] = {k: [] for k, _ in bc.KINDS}
    with bc._gc_off():
        bc._moving_loop(robot, args.starts, args.between, 20, out)
    print("| step | part | calls | p50 [µs] | p99 [µs] |")
    print("|---|---|---:|---:|---:|")
    for (k, name), v in sorted(times.items(), key=lambda kv: (kv[0][0], -np.median(kv[1]))):
        p50, p99 = np.percentile(v, 50) / 1e3, np.percentile(v, 99) / 1e3
        print(f"| {k} | {name} | {len(v)} | {p50:.1f} | {p99:.1f} |")
    print(f"load average before {load0}, after {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
