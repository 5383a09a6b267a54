"""The Release tab: plan the release of cable k at the current pose (paper §6.2-6.3),
then scrub or play it: the 3-D cables show tau(t), a plotly panel the lambda-space
polygon at t (Fig. 24) and another the tensions tau_i(t) (Fig. 23)."""

from __future__ import annotations

import threading
import time
import warnings
from typing import TYPE_CHECKING

import numpy as np
import viser

from cdpr_ws.errors import CdprError
from cdpr_ws.errors import InputError as CdprInputError
from cdpr_ws.palette import cable_color

from ..figures import VIEW_PAD, line_foot, polygon_figure, polygon_view, tensions_figure
from ..util import MessageBox, fmt, number_text, read_number

if TYPE_CHECKING:
    from ..session import ViewerSession

__all__ = ["BOUNDS", "ReleasePanel"]

FRAME_PERIOD = 0.05
"""Wall time between two frames of the playback [s]."""

BOUNDS = {
    "rise": (0.0, 10.0, "s", True),
    "hold": (0.0, 10.0, "s", False),
    "fall": (0.0, 10.0, "s", True),
    "dt": (1e-4, 0.1, "s", False),
    "playback speed": (0.01, 10.0, "", False),
}
"""Bounds of the number fields: (low, high, unit, low excluded)."""

MAX_SAMPLES = 20_000
"""Most time samples of one release, (rise + hold + fall) / dt."""

_WARNINGS_LOCK = threading.Lock()  # warnings.catch_warnings is process-global


class ReleasePanel:
    """Release planning and playback.

    Attributes:
        cable, profile: dropdowns (cable 1..m; "trapezoid" or "smooth").
        rise, hold, fall, dt: profile parameters [s]; partial: floor the bound at the
            smallest reachable tension when the pose is outside RSFW_k.
        plan_button, play_button, speed: planning and playback controls.
        time: the time slider [s].
        message: bad values and infeasible releases.
        status: the line under the slider.
        polygon_plot, tension_plot: the plotly handles.
        trajectory: the planned :class:`~cdpr_ws.release.ReleaseTrajectory`, or None.
        polygon: the feasibility polygon shown, or None.
    """

    def __init__(self, session: ViewerSession, gui: viser.GuiApi) -> None:
        from cdpr_ws.release import PROFILES

        self.session = session
        robot = session.robot
        self.trajectory = None
        self.polygon = None
        self._box: tuple | None = None
        self._cleared: str | None = None
        self._speed = 1.0
        self._playing = threading.Event()
        self._player: threading.Thread | None = None
        self.cable = gui.add_dropdown(
            "released cable", [str(i + 1) for i in range(robot.m)], initial_value="1"
        )
        self.profile = gui.add_dropdown("profile s(t)", list(PROFILES), initial_value="trapezoid")
        self.rise = self._field(gui, "rise", 0.2)
        self.hold = self._field(gui, "hold", 0.2)
        self.fall = self._field(gui, "fall", 0.2)
        self.dt = self._field(gui, "dt", 0.01)
        self.partial = gui.add_checkbox(
            "partial release",
            False,
            hint="outside RSFW_k, stop the bound at the lowest "
            "tension cable k can reach instead of failing",
        )
        self.retreat = gui.add_checkbox(
            "retreat (move into RSFW_k)",
            False,
            hint="plan a retreat with cdpr_ws.retreat.plan_retreat: the platform moves to "
            "a pose inside RSFW_k while cable k is released",
        )
        self.plan_button = gui.add_button("Plan release at the current pose")
        self.plan_button.on_click(lambda _e: self.plan())
        self.message = MessageBox(gui)
        self.time = gui.add_slider("t [s]", min=0.0, max=1.0, step=0.01, initial_value=0.0)
        self.time.disabled = True
        self.time.on_update(lambda _e: self.show_time())
        self.play_button = gui.add_button("Play", disabled=True)
        self.play_button.on_click(lambda _e: self.toggle_play())
        self.speed = self._field(gui, "playback speed", 0.2, "1 = real time; ")
        self.status = gui.add_markdown("Plan a release to see the polygon evolve.")
        gui.add_html(cable_key_html(robot.m))
        self.polygon_plot = gui.add_plotly(_empty_figure("λ-space polygon"), aspect=1.0)
        self.tension_plot = gui.add_plotly(_empty_figure("τ_i(t)"), aspect=0.55)

    @staticmethod
    def _field(gui: viser.GuiApi, name: str, value: float, hint: str = "") -> viser.GuiTextHandle:
        lo, hi, unit, lo_open = BOUNDS[name]
        label = f"{name} [{unit}]" if unit else name
        left = "(" if lo_open else "["
        return gui.add_text(
            label, number_text(value), hint=f"{hint}{left}{lo:g}, {hi:g}] {unit}".rstrip()
        )

    def value(self, name: str) -> float:
        """The checked value of the field ``name`` of :data:`BOUNDS` (raises InputError)."""
        lo, hi, unit, lo_open = BOUNDS[name]
        handle = {
            "rise": self.rise,
            "hold": self.hold,
            "fall": self.fall,
            "dt": self.dt,
            "playback speed": self.speed,
        }[name]
        return read_number(handle.value, name, lo, hi, unit, lo_open=lo_open)

    # ------------------------------------------------------------ planning
    def plan(self) -> bool:
        """Plan the release with the GUI's values at the session's pose; False (and a
        message) on bad values or a failed plan."""
        from cdpr_ws.release import IsoTransientWarning, make_profile, release_trajectory

        self.stop()
        self.clear("no plan")
        session = self.session
        pose = session.pose_panel.pose()
        notes = []
        try:
            rise, hold, fall, dt = (self.value(n) for n in ("rise", "hold", "fall", "dt"))
            if (rise + hold + fall) / dt > MAX_SAMPLES:
                raise CdprInputError(
                    f"dt = {self.dt.value.strip()} s gives {(rise + hold + fall) / dt:.0f} "
                    f"samples over the {rise + hold + fall:g} s release (at most "
                    f"{MAX_SAMPLES}): choose a larger dt"
                )
            with _WARNINGS_LOCK, warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", IsoTransientWarning)
                profile = make_profile(self.profile.value, rise, hold, fall)
            notes = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
            if self.retreat.value:
                return self._plan_retreat(pose, profile, notes)
            traj = release_trajectory(
                session.robot,
                pose,
                int(self.cable.value),
                profile,
                dt,
                partial=bool(self.partial.value),
            )
        except CdprError as err:
            self.message.show(f"release not planned: {err}")
            return False
        self.trajectory = traj
        self._cleared = None
        k = traj.cable
        if not traj.samples_feasible:
            if not np.isfinite(traj.min_tau_k):
                why = (
                    "the pose itself is infeasible (outside the SFW): no tensions balance "
                    "the platform even before the release"
                )
            else:
                why = (
                    f"the pose is outside RSFW_{k}: no tensions balance the platform from "
                    f"t = {traj.first_infeasible_t:g} s on; cable {k} can only be brought "
                    f"down to {traj.min_tau_k:.2f} N. Tick 'partial release' to stop the "
                    "bound there"
                )
            notes.insert(0, f"infeasible release: {why}")
            self.message.show("\n".join(notes), "error")
        elif notes or (traj.partial and not traj.inside_rsfw):
            if traj.partial and not traj.inside_rsfw:
                notes.insert(
                    0,
                    f"partial release: cable {k} can only be brought down to "
                    f"{traj.min_tau_k:.2f} N at this pose",
                )
            self.message.show("\n".join(notes), "warning")
        else:
            self.message.clear()
        # a view that holds the polygon before and after, and the released cable's max
        # line all along its travel (its feet at t_max,k and at t_min,k)
        first, last = traj.polygon(0), traj.polygon(traj.samples - 1)
        row = 2 * (k - 1)
        feet = [
            line_foot(first.A[row], first.c[row]),
            line_foot(first.A[row], traj.t_min[k - 1] - traj.tau_p[k - 1]),
        ]
        self._box = polygon_view([first, last], extra=np.array(feet), pad=VIEW_PAD)
        self.time.max = float(traj.t[-1])
        self.time.step = float(traj.dt)
        self.time.disabled = False
        self.play_button.disabled = False
        if self.time.value != 0.0:
            self.time.value = 0.0  # calls show_time
        else:
            self.show_time()
        return True

    def _plan_retreat(self, pose: np.ndarray, profile, notes: list[str]) -> bool:
        from cdpr_ws.retreat import plan_retreat

        session = self.session
        try:
            f_adm = session.thresholds_inputs()
            plan = plan_retreat(
                session.robot,
                pose,
                int(self.cable.value),
                profile=profile,
                f_adm=f_adm[0],
                es=f_adm[1],
            )
        except CdprError as err:
            self.message.show(f"retreat not planned: {err}")
            return False
        k = plan.cable
        if not plan.found:
            self.message.show(f"no retreat: {plan.reason}", "error")
            return False
        view = RetreatTrajectory(session.robot, plan)
        self.trajectory = view
        self._cleared = None
        if plan.moved:
            target = " ".join(f"{v:.2f}" for v in plan.target_pose[:3])
            head = (
                f"retreat: the platform moves {plan.path_length:.2f} m to [{target}] m in "
                f"{plan.motion_time:.2f} s; cable {k} is released after "
                f"{plan.time_to_release:.3f} s"
            )
        else:
            head = f"retreat: the pose is inside RSFW_{k}, cable {k} is released in place"
        self.message.show("\n".join([head, *notes]), "warning" if notes else "info")
        polys = [view.polygon(i) for i in (0, view.samples // 2, view.samples - 1)]
        self._box = polygon_view(polys, pad=VIEW_PAD)
        session.show_path(plan.pose[:, :3])
        self.time.max = float(view.t[-1])
        self.time.step = float(view.dt)
        self.time.disabled = False
        self.play_button.disabled = False
        if self.time.value != 0.0:
            self.time.value = 0.0  # calls show_time
        else:
            self.show_time()
        return True

    def invalidate(self) -> None:
        """Forget the plan and clear its plots and messages (the pose changed): a plot
        of another pose never stays on screen."""
        if self.trajectory is None and self.message.text == "":
            return
        self.stop()
        self.clear("the pose changed")
        self.message.clear()
        self.status.content = "The pose changed: plan the release again."

    def clear(self, why: str) -> None:
        """Drop the plan: empty plots titled ``why``, time slider and Play disabled."""
        if self.trajectory is None and self._cleared == why:
            return
        self._cleared = why
        self.trajectory = None
        self.session.show_path(None)
        self.polygon = None
        self.time.disabled = True
        self.play_button.disabled = True
        self.polygon_plot.figure = _empty_figure(f"λ-space polygon ({why})")
        self.tension_plot.figure = _empty_figure(f"τ_i(t) ({why})")

    # ------------------------------------------------------------ display
    def show_time(self) -> None:
        """Show the plan at the time slider's value: polygon, tensions, 3-D cables."""
        traj = self.trajectory
        if traj is None:
            return
        i = traj.sample_at(float(self.time.value))
        poly = traj.polygon(i)
        self.polygon = poly
        k = traj.cable
        t = float(traj.t[i])
        title = f"t = {t:.3f} s, t_max,{k} = {traj.t_max_k[i]:.2f} N"
        self.polygon_plot.figure = polygon_figure(poly, self._box, released=k, title=title)
        self.tension_plot.figure = tensions_figure(traj, t)
        found = bool(traj.found[i])
        tau = traj.tau[i]
        if found:
            self.status.content = (
                f"t = {t:.3f} s, s(t) = {traj.s[i]:.3f}, t_max,{k} = {traj.t_max_k[i]:.2f} N, "
                f"τ_{k} = {fmt(tau[k - 1])} N; polygon area {poly.area:.1f} N²"
            )
        else:
            self.status.content = (
                f"t = {t:.3f} s, t_max,{k} = {traj.t_max_k[i]:.2f} N: **infeasible**, the "
                "polygon is empty"
            )
        pose = traj.pose if np.ndim(traj.pose) == 1 else traj.pose[i]
        self.session.show_release(pose, tau, found)

    # ------------------------------------------------------------ playback
    def toggle_play(self) -> None:
        """Start or pause the playback."""
        if self._playing.is_set():
            self.stop()
            return
        if self.trajectory is None:
            return
        try:
            self._speed = self.value("playback speed")
        except CdprError as err:
            self.message.show(f"not played: {err}")
            return
        self._playing.set()
        self.play_button.label = "Pause"
        self._player = threading.Thread(target=self._play, name="cdpr-ws-release", daemon=True)
        self._player.start()

    def stop(self) -> None:
        """Pause the playback. The player thread shows each frame under the session
        lock and checks this flag there, so no frame follows once the caller holds
        the lock."""
        self._playing.clear()
        if not self.session.closed:
            self.play_button.label = "Play"

    def _play(self) -> None:
        traj = self.trajectory
        if traj is None:
            return
        speed = self._speed
        t = float(self.time.value)
        if t >= traj.t[-1] - 1e-12:
            t = 0.0
        wall = time.perf_counter()
        t0 = t
        while True:
            time.sleep(FRAME_PERIOD)
            t = t0 + (time.perf_counter() - wall) * speed
            t = min(t, float(traj.t[-1]))
            with self.session.lock:
                if not self._playing.is_set() or self.session.closed:
                    return
                if traj is not self.trajectory:
                    break
                self.time.value = float(traj.t[traj.sample_at(t)])
            if t >= traj.t[-1]:
                break
        self._playing.clear()
        if not self.session.closed:
            self.play_button.label = "Play"


class RetreatTrajectory:
    """A :class:`cdpr_ws.retreat.RetreatPlan` seen as the release panel sees a
    ``ReleaseTrajectory``: per-sample poses, tensions, bounds and polygons.

    Attributes:
        plan: the plan; t, tau, t_max_k, s, pose, found: its samples; dt [s].
    """

    def __init__(self, robot, plan) -> None:
        self.robot = robot
        self.plan = plan
        self.cable = plan.cable
        self.index = plan.index
        self.m = plan.m
        self.t = plan.t
        self.tau = plan.tau
        self.t_max_k = plan.t_max_k
        self.s = plan.s
        self.pose = plan.pose
        self.found = plan.found_samples
        self.samples = plan.samples
        self.dt = float(plan.t[1] - plan.t[0]) if plan.samples > 1 else 0.01
        self.t_min = plan.t_min

    def sample_at(self, t: float) -> int:
        """Index of the sample nearest to time t [s]."""
        return int(np.argmin(np.abs(self.t - float(t))))

    def polygon(self, i: int):
        """The feasibility polygon at sample i: pose, gravity + inertia wrench and the
        applied bound of cable k of that sample."""
        from cdpr_ws.polygon import feasibility_polygon

        hi = self.plan.t_max.copy()
        hi[self.index] = self.t_max_k[i]
        return feasibility_polygon(
            self.robot, self.pose[i], self.plan.t_min, hi, self.plan.w_ext[i]
        )


def cable_key_html(m: int) -> str:
    """One line naming the cable colours of both plots (the plots carry no legend, which
    would take half their height): cable i's swatch, solid max line, dotted min line."""
    items = "".join(
        f'<span style="white-space:nowrap;margin-right:6px"><span style="display:inline-block;'
        f'width:14px;border-top:3px solid {cable_color(i)};vertical-align:middle"></span> '
        f"{i}</span>"
        for i in range(1, m + 1)
    )
    return (
        '<div class="cdpr-cable-key" style="font-size:0.75em;padding:0 8px">'
        f"<b>cables</b> {items}<br>polygon: max solid, min dotted; λ* blue dot, "
        "feasible set green</div>"
    )


def _empty_figure(title: str):
    import plotly.graph_objects as go

    fig = go.Figure()
    fig.update_layout(
        title={"text": title, "font": {"size": 12}},
        margin={"l": 40, "r": 10, "t": 30, "b": 30},
        xaxis={"visible": False},
        yaxis={"visible": False},
    )
    return fig
