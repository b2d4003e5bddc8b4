"""What every screen shares: the station bar, the hazard banner and the footer."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, cast

from textual.app import ComposeResult
from textual.containers import Container
from textual.screen import Screen
from textual.widgets import Footer

from pmt_lab.tui.widgets import HazardBanner, StationBar

if TYPE_CHECKING:
    from pmt_lab.tui.app import PmtLabApp

logger = logging.getLogger(__name__)


class PmtScreen(Screen[None]):
    """A screen with the station bar on top, the UV banner under it, the footer below."""

    SCREEN_TITLE = ""

    def __init__(self) -> None:
        super().__init__()
        self._bar_shown: tuple[str, bool, str, str] | None = None

    @property
    def pmt(self) -> PmtLabApp:
        """The app, typed."""
        return cast("PmtLabApp", self.app)

    def compose(self) -> ComposeResult:
        yield StationBar(
            [
                ("1", "Run"),
                ("2", "Station"),
                ("3", "Samples"),
                ("4", "Measure"),
                ("5", "Designs"),
                ("6", "Reports"),
            ],
            self.SCREEN_TITLE,
        )
        yield HazardBanner()
        with Container(id="body"):
            yield from self.compose_body()
        yield Footer(compact=True)

    def compose_body(self) -> ComposeResult:
        """The screen's own content."""
        yield from ()

    def on_mount(self) -> None:
        self.watch(self.app, "uv", self._uv_changed)
        self.watch(self.app, "station_revision", self._bar_changed)
        self.watch(self.app, "run_revision", self._bar_changed)

    def _uv_changed(self, text: str) -> None:
        self.query_one(HazardBanner).text = text

    def _bar_changed(self, _: int) -> None:
        app = self.pmt
        run = ""
        if app.model.run_id is not None:
            run = f"run {app.model.run_id} {app.model.status.upper()}"
        shown = (app.context.actor.station, app.context.simulated, app.speed_label(), run)
        if shown != self._bar_shown:
            self._bar_shown = shown
            self.query_one(StationBar).show(*shown)
