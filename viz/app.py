"""The viewer application: a viser server, the shared frame, one session per tab.

    >>> from cdpr_ws import load_robot
    >>> from cdpr_ws_viz.app import ViewerApp
    >>> app = ViewerApp(load_robot("craft"), host="127.0.0.1", port=0)  # doctest: +SKIP
    >>> print(app.url)                                                  # doctest: +SKIP
    >>> app.serve_forever()  # Ctrl-C stops it                          # doctest: +SKIP

Every browser tab that connects gets its own :class:`~cdpr_ws_viz.session.ViewerSession`
on its client handle (its own pose, layers, release and scene nodes); the workspace
result is shared, and says which tab computed or loaded it.
"""

from __future__ import annotations

import ctypes
import gc
import threading
import time
from pathlib import Path

import numpy as np
import plotly.graph_objects as go
import viser

from cdpr_ws.robot import Robot
from cdpr_ws.tension import solve_tensions

from .colors import tension_colors
from .panels.pose import default_pose
from .scene import frame_box
from .session import ViewerContext, ViewerSession
from .workspace_store import WorkspaceStore

__all__ = ["ViewerApp", "release_free_memory"]


def release_free_memory() -> None:
    """Collect garbage and hand the freed heap back to the system (glibc's
    ``malloc_trim``; nothing elsewhere), so that the server's resident memory falls
    back once a tab's messages and scene are freed instead of staying at its peak."""
    gc.collect()
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc
        return
    libc.malloc_trim(0)


class ViewerApp:
    """A running viewer.

    Args:
        robot: the robot to show.
        workspace_dir: a folder written by ``WorkspaceResult.save`` to load, or None
            (the Workspace tab then offers to compute one).
        host: interface to bind; the default 127.0.0.1 serves this machine only (use
            an SSH tunnel to view it from elsewhere, docs/viewer.md).
        port: TCP port; 0 picks a free one (see :attr:`port`).
        initial_pose: the pose tabs open at (6,) [m, rad]; default the frame centre.
        compare_dir: a saved workspace folder every tab compares the shown workspace
            with at start (``cdpr-ws view --design``: the base robot's); None: none.
        hide_scene: test only: draw nothing in the 3-D scene (every tab's root node is
            hidden), so that a browser test can prove it notices a missing scene.
        search_root: where the Files panel looks for saved workspaces and robot files
            (default: the folder above ``workspace_dir``, else the current folder).
    """

    def __init__(
        self,
        robot: Robot,
        *,
        workspace_dir: str | Path | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        initial_pose: np.ndarray | None = None,
        hide_scene: bool = False,
        compare_dir: str | Path | None = None,
        search_root: str | Path | None = None,
    ) -> None:
        store = WorkspaceStore(robot)
        if workspace_dir is not None:
            store.load(workspace_dir)  # raises a CdprError on a bad folder, before serving
        if search_root is None:
            search_root = Path(workspace_dir).resolve().parent if workspace_dir else Path.cwd()
        self.context = ViewerContext(
            robot=robot,
            initial_pose=initial_pose,
            store=store,
            hide_scene=hide_scene,
            compare_with=None if compare_dir is None else str(compare_dir),
            search_root=Path(search_root),
        )
        self.sessions: dict[int, ViewerSession] = {}
        self._lock = threading.Lock()
        self.server = viser.ViserServer(host=host, port=port, label=f"cdpr-ws: {robot.name}")
        self.host = host
        self._configure(self.server.gui)
        self._place_camera()
        self.server.scene.set_up_direction("+z")
        self._warm_up()
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    @property
    def port(self) -> int:
        """The port actually bound."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The viewer's address."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}"

    @staticmethod
    def _configure(gui: viser.GuiApi) -> None:
        gui.configure_theme(control_width="large", show_share_button=False)

    def _place_camera(self) -> None:
        lo, hi = frame_box(self.context.robot)
        centre = 0.5 * (lo + hi)
        size = hi - lo
        cam = self.server.initial_camera
        target = np.array([centre[0], centre[1], 0.4 * hi[2]])
        eye = target + np.array([0.75 * size[0], -1.05 * size[1], hi[2] + 0.05 * size[2]])
        # aim a little to the right of the frame, so that the GUI panel (on the right of
        # the page) does not hide it
        forward = (target - eye) / np.linalg.norm(target - eye)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        shift = 0.22 * float(np.linalg.norm(size[:2])) * right / np.linalg.norm(right)
        cam.look_at = tuple(float(v) for v in target + shift)
        cam.position = tuple(float(v) for v in eye + shift)
        cam.up = (0.0, 0.0, 1.0)

    def _warm_up(self) -> None:
        """Do once, before any tab connects, what the first tab would otherwise pay for:
        load the compiled tension model, the colour tables and plotly. The server's
        memory before the first tab then already holds them, and a tab's cost is its
        own (docs/viewer.md, "Load and memory")."""
        robot = self.context.robot
        pose = self.context.initial_pose
        pose = default_pose(robot) if pose is None else pose
        res = solve_tensions(robot, np.asarray(pose, dtype=float))
        tension_colors(res.tau[0], robot.t_min, robot.t_max, bool(res.found[0]))
        go.Figure(go.Scatter(x=[0.0], y=[0.0]))

    # ------------------------------------------------------------- clients
    def _on_connect(self, client: viser.ClientHandle) -> None:
        self._configure(client.gui)
        session = ViewerSession(self.context, client.gui, client.scene, client)
        with self._lock:
            self.sessions[client.client_id] = session
            self.context.sessions.append(session)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
            if session is not None and session in self.context.sessions:
                self.context.sessions.remove(session)
        if session is not None:
            session.close()
        release_free_memory()

    # ------------------------------------------------------------- lifetime
    def stop(self) -> None:
        """Stop every session, the background computation and the server (once: a second
        call does nothing)."""
        with self._lock:
            if getattr(self, "_stopped", False):
                return
            self._stopped = True
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for s in sessions:
            s.close()
        self.context.store.cancel()
        self.server.stop()

    def serve_forever(self) -> None:
        """Block until Ctrl-C (KeyboardInterrupt), then stop cleanly."""
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()
