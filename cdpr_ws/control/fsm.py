"""The reaction as one explicit state machine (docs/control.md#states).

Named states are small objects (:class:`State`) with ``enter``, ``step`` and ``exit``;
events are plain strings (:data:`EVENTS`); :data:`TABLE` maps (state, event) to
(next state, action) and :meth:`Machine.fire` is the only place the state changes. The
fault monitor and the watchdog run outside the table, in every state: what they find
is a ``stop0`` or ``stop1`` event (its IEC 60204-1 stop category, :data:`FAULT_REACTIONS`),
which every state's rows answer. docs/control.md prints the table from this module
(:func:`docs_block`; ``studies/control_table.py`` writes it there).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = [
    "EVENTS",
    "FAULT_REACTIONS",
    "STATES",
    "TABLE",
    "Machine",
    "State",
    "fault_table_markdown",
    "table_markdown",
]


class Stop(Exception):
    """Internal: a fault or a stop request found in a period, with (fault, reason)."""

    def __init__(self, fault: str, reason: str) -> None:
        super().__init__(reason)
        self.fault = fault
        self.reason = reason


@dataclass(frozen=True)
class State:
    """One named state of the reaction.

    Attributes:
        name: the state's name (``ControlStatus.state``).
        mode: the coarse mode it reports (``nominal``, ``release``, ``stop``).
        kind: which period runs in it: ``start`` (decides nominal or re-arm),
            ``running`` (the law with the detector: nominal, release, retreat),
            ``stopping`` (a controlled stop's drives-on period), ``braked`` (zero
            torque, brakes on), ``confirm``, ``wind_in``, ``resume`` (the restart).
        brake: the brakes are on in this state.
        text: one line for the docs.
    """

    name: str
    mode: str
    kind: str
    brake: bool
    text: str

    def enter(self, ctrl: Any, t: float) -> None:
        """Run on entering the state (the controller's hook of that name, if any)."""
        hook = getattr(ctrl, f"_enter_{self.name}", None)
        if hook is not None:
            hook(t)

    def step(self, ctrl: Any, t: float, q: Any, q_dot: Any, tau_m: Any):
        """One period in this state: ``(torque, status)``."""
        return ctrl.periods[self.kind](t, q, q_dot, tau_m)

    def exit(self, ctrl: Any, t: float) -> None:
        """Run on leaving the state (the controller's hook of that name, if any)."""
        hook = getattr(ctrl, f"_exit_{self.name}", None)
        if hook is not None:
            hook(t)


_S = State
STATES: dict[str, State] = {
    s.name: s
    for s in (
        _S("start", "nominal", "start", False, "first period after construction or reset()"),
        _S("nominal", "nominal", "running", False, "following the trajectory, detector armed"),
        _S("release_decel", "release", "running", False,
           "decelerate: trajectory brought to rest, cable k's bound lowered (s rising)"),
        _S("retreat", "release", "running", False,
           "decelerate, then the planned retreat into RSFW_k (cable k's bound lowered)"),
        _S("release_hold", "release", "running", False,
           "hold: cable k at t_min; detector re-armed once the residuals settle"),
        _S("release_wind_in", "release", "running", False,
           "wind-in: cable k, off its path after the hold, wound back at a bounded speed"),
        _S("release_verify", "release", "running", False,
           "verify: the profile's fall, cable k's bound restored"),
        _S("restored", "nominal", "running", False,
           "trajectory paused; detector waits for the residuals to settle; a cable "
           "firing for still_pressed_time is a contact"),
        _S("paused", "nominal", "running", False, "trajectory paused, detector armed"),
        _S("stop_decel", "stop", "stopping", False,
           "decelerate: trajectory to rest along its path, drives on, cables yield"),
        _S("stop_hold", "stop", "stopping", False,
           "hold/yield: at rest, drives on, a cable over its yield tension paid out"),
        _S("stop_verify", "stop", "stopping", False,
           "verify: waiting for every cable wound back and the tensions settled"),
        _S("braked", "stop", "braked", True, "zero torque, brakes on (latched)"),
        _S("rearm_confirm", "stop", "confirm", True,
           "restart: brakes on, every sensor confirmed for REARM_CONFIRM_TIME"),
        _S("rearm_wind_in", "stop", "wind_in", False,
           "restart: drives on at the pause pose, slack wound in at REARM_WIND_SPEED"),
        _S("resume", "nominal", "resume", False,
           "restart: trajectory accelerated from rest over REARM_RESUME_TIME, detector on"),
    )
}  # fmt: skip
"""Every state, by name."""

EVENTS: dict[str, str] = {
    "aligned": "the drums are where the trajectory wants them (within REARM_ALIGNED)",
    "misaligned": "a cable is off its path by more than REARM_ALIGNED",
    "release": "a collision flagged, its cable releasable in place",
    "retreat": "a collision flagged, its cable released along a planned retreat",
    "renamed": "in a retreat's deceleration the isolation names j for rename_samples",
    "renamed_in_place": "as renamed, the hold pose inside RSFW_j: j released in place",
    "at_hold": "cable k has reached t_min (s = 1; a retreat: at its target)",
    "hold_over": "the release profile's hold is over",
    "hold_over_slack": "the hold is over, cable k paid out beyond its path by > REARM_ALIGNED",
    "profile_over": "the release profile is over",
    "settled": "the residuals have settled (or rearm_timeout), no cable firing",
    "stop1": "a stop of category 1: a collision or the SFW ahead (drives on until braked)",
    "stop0": "a stop of category 0: a fault (zero torque, brakes at once)",
    "at_rest": "the stop's deceleration is over",
    "hold_elapsed": "stop_hold has passed at rest",
    "quiet": "every cable wound back, none over its yield tension, tensions settled",
    "timeout": "stop_brake_timeout has passed at rest",
    "rearm": "Controller.rearm(): a restart is asked for",
    "sensors_ok": "every check passed for REARM_CONFIRM_TIME",
    "wound_in": "every cable (a release's wind-in: cable k) back on its path",
    "resumed": "the trajectory is back at full speed",
}
"""Every event, with its meaning."""

_RUNNING = ("nominal", "release_decel", "retreat", "release_hold", "release_wind_in",
            "release_verify", "restored", "paused")  # fmt: skip


def _rows() -> dict[tuple[str, str], tuple[str, str]]:
    rows: dict[tuple[str, str], tuple[str, str]] = {
        ("start", "aligned"): ("nominal", "follow the trajectory"),
        ("start", "misaligned"): ("rearm_confirm", "brakes on, confirm the sensors"),
        ("nominal", "release"): ("release_decel", "start the release profile, pause"),
        ("nominal", "retreat"): ("retreat", "start the planned retreat, pause"),
        ("nominal", "stop1"): ("stop_decel", "controlled stop along the path"),
        ("paused", "release"): ("release_decel", "start the release profile"),
        ("paused", "retreat"): ("retreat", "start the planned retreat"),
        ("paused", "stop1"): ("braked", "brake now (the motion is at rest already)"),
        ("restored", "settled"): ("paused", "re-arm the detector"),
        ("restored", "release"): ("release_decel", "still pressed: release the next pick"),
        ("restored", "retreat"): ("retreat", "still pressed: retreat, release the next pick"),
        ("restored", "stop1"): ("stop_decel", "still pressed, no release: a stop at rest"),
        ("retreat", "renamed"): ("retreat", "release cable j along its plan instead"),
        ("retreat", "renamed_in_place"): ("release_decel", "release cable j in place instead"),
        ("release_decel", "at_hold"): ("release_hold", "wait for the residuals"),
        ("retreat", "at_hold"): ("release_hold", "wait for the residuals"),
        ("release_hold", "hold_over"): ("release_verify", "disarm the detector, restore"),
        ("release_hold", "hold_over_slack"): (
            "release_wind_in",
            "disarm the detector, wind cable k back in",
        ),
        ("release_wind_in", "wound_in"): ("release_verify", "restore cable k (the fall)"),
        ("release_verify", "profile_over"): ("restored", "restore cable k, reset its integral"),
        ("stop_decel", "at_rest"): ("stop_hold", "hold at rest, yield"),
        ("stop_hold", "hold_elapsed"): ("stop_verify", "wait for quiet and settled"),
        ("stop_verify", "quiet"): ("braked", "brakes on"),
        ("braked", "rearm"): ("rearm_confirm", "confirm the sensors, brakes on"),
        ("rearm_confirm", "sensors_ok"): ("rearm_wind_in", "release the brakes, wind in"),
        ("rearm_wind_in", "wound_in"): ("resume", "accelerate the trajectory"),
        ("resume", "resumed"): ("nominal", "follow the trajectory"),
    }
    # a second collision, flagged once the detector is re-armed in the hold
    rows[("release_hold", "stop1")] = ("braked", "brake now (the motion is paused already)")
    rows[("resume", "stop1")] = ("braked", "brake now (a restart is not stopped along a path)")
    # (the timeout counts from the end of the deceleration: stop_decel has none)
    for s in ("stop_hold", "stop_verify"):
        rows[(s, "timeout")] = ("braked", "brakes on, not settled")
    for s in (*_RUNNING, "start", "stop_decel", "stop_hold", "stop_verify", "rearm_confirm",
              "rearm_wind_in", "resume"):  # fmt: skip
        rows[(s, "stop0")] = ("braked", "zero torque, brakes on")
    return rows


TABLE: dict[tuple[str, str], tuple[str, str]] = _rows()
"""(state, event) -> (next state, action): the only transitions there are."""

FAULT_REACTIONS: dict[str, tuple[int, str, str]] = {
    "collision": (1, "drives on: decelerate along the path, yield, then brakes on",
                  "stop_decel + stop_hold + settling, at most + stop_brake_timeout"),
    "sfw": (1, "drives on: come to rest sfw_lookahead before the SFW exit, then brakes on",
            "as collision"),
    "sensor": (0, "zero torque, brakes on", "this period"),
    "encoder": (0, "zero torque, brakes on", "this period"),
    "watchdog": (0, "zero torque, brakes on; the drive's own heartbeat timeout: safe torque off",
                 "this period (STO after HEARTBEAT_TIMEOUT)"),
    "solver": (0, "zero torque, brakes on", "this period"),
    "actuator": (0, "zero torque, brakes on", "this period"),
    "input": (0, "zero torque, brakes on", "this period"),
    "internal": (0, "zero torque, brakes on", "this period"),
}  # fmt: skip
"""Fault kind -> (IEC 60204-1 stop category, what the drives do, how long). Category 1 is
a stop with the drives powered until the brakes hold; category 0 removes torque at once.
A category-1 stop falls back to category 0 with ``stop_decel = 0``, and in a state whose
``stop1`` row brakes (the motion paused by a release, a restart) or that has none. No
fault is category 2 (drives left powered at rest)."""


class Machine:
    """The current state and the one transition function.

    Args:
        ctrl: the controller whose ``_enter_*`` / ``_exit_*`` hooks and ``periods`` the
            states call.
        on_change: called with (old, event, new) after every transition (tests, logs).
    """

    def __init__(self, ctrl: Any, on_change: Callable[[str, str, str], None] | None = None):
        self.ctrl = ctrl
        self.state = STATES["start"]
        self.on_change = on_change

    def fire(self, event: str, t: float) -> State:
        """Take the transition of (state, event): exit, enter; returns the new state.
        A pair that is not in :data:`TABLE` raises :class:`KeyError` (a bug: the step
        turns it into an internal fault)."""
        old = self.state
        new_name, _ = TABLE[(old.name, event)]
        new = STATES[new_name]
        old.exit(self.ctrl, t)
        self.state = new
        new.enter(self.ctrl, t)
        if self.on_change is not None:
            self.on_change(old.name, event, new_name)
        return new

    def reset(self) -> None:
        """Back to ``start`` (reset(): not a transition, a new run)."""
        self.state = STATES["start"]


def table_markdown() -> str:
    """The transition table as a markdown table, in the code's order."""
    lines = ["| state | event | next state | action |", "|---|---|---|---|"]
    for (state, event), (new, action) in TABLE.items():
        lines.append(f"| `{state}` | `{event}` | `{new}` | {action} |")
    return "\n".join(lines)


def states_markdown() -> str:
    """The states as a markdown table."""
    lines = ["| state | mode | brakes | what happens |", "|---|---|---|---|"]
    for s in STATES.values():
        lines.append(f"| `{s.name}` | {s.mode} | {'on' if s.brake else 'off'} | {s.text} |")
    return "\n".join(lines)


def fault_table_markdown() -> str:
    """The fault-reaction table as a markdown table."""
    lines = [
        "| fault | IEC 60204-1 category | the drives | how long |",
        "|---|---|---|---|",
    ]
    for fault, (cat, drives, how_long) in FAULT_REACTIONS.items():
        lines.append(f"| `{fault}` | {cat} | {drives} | {how_long} |")
    return "\n".join(lines)


def docs_block() -> str:
    """What docs/control.md holds between its ``<!-- fsm-table -->`` markers."""
    return "\n\n".join((states_markdown(), table_markdown(), fault_table_markdown()))
