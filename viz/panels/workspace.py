"""The Workspace tab: layers of the static feasible workspaces (paper §3.3, §6.1), the
release map, a slice tool, their volumes, and the computation in the background."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from cdpr_ws.errors import CdprError, InputError
from cdpr_ws.palette import (
    LAYER_COLORS,
    MIN_TENSION_CMAP,
    RESCUE_BINS,
    RESCUE_COLORS,
    RESCUE_NEVER_COLOR,
    rescue_class,
    rescue_labels,
    rgb,
)

from ..colors import (
    discrete_legend_html,
    gradient_legend_html,
    layer_key_html,
    min_tension_colors,
    releasable_colors,
)
from ..util import (
    MessageBox,
    check_option,
    check_value,
    fmt,
    guard,
    html_table,
    number_text,
    read_number,
    read_numbers,
    watch,
)

if TYPE_CHECKING:
    from ..session import ViewerSession

__all__ = [
    "EXTRA_COLOR",
    "LAYERS",
    "LAYER_COLORS",
    "MAP_MODES",
    "RESCUE_MODES",
    "SLICE_MODES",
    "WorkspacePanel",
    "mask_shell",
    "rescue_colors",
    "shell_points",
    "slice_mask",
]

LAYERS = ("sfw", "pinv", "rsfw_k", "release_safe", "other", "release_map")
"""The layer toggles; ``rsfw_k`` shows the restrained workspace of the selected cable,
``other`` any further set the result holds (capacity margin, interference-free, ...),
and ``release_map`` colours the SFW points by the release map."""

STANDARD_KINDS = ("sfw", "pinv", "release_safe")

SLICE_PLANE_COLOR = (120, 120, 120)
"""RGB of the drawn slice plane (grey, translucent)."""

EXTRA_COLOR = (140, 86, 75)
"""RGB of a set the palette has no colour for (the ``other`` layer)."""

MAP_MODES = (
    "releasable cables",
    "min_tension_k",
    "capacity margin",
    "rescue time, cable k",
    "rescue time, worst cable",
)
"""What the release map colours a point by: the number of cables that can be released
there (discrete), the lowest tension cable k can be brought down to [N], the capacity
margin [N] (when the result has the ``capacity`` kind), or the time to free a hand
caught on cable k, or on the worst cable, in the discrete classes of
:data:`cdpr_ws.palette.RESCUE_BINS` [s] (when it has the ``rescue_time`` kind)."""

RESCUE_MODES = MAP_MODES[3:]


def rescue_colors(times: np.ndarray) -> np.ndarray:
    """sRGB colours (K, 3) uint8 of rescue times (K,) [s]: one per class of
    :data:`cdpr_ws.palette.RESCUE_BINS`, "never" (inf) its own."""
    table = np.array([rgb(c) for c in (*RESCUE_COLORS, RESCUE_NEVER_COLOR)], dtype=np.uint8)
    return table[np.clip(rescue_class(times), 0, len(table) - 1)]


GEOMETRY_KINDS = ("capacity", "interference_free", "sfw_interference_free")
"""Kinds the "capacity and interference" box adds to a computation."""

SLICE_AXES = ("off", "x", "y", "z")

DOT_SHADINGS = ("shaded spheres", "flat discs")
"""How a layer's dots are drawn: viser's "gradient" shading (a sphere-like dot, darker
at its rim: nearer dots, drawn larger by the perspective, cover farther ones with a
visible edge) or "flat" (the palette's exact colour)."""

SLICE_MODES = ("cross-section", "hide beyond", "translucent beyond")
"""The slice tool: only the grid plane nearest the slider; the side up to the plane
(the far side hidden); or that side plus the far side as a faint surface."""

MESH_OPACITY = 0.35
"""Default opacity of the marching-cubes surfaces [-]."""

FAR_OPACITY = 0.12
"""Opacity of the far side of a translucent slice [-]."""

DEFAULT_STEP = 0.1
"""Default grid step of the Compute button [m]."""

STEP_BOUNDS = (0.005, 1.0)
"""Bounds of the step field [m]."""

MIN_AXIS_POINTS = 3
"""A computed grid has at least this many points along each axis."""

MAX_POINTS = 6_000_000
"""Largest grid the Compute button accepts (about a 0.02 m step on CRAFT)."""

POINT_SIZE = {
    "sfw": 0.3,
    "pinv": 0.45,
    "rsfw_k": 0.6,
    "release_safe": 0.75,
    "other": 0.45,
    "release_map": 0.35,
}
"""Dot diameter of each points layer, as a fraction of the grid step [-]. A set nested
in another gets larger dots, so where both hold a grid point the inner set's dot covers
the outer's, and several layers shown at once stay readable."""


def mask_shell(mask: np.ndarray) -> np.ndarray:
    """The points of a boolean grid ``mask`` with at least one of their six neighbours
    outside it (or off the grid): the boundary layer, which hides the interior."""
    from scipy.ndimage import binary_erosion

    return mask & ~binary_erosion(mask, border_value=0)


def _positions(grid: Any, sel: np.ndarray) -> np.ndarray:
    return grid.box_min + grid.step * np.argwhere(sel)


def shell_points(result: Any, kind: str) -> np.ndarray:
    """Positions (K, 3) [m] of the boundary layer (:func:`mask_shell`) of ``kind``."""
    return _positions(result.grid, mask_shell(result.mask(kind)))


def slice_mask(grid: Any, axis: int, at: float, part: str) -> np.ndarray:
    """Grid points selected by a slice plane normal to ``axis`` (0, 1, 2) at ``at`` [m]:
    ``part`` "plane" (the grid plane nearest ``at``), "near" (the points up to and on
    it) or "far" (beyond it). Boolean array of ``grid.shape``."""
    n = grid.shape[axis]
    i0 = int(np.clip(np.round((at - grid.box_min[axis]) / grid.step), 0, n - 1))
    idx = np.arange(n)
    sel = {"plane": idx == i0, "near": idx <= i0, "far": idx > i0}[part]
    shape = [1, 1, 1]
    shape[axis] = n
    return np.broadcast_to(sel.reshape(shape), grid.shape)


def _mask_mesh(result: Any, mask: np.ndarray) -> Any:
    """The marching-cubes surface of any mask of ``result``'s grid (the library's)."""
    part = dataclasses.replace(result, masks={"part": mask}, kinds=("part",))
    return part.mesh("part")


RESCUE_BINS_MID = (
    *(0.5 * (lo + hi) for lo, hi in itertools.pairwise(RESCUE_BINS)),
    2 * RESCUE_BINS[-1],
)
"""A time [s] inside every class of :data:`cdpr_ws.palette.RESCUE_BINS` but the first (for
the legend's swatches)."""


def _seconds(t: float) -> str:
    return "never freed" if math.isinf(t) else f"{t:.3f} s"


def _capacity_top(res: Any) -> float:
    """The top of the capacity colour scale [N]: the largest margin in the SFW (1 N when
    there is none, so the scale never collapses)."""
    values = np.asarray(res.margin("capacity")[res.mask("capacity")], dtype=float)
    top = float(np.nanmax(values)) if values.size else 0.0
    return top if top > 0 else 1.0


class WorkspacePanel:
    """Layer toggles, release map, slice tool, volumes table and the computation.

    Attributes:
        toggles: checkbox per layer of :data:`LAYERS`.
        rsfw_cable: the cable k of the rsfw_k layer and of min_tension_k ("1".."m").
        other_kind: the set shown by the ``other`` layer.
        style: "points" or "mesh"; opacity: the meshes' opacity [-].
        map_mode: what the release map shows (:data:`MAP_MODES`); map_legend: its legend.
        slice_axis, slice_at, slice_mode: the slice tool.
        table: volumes and fractions (HTML); rows: its last rows.
        step, compute_button, progress: the computation controls.
        message: errors (bad step, failed load or computation) and notices.
        source: where the shown result came from.
        nodes: the scene nodes drawn, by (layer, kind, style[, slice...]).
    """

    def __init__(self, session: ViewerSession, gui: viser.GuiApi, scene: viser.SceneApi) -> None:
        self.session = session
        self.scene = scene
        self.gui = gui
        self._slice_plane: Any = None
        self.store = session.context.store
        robot = session.robot
        self.nodes: dict[tuple, Any] = {}
        self.rows: list[list[str]] = []
        self.source = gui.add_markdown("No workspace yet: compute one below.")
        self.toggles: dict[str, viser.GuiCheckboxHandle] = {}
        labels = {
            "rsfw_k": "rsfw_k (cable k released)",
            "other": "other set",
            "release_map": "release map",
        }
        for layer in LAYERS:
            cb = gui.add_checkbox(labels.get(layer, layer), False, disabled=True)
            self.toggles[layer] = cb
        self.rsfw_cable = gui.add_dropdown(
            "cable k", [str(i + 1) for i in range(robot.m)], initial_value="1"
        )
        self.other_kind = gui.add_dropdown("other set", ["none"], initial_value="none")
        self.map_mode = gui.add_dropdown(
            "release map of", list(MAP_MODES), initial_value=MAP_MODES[0]
        )
        self.map_legend = gui.add_html("", visible=False)
        self.key = gui.add_html("", visible=False)
        self.style = gui.add_dropdown("draw as", ["points", "mesh"], initial_value="points")
        self.shading = gui.add_dropdown(
            "dots",
            list(DOT_SHADINGS),
            initial_value=DOT_SHADINGS[0],
            hint="shaded spheres give a depth cue; flat discs show the key's exact colour",
        )
        self.opacity = gui.add_slider(
            "mesh opacity", min=0.05, max=1.0, step=0.05, initial_value=MESH_OPACITY
        )
        with gui.add_folder("Slice", expand_by_default=False) as self.slice_folder:
            self.slice_axis = gui.add_dropdown("slice axis", list(SLICE_AXES), initial_value="off")
            self.slice_at = self._slice_slider(gui, 0.0, 1.0, 0.01, 0.5)
            self.slice_mode = gui.add_dropdown(
                "slice shows", list(SLICE_MODES), initial_value=SLICE_MODES[0]
            )
        self.table = gui.add_html("")
        with gui.add_folder("Compute"):
            self.step = gui.add_text(
                "step [m]",
                number_text(DEFAULT_STEP),
                hint=f"grid spacing, {STEP_BOUNDS[0]:g} to {STEP_BOUNDS[1]:g} m",
            )
            self.box = gui.add_text(
                "box [m]",
                "",
                hint="x0 x1 y0 y1 z0 z1 (as --box); empty: the robot's default box",
            )
            self.orientation_box = gui.add_text(
                "orientation box [rad]",
                "",
                hint="r0 r1 p0 p1 y0 y1 (as --orientation-box): feasible at every sampled "
                "orientation; empty: level",
            )
            self.orientation_samples = gui.add_text(
                "orientation samples",
                "3",
                hint="with an orientation box: samples per axis, corners included (>= 2)",
            )
            self.wrenches = gui.add_text(
                "wrenches [N, N m]",
                "",
                hint="fx fy fz mx my mz, several separated by ';' (as --wrench); empty: "
                "the robot file's [loads]",
            )
            self.payload = gui.add_text(
                "payload [kg]",
                "",
                hint="MIN MAX (as --payload); empty: the robot file's [loads]",
            )
            self.geometry = gui.add_checkbox(
                "capacity and interference",
                False,
                hint="also compute the capacity margin and the interference-free sets "
                "(about twice the time)",
            )
            self.compute_button = gui.add_button("Compute workspace")
            self.progress = gui.add_progress_bar(0.0, animated=False)
        self.message = MessageBox(gui)
        self._watch_inputs()
        self.compute_button.on_click(
            lambda _e: guard(self.message, "workspace not computed", self.compute)
        )
        self._had_result = False
        self.store.subscribe(self._on_store)
        if self.store.result is not None:
            self._on_store("result")
        elif self.store.running:
            self._on_store("progress")

    # ------------------------------------------------------------ inputs
    @staticmethod
    def _slice_slider(
        gui: viser.GuiApi, lo: float, hi: float, step: float, value: float, order=None
    ) -> Any:
        """The *slice at* slider over [lo, hi] [m], its end labels rounded to the mm."""
        return gui.add_slider(
            "slice at [m]",
            min=lo,
            max=hi,
            step=step,
            initial_value=value,
            marks=((lo, f"{lo:.3f}"), (hi, f"{hi:.3f}")),
            order=order,
        )

    def _watch_inputs(self) -> None:
        """Every input of the tab checked on the server, its callback guarded."""
        msg, refresh = self.message, self.refresh_layers
        for layer, cb in self.toggles.items():
            watch(cb, msg, f"layer {layer}", refresh)
        for handle, field, options, apply in (
            (self.rsfw_cable, "cable k", self.rsfw_cable.options, refresh),
            (self.map_mode, "release map of", MAP_MODES, refresh),
            (self.style, "draw as", ("points", "mesh"), refresh),
            (self.shading, "dots", DOT_SHADINGS, self._restyle),
            (self.slice_axis, "slice axis", SLICE_AXES, self._on_axis),
            (self.slice_mode, "slice shows", SLICE_MODES, refresh),
        ):
            watch(handle, msg, field, apply, lambda v, f=field, o=options: check_option(v, f, o))
        watch(
            self.other_kind,
            msg,
            "other set",
            refresh,
            lambda v: check_option(v, "other set", self.other_kind.options),
        )
        watch(
            self.opacity,
            msg,
            "mesh opacity",
            self._set_opacity,
            lambda v: check_value(v, "mesh opacity", 0.05, 1.0, ""),
        )
        self._watch_slice()

    def _watch_slice(self) -> None:
        watch(
            self.slice_at,
            self.message,
            "slice at",
            self.refresh_layers,
            lambda v: check_value(v, "slice at", self.slice_at.min, self.slice_at.max, "m"),
        )

    def compute_request(self) -> tuple[Any, Any, Any]:
        """(grid, loads, orientations) of the Compute folder's fields, checked (raises
        InputError naming the field and the value typed)."""
        from cdpr_ws.sets import LoadSet, OrientationSet
        from cdpr_ws.workspace import Grid

        robot = self.session.robot
        step = read_number(self.step.value, "step", *STEP_BOUNDS, "m")
        if self.box.value.strip():
            box = read_numbers(self.box.value, "box", 6, "m")
        else:
            g = Grid.default(robot, step=STEP_BOUNDS[1])  # the default box, at any step
            box = [float(v) for pair in zip(g.box_min, g.box_max, strict=True) for v in pair]
        lo, hi = np.array(box[0::2]), np.array(box[1::2])
        if np.any(hi < lo):
            raise InputError(f"box: {self.box.value.strip()!r} has a max below its min")
        shape = np.floor((hi - lo) / step + 1e-9).astype(int) + 1
        where = "box" if self.box.value.strip() else "default box"
        if min(shape) < MIN_AXIS_POINTS:
            raise InputError(
                f"step = {self.step.value.strip()} m gives a {tuple(int(v) for v in shape)} grid "
                f"on the {where}; at least {MIN_AXIS_POINTS} points along each axis are "
                "needed: choose a smaller step or a larger box"
            )
        n = int(np.prod(shape))
        if n > MAX_POINTS:
            raise InputError(
                f"step = {self.step.value.strip()} m gives {n} grid points on the {where} (at "
                f"most {MAX_POINTS} here): choose a larger step or a smaller box"
            )
        grid = Grid.from_box(box, step)
        orientations = None
        if self.orientation_box.value.strip():
            obox = read_numbers(self.orientation_box.value, "orientation box", 6, "rad")
            samples = read_number(self.orientation_samples.value, "orientation samples", 2, 9, "")
            if not samples.is_integer():
                raise InputError(f"orientation samples: {samples:g} is not a whole number")
            orientations = OrientationSet(obox, int(samples))
        loads = robot.loads
        wtext, ptext = self.wrenches.value.strip(), self.payload.value.strip()
        if wtext or ptext:
            wrenches = list(loads.wrenches) if loads is not None else []
            if wtext:
                wrenches = [
                    read_numbers(w, "wrenches", 6, "N, N m") for w in wtext.split(";") if w.strip()
                ]
            payload = loads.payload if loads is not None else None
            if ptext:
                payload = read_numbers(ptext, "payload", 2, "kg")
                if not 0.0 <= payload[0] <= payload[1]:
                    raise InputError(f"payload: expected 0 <= MIN <= MAX [kg], got {ptext!r}")
            point = loads.payload_point if loads is not None else np.zeros(3)
            loads = LoadSet(wrenches=wrenches, payload=payload, payload_point=point)
        return grid, loads, orientations

    # ------------------------------------------------------------ actions
    def compute(self) -> bool:
        """Start the computation with the Compute folder's values; False (and a message)
        when a value is bad or one is already running."""
        try:
            grid, loads, orientations = self.compute_request()
        except CdprError as err:
            self.message.show(f"workspace not computed: {err}")
            return False
        kinds = ("all", *GEOMETRY_KINDS) if self.geometry.value else None
        started = self.store.start(
            grid, kinds, owner=self.session.label, loads=loads, orientations=orientations
        )
        if not started:
            self.message.show("a computation is already running", "warning")
            return False
        self.message.clear()
        return True

    def close(self) -> None:
        """Stop listening to the store."""
        self.store.unsubscribe(self._on_store)

    # ------------------------------------------------------------ store events
    def _on_store(self, event: str) -> None:
        guard(self.message, "workspace event", lambda: self._store_event(event))

    def _store_event(self, event: str) -> None:
        with self.session.lock:
            if self.session.closed:
                return
            store = self.store
            self.progress.value = 100.0 * store.progress
            self.compute_button.disabled = store.running
            if store.running:
                self.source.content = f"Computing… {100.0 * store.progress:.0f} % ({store.owner})"
            if event == "error":
                self.message.show(store.error)
                self._describe()
            elif event == "result":
                self.message.clear()
                if self._had_result and store.owner and store.owner != self.session.label:
                    self.message.show(
                        f"{store.owner} replaced the workspace shown in every tab: {store.source}",
                        "info",
                    )
                self._had_result = True
                self.remove_nodes()
                self._describe()
                res = store.result
                extra = [k for k in res.kinds if not _standard(k)]
                self.other_kind.options = extra or ["none"]
                self.other_kind.value = (extra or ["none"])[0]
                self._on_axis()
                files = getattr(self.session, "files_panel", None)
                if files is not None:
                    files.workspace_changed()

    def _describe(self) -> None:
        res = self.store.result
        if res is None:
            self.source.content = "No workspace yet: compute one below."
            return
        g = res.grid
        self.source.content = (
            f"Workspace {self.store.source}: {g.n_points} points, step {g.step:g} m, "
            f"orientation {tuple(round(float(v), 3) for v in g.orientation)} rad"
        )
        rows = []
        for kind in res.kinds:
            rows.append(
                [kind, str(res.count(kind)), fmt(res.volume(kind), 3), _fraction(res, kind)]
            )
        self.rows = rows
        self.table.content = html_table(
            ["set", "points", "volume [m³]", "fraction of SFW"], rows, css_class="cdpr-ws-table"
        ) + (
            '<div style="font-size:0.75em;padding:0 8px">fraction of SFW: of the sets inside '
            "the SFW; – for a set that is not (an interference-free set also holds "
            "points outside the SFW)</div>"
        )

    # ------------------------------------------------------------ layers
    def _kind(self, layer: str) -> str:
        if layer == "rsfw_k":
            return f"rsfw_{self.rsfw_cable.value}"
        if layer == "other":
            return self.other_kind.value
        if layer == "release_map":
            return "sfw"
        return layer

    def _available(self, res: Any, layer: str) -> bool:
        if layer == "release_map":
            if "sfw" not in res.masks:
                return False
            if self.map_mode.value == MAP_MODES[0]:
                return res.releasable is not None
            if self.map_mode.value == MAP_MODES[2]:
                return "capacity" in res.masks and "capacity" in res.margins
            if self.map_mode.value in RESCUE_MODES:
                return getattr(res, "rescue_time", None) is not None
            return res.min_tension is not None
        return self._kind(layer) in res.masks

    def _slice_key(self) -> tuple:
        if self.slice_axis.value == "off":
            return ()
        return (self.slice_axis.value, float(self.slice_at.value), self.slice_mode.value)

    def _key(self, layer: str) -> tuple:
        style = "points" if layer == "release_map" else self.style.value
        kind = self._kind(layer)
        if layer == "release_map":
            kind = {
                MAP_MODES[0]: "count",
                MAP_MODES[2]: "capacity",
                MAP_MODES[3]: f"rescue_time_{self.rsfw_cable.value}",
                MAP_MODES[4]: "rescue_time_worst",
            }.get(self.map_mode.value, f"min_tension_{self.rsfw_cable.value}")
        return (layer, kind, style, *self._slice_key())

    def node(self, layer: str) -> Any:
        """The scene node currently drawn for ``layer`` (None if none)."""
        return self.nodes.get(self._key(layer))

    def far_node(self, layer: str) -> Any:
        """The faint far side of ``layer`` in a translucent slice (None if none)."""
        return self.nodes.get((*self._key(layer), "far"))

    def _on_axis(self) -> None:
        res = self.store.result
        axis = self.slice_axis.value
        if res is not None and axis != "off":
            a = "xyz".index(axis)
            g = res.grid
            lo = float(g.box_min[a])
            hi = lo + g.step * (g.shape[a] - 1)
            if (self.slice_at.min, self.slice_at.max, self.slice_at.step) != (lo, hi, g.step):
                value = float(self.slice_at.value)
                if not lo <= value <= hi:
                    value = lo + g.step * (g.shape[a] // 2)
                order = self.slice_at.order
                self.slice_at.remove()
                with self.slice_folder:
                    self.slice_at = self._slice_slider(
                        self.gui, lo, hi, float(g.step), value, order=order
                    )
                self._watch_slice()
        self.refresh_layers()

    def _set_opacity(self) -> None:
        with self.session.lock:
            for key, node in self.nodes.items():
                if key[2] == "mesh" and key[-1] != "far" and node is not None:
                    node.opacity = float(self.opacity.value)

    def _restyle(self) -> None:
        """Redraw every layer (the dot shading changed)."""
        with self.session.lock:
            self.remove_nodes()
            self.refresh_layers()

    def refresh_layers(self) -> None:
        """Show the checked layers (building their nodes on first use), hide the rest.

        Nodes of another slice position are removed, not kept, so dragging the slice
        slider does not pile up nodes. A checked layer with nothing to draw says so. When
        drawing fails, every layer node is removed (no stale layer stays on screen under
        a new label) and the error propagates to the caller's guard.
        """
        with self.session.lock:
            try:
                self._refresh()
            except Exception:
                self.remove_nodes()
                self.key.visible = False
                self.map_legend.visible = False
                raise
            finally:
                files = getattr(self.session, "files_panel", None)  # None while building
                if files is not None:
                    files.redraw()

    def _refresh(self) -> None:
        res = self.store.result
        if self.session.closed:
            return
        if res is None:
            self._show_key()  # the comparison's part of the key
            return
        wanted = set()
        empty = []
        missing = []
        for layer, cb in self.toggles.items():
            available = self._available(res, layer)
            cb.disabled = not available and not cb.value
            if cb.value and not available:
                missing.append(self._missing(res, layer))
            if not (cb.value and available):
                continue
            key = self._key(layer)
            if key not in self.nodes:
                built = self._build(res, layer, key)
                self.nodes.update(built)
            wanted.update(k for k in self.nodes if k[: len(key)] == key)
            if self.nodes[key] is None:
                empty.append(key[1] if layer != "release_map" else "the release map")
        show_map = self.toggles["release_map"].value and self._available(res, "release_map")
        self.map_legend.visible = show_map
        if show_map:
            self.map_legend.content = self._legend(res)
        current = self._slice_key()
        for key in list(self.nodes):
            node = self.nodes[key]
            sliced = key[3:6] if key[-1] != "far" else key[3:-1]
            if tuple(sliced) != current:
                if node is not None:
                    node.remove()
                del self.nodes[key]
            elif node is not None:
                node.visible = key in wanted
        self._draw_slice_plane(res)
        self._show_key()
        if missing:
            self.message.show("; ".join(missing))
        elif empty:
            where = " in this slice" if current else ""
            self.message.show(f"nothing to draw{where}: {', '.join(empty)} has 0 points", "warning")
        elif self.message.text.startswith(("nothing", "not drawn")):
            self.message.clear()

    def _missing(self, res: Any, layer: str) -> str:
        """Why a ticked ``layer`` cannot be drawn from ``res``."""
        if layer == "release_map":
            mode = self.map_mode.value
            if "sfw" not in res.masks:
                need = "the sfw set"
            elif mode in RESCUE_MODES:
                need = (
                    "the rescue_time kind: load a workspace saved with cdpr-ws workspace "
                    "--kinds ... rescue_time --out DIR"
                )
            elif mode == MAP_MODES[2]:
                need = (
                    "the capacity kind: tick 'capacity and interference' in Compute and "
                    "compute again, or load a workspace saved with --kinds ... capacity"
                )
            else:
                need = "every rsfw_k (compute with the default kinds)"
            return f"not drawn: the release map of {mode} needs {need}"
        return f"not drawn: this workspace has no set {self._kind(layer)!r}"

    def slice_plane(self) -> Any:
        """The drawn slice plane (a translucent grey rectangle), or None."""
        return self._slice_plane

    def _draw_slice_plane(self, res: Any) -> None:
        if self._slice_plane is not None:
            self._slice_plane.remove()
            self._slice_plane = None
        axis = self.slice_axis.value
        if axis == "off":
            return
        a = "xyz".index(axis)
        g = res.grid
        lo = np.asarray(g.box_min, dtype=float)
        hi = lo + g.step * (np.array(g.shape) - 1)
        i0 = int(
            np.clip(np.round((float(self.slice_at.value) - lo[a]) / g.step), 0, g.shape[a] - 1)
        )
        at = lo[a] + g.step * i0
        u, v = [k for k in range(3) if k != a]
        corners = np.zeros((4, 3))
        for n, (cu, cv) in enumerate(
            ((lo[u], lo[v]), (hi[u], lo[v]), (hi[u], hi[v]), (lo[u], hi[v]))
        ):
            corners[n, a], corners[n, u], corners[n, v] = at, cu, cv
        self._slice_plane = self.scene.add_mesh_simple(
            f"{self.session.root_name}/workspace/slice_plane",
            vertices=corners.astype(np.float32),
            faces=np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
            color=SLICE_PLANE_COLOR,
            opacity=0.18,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )

    def _show_key(self) -> None:
        """The colour key of the drawn point and mesh layers (the release map has its own
        legend, the comparison its own in the same key)."""
        rows = []
        res = self.store.result
        for layer, cb in self.toggles.items():
            if layer == "release_map" or not cb.value or res is None:
                continue
            if not self._available(res, layer):
                continue
            rows.append((self._kind(layer), self._color(layer)))
        files = getattr(self.session, "files_panel", None)
        comp = files.key_rows() if files is not None else []
        self.key.visible = bool(rows or comp)
        if self.key.visible:
            self.key.content = layer_key_html(rows, comp)

    def _legend(self, res: Any) -> str:
        if self.map_mode.value == MAP_MODES[0]:
            counts = np.arange(res.m + 1)
            return discrete_legend_html(
                "Releasable cables (SFW points)",
                [str(c) for c in counts],
                releasable_colors(counts, res.m),
            )
        if self.map_mode.value == MAP_MODES[2]:
            return gradient_legend_html(
                "capacity margin: the largest disturbance wrench the cables still balance",
                MIN_TENSION_CMAP,
                0.0,
                _capacity_top(res),
                "N",
            )
        if self.map_mode.value in RESCUE_MODES:
            who = (
                "the worst cable"
                if self.map_mode.value == MAP_MODES[4]
                else f"cable {self.rsfw_cable.value}"
            )
            labels = rescue_labels()
            return discrete_legend_html(
                f"time to free a hand caught on {who} [s] (SFW points)",
                labels,
                rescue_colors(np.array([0.0, *RESCUE_BINS_MID, np.inf])),
            )
        k = int(self.rsfw_cable.value)
        return gradient_legend_html(
            f"min_tension_{k}: lowest tension of cable {k}",
            MIN_TENSION_CMAP,
            0.0,
            float(res.t_max[k - 1]),
            "N",
        )

    def _selection(self, res: Any, mask: np.ndarray, style: str) -> tuple[np.ndarray, Any]:
        """(near part, far part or None) of ``mask`` under the slice tool."""
        axis = self.slice_axis.value
        if axis == "off":
            return mask, None
        a = "xyz".index(axis)
        at = float(self.slice_at.value)
        mode = self.slice_mode.value
        if mode == "cross-section":
            return mask & slice_mask(res.grid, a, at, "plane"), None
        near = mask & slice_mask(res.grid, a, at, "near")
        far = mask & slice_mask(res.grid, a, at, "far") if mode == "translucent beyond" else None
        return near, far

    def _build(self, res: Any, layer: str, key: tuple) -> dict[tuple, Any]:
        """The nodes of ``layer`` under ``key`` (None for an empty selection)."""
        name = f"{self.session.root_name}/workspace/" + "_".join(str(v) for v in key).replace(
            " ", "-"
        )
        style = key[2]
        mask = res.mask("sfw") if layer == "release_map" else res.mask(key[1])
        near, far = self._selection(res, mask, style)
        out: dict[tuple, Any] = {key: None}
        if far is not None and far.any():
            mesh = _mask_mesh(res, far)
            out[(*key, "far")] = self._mesh(f"{name}_far", mesh, self._color(layer), FAR_OPACITY)
        if not near.any():
            return out
        if layer == "release_map":
            sel = mask_shell(near)
            if self.map_mode.value == MAP_MODES[0]:
                colors = releasable_colors(res.releasable[sel], res.m)
            elif self.map_mode.value == MAP_MODES[2]:
                values = np.asarray(res.margin("capacity")[sel], dtype=float)
                colors = min_tension_colors(np.clip(values, 0.0, None), _capacity_top(res))
            elif self.map_mode.value in RESCUE_MODES:
                full = (
                    res.rescue_worst()
                    if self.map_mode.value == MAP_MODES[4]
                    else res.rescue_time[int(self.rsfw_cable.value) - 1]
                )
                colors = rescue_colors(np.asarray(full[sel], dtype=float))
            else:
                k = int(self.rsfw_cable.value)
                values = res.min_tension[k - 1][sel]
                good = np.isfinite(values)
                sel = sel.copy()
                sel[sel] = good
                colors = min_tension_colors(values[good], float(res.t_max[k - 1]))
            if not sel.any():
                return out
            out[key] = self._points(name, _positions(res.grid, sel), colors, layer, res.grid)
        elif style == "mesh":
            mesh = res.mesh(key[1]) if near is mask else _mask_mesh(res, near)
            out[key] = self._mesh(name, mesh, self._color(layer), float(self.opacity.value))
        else:
            pts = _positions(res.grid, mask_shell(near))
            out[key] = self._points(name, pts, self._color(layer), layer, res.grid)
        return out

    def readout_at(self, origin: np.ndarray, direction: np.ndarray) -> str:
        """The readout of the grid point of a drawn layer nearest to the ray ``origin``
        (3,) [m] + t ``direction`` (3,): within 0.75 step of the ray, the nearest to the
        camera. Its coordinates, the sets that hold it and the values the result has
        there: releasable count, min_tension_k of the *cable k*, the SFW's margin, the
        capacity margin; the comparison's part when one is drawn."""
        res = self.store.result
        if res is None:
            return "no workspace is shown"
        g = res.grid
        drawn = np.zeros(g.shape, dtype=bool)
        for layer, cb in self.toggles.items():
            if cb.value and self._available(res, layer):
                mask = res.mask("sfw") if layer == "release_map" else res.mask(self._kind(layer))
                drawn |= self._selection(res, mask, "points")[0]
        if not drawn.any():
            return "no layer is drawn: tick one to read its values"
        idx = np.argwhere(drawn)
        pts = g.box_min + g.step * idx
        d = np.asarray(direction, dtype=float)
        d = d / np.linalg.norm(d)
        rel = pts - np.asarray(origin, dtype=float)
        t = rel @ d
        miss = np.linalg.norm(rel - t[:, None] * d, axis=1)
        near = (miss <= 0.75 * g.step) & (t > 0)
        if not near.any():
            return "no drawn point under the click"
        i = int(np.flatnonzero(near)[np.argmin(t[near])])
        ijk = tuple(int(v) for v in idx[i])
        p = pts[i]
        lines = [f"point x = {p[0]:.3f} m, y = {p[1]:.3f} m, z = {p[2]:.3f} m"]
        held = [k for k in res.kinds if res.masks[k][ijk]]
        lines.append("in: " + (", ".join(held) if held else "no set"))
        if res.releasable is not None:
            lines.append(f"releasable cables: {int(res.releasable[ijk])} of {res.m}")
        if res.min_tension is not None:
            k = int(self.rsfw_cable.value)
            v = float(res.min_tension[k - 1][ijk])
            lines.append(
                f"min_tension_{k}: {fmt(v)} N" if np.isfinite(v) else f"min_tension_{k}: undefined"
            )
        if getattr(res, "rescue_time", None) is not None:
            k = int(self.rsfw_cable.value)
            t_k, worst = float(res.rescue_time[k - 1][ijk]), float(res.rescue_worst()[ijk])
            lines.append(f"rescue time, cable {k}: {_seconds(t_k)}; worst cable: {_seconds(worst)}")
        for kind, label in (("sfw", "SFW margin"), ("capacity", "capacity margin")):
            if kind in res.margins:
                lines.append(f"{label}: {fmt(float(res.margins[kind][ijk]))} N")
        files = getattr(self.session, "files_panel", None)
        part = files.part_at(p) if files is not None else None
        if part is not None:
            lines.append(f"comparison: {part}")
        return "\n".join(lines)

    @staticmethod
    def _color(layer: str) -> tuple[int, int, int]:
        return LAYER_COLORS.get(layer, EXTRA_COLOR)

    def _points(self, name: str, pts: np.ndarray, colors: Any, layer: str, grid: Any) -> Any:
        # viser draws point colours as given (sRGB): the palette goes in unchanged
        if not isinstance(colors, tuple):
            colors = np.asarray(colors, dtype=np.uint8)
        return self.scene.add_point_cloud(
            name,
            points=pts.astype(np.float32),
            colors=colors,
            point_size=POINT_SIZE[layer] * float(grid.step),
            point_shape="circle",
            point_shading="flat" if self.shading.value == DOT_SHADINGS[1] else "gradient",
            precision="float32",
        )

    def _mesh(self, name: str, mesh: Any, color: tuple[int, int, int], opacity: float) -> Any:
        return self.scene.add_mesh_simple(
            name,
            vertices=np.asarray(mesh.vertices, dtype=np.float32),
            faces=np.asarray(mesh.faces, dtype=np.uint32),
            color=color,
            opacity=opacity,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )

    def remove_nodes(self) -> None:
        """Remove every layer node of this tab from the scene."""
        for node in self.nodes.values():
            if node is not None:
                node.remove()
        self.nodes.clear()
        if self._slice_plane is not None:
            self._slice_plane.remove()
            self._slice_plane = None


def _fraction(res: Any, kind: str) -> str:
    """The table's "fraction of SFW" of ``kind``: its share of the SFW's points when it
    lies inside the SFW, else an en dash (a ratio above 1 would read as a fraction)."""
    if "sfw" not in res.masks:
        return "–"
    mask, sfw = res.mask(kind), res.mask("sfw")
    if np.any(mask & ~sfw):
        return "–"
    return fmt(res.fraction(kind), 3)


def _standard(kind: str) -> bool:
    return kind in STANDARD_KINDS or (kind.startswith("rsfw_") and kind[5:].isdigit())
