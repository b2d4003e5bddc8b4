"""A countdown for a timed step: what is timed, time left, and a progress bar.

The bar is drawn as text (no animation), so a screenshot of it is the same every time.
"""

from __future__ import annotations

import logging

from textual.app import ComposeResult
from textual.containers import Vertical
from textual.widgets import Label, Static

logger = logging.getLogger(__name__)


def format_seconds(seconds: float) -> str:
    """``85 s``, ``29 min 40 s``, ``11 h 58 min``: the units a technician reads."""
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        m, s = divmod(s, 60)
        return f"{m} min {s:02d} s"
    h, rest = divmod(s, 3600)
    return f"{h} h {rest // 60:02d} min"


def bar_text(fraction: float, width: int) -> str:
    """``━━━━━━╺────── 46 %`` filling ``width`` characters."""
    fraction = min(max(fraction, 0.0), 1.0)
    cells = max(width - 6, 4)
    filled = int(round(fraction * cells))
    return "█" * filled + "░" * (cells - filled) + f" {fraction * 100:3.0f} %"


class Countdown(Vertical):
    """``exposure: 62 s left of 85 s`` above a bar that fills as the time passes."""

    DEFAULT_CSS = """
    Countdown { height: 2; }
    Countdown > #countdown-label { width: 100%; text-style: bold; }
    Countdown > #countdown-bar { width: 100%; color: $accent; }
    """

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self._fraction: float | None = None
        self._label = "no timed phase"
        self._bar = ""

    def compose(self) -> ComposeResult:
        yield Label("no timed phase", id="countdown-label")
        yield Static("", id="countdown-bar")

    def show(self, label: str, done: float, total: float) -> None:
        """Show ``done`` of ``total`` s of the phase ``label``."""
        left = max(0.0, total - done)
        text = f"{label}: {format_seconds(left)} left of {format_seconds(total)}"
        fraction = done / total if total > 0 else 1.0
        if text != self._label:
            self._label = text
            self.query_one("#countdown-label", Label).update(text)
        if fraction != self._fraction:
            self._fraction = fraction
            self._draw()

    def clear(self) -> None:
        """No timed phase now."""
        if self._label != "no timed phase" or self._fraction is not None:
            self._label = "no timed phase"
            self.query_one("#countdown-label", Label).update(self._label)
            self._fraction = None
            self._draw()

    def on_resize(self) -> None:
        self._draw()

    def _draw(self) -> None:
        text = "" if self._fraction is None else bar_text(self._fraction, max(self.size.width, 20))
        if text != self._bar:
            self._bar = text
            self.query_one("#countdown-bar", Static).update(text)
