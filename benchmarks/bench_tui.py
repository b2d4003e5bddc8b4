"""Event-loop lag of the TUI: worst delay of a 10 ms timer while the app works.

Two phases, each on the real app (headless, 80 × 24) with a simulated station:

- an 85 s exposure counting down on the Run screen (clock at 10×, so 8.5 s of wall time),
  its prompts answered through the dialogs;
- a dome design computed in the Designs screen's thread worker.

Goal: worst lag ≤ 50 ms in both.
"""

from __future__ import annotations

import asyncio
import contextlib
import tempfile
import time
from pathlib import Path
from typing import Any


class LagMonitor:
    """Measures how late a 10 ms sleep wakes up, on the app's event loop."""

    def __init__(self) -> None:
        self.worst = 0.0
        self.samples = 0
        self.lags: list[float] = []
        self._task: asyncio.Task[None] | None = None

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            start = loop.time()
            await asyncio.sleep(0.01)
            lag = loop.time() - start - 0.01
            self.worst = max(self.worst, lag)
            self.lags.append(lag)
            self.samples += 1

    def start(self) -> None:
        self.worst, self.samples, self.lags = 0.0, 0, []
        self._task = asyncio.get_running_loop().create_task(self._run())

    def p99(self) -> float:
        """99th percentile of the lags, s."""
        ordered = sorted(self.lags)
        return ordered[int(0.99 * (len(ordered) - 1))] if ordered else 0.0

    async def stop(self) -> float:
        assert self._task is not None
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task
        return self.worst


async def _measure(tmp: Path) -> list[tuple[str, float, str]]:
    from pmt_lab.clock import ScaledClock
    from pmt_lab.commands.tui_cmd import SimulatedHands
    from pmt_lab.config import load_settings
    from pmt_lab.db import open_database
    from pmt_lab.db.repository import Actor, create_batch, create_samples
    from pmt_lab.protocols.engine import ProtocolDefinition
    from pmt_lab.protocols.pmt import ExposureStep, PMTParameters
    from pmt_lab.station import simulated_station
    from pmt_lab.tui.app import PmtLabApp
    from pmt_lab.tui.context import StationContext
    from pmt_lab.tui.dialogs import ConfirmDialog
    from pmt_lab.tui.messages import DesignDone
    from pmt_lab.tui.screens.designs import DesignsScreen, design_and_store

    settings = load_settings(overrides={"database.url": f"sqlite:///{tmp / 'b.sqlite'}"}).settings
    db = open_database(settings)
    actor = Actor("bench", "bench (simulated)")
    # The exposure needs a bitmap: design once (off the app) and attach it.
    with db.write() as session:
        batch = create_batch(session, actor, "B-1")
        create_samples(session, actor, batch, ["B-1-01"])
    design_and_store(db, actor, "dome", "none", settings.printer.profile, "B-1-01")
    clock = ScaledClock(10.0)
    exposure_only = ProtocolDefinition(
        "exposure-only", "1", PMTParameters, lambda params: [ExposureStep()]
    )
    context = StationContext(
        db,
        actor,
        lambda: simulated_station(settings, clock, usb_folder=tmp / "usb"),
        simulated=True,
        hands=lambda station: SimulatedHands(station, 0),
        protocol=exposure_only,
    )
    app = PmtLabApp(context, offer_resume=False)
    monitor = LagMonitor()
    done: list[DesignDone] = []
    rows: list[tuple[str, float, str]] = []

    def hook(message: Any) -> None:
        if isinstance(message, DesignDone):
            done.append(message)

    async with app.run_test(size=(80, 24), message_hook=hook) as pilot:
        await app.wait_for_station()
        with db.read() as session:
            from pmt_lab.db.models import Sample

            sample_id = session.query(Sample.id).scalar()
        monitor.start()
        await asyncio.sleep(3.0)
        rows.append(
            ("worst event-loop lag, idle Run screen (3 s)", await monitor.stop() * 1000, "ms")
        )
        await app.start_run(sample_id)

        async def prompt(key: str) -> None:
            while not (isinstance(app.screen, ConfirmDialog) and app.screen.key == key):
                await pilot.pause(0.01)

        await prompt("exposure/start")
        await pilot.press("enter")
        # The lag is measured once the countdown runs: the simulated printer reading the
        # job (on the loop, in the simulator) is not the TUI's doing.
        while app.model.progress is None or app.model.progress.done < 2:
            await pilot.pause(0.01)
        monitor.start()
        ticks_before = app.model.progress.done
        await prompt("exposure/end")
        lag = await monitor.stop()
        rows.append(("worst event-loop lag, 85 s exposure countdown", lag * 1000, "ms"))
        rows.append(("  99th percentile", monitor.p99() * 1000, "ms"))
        # The worst is one stall as the countdown ends and the exposure/end dialog opens
        # (asyncio debug: Textual's screen_update restyling the screen under the modal).
        rows.append(("  samples over 50 ms", sum(x > 0.05 for x in monitor.lags), ""))
        rows.append(
            (
                "countdown ticks shown",
                (app.model.progress.done if app.model.progress else 0) - ticks_before,
                "s",
            )
        )
        await pilot.press("enter")
        while app.run_active():
            await pilot.pause(0.01)
        await app.switch_mode("designs")
        await pilot.pause(0.2)
        screen = app.screen
        assert isinstance(screen, DesignsScreen)
        monitor.start()
        start = time.perf_counter()
        screen.run_design("dome", "none")
        while not done:
            await pilot.pause(0.01)
        seconds = time.perf_counter() - start
        lag = await monitor.stop()
        if done[0].error:
            raise RuntimeError(f"design failed: {done[0].error}")
        rows.append(("worst event-loop lag, dome design in a worker", lag * 1000, "ms"))
        rows.append(("  99th percentile", monitor.p99() * 1000, "ms"))
        rows.append(("design computation (child process)", seconds, "s"))
        await app.close_station()
    db.dispose()
    return rows


async def _baseline() -> list[tuple[str, float, str]]:
    monitor = LagMonitor()
    monitor.start()
    await asyncio.sleep(3.0)
    worst = await monitor.stop()
    return [("baseline: worst lag of a bare asyncio loop (3 s)", worst * 1000, "ms")]


def main() -> list[tuple[str, float, str]]:
    """Run both phases (and the machine's own baseline); return (what, value, unit) rows."""
    rows = asyncio.run(_baseline())
    with tempfile.TemporaryDirectory() as tmp:
        return rows + asyncio.run(_measure(Path(tmp)))


if __name__ == "__main__":
    for what, value, unit in main():
        print(f"{what:<52} {value:>10.3f} {unit}")
