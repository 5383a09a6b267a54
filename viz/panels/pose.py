"""The Pose tab: six pose sliders, a typed pose, live tensions and the cable table."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import viser

from cdpr_ws.errors import CdprError
from cdpr_ws.robot import Robot

from ..colors import cable_states, legend_html, tension_colors
from ..scene import frame_box
from ..util import (
    MessageBox,
    check_value,
    fmt,
    guard,
    html_table,
    number_text,
    read_numbers,
    watch,
)

if TYPE_CHECKING:
    from ..session import ViewerSession

__all__ = [
    "ANGLE_LIMIT",
    "AXES",
    "ES_BOUNDS",
    "F_ADM_BOUNDS",
    "PosePanel",
    "check_pose",
    "default_pose",
    "parse_pose",
]

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
"""Pose components, in the order of the library's pose vector."""

ANGLE_LIMIT = 1.5
"""Range of the orientation sliders, ±ANGLE_LIMIT [rad]."""

F_ADM_BOUNDS = (0.0, 1000.0)
"""Bounds of the f_adm field [N]."""

ES_BOUNDS = (0.0, 1e7)
"""Bounds of the ES field [N] (0 excluded)."""


def default_pose(robot: Robot) -> np.ndarray:
    """The pose the viewer opens at: the centre of the exit-point footprint, at 40 % of
    the lowest exit point's height, level (6,) [m, rad]."""
    lo, hi = frame_box(robot)
    centre = 0.5 * (lo + hi)
    pose = np.array([centre[0], centre[1], 0.4 * robot.a[:, 2].min(), 0.0, 0.0, 0.0])
    return np.round(pose, 2)


def check_pose(robot: Robot, pose: np.ndarray) -> str | None:
    """Why ``pose`` (6,) [m, rad] cannot be shown, or None when it can.

    The position must lie in the frame box (the exit points' footprint, from the floor to
    the highest exit point) and each angle within ±ANGLE_LIMIT rad.
    """
    lo, hi = frame_box(robot)
    for k in range(3):
        v = float(pose[k])
        if not (lo[k] - 1e-9 <= v <= hi[k] + 1e-9):
            return (
                f"pose outside the frame: {AXES[k]} = {v:g} m is not in "
                f"[{lo[k]:.3f}, {hi[k]:.3f}] m"
            )
    for k in range(3, 6):
        v = float(pose[k])
        if abs(v) > ANGLE_LIMIT + 1e-12:
            return f"{AXES[k]} = {v:g} rad is outside ±{ANGLE_LIMIT:g} rad"
    return None


def parse_pose(text: str) -> tuple[np.ndarray | None, str | None]:
    """Parse "x y z roll pitch yaw" [m, rad] (commas allowed): (pose, None) or
    (None, error message)."""
    try:
        return np.array(read_numbers(text, "typed pose", 6, "x y z roll pitch yaw: m, rad")), None
    except CdprError as err:
        return None, str(err)


def _swatch(rgb: np.ndarray) -> str:
    r, g, b = (int(v) for v in rgb)
    return (
        f'<span style="display:inline-block;width:10px;height:10px;border-radius:2px;'
        f'background:rgb({r},{g},{b})"></span>'
    )


class PosePanel:
    """Pose sliders x, y, z [m], roll, pitch, yaw [rad]; a typed pose; the tension
    status and the cable table (tension, bounds, detection threshold tau_adm).

    Attributes:
        sliders: the six slider handles, by name in :data:`AXES`.
        pose_text, set_pose_button: the typed pose and its button.
        message: bad-value messages.
        status: feasibility line; table: the cable table (HTML).
        f_adm, es: inputs of the detection threshold [N].
        rows: the table's last rows (for tests and the browser check).
    """

    def __init__(self, session: ViewerSession, gui: viser.GuiApi, pose: np.ndarray) -> None:
        self.session = session
        robot = session.robot
        self._quiet = False
        lo, hi = frame_box(robot)
        limits = {}
        self.sliders: dict[str, viser.GuiSliderHandle] = {}
        for k, name in enumerate(AXES):
            if k < 3:  # the frame box
                lim = (float(lo[k]), float(hi[k]))
                label, step = f"{name} [m]", 0.01
            else:
                lim = (-ANGLE_LIMIT, ANGLE_LIMIT)
                label, step = f"{name} [rad]", 0.01
            value = float(np.clip(pose[k], *lim))
            s = gui.add_slider(
                label,
                min=lim[0],
                max=lim[1],
                step=step,
                initial_value=value,
                marks=((lim[0], f"{lim[0]:.2f}"), (lim[1], f"{lim[1]:.2f}")),
            )
            limits[name] = (*lim, "m" if k < 3 else "rad")
            self.sliders[name] = s
        self.pose_text = gui.add_text(
            "typed pose",
            " ".join(f"{v:.3f}" for v in pose),
            hint="x y z roll pitch yaw [m, rad]; press 'Set pose'",
        )
        self.set_pose_button = gui.add_button("Set pose")
        self.set_pose_button.on_click(
            lambda e: guard(self.message, "pose not set", lambda: self._on_set_pose(e))
        )
        self.message = MessageBox(gui)
        for name, s in self.sliders.items():  # checked on the server, not by the browser
            watch(
                s,
                self.message,
                f"pose slider {name}",
                lambda: self._on_slider(None),
                lambda v, n=name: check_value(v, n, *limits[n]),
            )
        self.status = gui.add_markdown("")
        gui.add_html(legend_html(robot.t_min, robot.t_max))
        self.table = gui.add_html("")
        with gui.add_folder("Detection threshold τ_adm", expand_by_default=False):
            self.f_adm = gui.add_text(
                "f_adm [N]",
                number_text(session.default_f_adm()),
                hint="admissible contact force (paper Eq. 1-3), "
                f"[{F_ADM_BOUNDS[0]:g}, {F_ADM_BOUNDS[1]:g}] N",
            )
            self.es = gui.add_text(
                "ES [N]",
                number_text(robot.cable.es_calibrated),
                hint="cable stiffness product used by the threshold (paper §4.4), "
                f"({ES_BOUNDS[0]:g}, {ES_BOUNDS[1]:g}] N",
            )
        for handle in (self.f_adm, self.es):  # read (and checked) by session.thresholds
            watch(handle, self.message, "threshold input", lambda: self._on_slider(None))
        self.rows: list[list[str]] = []

    # ------------------------------------------------------------ state
    def pose(self) -> np.ndarray:
        """The slider pose (6,) [m, rad]."""
        return np.array([float(self.sliders[n].value) for n in AXES])

    def set_pose(self, pose: np.ndarray) -> None:
        """Move the six sliders to ``pose`` (6,) [m, rad], then update once."""
        self._quiet = True
        try:
            for k, name in enumerate(AXES):
                self.sliders[name].value = float(pose[k])
        finally:
            self._quiet = False
        self.session.pose_changed()

    # ------------------------------------------------------------ callbacks
    def _on_slider(self, _event: object) -> None:
        if not self._quiet:
            self.message.clear()
            self.session.pose_changed()

    def _on_set_pose(self, _event: object) -> None:
        pose, err = parse_pose(self.pose_text.value)
        if err is None:
            err = check_pose(self.session.robot, pose)
        if err is not None:
            self.message.show(f"{err}; the pose was not changed")
            return
        self.message.clear()
        self.set_pose(pose)

    # ------------------------------------------------------------ display
    def show(
        self,
        tau: np.ndarray,
        found: bool,
        residual: float,
        t_min: np.ndarray,
        t_max: np.ndarray,
        tau_adm: np.ndarray | None,
        note: str = "",
    ) -> None:
        """Fill the status line and the cable table.

        Args:
            tau: tensions (m,) [N]; found: feasible; residual: |W tau + w| [N, N m];
            t_min, t_max: the bounds in force (m,) [N]; tau_adm: detection thresholds
            (m,) [N] or None; note: a prefix for the status line.
        """
        robot = self.session.robot
        if found:
            self.status.content = (
                f"{note}**feasible**: |W τ + w| = {residual:.1e} N; Σ τ = {np.nansum(tau):.1f} N"
            )
        else:
            self.status.content = (
                f"{note}**infeasible**: no tensions within [t_min, t_max] balance the "
                "platform at this pose (cables drawn red)"
            )
        colors = tension_colors(tau, robot.t_min, robot.t_max, found)
        states = cable_states(tau, found)
        adm = np.full(robot.m, np.nan) if tau_adm is None else tau_adm
        self.rows = [
            [
                str(i + 1),
                fmt(tau[i]),
                fmt(t_min[i], 1),
                fmt(t_max[i], 1),
                fmt(adm[i]),
                f"{_swatch(colors[i])} {states[i]}",
            ]
            for i in range(robot.m)
        ]
        self.table.content = html_table(
            ["cable", "τ [N]", "t_min [N]", "t_max [N]", "τ_adm [N]", "state"],
            self.rows,
            css_class="cdpr-cable-table",
        )
