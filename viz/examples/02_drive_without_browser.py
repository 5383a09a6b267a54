"""Drive the viewer's GUI handles from Python, without a browser.

    python3 viz/examples/02_drive_without_browser.py

A session is built on ``server.gui`` / ``server.scene``; assigning a handle's value
runs its callbacks as a browser edit would. This plans the release of cable 1 at the
paper's pose and prints the polygon at the three bounds of the paper's Fig. 24.
"""

from __future__ import annotations

import numpy as np
import viser

from cdpr_ws import load_robot
from cdpr_ws_viz.session import ViewerContext, ViewerSession
from cdpr_ws_viz.workspace_store import WorkspaceStore


def main() -> None:
    robot = load_robot("craft")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        context = ViewerContext(
            robot=robot,
            store=WorkspaceStore(robot),
            initial_pose=np.array([2.5, 3.0, 0.5, 0, 0, 0]),
        )
        session = ViewerSession(context, server.gui, server.scene)
        print("cable tensions [N]:", np.round(session.cables.state.tau, 2))
        release = session.release_panel
        # the number fields are text, read as typed
        release.rise.value, release.hold.value, release.fall.value = "0.2", "0.2", "0.2"
        release.dt.value = "0.0025"  # t_max,1 = 80 - 400 t N hits 9 N and 3 N on samples
        if not release.plan():
            print(release.message.text)
            return
        traj = release.trajectory
        for bound in (80.0, 9.0, 3.0):  # Fig. 24 (a), (b), (c)
            t = float(traj.t[np.argmin(np.abs(traj.t_max_k[: traj.samples // 2] - bound))])
            release.time.value = t
            poly = release.polygon
            print(
                f"t = {t:.2f} s, t_max,1 = {traj.t_max_k[traj.sample_at(t)]:5.1f} N: "
                f"{poly.vertices.shape[0]} vertices, area {poly.area:7.1f} N^2, "
                f"lambda* = {np.round(poly.lam, 2)} N"
            )
        session.close()
    finally:
        server.stop()


if __name__ == "__main__":
    main()
