"""The release reaction: release in place or along a planned retreat (docs/control.md#modes).

The states ``release_decel`` (or ``retreat``) -> ``release_hold`` (-> ``release_wind_in``)
-> ``release_verify`` -> ``restored`` -> ``paused`` (:mod:`cdpr_ws.control.fsm`); the
decisions a release needs are read from tables prepared at construction
(:mod:`cdpr_ws.control.plans`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..tension.rate import MONO_TOL
from .detectors import _names, _rearm
from .fsm import Stop
from .plans import _RetreatTrack
from .windin import WindIn

__all__ = ["ReleaseReaction"]


class ReleaseReaction:
    """The release logic of controller ``c`` (its fields live on ``c``: ``_released``,
    ``_track``, ``_tau_env``, ``_armed``, ...)."""

    def __init__(self, c: Any) -> None:
        self.c = c
        self.renamed: list[tuple[float, int, int]] = []  # (t, from, to) since reset()
        self._cand = -1  # the cable the isolation names instead (rename), and ...
        self._cand_n = 0  # ... for how many periods in a row
        self.acc = np.zeros(3)  # this period's desired acceleration [m/s^2] (isolation)
        self.wind = WindIn(c)  # cable k wound back onto its path before the fall

    def reset(self) -> None:
        """A new run: no rename, no wind-in, no release restored."""
        self.renamed = []
        self.wind.reset()
        self.c._restored.reset()

    def isolate_now(self, x: np.ndarray, ref: np.ndarray, q: np.ndarray, tm: np.ndarray) -> int:
        """The collided cable (0-based) by the configured rule (docs/control.md#isolation):
        the smallest misfit chi_k of a force through B_k (``wrench``), or the largest
        low-passed residual (``residual``)."""
        c = self.c
        iso = c._isolation
        if iso is None:
            return int(c._residual.argmax())
        c.isolation_misfit = chi = iso(x, ref + c._residual, q, tm, self.acc)
        return int(chi.argmin())

    def release_phase(self, t: float) -> tuple[int, float, np.ndarray]:
        """(k, s, t_max) of this period: the released cable (0-based, -1: none), the
        profile value s(t - t_col) and the upper tension bounds [N]. Ends a release whose
        profile is over, and re-arms the detector once the redistribution has settled."""
        c = self.c
        if c.fsm.state.mode != "release":
            return c._released, 0.0, c.t_max
        if c._track is not None:
            return self.retreat_phase(t)
        if c.fsm.state.name == "release_wind_in":
            return self.winding()
        prof = c.config.release_profile
        u = t - c._t_col - self.wind.shift
        if self.advance(t, u, prof.rise, prof.rise + prof.hold, prof.duration):
            return -1, 0.0, c.t_max
        if c.fsm.state.name == "release_wind_in":
            return self.winding()
        self.arm_in_hold(prof.rise <= u <= prof.rise + prof.hold)
        return c._released, float(prof(u)), c._bounds(u)  # type: ignore[misc]

    def retreat_phase(self, t: float) -> tuple[int, float, np.ndarray]:
        """(k, s, t_max) of a period of a retreat (docs/control.md#retreat): the nominal
        bounds while a moving trajectory is brought to rest at the hold pose; then the
        planned track's bound of cable k and its s (the profile's rise, then 1); at the
        target, cable k held at t_min,k for the profile's hold, then its fall; then
        nominal, holding at the target. Re-arms the detector in the hold at the target
        once the residuals have settled."""
        c = self.c
        k = c._released
        u = t - c._t_retreat
        if u < 0.0:
            return k, 0.0, c.t_max
        if c.fsm.state.name == "release_wind_in":
            return self.winding()
        tr = c._track
        prof = c.config.release_profile
        hi = c.t_max.copy()
        v = u - tr.duration - self.wind.shift
        if v > 0.0 and not c._at_target:
            # at rest at the target: the platform settles on the new distribution (and
            # springs back if the hand leaves); wait for the residuals from here
            c._at_target = True
            c._start_settling()
        if self.advance(t, v, 1e-300, prof.hold, prof.hold + prof.fall):
            return -1, 0.0, c.t_max
        if c.fsm.state.name == "release_wind_in":
            return self.winding()
        c._t_lo = None
        if v <= 0.0:
            # the plan's bounds of cable k, its upper one capped at the running minimum
            # of this retreat's tau_k: tau_k never rises (docs/release.md#relief), while
            # the other cables are solved at the pose as in every period
            i = c._row
            s = float(tr.s[i])
            hi[k] = min(tr.t_max_k[i], c._tau_k_run + MONO_TOL)
            lo = c.t_min.copy()
            lo[k] = min(tr.t_min_k[i], hi[k])
            c._t_lo = lo
        else:
            s = float(prof(prof.rise + v))
            hi[k] = c.t_max[k] - s * (c.t_max[k] - c.t_min[k])
        self.arm_in_hold(0.0 <= v <= prof.hold)
        return k, s, hi

    def winding(self) -> tuple[int, float, np.ndarray]:
        """(k, s, t_max) of a ``release_wind_in`` period (:class:`WindIn`): the hold's
        bounds, the detector disarmed as for the fall (cable k coming taut moves every
        tension)."""
        self.c._t_lo = None
        self.arm_in_hold(False)
        return self.wind.phase()

    def arm_in_hold(self, holding: bool) -> None:
        """Re-arm the detector in a release's hold once the residuals have settled;
        disarm it for the fall."""
        c = self.c
        settled = c._settled()
        if holding and not c._armed and settled:
            # the redistribution has settled (and the platform's spring-back when the
            # hand left): re-arm the detector for a second collision against the new
            # distribution (from the measured tensions)
            _rearm(c.detector)
            c._flags_at_release[:] = False
            c._armed = True
        elif not holding and c._armed:  # the fall: transients again
            c._armed = False
            c._start_settling()

    def selector(self, k: int, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(weights, gate mask) of Eq. 20's cable selector: weight 1 - s on the released
        cable k and its integrator frozen (mask 0); all ones when k < 0."""
        c = self.c
        if k < 0:
            return c._ones, c._ones
        weight = c._ones.copy()
        weight[k] = 1.0 - s
        gmask = c._ones.copy()
        gmask[k] = 0.0
        return weight, gmask

    def release_choice(
        self, t: float, x: np.ndarray, ref: np.ndarray, q: np.ndarray, tm: np.ndarray
    ) -> tuple[int, int, float, _RetreatTrack | None]:
        """(k, why, t_hold, track) of a release decided now: the cable to release
        (0-based) and 0, or the reason it cannot be released (1: no cable carries more
        tension than planned, 2: no release profile, 3: the hold pose is outside RSFW_k
        and no retreat from it was planned); the trajectory time of the hold pose [s];
        the planned retreat where the hold pose is outside RSFW_k (None: in place).
        Cheap (a few microseconds): the running period's ``detect`` runs it every
        nominal period."""
        c = self.c
        # isolation: the collided cable is not the first flagged (a contact also loads
        # the other cables through the platform, and a loaded cable's small admissible
        # increase can make it the first flagged), nor always the one with the largest
        # residual (the paired cable often takes more): see _isolate
        k = self.isolate_now(x, ref, q, tm)
        if c._residual.max() <= 0.0:
            return k, 1, 0.0, None
        return self.choice_for(k, t)

    def choice_for(self, k: int, t: float) -> tuple[int, int, float, _RetreatTrack | None]:
        """(k, why, t_hold, track) of releasing cable k (0-based) decided at clock time t
        (:meth:`release_choice`, once the isolation has named k)."""
        c = self.c
        if c._release_bounds[k] is None:
            return k, 2, 0.0, None
        t0, t1 = self.release_window(t)
        if c.plans.rsfw_over(k, t0, t1):
            return k, 0, t1, None
        track = c.plans.retreat_track(k, t1)  # None unless release_mode is "retreat"
        return (k, 3, t1, None) if track is None else (k, 0, t1, track)

    def rename(self, t: float, x: np.ndarray, ref: np.ndarray, q: np.ndarray, tm: np.ndarray):
        """A retreat's deceleration (docs/control.md#rename): the trajectory is brought to
        rest at the hold pose with the nominal bounds, so nothing is lowered yet and the
        released cable can still change at no cost. The isolation runs on every period;
        a cable j it names for ``rename_samples`` periods in a row replaces cable k: its
        own plan from the same hold pose (``renamed``), or in place where the hold pose
        is inside RSFW_j (``renamed_in_place``); a cable that cannot be released leaves
        k released."""
        c = self.c
        need = c.config.rename_samples
        if need <= 0:
            return
        j = self.isolate_now(x, ref, q, tm)
        if j == c._released:
            self._cand, self._cand_n = -1, 0
            return
        self._cand_n = self._cand_n + 1 if j == self._cand else 1
        self._cand = j
        if self._cand_n < need:
            return
        self._cand, self._cand_n = -1, 0
        _, why, t1, track = self.choice_for(j, t)
        if why:
            return  # j cannot be released from here: k stays
        self.renamed.append((float(t), c._released + 1, j + 1))
        c._released = j
        c._bounds = c._release_bounds[j]
        if track is None:  # in place: the release profile starts now
            c._track, c._t_retreat, c._offset_on = None, math.inf, False
            c._t_col = float(t)
            c._reason = c._release_reasons[j]
            c.fsm.fire("renamed_in_place", t)
            return
        t_retreat = c._t_retreat
        self.start_retreat(float(t), t1, track)
        c._t_retreat = t_retreat  # the trajectory comes to rest when it would have
        c.fsm.fire("renamed", t)

    def release_window(self, t: float) -> tuple[float, float]:
        """Trajectory times [s] over which a release decided at clock time t holds its
        cable at t_min. RSFW_k where the platform will hold cable k at t_min: the
        trajectory goes on while it is brought to rest, so the poses from s = 1 to the
        hold pose (read from the table prepared at construction), not the detection
        pose; a trajectory already paused (a second release) stays where it is, not at
        the clock's time."""
        c = self.c
        if math.isnan(c._pause_t):
            return c.plans.hold_window(t - c._shift)
        # from where it is now to where it comes to rest
        u = min(max((t - c._pause_t) / c._decel, 0.0), 1.0)
        base = c._pause_t - c._shift  # the trajectory time of the pause
        return base + c._decel * (u - u**3 + 0.5 * u**4), base + 0.5 * c._decel

    def react(self, t: float, flags: np.ndarray, x: np.ndarray) -> None:
        """The reaction to the detector's flags: monitor (nothing), stop (raises
        :class:`Stop`), or release: start a release or a retreat (``release`` /
        ``retreat`` events), or stop where it cannot be released."""
        c = self.c
        reaction = c.config.reaction
        if math.isnan(c._t_col):
            c._t_col = float(t)
        if reaction == "monitor":
            return
        c._in_contact = True  # (until reset() or a re-arm: the monitor's slack rule)
        if reaction == "stop":
            names = _names(flags)
            raise Stop("collision", f"collision detected on cable {names} at t = {t:.3f} s")
        # release
        if c.fsm.state.mode == "release":
            new = flags.copy()
            new[c._released] = False
            new &= ~c._flags_at_release
            if not c._armed or not new.any():
                return  # the released cable, or the transients of the redistribution
            raise Stop(
                "collision",
                f"collision on cable {_names(new)} at t = {t:.3f} s while releasing cable "
                f"{c._released + 1}",
            )
        if c.fsm.state.name == "resume":  # the trajectory is coming back to speed
            raise Stop("collision", f"collision on cable {_names(flags)} at t = {t:.3f} s "
                       "during a restart's resume")  # fmt: skip
        if c._track is not None:  # the table's hold poses are the trajectory's
            raise Stop(
                "collision",
                f"collision on cable {_names(flags)} at t = {t:.3f} s after a retreat, at "
                "its target (no release planned from there)",
            )
        k, why, t1, track = c._choice  # made in this period by _release_choice
        if why:
            raise Stop("collision", self.no_release_message(why, k, t, flags))
        paused = not math.isnan(c._pause_t)  # a second release: it stays paused
        np.copyto(c._tau_env, c._last.tau_ff if c._last is not None else c.t_max)
        np.copyto(c._flags_at_release, flags)
        c._armed = False
        c._start_settling()
        c._reason = c._release_reasons[k]
        c._released = k
        c._t_col = float(t)
        if not paused:
            c._pause_t = float(t)
            c._decel = c.config.release_decel
        c._bounds = c._release_bounds[k]  # prepared at construction (t_start 0)
        self.wind.reset()
        if track is not None:
            self.start_retreat(float(t), t1, track)
        c.fsm.fire("release" if track is None else "retreat", t)

    def start_retreat(self, t: float, t_hold: float, track: _RetreatTrack) -> None:
        """Start the planned retreat of the released cable: from the hold pose at once
        when the desired pose is at rest, else once the trajectory is brought to rest
        there (``release_decel`` later)."""
        c = self.c
        cfg = c.config
        self._cand, self._cand_n = -1, 0
        # (byte comparisons: a few hundred ns, where np.array_equal takes microseconds)
        x_hold = np.asarray(c.trajectory.sample(t_hold)[0], dtype=float)
        last = c._last
        x_now = last.x_d if last is not None else c.trajectory.sample(t)[0]
        hold_bytes = x_hold.tobytes()
        moving = hold_bytes != np.asarray(x_now, dtype=float).tobytes()
        c._track = track
        c._tau_k_run = math.inf  # the running minimum of tau_k since the retreat began
        c._t_retreat = t + cfg.release_decel if moving else t
        c._offset_on = hold_bytes != track.start_bytes
        if c._offset_on:
            c._offset = x_hold - track.x[0]
        c._reason = (
            f"retreating to [{track.target_text}] m and releasing cable {c._released + 1} "
            f"(collision at t = {t:.3f} s; the hold pose is outside RSFW_{c._released + 1})"
        )

    def no_release_message(self, why: int, k: int, t: float, flags: np.ndarray) -> str:
        """The stop reason of a collision whose cable cannot be released (see
        :meth:`release_choice`)."""
        c = self.c
        if why == 1:
            return (
                f"collision flagged on cable {_names(flags)} at t = {t:.3f} s, but no "
                "cable carries more tension than planned: cannot isolate it"
            )
        if why == 2:
            return (
                f"collision on cable {k + 1} at t = {t:.3f} s: its t_max is not finite, "
                "no release profile"
            )
        t1 = self.release_window(t)[1]
        none = "" if c.plans.retreats is None else "; no retreat into it was found"
        return (
            f"collision on cable {k + 1} at t = {t:.3f} s: the hold pose (trajectory "
            f"time {t1:.3f} s) is outside RSFW_{k + 1}: releasing it would drop the "
            f"platform{none}"
        )

    def advance(self, t: float, u: float, u_hold: float, u_fall: float, u_end: float) -> bool:
        """The release sequence's events at profile time u [s] (at_hold from u_hold,
        hold_over past u_fall, profile_over from u_end), in order; True once over."""
        fsm = self.c.fsm
        if fsm.state.name in ("release_decel", "retreat") and u >= u_hold:
            fsm.fire("at_hold", t)
        if fsm.state.name == "release_hold" and u > u_fall:
            if self.wind.needed():  # cable k off its path: wound back first
                self.wind.begin(t)
                fsm.fire("hold_over_slack", t)
                return False
            fsm.fire("hold_over", t)
        if fsm.state.name == "release_verify" and u >= u_end:
            self.end_release()
            fsm.fire("profile_over", t)
            return True
        return False

    def end_release(self) -> None:
        """Restore cable k: its integral reset, the detector to re-arm once the
        residuals settle (the ``restored`` state)."""
        c = self.c
        k = c._released
        c._reason = f"cable {k + 1} released and restored; trajectory paused"
        if c._track is not None:
            c._reason = (
                f"cable {k + 1} released and restored after a retreat; holding at "
                f"[{c._track.target_text}] m"
            )
        c._released = -1
        c._restored.begin(k)
        c._bounds = None
        c._ie[k] = 0.0
        c._t_col = math.nan
        # re-armed once the residuals settle (the tensions follow the restored
        # distribution with the plant's lag; a hand that left lets the platform spring
        # back), not now
        c._armed = False
        c._start_settling()
