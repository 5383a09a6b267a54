"""One viewer session: the GUI tabs and the platform/cables of one browser tab.

A session is built on a pair of viser APIs. The app builds one per connected browser
tab on ``client.gui`` / ``client.scene``, so each tab has its own pose, layers and
release. Tests build one on ``server.gui`` / ``server.scene`` and drive its handles
without a browser.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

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
from .scene import CAMERA_PRESETS, CableScene, add_axes, add_frame, camera_preset, pose_transform
from .util import MessageBox, guard, read_number, watch
from .workspace_store import WorkspaceStore

__all__ = ["READOUT_HINT", "ViewerContext", "ViewerSession"]

READOUT_HINT = (
    '<div class="cdpr-readout" style="font-size:0.8em;padding:2px 8px">Click a point of a '
    "layer in the scene for its coordinates and values.</div>"
)

ORTHO_HINT = "2°"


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
        search_root: the folder the Files panel looks for saved workspaces and robot
            files in (default: the current folder).
    """

    robot: Robot
    store: WorkspaceStore
    initial_pose: np.ndarray | None = None
    sessions: list = field(default_factory=list)
    hide_scene: bool = False
    compare_with: str | None = None
    search_root: Path = field(default_factory=Path.cwd)

    def switch_robot(self, robot: Robot, source: str, by: str) -> None:
        """Show ``robot`` in every tab: the workspace is dropped (it belongs to the old
        robot) and every session is rebuilt, with a note naming who loaded it and what
        was reset."""
        self.store.reset(robot)
        self.robot = robot
        self.initial_pose = None
        note = (
            f"{by} loaded robot {robot.name!r} from {source} for every tab. Reset: the "
            "workspace (it belonged to the old robot), layers, slice, comparison, release "
            "plan and retreat path, typed values; the pose is kept when it lies in the new "
            "frame."
        )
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
        """Build the tabs' contents and the scene nodes for ``context.robot`` at ``pose``
        (None: the robot's default pose). The header, the notice line and the tab group
        are made once and kept across robot loads, so the tab shown stays shown."""
        context = self.context
        self.robot = context.robot
        pose = default_pose(self.robot) if pose is None else pose
        self.tension = None
        self.shown = "pose"
        self.path_nodes: list = []
        self._gizmo_quiet = False
        scene, gui = self.scene, self.gui
        with self.lock:  # store events wait until the session is whole
            gui.set_panel_label(f"cdpr-ws: {self.robot.name}")
            if not hasattr(self, "tabs"):
                self.header = gui.add_markdown("")
                self.notice = MessageBox(gui)
                self.tabs = gui.add_tab_group()
                self.tab = {
                    name: self.tabs.add_tab(name) for name in ("Pose", "Workspace", "Release")
                }
            self.header.content = f"**Robot {self.robot.name}**: {self.robot.m} cables"
            self.root = scene.add_frame(
                self.root_name, show_axes=False, visible=not context.hide_scene
            )
            self.frame_nodes = add_frame(scene, self.robot, prefix=f"{self.root_name}/frame")
            self.axes_nodes = add_axes(scene, self.robot, prefix=f"{self.root_name}/axes")
            self.cables = CableScene(scene, self.robot, prefix=f"{self.root_name}/robot")
            position, wxyz = pose_transform(pose)
            self.gizmo = scene.add_transform_controls(
                f"{self.root_name}/gizmo",
                scale=0.6,
                position=position,
                wxyz=wxyz,
                visible=False,
                depth_test=False,
            )
            with self.tab["Pose"]:
                self.pose_panel = PosePanel(self, gui, pose)
                self._build_view_folder(gui)
            with self.tab["Workspace"]:
                self.workspace_panel = WorkspacePanel(self, gui, scene)
                self.files_panel = FilesPanel(self, gui, scene)
                self.readout = gui.add_html(READOUT_HINT)
            with self.tab["Release"]:
                self.release_panel = ReleasePanel(self, gui)
            self.gizmo.on_update(self._on_gizmo)
            self._click = scene.on_click()(self._on_click)
            self.workspace_panel.refresh_layers()
            self.pose_changed()

    def _build_view_folder(self, gui: viser.GuiApi) -> None:
        """The *View* folder: camera presets, the near-orthographic view, the axes and
        dragging the platform."""
        msg = self.pose_panel.message
        with gui.add_folder("View", expand_by_default=False):
            self.drag = gui.add_checkbox(
                "drag the platform",
                False,
                hint="a gizmo on the platform: drag its arrows, planes or rings to move it",
            )
            self.ortho = gui.add_checkbox(
                "orthographic",
                False,
                hint=f"a narrow view ({ORTHO_HINT}) from far away: parallel lines stay parallel",
            )
            self.show_axes = gui.add_checkbox("axes [m]", True)
            self.camera_buttons = gui.add_button_group(
                "camera", [*CAMERA_PRESETS, "along slice axis"]
            )
        watch(self.drag, msg, "drag the platform", self._on_drag)
        watch(self.show_axes, msg, "axes", self._on_axes)
        watch(self.ortho, msg, "orthographic", lambda: self.set_camera(self.camera_view))
        self.camera_view = "front"
        self.camera_buttons.on_click(
            lambda e: guard(msg, "camera not moved", lambda: self.set_camera(e.target.value))
        )

    def set_camera(self, preset: str) -> dict:
        """Move this tab's camera to ``preset`` (:data:`~cdpr_ws_viz.scene.CAMERA_PRESETS`
        or "along slice axis"), near-orthographic when *orthographic* is ticked; returns
        the camera set (raises InputError for "along slice axis" without a slice)."""
        from cdpr_ws.errors import InputError

        if preset == "along slice axis":
            axis = self.workspace_panel.slice_axis.value
            if axis == "off":
                raise InputError("along slice axis: choose a slice axis in the Workspace tab first")
            preset = {"x": "side", "y": "front", "z": "top"}[axis]
        cam = camera_preset(self.robot, preset, bool(self.ortho.value))
        self.camera_view = preset
        if self.client is not None:
            c = self.client.camera
            with self.client.atomic():
                c.far = cam["far"]
                c.fov = cam["fov"]
                c.up_direction = tuple(cam["up"])
                c.position = tuple(float(v) for v in cam["position"])
                c.look_at = tuple(float(v) for v in cam["look_at"])
        return cam

    def _on_axes(self) -> None:
        for node in self.axes_nodes:
            node.visible = bool(self.show_axes.value)

    def _on_drag(self) -> None:
        with self.lock:
            self.gizmo.visible = bool(self.drag.value)
            self._place_gizmo(self.pose_panel.pose())

    def _place_gizmo(self, pose: np.ndarray) -> None:
        self._gizmo_quiet = True
        try:
            position, wxyz = pose_transform(pose)
            self.gizmo.position = position
            self.gizmo.wxyz = wxyz
        finally:
            self._gizmo_quiet = False

    def _on_gizmo(self, _event: object) -> None:
        guard(self.pose_panel.message, "platform not moved", self._gizmo_moved)

    def _gizmo_moved(self) -> None:
        """The gizmo was dragged: its pose becomes the sliders' pose when it lies in the
        frame box and within the angle limits; else the gizmo goes back and says why."""
        import viser.transforms as vtf

        if self._gizmo_quiet or self.closed:
            return
        rpy = vtf.SO3(np.asarray(self.gizmo.wxyz, dtype=float)).as_rpy_radians()
        pose = np.array(
            [*np.asarray(self.gizmo.position, dtype=float), rpy.roll, rpy.pitch, rpy.yaw]
        )
        why = check_pose(self.robot, pose)
        if why is not None:
            self._place_gizmo(self.pose_panel.pose())
            self.pose_panel.message.show(f"{why}; the platform was not moved")
            return
        self.pose_panel.message.clear()
        self.pose_panel.set_pose(pose)

    def _on_click(self, event: object) -> None:
        guard(
            self.workspace_panel.message,
            "no readout",
            lambda: self.show_readout(
                np.asarray(event.ray_origin, dtype=float),
                np.asarray(event.ray_direction, dtype=float),
            ),
        )

    def show_readout(self, origin: np.ndarray, direction: np.ndarray) -> str:
        """The readout of the drawn point nearest to the click's ray (origin (3,) [m],
        direction (3,)): its coordinates and every layer's value there; shown under the
        Workspace tab's folders and returned (plain text)."""
        import html

        text = self.workspace_panel.readout_at(origin, direction)
        self.readout.content = (
            '<div class="cdpr-readout" style="font-size:0.8em;padding:2px 8px;'
            f'white-space:pre-wrap">{html.escape(text)}</div>'
        )
        return text

    def rebuild(self, note: str = "") -> None:
        """Rebuild the tabs' contents and the nodes for the context's (new) robot,
        keeping the pose when it is inside the new frame and the tab shown; ``note`` is
        shown above the tabs (always visible)."""
        with self.lock:
            if self.closed:
                return
            pose = self.pose_panel.pose()
            self.release_panel.stop()
            self.workspace_panel.close()
            self._teardown(keep_tabs=True)
            if check_pose(self.context.robot, pose) is not None:
                pose = None
            self._build(pose)
            if note:
                self.notice.show(note, "info")

    def _teardown(self, keep_tabs: bool = False) -> None:
        self.show_path(None)
        self.files_panel.remove_nodes()
        self.workspace_panel.remove_nodes()
        self.scene.remove_click_callback(self._click)
        for node in [*self.robot_nodes(), *self.axes_nodes, self.gizmo]:
            node.remove()
        self.root.remove()
        if keep_tabs:
            for tab in self.tab.values():
                # viser has no "clear this tab": remove each child it holds
                for child in tuple(tab._children.values()):
                    child.remove()
        else:
            self.tabs.remove()
            self.header.remove()
            self.notice.handle.remove()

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
            self._place_gizmo(pose)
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
