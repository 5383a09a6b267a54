"""Small helpers shared by the panels: messages, HTML tables, number formatting."""

from __future__ import annotations

import html
import math
from collections.abc import Sequence

import viser

from cdpr_ws.errors import InputError

__all__ = ["MessageBox", "fmt", "html_table", "number_text", "read_number"]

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
