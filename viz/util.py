"""Small helpers shared by the panels: messages, HTML tables, number formatting."""

from __future__ import annotations

import html
import math
from collections.abc import Sequence

import viser

__all__ = ["MessageBox", "fmt", "html_table"]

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
