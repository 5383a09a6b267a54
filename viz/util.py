"""Small helpers shared by the panels: messages, HTML tables, number formatting."""

from __future__ import annotations

import html
import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

import viser

from cdpr_ws.errors import CdprError, InputError

__all__ = [
    "LOG",
    "MessageBox",
    "check_option",
    "check_value",
    "fmt",
    "guard",
    "html_table",
    "number_text",
    "read_number",
    "read_numbers",
    "watch",
]

LOG = logging.getLogger("cdpr_ws_viz")
"""The viewer's log: every refused input (warning) and failed callback (error, with the
traceback) is written here as well as shown in the tab."""

CHROMIUM = "/usr/bin/chromium"
"""Debian's Chromium, used headless by the screenshot example and the browser test."""

CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
"""Flags for a headless Chromium on a closed network (no background connections)."""


def number_text(value: float) -> str:
    """A number as a field shows it: the shortest text that reads back the same value
    (``repr``), so 1e-4 and 0.005 stay what they are."""
    v = float(value)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def read_number(
    text: str,
    field: str,
    lo: float,
    hi: float,
    unit: str,
    *,
    lo_open: bool = False,
) -> float:
    """The number typed in the text field ``field``, checked against its bounds.

    The text is parsed as Python does (``1e-4``, ``0.005``, ``1e9``), never rounded.

    Args:
        text: what the user typed.
        field: the field's label, for the message.
        lo, hi: the documented bounds, in ``unit``; ``lo_open``: ``lo`` itself excluded.

    Raises:
        InputError: not a finite number, or outside the bounds (the message names the
            field, the value typed and the bounds).
    """
    raw = str(text).strip()
    try:
        v = float(raw)
    except ValueError:
        raise InputError(f"{field}: {raw!r} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{field}: {raw!r} is not a finite number")
    below = v <= lo if lo_open else v < lo
    if below or v > hi:
        left = "(" if lo_open else "["
        sp = f" {unit}" if unit else ""
        raise InputError(f"{field} = {raw}{sp} is outside {left}{lo:g}, {hi:g}]{sp}")
    return v


def read_numbers(text: str, field: str, count: int, unit: str) -> list[float]:
    """``count`` finite numbers typed in ``field`` (spaces or commas between them).

    Raises:
        InputError: another count, a non-number or a non-finite number (the message
            names the field and the text typed).
    """
    parts = str(text).replace(",", " ").split()
    if len(parts) != count:
        raise InputError(f"{field}: type {count} numbers [{unit}], got {len(parts)} in {text!r}")
    out = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise InputError(f"{field}: {p!r} is not a number") from None
        if not math.isfinite(v):
            raise InputError(f"{field}: {p!r} is not a finite number")
        out.append(v)
    return out


def check_value(value: Any, field: str, lo: float, hi: float, unit: str) -> float:
    """A slider's or number box's value as the server received it, checked: a finite
    number in [lo, hi] [unit] (the browser's own clamping is not relied on).

    Raises:
        InputError: not a number, not finite, or outside [lo, hi].
    """
    sp = f" {unit}" if unit else ""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{field}: {value!r} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{field}: {value!r} is not a finite number")
    tol = 1e-9 * max(1.0, abs(lo), abs(hi))
    if v < lo - tol or v > hi + tol:
        raise InputError(f"{field} = {v:g}{sp} is outside [{lo:.4g}, {hi:.4g}]{sp}")
    return v


def check_option(value: Any, field: str, options: Sequence[str]) -> str:
    """A dropdown's value, checked against its options (raises InputError)."""
    if value not in tuple(options):
        raise InputError(f"{field}: {value!r} is not one of {', '.join(map(str, options))}")
    return str(value)


def guard(message: MessageBox, what: str, fn: Callable[[], Any]) -> Any:
    """Run ``fn()``; an exception becomes a red message in ``message`` and a log line
    instead of a traceback in the server's log and a stale view. A ``CdprError`` is a
    refused input (its message); anything else is a bug, logged with its traceback.
    Returns ``fn()``'s value, or None when it raised."""
    try:
        return fn()
    except CdprError as err:
        LOG.warning("%s: %s", what, err)
        message.show(f"{what}: {err}")
    except Exception as err:
        LOG.exception("%s failed", what)
        message.show(f"{what} failed: {type(err).__name__}: {err} (written to the server log)")
    return None


def watch(
    handle: Any,
    message: MessageBox,
    what: str,
    apply: Callable[[], Any],
    check: Callable[[Any], Any] | None = None,
) -> None:
    """Attach the callback of a GUI input: ``check(value)`` on the server (raises a
    CdprError for a bad value; the input then goes back to its last good value and the
    message says why), then ``apply()`` under :func:`guard`."""
    state = {"good": handle.value, "quiet": False}

    def on_update(_event: Any) -> None:
        if state["quiet"]:
            return
        value = handle.value
        if check is not None:
            try:
                check(value)
            except CdprError as err:
                LOG.warning("%s: refused %r: %s", what, value, err)
                state["quiet"] = True
                try:
                    handle.value = state["good"]
                finally:
                    state["quiet"] = False
                message.show(f"{err}; kept {state['good']!r}")
                return
        state["good"] = value
        guard(message, what, apply)

    handle.on_update(on_update)


_LEVEL_COLOR = {"error": "#c92a2a", "warning": "#e67700", "info": "#1864ab"}


def fmt(value: float, digits: int = 2) -> str:
    """A number for a table cell, or an en dash for NaN / None."""
    if value is None:
        return "–"
    v = float(value)
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    if round(v, digits) == 0.0:
        v = 0.0  # no "-0.00"
    return f"{v:.{digits}f}"


def html_table(header: Sequence[str], rows: Sequence[Sequence[str]], *, css_class: str = "") -> str:
    """A compact HTML table; cells are escaped, except cells starting with ``<span``
    (colour swatches built by the panels)."""

    def cell(text: str, tag: str) -> str:
        body = text if text.startswith("<span") else html.escape(text)
        return f'<{tag} style="padding:1px 6px;text-align:right">{body}</{tag}>'

    head = "".join(cell(h, "th") for h in header)
    body = "".join("<tr>" + "".join(cell(c, "td") for c in row) + "</tr>" for row in rows)
    return (
        f'<table class="{html.escape(css_class)}" '
        'style="font-size:0.8em;border-collapse:collapse;margin:0 auto">'
        f"<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
    )


class MessageBox:
    """A GUI message line: hidden when empty, coloured by level.

    Attributes:
        text: the current message (plain text), "" when none.
        level: "error", "warning" or "info".
    """

    def __init__(self, gui: viser.GuiApi) -> None:
        self.handle = gui.add_html("", visible=False)
        self.text = ""
        self.level = "info"

    def show(self, text: str, level: str = "error") -> None:
        """Show ``text`` at ``level``."""
        self.text = text
        self.level = level
        color = _LEVEL_COLOR.get(level, _LEVEL_COLOR["info"])
        self.handle.content = (
            f'<div class="cdpr-message cdpr-{level}" style="color:{color};font-size:0.85em;'
            f'padding:2px 8px;white-space:pre-wrap">{html.escape(text)}</div>'
        )
        self.handle.visible = True

    def clear(self) -> None:
        """Hide the message."""
        self.text = ""
        self.handle.visible = False
