"""The bar that says which station this is, and the banner that cannot be missed under UV.

Both read the app's attributes (``uv``, ``station_label``, ``speed_label``) through
watchers: attributes down. The hazard banner is three lines of reversed warning colour,
shown on every screen while the lamp or the printer's UV is on, and gone the moment it
is off.
"""

from __future__ import annotations

import logging

from textual.app import ComposeResult
from textual.reactive import reactive
from textual.widget import Widget
from textual.widgets import Static

logger = logging.getLogger(__name__)


class HazardBanner(Static):
    """``⚠ UV ON`` across the full width while ``text`` is set; hidden otherwise."""

    DEFAULT_CSS = """
    HazardBanner {
        display: none;
        height: 3;
        width: 100%;
        content-align: center middle;
        text-style: bold;
        background: $error;
        color: $text;
    }
    HazardBanner.on { display: block; }
    """

    text: reactive[str] = reactive("")

    def watch_text(self, text: str) -> None:
        self.set_class(bool(text), "on")
        self.update(f"⚠  {text}  ⚠" if text else "")


class StationBar(Widget):
    """One line: app, station name, SIMULATED or REAL, clock speed, current run."""

    DEFAULT_CSS = """
    StationBar { height: 1; width: 100%; layout: horizontal; background: $panel; }
    StationBar > #bar-title { width: 1fr; padding: 0 1; text-style: bold; }
    StationBar > #bar-kind { width: auto; padding: 0 1; text-style: bold; }
    StationBar.simulated > #bar-kind { background: $warning; color: $text; }
    StationBar.real > #bar-kind { background: $success; color: $text; }
    """

    def __init__(self, title: str) -> None:
        super().__init__()
        self.title_text = title

    def compose(self) -> ComposeResult:
        yield Static(self.title_text, id="bar-title")
        yield Static("", id="bar-kind")

    def show(self, station: str, simulated: bool, speed: str, run: str) -> None:
        """Update the bar's texts."""
        parts = [self.title_text, station]
        if run:
            parts.append(run)
        self.query_one("#bar-title", Static).update("  ·  ".join(parts))
        kind = "SIMULATED STATION" if simulated else "REAL STATION"
        if simulated and speed:
            kind = f"{kind} {speed}"
        self.query_one("#bar-kind", Static).update(kind)
        self.set_class(simulated, "simulated")
        self.set_class(not simulated, "real")
