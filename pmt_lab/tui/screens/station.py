"""The Station screen: each device, connected or not, real or simulated, with actions.

Checks (identify, one reading), reconnects and the safe state run in workers; their
results come back as :class:`~pmt_lab.tui.messages.DeviceChecked` messages.
"""

from __future__ import annotations

import logging
from typing import Any, ClassVar

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.widgets import DataTable, Static

from pmt_lab.tui.dialogs import YesNoDialog
from pmt_lab.tui.messages import DeviceChecked
from pmt_lab.tui.screens.base import PmtScreen

logger = logging.getLogger(__name__)


def _identity(driver: Any) -> str:
    identity = getattr(driver, "identity", None)
    if identity is None:
        return ""
    model = getattr(identity, "model", "")
    serial = getattr(identity, "serial_number", "")
    return f"{model} S/N {serial}".strip()


class StationScreen(PmtScreen):
    """The station's devices."""

    SCREEN_TITLE = "Station"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("c", "check", "Check"),
        Binding("r", "reconnect", "Retry"),
        Binding("s", "safe", "Safe state"),
    ]

    def compose_body(self) -> ComposeResult:
        yield Static("", id="station-kind")
        yield DataTable(id="devices", cursor_type="row")
        yield Static("", id="device-detail")
        yield Static(
            "c: identify and read the selected device · r: reconnect it · "
            "s: put every device in its safe state (lamp off, verified)",
            id="station-help",
        )

    def on_mount(self) -> None:
        super().on_mount()
        table = self.query_one("#devices", DataTable)
        table.add_columns("device", "kind", "state", "where", "identity / detail", "last reading")
        self.watch(self.app, "station_revision", self._redraw)
        self.watch(self.app, "run_revision", self._redraw)

    def _redraw(self, _: int) -> None:
        app = self.pmt
        kind = self.query_one("#station-kind", Static)
        if app.station is None:
            kind.update(app.station_error or "opening the station…")
        elif app.station.simulated:
            kind.update(
                "[b reverse] SIMULATED STATION [/] every device below is a simulator "
                "speaking its wire protocol; nothing real is switched"
            )
        else:
            kind.update("[b]Real station:[/b] the devices below are instruments on the bench")
        table = self.query_one("#devices", DataTable)
        selected = self._selected()
        table.clear()
        station = app.station
        for device in station.devices if station is not None else []:
            state, detail, reading = app.device_states.get(device.name, ("?", device.detail, ""))
            if device.name == "balance" and app.model.masses:
                reading = reading or f"{app.model.masses[-1]:.4f} g"
            if device.name == "radiometer" and app.model.irradiance is not None:
                reading = reading or f"{app.model.irradiance:.1f} mW/cm²"
            table.add_row(
                device.name,
                "SIMULATED" if device.simulated else "real",
                state,
                device.url,
                detail or device.detail,
                reading,
                key=device.name,
            )
        if selected is not None and selected in table.rows:
            # a redraw keeps the technician's place (clear() puts the cursor on row 0)
            table.move_cursor(row=table.get_row_index(selected))
        self._show_detail()

    @on(DataTable.RowHighlighted, "#devices")
    def _highlighted(self, _: DataTable.RowHighlighted) -> None:
        self._show_detail()

    def _show_detail(self) -> None:
        """The highlighted device in full, wrapped: nothing is lost to a narrow terminal."""
        name = self._selected()
        panel = self.query_one("#device-detail", Static)
        if name is None:
            panel.update("")
            return
        table = self.query_one("#devices", DataTable)
        _, kind, state, where, detail, reading = table.get_row(name)
        panel.update(
            f"[b]{name}[/b] · {kind} · {state} · {where}\n"
            f"{detail or '—'}\nlast reading: {reading or '—'}"
        )

    def _selected(self) -> str | None:
        table = self.query_one("#devices", DataTable)
        if table.row_count == 0:
            return None
        return str(table.coordinate_to_cell_key(table.cursor_coordinate).row_key.value)

    def _driver(self, name: str) -> Any:
        station = self.pmt.station
        if station is None:
            return None
        return {
            "balance": station.balance.driver,
            "lamp": station.lamp.driver,
            "radiometer": station.radiometer.driver,
        }.get(name)

    def action_check(self) -> None:
        """Identify the selected device and take one reading (in a worker)."""
        name = self._selected()
        if name is not None:
            self._check(name)

    def action_reconnect(self) -> None:
        """Reconnect the selected device (in a worker)."""
        name = self._selected()
        if name is not None:
            self._reconnect(name)

    @work(group="device", exclusive=True, exit_on_error=False)
    async def _check(self, name: str) -> None:
        driver = self._driver(name)
        station = self.pmt.station
        try:
            if name == "balance":
                info = await driver.identify()
                reading = await driver.weigh_immediately()
                detail = f"{info.model} S/N {info.serial_number}"
                result = DeviceChecked(name, "connected", detail, f"{reading.mass:.4f} g")
            elif name == "lamp":
                on = await driver.is_on()
                result = DeviceChecked(name, "connected", _identity(driver), "ON" if on else "off")
            elif name == "radiometer":
                value = await station.radiometer.irradiance() if station else 0.0
                result = DeviceChecked(name, "connected", _identity(driver), f"{value:.1f} mW/cm²")
            else:
                folder = station.printer.usb_folder if station else None
                ok = folder is not None and folder.exists()
                result = DeviceChecked(
                    name,
                    "ready" if ok else "no stick",
                    station.printer.profile.key if station else "",
                )
        except Exception as exc:
            result = DeviceChecked(name, "error", f"{type(exc).__name__}: {exc}")
        self.post_message(result)

    @work(group="device", exclusive=True, exit_on_error=False)
    async def _reconnect(self, name: str) -> None:
        driver = self._driver(name)
        if driver is None:
            self.post_message(DeviceChecked(name, "ready", "nothing to reconnect"))
            return
        try:
            await driver.reconnect()
            self.post_message(DeviceChecked(name, "connected", _identity(driver) or "reconnected"))
        except Exception as exc:
            self.post_message(DeviceChecked(name, "lost", f"{type(exc).__name__}: {exc}"))

    @work(group="device", exclusive=True, exit_on_error=False)
    async def action_safe(self) -> None:
        """Put every device in its safe state, after a confirmation."""
        station = self.pmt.station
        if station is None:
            return
        if self.pmt.run_active():
            sure = await self.app.push_screen_wait(
                YesNoDialog(
                    "Safe state during a run?",
                    "A run is active; switching the lamp off now will suspend or fault its "
                    "current step.",
                    "Safe state now",
                )
            )
            if not sure:
                return
        try:
            await station.safe_state()
            self.notify("every device is in its safe state (lamp off, verified)")
            for device in station.devices:
                self.post_message(DeviceChecked(device.name, "safe", ""))
        except Exception as exc:
            self.notify(f"SAFE STATE NOT CONFIRMED: {exc}", severity="error", timeout=30)

    @on(DeviceChecked)
    def _checked(self, message: DeviceChecked) -> None:
        old = self.pmt.device_states.get(message.name, ("", "", ""))
        self.pmt.device_states[message.name] = (
            message.state,
            message.detail or old[1],
            message.reading or old[2],
        )
        self.pmt.station_revision += 1
