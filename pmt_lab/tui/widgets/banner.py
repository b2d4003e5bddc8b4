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


#: Tab names when the bar is narrow (the current screen keeps its full name).
SHORT_TABS = {
    "Station": "Stat",
    "Samples": "Smpl",
    "Measure": "Meas",
    "Designs": "Dsgn",
    "Reports": "Rept",
}


class StationBar(Widget):
    """One line: the screens (current one highlighted), then SIMULATED or REAL and the run."""

    DEFAULT_CSS = """
    StationBar { height: 1; width: 100%; layout: horizontal; background: $panel; }
    StationBar > #bar-tabs { width: 1fr; padding: 0 0; }
    StationBar > #bar-kind { width: auto; padding: 0 1; text-style: bold; }
    StationBar.simulated > #bar-kind { background: $warning; color: $text; }
    StationBar.real > #bar-kind { background: $success; color: $text; }
    """

    def __init__(self, tabs: list[tuple[str, str]], current: str) -> None:
        super().__init__()
        self.tabs = tabs
        self.current = current

    def _tabs(self, short: bool) -> str:
        parts = []
        for key, label in self.tabs:
            if label == self.current:
                parts.append(f"[b reverse]{key} {label}[/]")
            else:
                shown = SHORT_TABS.get(label, label) if short else label
                parts.append(f"[b]{key}[/b] {shown}")
        return " " + " ".join(parts)

    def compose(self) -> ComposeResult:
        yield Static(self._tabs(short=False), id="bar-tabs")
        yield Static("", id="bar-kind")

    def on_resize(self) -> None:
        # at 80 columns the six tabs and "SIMULATED ×60 · run 3 RUNNING" do not fit:
        # the other screens' names shorten so that every tab stays in view
        self.query_one("#bar-tabs", Static).update(self._tabs(short=self.size.width < 100))

    def show(self, station: str, simulated: bool, speed: str, run: str) -> None:
        """Update the right-hand label (the tabs are fixed)."""
        kind = "SIMULATED" if simulated else "REAL"
        if simulated and speed:
            kind = f"{kind} {speed}"
        text = f"{kind} · {run}" if run else f"{kind} STATION"
        text = text.replace("running", "RUNNING")
        self.query_one("#bar-kind", Static).update(text)
        self.tooltip = station
        self.set_class(simulated, "simulated")
        self.set_class(not simulated, "real")
