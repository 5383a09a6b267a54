"""The workspace result shared by every tab, and its background computation.

The computation runs in a daemon thread, so the server keeps answering (sliders,
other tabs) while it runs; its progress goes to every tab's progress bar through
listeners. One computation runs at a time.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cdpr_ws.errors import Cancelled, CdprError, InputError
from cdpr_ws.robot import Robot

__all__ = ["WorkspaceStore"]

Listener = Callable[[str], None]


class WorkspaceStore:
    """The current workspace result and its computation.

    Attributes:
        result: the ``WorkspaceResult`` shown, or None.
        source: where it came from ("loaded from DIR" or "computed here, step S m").
        progress: fraction done of the running computation [0, 1].
        running: a computation is in progress.
        error: the message of the last failed computation, or "".
        owner: who started the running or last computation, or loaded the result
            (a tab's label, e.g. "tab 3"; "" for the folder given at start).
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.result: Any = None
        self.source = ""
        self.progress = 0.0
        self.running = False
        self.error = ""
        self.owner = ""
        self._listeners: list[Listener] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._cancel = threading.Event()

    # ------------------------------------------------------------ listeners
    def subscribe(self, listener: Listener) -> None:
        """Call ``listener(event)`` on "progress", "result" and "error" events."""
        with self._lock:
            self._listeners.append(listener)

    def unsubscribe(self, listener: Listener) -> None:
        """Stop calling ``listener``."""
        with self._lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    def _emit(self, event: str) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for f in listeners:
            f(event)

    # ------------------------------------------------------------ sources
    def load(self, folder: str | Path, owner: str = "") -> None:
        """Load a result saved by ``WorkspaceResult.save`` (raises a CdprError); ``owner``
        is who asked (a tab's label)."""
        from cdpr_ws.workspace import load_workspace

        result = load_workspace(folder)
        if result.robot_digest != self.robot.digest():
            raise InputError(
                f"{folder}: this workspace was computed for robot {result.robot_name!r} "
                f"(model digest {result.robot_digest}), not for robot {self.robot.name!r} "
                f"(digest {self.robot.digest()}); pass the same --robot"
            )
        if self.running:
            raise InputError(f"{folder}: not loaded, a computation is running")
        self.show(result, f"loaded from {folder}" + (f" by {owner}" if owner else ""), owner)

    def reset(self, robot: Robot) -> None:
        """Drop the result and serve ``robot`` from now on (raises InputError while a
        computation runs)."""
        if self.running:
            raise InputError("a workspace computation is running; wait for it to end")
        self.robot = robot
        self.result = None
        self.source = ""
        self.owner = ""
        self.progress = 0.0

    def show(self, result: Any, source: str, owner: str = "") -> None:
        """Make ``result`` (a ``WorkspaceResult``) the one every tab shows."""
        self.result = result
        self.owner = owner
        self.source = source
        self._emit("result")

    def start(
        self,
        grid: Any,
        kinds: tuple[str, ...] | None = None,
        owner: str = "",
        *,
        loads: Any = None,
        orientations: Any = None,
    ) -> bool:
        """Start computing the workspace on ``grid`` (a ``cdpr_ws.workspace.Grid``) in a
        background thread; False when one is already running. ``owner`` is who started
        it (a tab's label), shown with the result in every tab; ``loads`` (a
        ``LoadSet``, None: the robot file's) and ``orientations`` (an
        ``OrientationSet`` or None) go to ``compute_workspace``."""
        with self._lock:
            if self.running:
                return False
            self.running = True
            self.owner = owner
            self.progress = 0.0
            self.error = ""
            self._cancel.clear()
        self._thread = threading.Thread(
            target=self._compute,
            args=(grid, kinds, loads, orientations),
            name="cdpr-ws-workspace",
            daemon=True,
        )
        self._thread.start()
        self._emit("progress")
        return True

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the running computation; True when none is running any more."""
        t = self._thread
        if t is not None:
            t.join(timeout)
        return not self.running

    def cancel(self) -> None:
        """Ask the running computation to stop (at its next progress report)."""
        self._cancel.set()

    def _on_progress(self, fraction: float) -> None:
        if self._cancel.is_set():
            raise Cancelled("workspace computation cancelled")
        self.progress = min(max(float(fraction), 0.0), 1.0)
        self._emit("progress")

    def _compute(self, grid: Any, kinds: Any, loads: Any, orientations: Any) -> None:
        from cdpr_ws.workspace import compute_workspace

        try:
            result = compute_workspace(
                self.robot,
                grid,
                kinds,
                progress=self._on_progress,
                loads=loads,
                orientations=orientations,
            )
        except Cancelled:
            self.error = "computation cancelled"
        except CdprError as err:
            self.error = str(err)
        except Exception as err:  # the server must keep running; report and go on
            self.error = f"workspace computation failed: {type(err).__name__}: {err}"
        else:
            self.result = result
            by = f"by {self.owner}" if self.owner else "here"
            self.source = f"computed {by}"  # the tab adds the grid (step, points)
            self.progress = 1.0
        finally:
            self.running = False
        self._emit("error" if self.error else "result")
