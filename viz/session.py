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
from cdpr_ws.palette import LAMBDA_COLOR
from cdpr_ws.palette import rgb as palette_rgb
from cdpr_ws.robot import Robot
from cdpr_ws.tension import solve_tensions

from .colors import display_colors
from .panels.files import FilesPanel
from .panels.pose import ES_BOUNDS, F_ADM_BOUNDS, PosePanel, check_pose, default_pose
from .panels.release import ReleasePanel
from .panels.workspace import WorkspacePanel
from .scene import CableScene, add_frame
from .util import read_number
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
        hide_scene: test only: every session's scene root is hidden (nothing drawn).
        compare_with: a saved workspace folder every new tab compares the shown one
            with (design B of the Files folder), e.g. the base robot's for
            ``cdpr-ws view --design``; None: no comparison at start.
    """

    robot: Robot
    store: WorkspaceStore
    initial_pose: np.ndarray | None = None
    sessions: list = field(default_factory=list)
    hide_scene: bool = False
    compare_with: str | None = None

    def switch_robot(self, robot: Robot, source: str, by: str) -> None:
        """Show ``robot`` in every tab: the workspace is dropped (it belongs to the old
        robot) and every session is rebuilt, with a note naming who loaded it."""
        self.store.reset(robot)
        self.robot = robot
        self.initial_pose = None
        note = f"{by} loaded robot {robot.name!r} from {source} for every tab"
        for session in list(self.sessions):
            session.rebuild(note)


class ViewerSession:
    """The GUI and the per-tab scene nodes of one viewer tab.

    Args:
        context: the shared context.
        gui: ``server.gui`` or ``client.gui``.
        scene: ``server.scene`` or ``client.scene``.
        client: the client handle, when the session belongs to one browser tab.
        label: the session's name in notices; default "tab N" for a client, else
            "this viewer".

    Attributes:
        label: the session's name in notices, "tab N" (N the viser client id).
        root: the scene frame every node of this session hangs from (``root_name``:
            ``/cdpr`` in a tab's own tree, ``/cdprN`` in the server's).
        frame_nodes: the frame (exit points, edges, floor grid, cable numbers).
        cables: the platform box and cable segments (:class:`CableScene`).
        pose_panel: the Pose tab.
        tension: the last tension result shown by the Pose tab.
    """

    _count = 0

    def __init__(
        self,
        context: ViewerContext,
        gui: viser.GuiApi,
        scene: viser.SceneApi,
        client: viser.ClientHandle | None = None,
        label: str | None = None,
    ) -> None:
        self.context = context
        self.gui = gui
        self.scene = scene
        self.client = client
        self.lock = threading.RLock()
        self.closed = False
        if label is None:
            label = f"tab {client.client_id}" if client is not None else "this viewer"
        self.label = label
        if client is not None:  # a tab's own scene tree
            self.root_name = "/cdpr"
        else:  # several sessions may share the server's tree
            ViewerSession._count += 1
            self.root_name = f"/cdpr{ViewerSession._count}"
        pose = context.initial_pose
        self._build(None if pose is None else np.asarray(pose, dtype=float))

    def _build(self, pose: np.ndarray | None) -> None:
        """Build the tabs and the scene nodes for ``context.robot`` at ``pose`` (None: the
        robot's default pose)."""
        context = self.context
        self.robot = context.robot
        pose = default_pose(self.robot) if pose is None else pose
        self.tension = None
        self.shown = "pose"
        self.path_nodes: list = []
        scene, gui = self.scene, self.gui
        with self.lock:  # store events wait until the session is whole
            self.root = scene.add_frame(
                self.root_name, show_axes=False, visible=not context.hide_scene
            )
            self.frame_nodes = add_frame(scene, self.robot, prefix=f"{self.root_name}/frame")
            self.cables = CableScene(scene, self.robot, prefix=f"{self.root_name}/robot")
            self.tabs = gui.add_tab_group()
            with self.tabs.add_tab("Pose"):
                self.pose_panel = PosePanel(self, gui, pose)
            with self.tabs.add_tab("Workspace"):
                self.workspace_panel = WorkspacePanel(self, gui, scene)
                self.files_panel = FilesPanel(self, gui, scene)
            with self.tabs.add_tab("Release"):
                self.release_panel = ReleasePanel(self, gui)
            self.pose_changed()

    def rebuild(self, note: str = "") -> None:
        """Rebuild the tabs and nodes for the context's (new) robot, keeping the pose
        when it is inside the new frame; ``note`` is shown in the Files folder."""
        with self.lock:
            if self.closed:
                return
            pose = self.pose_panel.pose()
            self.release_panel.stop()
            self.workspace_panel.close()
            self._teardown()
            if check_pose(self.context.robot, pose) is not None:
                pose = None
            self._build(pose)
            if note:
                self.files_panel.message.show(note, "info")

    def _teardown(self) -> None:
        self.show_path(None)
        self.files_panel.remove_nodes()
        self.workspace_panel.remove_nodes()
        for node in self.robot_nodes():
            node.remove()
        self.root.remove()
        self.tabs.remove()

    # --------------------------------------------------------------- physics
    def default_f_adm(self) -> float:
        """Admissible contact force of the threshold [N] (the collision module's default)."""
        from cdpr_ws.collision import admissible_force

        return float(admissible_force())

    def thresholds_inputs(self) -> tuple[float, float]:
        """(f_adm [N], ES [N]) typed in the Pose tab (raises InputError)."""
        f_adm = read_number(self.pose_panel.f_adm.value, "f_adm", *F_ADM_BOUNDS, "N")
        es = read_number(self.pose_panel.es.value, "ES", *ES_BOUNDS, "N", lo_open=True)
        return f_adm, es

    def thresholds(self, tau: np.ndarray) -> np.ndarray:
        """Detection thresholds tau_adm (m,) [N] at feed-forward tensions ``tau`` [N]."""
        from cdpr_ws.collision import tension_threshold

        f_adm, es = self.thresholds_inputs()
        return np.asarray(tension_threshold(tau, f_adm, es), dtype=float)

    def show_path(self, points: np.ndarray | None) -> None:
        """Draw a platform path (N, 3) [m] as a polyline with its end marked, or remove
        it (None)."""
        with self.lock:
            for node in self.path_nodes:
                node.remove()
            self.path_nodes = []
            if points is None or self.closed or len(points) < 2:
                return
            pts = np.asarray(points, dtype=np.float32)
            seg = np.stack([pts[:-1], pts[1:]], axis=1)
            color = palette_rgb(LAMBDA_COLOR)
            self.path_nodes = [
                self.scene.add_line_segments(
                    f"{self.root_name}/retreat/path",
                    points=seg,
                    colors=display_colors(np.array(color)),
                    thickness=3.0,
                    thickness_units="screen",
                ),
                self.scene.add_point_cloud(
                    f"{self.root_name}/retreat/target",
                    points=pts[-1:],
                    colors=color,
                    point_size=0.06,
                    point_shape="circle",
                    point_shading="flat",
                    precision="float32",
                ),
            ]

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

    def robot_nodes(self) -> list:
        """The scene nodes of the robot: frame, platform and cables."""
        return [*self.frame_nodes, *self.cables.nodes()]

    def close(self) -> None:
        """Stop the session's background activity (a playing release); returns once no
        callback of this session is running. A session without a client (built on
        ``server.gui`` / ``server.scene``) also removes its GUI and scene nodes; a
        browser tab's go with its client."""
        with self.lock:
            self.closed = True
            self.release_panel.stop()
        self.workspace_panel.close()
        if self.client is None:
            with self.lock:
                self._teardown()
