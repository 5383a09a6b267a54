"""The ``restored`` state: a release is over and the trajectory paused; the detector
waits for the residuals to settle before it re-arms (docs/control.md#still-pressed).

A hand that the release did not free is still pressing when the released cable's bound
is restored: its cable keeps firing at rest. Such a cable is a contact, not a transient
of the restore: once one cable has fired for ``still_pressed_time`` without a break, the
reaction releases another cable, or stops at rest where it cannot; and the detector
never re-arms while a cable is firing, so a pressing hand never becomes part of its
baseline. The cable released next is the best fit (the isolation's misfit) among the
cables firing, every cable already released and restored left out: its full release
did not free the hand.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .detectors import _names, _rearm
from .fsm import Stop

__all__ = ["Restored", "firing_now"]


def firing_now(detector: Any) -> np.ndarray | None:
    """(m,) bool: the cables the detector fires on at its last update, unlatched: a
    :class:`~cdpr_ws.detection.CollisionDetector`'s ``below`` decision (persistence
    applied), negated; a :class:`~cdpr_ws.localisation.LocalisedDetector`'s ``fire``.
    None for a detector that has neither (its latched flags never clear: the
    still-pressed rule is off for it)."""
    below = getattr(detector, "below", None)
    if below is not None:
        return np.logical_not(below)
    fire = getattr(detector, "fire", None)
    if isinstance(fire, np.ndarray) and fire.dtype == bool:
        return fire
    return None


class Restored:
    """The periods of the ``restored`` state of controller ``c``."""

    def __init__(self, c: Any) -> None:
        self.c = c
        self.reset()

    def reset(self) -> None:
        """A new run: no release restored, no still-pressed contact seen."""
        self.events: list[tuple[float, int, str]] = []  # (t, restored cable, firing)
        self.choice: tuple = (-1, 1, 0.0, None)  # this period's decision (choice_for)
        self.clear()

    def clear(self) -> None:
        """A contact from here on is a new one (the detector re-armed in ``restored``, or
        a restart after a stop): no cable tried, no count."""
        self.k = -1  # the cable (0-based) whose release was just restored
        self.n: np.ndarray | None = None  # per cable: periods in a row firing
        self.tried: set[int] = set()  # cables released and restored since then

    def begin(self, k: int) -> None:
        """Cable k's release is over (``profile_over``): wait from here."""
        self.k = k
        self.n = None
        self.tried.add(k)

    def period(
        self, t: float, flags: np.ndarray, x: np.ndarray, ref: np.ndarray, q: np.ndarray,
        tm: np.ndarray,
    ) -> None:  # fmt: skip
        """One period: re-arm once settled with no cable firing (``settled``), or react
        to a cable that has fired for ``still_pressed_time``."""
        c = self.c
        need = c.config.still_pressed_time
        firing = firing_now(c.detector) if need > 0.0 else None
        if firing is None:  # the rule off: the fall's flags are transients
            need, firing = 0.0, flags
        n = np.zeros(firing.shape, dtype=np.int64) if self.n is None else self.n
        self.n = n = np.where(firing, n + 1, 0)
        busy = bool(firing.any())
        settled = c._settled()
        if need > 0.0 and busy and c._track is None:
            # the decision of this period, made on every period a cable fires: the
            # period that reacts then runs no code that the periods before it did not
            # (rarely run code is 10-40x slower on a cold cache)
            j = self.pick(firing, x, ref, q, tm)
            self.choice = (j, 4, 0.0, None) if j < 0 else c._release.choice_for(j, t)
        if need > 0.0 and int(n.max()) * c.config.dt >= need - 1e-12:
            self.react(t, firing, x)
        elif settled and not (need > 0.0 and busy):
            _rearm(c.detector)
            self.clear()
            c.fsm.fire("settled", t)

    def pick(
        self, firing: np.ndarray, x: np.ndarray, ref: np.ndarray, q: np.ndarray, tm: np.ndarray
    ) -> int:
        """The cable (0-based) to release now, -1: none left. A cable released and
        restored since the detector was last armed did not free the hand, so it is not
        a candidate (the one just released, and any before it: no release is tried
        twice). ``still_pressed_pick="firing"``: the candidates are the untried cables
        the detector fires on (all the untried ones where it fires on none of them);
        ``"misfit"``: all the untried ones. Among them, the isolation's smallest misfit
        (the largest residual with ``isolation="residual"``)."""
        c = self.c
        c._release.isolate_now(x, ref, q, tm)
        score = c.isolation_misfit if c._isolation is not None else -c._residual
        score = np.where(np.isfinite(score), score, np.inf)
        others = np.ones(firing.shape, dtype=bool)
        for k in self.tried:
            others[k] = False
        if not others.any():
            return -1
        cand = others & firing
        if c.config.still_pressed_pick == "misfit" or not cand.any():
            cand = others
        idx = np.flatnonzero(cand)
        return int(idx[np.argmin(score[idx])])

    def react(self, t: float, firing: np.ndarray, x: np.ndarray) -> None:
        """The still-pressed contact: release again (``release`` / ``retreat``) the cable
        of this period's decision (``choice``), or stop (raises :class:`Stop`)."""
        c = self.c
        self.n = None
        names = _names(firing)
        self.events.append((float(t), self.k + 1, names))
        what = (
            f"cable {names} still firing {c.config.still_pressed_time:.3f} s after cable "
            f"{self.k + 1}'s release was restored (t = {t:.3f} s)"
        )
        if c._track is not None:  # at a retreat's target: its hold poses are not here
            raise Stop("collision", f"{what}, at a retreat's target: no release planned there")
        if c._residual.max() <= 0.0:
            raise Stop("collision", f"{what}, but no cable carries more tension than planned")
        choice = self.choice
        k = choice[0]
        if choice[1] == 4:
            raise Stop("collision", f"{what}; every cable has been released once")
        if choice[1]:
            why = c._release.no_release_message(choice[1], k, t, firing)
            raise Stop("collision", f"{what}; {why}")
        c._choice = choice
        c._release.react(t, firing, x)
