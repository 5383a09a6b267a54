"""One viewer session: the GUI tabs and the platform/cables of one browser tab.

A session is built on a pair of viser APIs. The app builds one per connected browser
tab on ``client.gui`` / ``client.scene``, so each tab has its own pose, layers and
release. Tests build one on ``server.gui`` / ``server.scene`` and drive its handles
without a browser.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
import viser

from cdpr_ws.errors import CdprError
from cdpr_ws.robot import Robot
from cdpr_ws.tension import solve_tensions

from .panels.pose import PosePanel, default_pose
from .panels.release import ReleasePanel
from .panels.workspace import WorkspacePanel
from .scene import CableScene
from .workspace_store import WorkspaceStore

__all__ = ["ViewerContext", "ViewerSession"]


@dataclass
class ViewerContext:
    """What every session of one viewer shares.

    Attributes:
        robot: the robot.
        store: the shared workspace result and its background computation.
        initial_pose: the pose new sessions open at (6,) [m, rad]; None for the default.
        sessions: the sessions of connected browser tabs.
    """

    robot: Robot
    store: WorkspaceStore
    initial_pose: np.ndarray | None = None
    sessions: list = field(default_factory=list)


class ViewerSession:
    """The GUI and the per-tab scene nodes of one viewer tab.

    Args:
        context: the shared context.
        gui: ``server.gui`` or ``client.gui``.
        scene: ``server.scene`` or ``client.scene``.
        client: the client handle, when the session belongs to one browser tab.

    Attributes:
        cables: the platform box and cable segments (:class:`CableScene`).
        pose_panel: the Pose tab.
        tension: the last tension result shown by the Pose tab.
    """

    def __init__(
        self,
        context: ViewerContext,
        gui: viser.GuiApi,
        scene: viser.SceneApi,
        client: viser.ClientHandle | None = None,
    ) -> None:
        self.context = context
        self.robot = context.robot
        self.gui = gui
        self.scene = scene
        self.client = client
        self.lock = threading.RLock()
        self.closed = False
        pose = context.initial_pose
        pose = default_pose(self.robot) if pose is None else np.asarray(pose, dtype=float)
        self.tension = None
        self.shown = "pose"
        with self.lock:  # store events wait until the session is whole
            self.cables = CableScene(scene, self.robot)
            self.tabs = gui.add_tab_group()
            with self.tabs.add_tab("Pose"):
                self.pose_panel = PosePanel(self, gui, pose)
            with self.tabs.add_tab("Workspace"):
                self.workspace_panel = WorkspacePanel(self, gui, scene)
            with self.tabs.add_tab("Release"):
                self.release_panel = ReleasePanel(self, gui)
            self.pose_changed()

    # --------------------------------------------------------------- physics
    def default_f_adm(self) -> float:
        """Admissible contact force of the threshold [N] (the collision module's default)."""
        from cdpr_ws.collision import admissible_force

        return float(admissible_force())

    def thresholds(self, tau: np.ndarray) -> np.ndarray:
        """Detection thresholds tau_adm (m,) [N] at feed-forward tensions ``tau`` [N]."""
        from cdpr_ws.collision import tension_threshold

        f_adm = float(self.pose_panel.f_adm.value)
        es = float(self.pose_panel.es.value)
        return np.asarray(tension_threshold(tau, f_adm, es), dtype=float)

    def pose_changed(self) -> None:
        """Solve the tensions at the slider pose and show them (Pose tab and scene).

        A library error (for example a bad threshold input) becomes a message in the
        Pose tab; the session goes on.
        """
        with self.lock:
            if self.closed:
                return
            panel = self.pose_panel
            pose = panel.pose()
            panel.pose_text.value = " ".join(f"{v:.3f}" for v in pose)
            try:
                res = solve_tensions(self.robot, pose)
            except CdprError as err:
                panel.message.show(f"tensions not computed: {err}")
                return
            self.tension = res
            tau = res.tau[0]
            found = bool(res.found[0])
            self.cables.show(pose, tau, found)
            adm = None
            if found:
                try:
                    adm = self.thresholds(tau)
                except CdprError as err:
                    panel.message.show(f"threshold τ_adm not computed: {err}")
            panel.show(tau, found, float(res.residual[0]), self.robot.t_min, self.robot.t_max, adm)
            self.shown = "pose"
            self.release_panel.invalidate()

    def show_release(self, pose: np.ndarray, tau: np.ndarray, found: bool) -> None:
        """Show a release sample in the scene: tensions ``tau`` (m,) [N] at ``pose``."""
        with self.lock:
            if self.closed:
                return
            self.cables.show(pose, tau, found)
            self.shown = "release"

    def close(self) -> None:
        """Stop the session's background activity (a playing release); returns once no
        callback of this session is running."""
        with self.lock:
            self.closed = True
            self.release_panel.stop()
        self.workspace_panel.close()
