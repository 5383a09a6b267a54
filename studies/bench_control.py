"""Benchmark: controller step latency and closed-loop simulation speed.

* ``Controller.step`` for m = 8 (the paper's 5th-order Butterworth detector, reaction
  stop), measured inside a closed-loop run of the circular trajectory: p50 / p99 /
  max latency over --calls calls (default 100,000 = 100 s at 1 kHz), against baselines
  measured in the same run: an empty Python call and the RealtimeSolver alone (the core
  piece of every step), both on the same poses.
* The full loop (1 kHz controller, plant at 0.25 ms inner steps, sensors, recording):
  simulated time / wall time, and / process CPU time (less sensitive to other load).
* Release starts (issue 13 section 4): ``Controller.step`` with ``reaction="release"``
  at the paper's release pose, a detector that flags cable 1 every 1.5 s (so a release,
  its hold, its fall and the wait for the residuals to settle, then the next), over
  --release-steps steps (default 10^6) of synthetic measurements: p50 / p99 / max over
  every step and over the steps that start a release.
* Retreat starts (issue 14 section 5): ``Controller.step`` with ``reaction="release",
  release_mode="retreat"`` at [1, 1, 0.5] m (outside RSFW_k for several cables), a
  detector that flags one of them, in turn, after ``--between`` nominal periods; each
  start is followed by 20 retreat periods and a ``reset()``: p50 / p99 / max over
  --retreat-starts starts (default 1,000), against the nominal steps of the same run,
  and the construction time (the retreats planned in advance); the same loop of
  in-place release starts at the paper's release pose as the baseline. Wall time
  (perf_counter) and the thread's CPU time (thread_time: the work without the time the
  process was descheduled on a loaded machine) of the same steps.

* ``--kinds`` (issue 21 §7): every kind of step in the thread's CPU time, p50 / p99 /
  max over --starts starts of each (default 500), each start after a ``reset()`` and
  --between nominal periods, followed by 20 periods of its kind: the nominal step and a
  collision stop's start and first stopping periods (the default controller on the
  endless paper circle, the drums following their desired angles, the tensions the
  distribution's plus 0.5 N noise), an in-place release start and its first periods
  (the paper's release pose, a hand on cable 1), a retreat start and its first
  periods, and the first periods of a release's wind-in (the same release, cable 1's
  drum paid out by 50 mm in the hold: docs/control.md#wind-in). The controller's own
  detector runs in every step; the bench replaces its flags with one at the chosen
  period (so each start is where it is asked for).

The loop runs with Python's garbage collector frozen and disabled, as a real-time loop
should (docs/control.md#real-time). Writes bench_control.json into --out (default
out/bench_control/). Usage::

    python3 studies/bench_control.py [--calls 100000] [--release-steps 1000000]
        [--retreat-starts 1000] [--between 200] [--retreat-only] [--out DIR]
    python3 studies/bench_control.py --kinds [--starts 500] [--between 200]
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.robot import load_robot
from cdpr_ws.sim import Plant, PlantConfig, simulate
from cdpr_ws.tension.realtime import RealtimeSolver
from cdpr_ws.trajectory import paper_circle


@contextlib.contextmanager
def _gc_off():
    """The garbage collector collected, frozen and disabled for a timed block."""
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()


def _machine(load0: tuple[float, float, float]) -> dict:
    """The machine a benchmark ran on, with the load average before and now."""
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_before": load0,
        "load_average_after": os.getloadavg(),
    }


def _pct(ts: np.ndarray) -> dict[str, float]:
    us = ts * 1e6
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "p999_us": float(np.percentile(us, 99.9)),
        "max_us": float(us.max()),
        "calls": int(us.size),
    }


class _EveryFewSeconds:
    """A detector stub: flags cable 1 for one period every ``every`` seconds."""

    def __init__(self, m: int, every: float = 1.5, t_on: float = 0.2) -> None:
        self.m, self.every, self.t_on = m, every, t_on
        self._none = np.zeros(m, dtype=bool)
        self._one = self._none.copy()
        self._one[0] = True

    def update(self, tau_measured, tau_ff, t):
        return self._one if abs(t % self.every - self.t_on) < 5e-4 else self._none

    def reset(self) -> None:
        pass

    def rearm(self) -> None:
        pass


def _bent_sample(robot, pose: np.ndarray, k: int, extra: float = 15.0, angle: float = 0.15):
    """Tensions [N] of the platform held at ``pose`` with cable k (0-based) bent by a hand:
    it pulls along its anchor's direction turned by ``angle`` [rad] (horizontally) with
    ``extra`` N more than planned; the other cables balance it (least change)."""
    from cdpr_ws.model import get_model
    from cdpr_ws.tension import solve_tensions

    st = get_model(robot).statics(pose[None])
    W, w_g = st.W[0], st.w_g[0]
    tau = solve_tensions(robot, pose).tau[0]
    u = W[:3, k]
    n = np.cross(u, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    u_bent = np.cos(angle) * u + np.sin(angle) * n
    r_b = robot.a[k] - st.lengths[0, k] * u - pose[:3]  # the anchor B_k, base frame
    tau_k = tau[k] + extra
    others = [i for i in range(robot.m) if i != k]
    W_o = W[:, others]
    rhs = -(w_g + tau_k * np.concatenate([u_bent, np.cross(r_b, u_bent)]))
    out = tau.copy()
    out[others] = tau[others] + np.linalg.lstsq(W_o, rhs - W_o @ tau[others], rcond=None)[0]
    out[k] = tau_k
    return out


def release_starts(robot, n: int, isolation: str = "wrench") -> dict:
    """Step latencies over n synthetic periods with a release every 1.5 s, the cable
    picked by the isolation rule ``isolation`` (ControllerConfig.isolation)."""
    from cdpr_ws.experiments import RELEASE_POSE
    from cdpr_ws.trajectory import Hold

    pose = np.array(RELEASE_POSE)
    cfg = ControllerConfig(reaction="release", saturation_samples=0, isolation=isolation)
    ctrl = Controller(robot, Hold(pose), cfg, detector=_EveryFewSeconds(robot.m))
    q = ctrl.initial_angles()
    qd = np.zeros(robot.m)
    tau = _bent_sample(robot, pose, 0)  # a hand on cable 1: the isolation picks it
    noise = np.random.default_rng(0).normal(0.0, 0.5, (4096, robot.m))
    samples = tau + noise
    times = np.empty(n)
    start = np.zeros(n, dtype=bool)
    modes = np.empty(n, dtype=np.int8)
    code = {"nominal": 0, "release": 1, "stop": 2}
    prev = "nominal"
    for i in range(n):
        t = i * 1e-3
        sample = samples[i & 4095]
        t0 = time.perf_counter()
        _, status = ctrl.step(t, q, qd, sample)
        times[i] = time.perf_counter() - t0
        mode = status.mode
        start[i] = mode == "release" and prev != "release"
        modes[i] = code[mode]
        prev = mode
    return {
        "isolation": isolation,
        "all_steps": _pct(times),
        "nominal_steps": _pct(times[modes == 0]),
        "release_start_steps": _pct(times[start]) if start.any() else None,
        "releases": int(start.sum()),
        "stopped": bool((modes == 2).any()),
        "stop_reason": status.reason if (modes == 2).any() else "",
    }


class _FlagOnce:
    """A detector stub: flags cable ``fire`` (1..m, 0: none) for one period."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.fire = 0
        self._none = np.zeros(m, dtype=bool)

    def update(self, tau_measured, tau_ff, t):
        if not self.fire:
            return self._none
        flags = self._none.copy()
        flags[self.fire - 1] = True
        self.fire = 0
        return flags

    def reset(self) -> None:
        pass

    def rearm(self) -> None:
        pass


def _start_loop(ctrl, stub, meas: dict, n: int, between: int, after: int) -> dict:
    """n starts of a release (cables of ``meas`` in turn), each after ``between``
    nominal periods and followed by ``after`` periods and a reset: wall and thread CPU
    times of the start steps, the nominal steps and the steps after a start."""
    m = ctrl.m
    q = ctrl.initial_angles()
    qd = np.zeros(m)
    cables = list(meas)
    t_start = np.empty(n)
    cpu_start = np.empty(n)  # the thread's CPU time: the work, without the descheduling
    cpu_nominal = np.empty(n * between)
    t_nominal = np.empty(n * between)
    t_after = np.empty(n * after)
    statuses = []
    clock = 0
    for j in range(n):
        c = cables[j % len(cables)]
        samples = meas[c]
        ctrl.reset()
        for i in range(between):
            t = clock * 1e-3
            c1 = time.thread_time()
            t1 = time.perf_counter()
            ctrl.step(t, q, qd, samples[clock & 4095])
            t_nominal[j * between + i] = time.perf_counter() - t1
            cpu_nominal[j * between + i] = time.thread_time() - c1
            clock += 1
        stub.fire = c
        t = clock * 1e-3
        c1 = time.thread_time()
        t1 = time.perf_counter()
        _, status = ctrl.step(t, q, qd, samples[clock & 4095])
        t_start[j] = time.perf_counter() - t1
        cpu_start[j] = time.thread_time() - c1
        clock += 1
        statuses.append((c, status.mode, status.released, ctrl.retreat is not None))
        for i in range(after):
            t = clock * 1e-3
            t1 = time.perf_counter()
            ctrl.step(t, q, qd, samples[clock & 4095])
            t_after[j * after + i] = time.perf_counter() - t1
            clock += 1
    return {
        "start_steps": _pct(t_start),
        "start_steps_thread_cpu": _pct(cpu_start),
        "nominal_steps": _pct(t_nominal),
        "nominal_steps_thread_cpu": _pct(cpu_nominal),
        "steps_after_start": _pct(t_after),
        "statuses": statuses,
    }


def _measurements(robot, pose: np.ndarray, cables: list[int]) -> dict:
    """Synthetic tension samples per cable: cable c 30 N above plan (the isolation picks
    it), with noise."""
    from cdpr_ws.tension import solve_tensions

    base = solve_tensions(robot, pose).tau[0]
    noise = np.random.default_rng(0).normal(0.0, 0.5, (4096, robot.m))
    meas = {}
    for c in cables:
        tau = base.copy()
        tau[c - 1] += 30.0
        meas[c] = tau + noise
    return meas


def retreat_starts(robot, n: int, between: int = 200, after: int = 20) -> dict:
    """Step latencies of n retreat starts (module docstring), and of n in-place release
    starts at the paper's release pose in the same loop (the baseline)."""
    from cdpr_ws.experiments import RELEASE_POSE, RETREAT_POSE
    from cdpr_ws.trajectory import Hold

    pose = np.array(RETREAT_POSE)
    m = robot.m
    # the residual isolation rule: it picks the synthetic sample's cable (for the wrench
    # rule one cable above plan on a straight cable is no contact)
    cfg = ControllerConfig(
        reaction="release", release_mode="retreat", saturation_samples=0, isolation="residual"
    )
    stub = _FlagOnce(m)
    t0 = time.perf_counter()
    ctrl = Controller(robot, Hold(pose), cfg, detector=stub)
    build = time.perf_counter() - t0
    plans = {c: ctrl.planned_retreat(c) for c in range(1, m + 1)}
    cables = [c for c, p in plans.items() if p is not None]
    loop = _start_loop(ctrl, stub, _measurements(robot, pose, cables), n, between, after)
    wrong = sum(
        not (mode == "release" and rel == c and retreat)
        for c, mode, rel, retreat in loop["statuses"]
    )
    # the baseline: the in-place release start (cable 1 at the paper's release pose)
    home = np.array(RELEASE_POSE)
    stub0 = _FlagOnce(m)
    cfg0 = ControllerConfig(reaction="release", saturation_samples=0)
    ctrl0 = Controller(robot, Hold(home), cfg0, detector=stub0)
    base = _start_loop(ctrl0, stub0, _measurements(robot, home, [1]), n, between, after)
    wrong0 = sum(
        not (mode == "release" and rel == c and not r) for c, mode, rel, r in base["statuses"]
    )
    return {
        "pose": list(RETREAT_POSE),
        "cables_with_a_retreat": cables,
        "construction_s": build,
        "plan_times_ms": {str(c): plans[c].plan_time * 1e3 for c in cables},
        "plan_samples": {str(c): plans[c].samples for c in cables},
        "retreat_start_steps": loop["start_steps"],
        "nominal_steps": loop["nominal_steps"],
        "retreat_start_steps_thread_cpu": loop["start_steps_thread_cpu"],
        "nominal_steps_thread_cpu": loop["nominal_steps_thread_cpu"],
        "retreat_steps_after_start": loop["steps_after_start"],
        "starts": n,
        "starts_not_retreating": int(wrong),
        "baseline_in_place_release_start_steps": base["start_steps"],
        "baseline_in_place_release_start_steps_thread_cpu": base["start_steps_thread_cpu"],
        "baseline_in_place_nominal_steps_thread_cpu": base["nominal_steps_thread_cpu"],
        "baseline_starts_not_releasing_in_place": int(wrong0),
    }


class _Forced:
    """The controller's own detector, run in every step (its cost is the step's), with
    its flags replaced by the bench's: cable ``fire`` (1..m, 0: none) for one period."""

    def __init__(self, inner, m: int) -> None:
        self.inner = inner
        self.fire = 0
        self.press: np.ndarray | None = None  # (m,) bool: cables firing now, if set
        self._none = np.zeros(m, dtype=bool)

    @property
    def below(self) -> np.ndarray:
        """The unlatched decision the ``restored`` state reads: the inner detector's,
        or not ``press`` where the bench sets it (a hand still pressed)."""
        return self.inner.below if self.press is None else ~self.press

    def update(self, tau_measured, tau_ff, t):
        self.inner.update(tau_measured, tau_ff, t)
        if not self.fire:
            return self._none
        flags = self._none.copy()
        flags[self.fire - 1] = True
        self.fire = 0
        return flags

    def __getattr__(self, name):  # reset, rearm, observe, threshold_at: the detector's
        return getattr(self.inner, name)


def _forced(ctrl):
    """Wrap ``ctrl``'s detector in :class:`_Forced`; the wrapper."""
    stub = _Forced(ctrl.detector, ctrl.m)
    ctrl.detector = stub
    ctrl._observe = getattr(stub, "observe", None)  # (read once at construction)
    return stub


KINDS = (
    ("nominal", "nominal (the default detector, moving circle)"),
    ("stop_start", "the step that starts a stop (collision, moving circle)"),
    ("stopping", "the first 20 stopping periods after it"),
    ("release_start", "release start in place (each the first after a reset())"),
    ("releasing", "the first 20 release periods after it"),
    ("retreat_start", "retreat start (each the first after a reset())"),
    ("retreating", "the first 20 retreat periods after it"),
    ("wind_in", "the first 20 wind-in periods of a release (cable paid out 50 mm)"),
    ("still_start", "release start from `restored` (a hand still pressed, cable 2 after 1)"),
)
"""The kinds of step of ``--kinds`` (issue 21 §7), with the table's words."""


def _timed(ctrl, t, q, qd, tau):
    """One step and its thread CPU time [s]."""
    c0 = time.thread_time()
    _, status = ctrl.step(t, q, qd, tau)
    return time.thread_time() - c0, status


def _moving_loop(robot, n: int, between: int, after: int, out: dict) -> None:
    """n stops of the default controller (reaction stop) on the endless paper circle, the
    drums following their desired angles and the tensions the distribution's plus
    noise; each after a reset() and ``between`` nominal periods."""
    traj = paper_circle(robot, radius=0.5, period=10.0, turns=float("inf"))
    ctrl = Controller(robot, traj, ControllerConfig())
    stub = _forced(ctrl)
    noise = np.random.default_rng(1).normal(0.0, 0.5, (4096, robot.m))
    dt = ctrl.config.dt
    clock = 0
    for j in range(n):
        ctrl.reset()
        q = ctrl.initial_angles(clock * dt)
        qd = np.zeros(robot.m)
        tau = None
        for i in range(between + 1 + after):
            t = clock * dt
            if i == between:
                stub.fire = 1 + j % robot.m
            sample = ctrl.solver.solve(traj.sample(t)[0]).tau if tau is None else tau
            cpu, status = _timed(ctrl, t, q, qd, sample + noise[clock & 4095])
            kind = "nominal" if i < between else "stop_start" if i == between else "stopping"
            if kind != "nominal" or i > 0:  # (the first period after reset() is `start`)
                out[kind].append(cpu)
            if i == between and status.state != "stop_decel":
                raise RuntimeError(f"not a controlled stop: {status.state}: {status.reason}")
            if np.isfinite(status.q_d).all():
                qd = (status.q_d - q) / dt
                q = status.q_d.copy()
            if np.isfinite(status.tau_ff).all():
                tau = status.tau_ff
            clock += 1


def _held_loop(ctrl, stub, samples, cables, n: int, between: int, after: int, names, want):
    """n release (or retreat) starts at a held pose, cables in turn, each after a
    reset() and ``between`` nominal periods: {start: [...], after: [...]} thread CPU [s]."""
    q = ctrl.initial_angles()
    qd = np.zeros(ctrl.m)
    got = {names[0]: [], names[1]: []}
    clock = 0
    for j in range(n):
        c = cables[j % len(cables)]
        ctrl.reset()
        for i in range(between + 1 + after):
            if i == between:
                stub.fire = c
            cpu, status = _timed(ctrl, clock * 1e-3, q, qd, samples[c][clock & 4095])
            if i == between:
                if status.state != want:
                    raise RuntimeError(f"not {want}: {status.state}: {status.reason}")
                got[names[0]].append(cpu)
            elif i > between:
                got[names[1]].append(cpu)
            clock += 1
    return got


def _wind_loop(ctrl, stub, samples, n: int, between: int, after: int) -> list[float]:
    """n in-place releases of cable 1 at a held pose, each after a reset() and
    ``between`` nominal periods, its drum paid out by 50 mm over 0.25 s of the hold (a
    quintic, the encoder's rate agreeing): the thread CPU [s] of the first ``after``
    periods of each ``release_wind_in`` (docs/control.md#wind-in)."""
    rd = float(ctrl.winch.drum_radius[0])
    got: list[float] = []
    clock = 0
    pay, pay_n = 0.05, 250
    for _ in range(n):
        ctrl.reset()
        q0 = ctrl.initial_angles()
        q, qd = q0.copy(), np.zeros(ctrl.m)
        state, i, paid, seen = "start", 0, 0, 0
        while seen < after:
            if i == between:
                stub.fire = 1
            if state == "release_hold" and paid < pay_n:
                paid += 1
                u = paid / pay_n
                q = q0.copy()
                q[0] -= pay / rd * u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
                qd = np.zeros(ctrl.m)
                qd[0] = -pay / rd * 30.0 * u * u * (1.0 - u) ** 2 / (pay_n * 1e-3)
            cpu, status = _timed(ctrl, clock * 1e-3, q, qd, samples[clock & 4095])
            state = status.state
            if state == "release_wind_in":
                got.append(cpu)
                seen += 1
            elif state in ("release_verify", "braked") or i > between + 2000:
                raise RuntimeError(f"no wind-in: {state}: {status.reason}")
            clock += 1
            i += 1
    return got


def _still_loop(ctrl, stub, samples, n: int, between: int) -> list[float]:
    """n in-place releases of cable 1 at a held pose, each after a reset() and
    ``between`` nominal periods, the hand then still pressing cable 2 (the detector's
    decision, ``_Forced.press``, firing on cables 1 and 2 once the release is restored):
    the thread CPU [s] of the step that starts cable 2's release from ``restored``
    (docs/control.md#still-pressed)."""
    got: list[float] = []
    clock = 0
    press = np.zeros(ctrl.m, dtype=bool)
    press[:2] = True
    for _ in range(n):
        ctrl.reset()
        stub.press = None
        q, qd = ctrl.initial_angles(), np.zeros(ctrl.m)
        state, i = "start", 0
        while True:
            if i == between:
                stub.fire = 1
            if state == "restored":
                stub.press = press
            cpu, status = _timed(ctrl, clock * 1e-3, q, qd, samples[clock & 4095])
            clock += 1
            i += 1
            if state == "restored" and status.state != "restored":
                if status.state != "release_decel" or status.released != 2:
                    raise RuntimeError(f"not cable 2's release: {status.state}: {status.reason}")
                got.append(cpu)
                break
            state = status.state
            if state == "braked" or i > between + 5000:
                raise RuntimeError(f"not restored: {state}: {status.reason}")
    stub.press = None
    return got


def step_kinds(robot, n: int, between: int = 200, after: int = 20) -> dict:
    """Thread CPU time of every kind of step (:data:`KINDS`), n starts of each."""
    from cdpr_ws.experiments import RELEASE_POSE, RETREAT_POSE
    from cdpr_ws.trajectory import Hold

    out: dict[str, list[float]] = {k: [] for k, _ in KINDS}
    _moving_loop(robot, n, between, after, out)
    pose = np.array(RELEASE_POSE)
    cfg = ControllerConfig(reaction="release", saturation_samples=0)
    ctrl = Controller(robot, Hold(pose), cfg)
    noise = np.random.default_rng(0).normal(0.0, 0.5, (4096, robot.m))
    samples = {1: _bent_sample(robot, pose, 0) + noise}  # a hand on cable 1
    stub = _forced(ctrl)
    got = _held_loop(ctrl, stub, samples, [1], n, between, after,
                     ("release_start", "releasing"), "release_decel")  # fmt: skip
    out.update(got)
    out["wind_in"] = _wind_loop(ctrl, stub, samples[1], n, between, after)
    out["still_start"] = _still_loop(ctrl, stub, samples[1], n, between)
    pose = np.array(RETREAT_POSE)
    cfg = ControllerConfig(
        reaction="release", release_mode="retreat", saturation_samples=0, isolation="residual"
    )
    ctrl = Controller(robot, Hold(pose), cfg)
    cables = [c for c in range(1, robot.m + 1) if ctrl.planned_retreat(c) is not None]
    got = _held_loop(ctrl, _forced(ctrl), _measurements(robot, pose, cables), cables, n,
                     between, after, ("retreat_start", "retreating"), "retreat")  # fmt: skip
    out.update(got)
    return {k: _pct(np.array(v)) for k, v in out.items()}


def kinds_table(kinds: dict) -> str:
    """The markdown table of :func:`step_kinds`' result (issue 21 §7's targets)."""
    lines = [
        "| step | n | p50 [µs] | p99 [µs] | max [µs] | p99 ≤ 100 µs | max ≤ 500 µs |",
        "|---|---:|---:|---:|---:|---|---|",
    ]
    for key, text in KINDS:
        r = kinds[key]
        p99, mx = r["p99_us"], r["max_us"]
        lines.append(
            f"| {text} | {r['calls']} | {r['p50_us']:.1f} | {p99:.1f} | {mx:.1f} | "
            f"{'yes' if p99 <= 100 else 'no'} | {'yes' if mx <= 500 else 'no'} |"
        )
    return "\n".join(lines)


def _kinds_main(robot, args, out: Path) -> int:
    """``--kinds``: every kind of step in thread CPU time, gc frozen and disabled."""
    load0 = os.getloadavg()
    with _gc_off():
        kinds = step_kinds(robot, int(args.starts), int(args.between))
    result = {
        "title": "every kind of controller step in thread CPU time (issue 21 section 7)",
        "command": f"python3 studies/bench_control.py --kinds --starts {args.starts} "
        f"--between {args.between}",
        "machine": _machine(load0),
        "kinds": kinds,
    }
    tmp = out / "bench_control_kinds.json.tmp"
    tmp.write_text(json.dumps(result, indent=1) + "\n")
    tmp.replace(out / "bench_control_kinds.json")
    print(kinds_table(kinds))
    print(json.dumps(result["machine"]))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--release-steps", type=int, default=1_000_000)
    parser.add_argument("--retreat-starts", type=int, default=1000)
    parser.add_argument("--between", type=int, default=200)
    parser.add_argument("--retreat-only", action="store_true")
    parser.add_argument("--kinds", action="store_true", help="every kind of step (§7)")
    parser.add_argument("--starts", type=int, default=500, help="starts per kind (--kinds)")
    parser.add_argument("--out", default="out/bench_control")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot("craft")
    if args.retreat_only:
        return _retreat_main(robot, args, out)
    if args.kinds:
        return _kinds_main(robot, args, out)
    n = int(args.calls)
    traj = paper_circle(robot, radius=0.5, period=10.0, turns=float("inf"))
    ctrl = Controller(robot, traj, ControllerConfig(detector="paper"))
    plant = Plant(robot, ctrl.winch, PlantConfig())
    simulate(robot, ctrl, 0.2, plant=plant)  # warm-up (JIT-free, but caches and buffers)
    load0 = os.getloadavg()
    with _gc_off():
        cpu0 = time.process_time()
        res = simulate(robot, ctrl, n * 1e-3, plant=plant, seed=1)
        cpu = time.process_time() - cpu0
        # baselines on the same poses
        solver = RealtimeSolver(robot)
        poses = res.x_d
        t_solve = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            solver.solve(poses[i])
            t_solve[i] = time.perf_counter() - t0
        t_empty = np.empty(n)

        def empty(*a):
            return None

        for i in range(n):
            t0 = time.perf_counter()
            empty(i, poses, poses, poses)
            t_empty[i] = time.perf_counter() - t0
        releases = release_starts(robot, int(args.release_steps))
        # the same with the isolation rule before (largest residual): the wrench rule's cost
        releases_old = release_starts(robot, int(args.release_steps), "residual")
        retreats = retreat_starts(robot, int(args.retreat_starts), int(args.between))
    step = _pct(res.step_times)
    solve = _pct(t_solve)
    result = {
        "title": "controller step latency and closed-loop simulation speed",
        "command": f"python3 studies/bench_control.py --calls {n} "
        f"--release-steps {args.release_steps} --retreat-starts {args.retreat_starts} "
        f"--between {args.between}",
        "machine": _machine(load0),
        "step": step,
        "baseline_realtime_solver": solve,
        "baseline_empty_call": _pct(t_empty),
        "step_over_solver_p50": step["p50_us"] / solve["p50_us"],
        "stopped": res.stop_time is not None,
        "stop_reason": res.stop_reason,
        "simulated_s": res.duration,
        "wall_s": res.wall_time,
        "cpu_s": cpu,
        "real_time_factor_wall": res.real_time_factor,
        "real_time_factor_cpu": res.duration / cpu,
        "plant_substeps": plant.config.substeps,
        "plant_codegen": plant.codegen_used,
        "release": releases,
        "baseline_release_residual_isolation": releases_old,
        "retreat": retreats,
    }
    (out / "bench_control.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0


def _retreat_main(robot, args, out: Path) -> int:
    """The retreat-start part alone (``--retreat-only``), gc frozen and disabled."""
    load0 = os.getloadavg()
    with _gc_off():
        retreats = retreat_starts(robot, int(args.retreat_starts), int(args.between))
    result = {
        "title": "controller steps that start a retreat (issue 14 section 5)",
        "command": f"python3 studies/bench_control.py --retreat-only --retreat-starts "
        f"{args.retreat_starts} --between {args.between}",
        "machine": _machine(load0),
        "retreat": retreats,
    }
    (out / "bench_control_retreat.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
