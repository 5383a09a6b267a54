"""Serve the viewer for CRAFT at the paper's release pose, until Ctrl-C.

    python3 viz/examples/01_view_craft.py [--port 8080]

The same as ``cdpr-ws view --pose 2.5 3 0.5 0 0 0``, from Python.
"""

from __future__ import annotations

import argparse

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws_viz.app import ViewerApp


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, default=8080, help="TCP port (0: any free one)")
    args = parser.parse_args()
    app = ViewerApp(
        load_robot("craft"), port=args.port, initial_pose=np.array([2.5, 3.0, 0.5, 0, 0, 0])
    )
    print(f"viewer at {app.url} (Ctrl-C to stop)")
    app.serve_forever()


if __name__ == "__main__":
    main()
