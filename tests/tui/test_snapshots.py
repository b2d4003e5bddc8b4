"""SVG snapshots of every screen at 80 × 24 and 120 × 40.

Deterministic: fixed database content and times (fixtures), the virtual clock, seeded
simulators, a fixed USB folder path, no cursor blink. Accept new images after looking at
them: ``.venv/bin/python -P -m pytest tests/tui --snapshot-update``.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import pytest
from textual.screen import ModalScreen
from textual.widgets import Input

from pmt_lab.protocols.pmt import PMT_PROTOCOL
from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.model import Progress, RunModel, nominal_durations
from tests.tui.conftest import FAST

SIZES = [(80, 24), (120, 40)]
#: A phone's browser showing the served TUI (pmt-lab serve): the Run screen stacks.
PHONE = (44, 34)
USB = Path("/tmp/pmt-lab-tui-snapshot-usb")
BACKGROUND = {"station", "protocol"}


@pytest.fixture
def usb_folder() -> Path:
    """A fixed folder, so the printer's row on the Station screen reads the same each time."""
    shutil.rmtree(USB, ignore_errors=True)
    return USB


@pytest.fixture
def snap_app(bench: Any) -> PmtLabApp:
    return PmtLabApp(bench.context, offer_resume=False)


#: Longest wait for a screen's workers, s: far beyond any load, so that a slow machine
#: waits instead of taking the picture early (and a hung worker fails the test).
SETTLE_SECONDS = 60.0


async def settle(pilot: Any) -> None:
    """Wait until the station is open and every screen worker has finished — or, for a
    worker that opened a dialog and waits for its answer, until the dialog is up.

    Waiting a fixed number of pauses instead made the picture depend on the machine's
    load: a key pressed before the sample dialog was mounted went to the screen below,
    and the snapshot showed another sample.
    """
    app: PmtLabApp = pilot.app
    await app.wait_for_station()
    deadline = time.monotonic() + SETTLE_SECONDS
    while True:
        busy = [w for w in app.workers if w.group not in BACKGROUND and not w.is_finished]
        if not busy:
            break
        if isinstance(app.screen, ModalScreen) and all(w.group.endswith("-dialog") for w in busy):
            break
        assert time.monotonic() < deadline, f"screen workers still busy: {busy}"
        await pilot.pause(0.02)
    for node in app.screen.query(Input):
        node.cursor_blink = False
    await pilot.pause()


def before(*keys: str) -> Any:
    async def run_before(pilot: Any) -> None:
        await settle(pilot)
        for key in keys:
            await pilot.press(key)
            await settle(pilot)

    return run_before


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize(
    "keys",
    [(), ("2",), ("3",), ("4", "s", "down", "enter"), ("5",), ("6",)],
    ids=["run", "station", "samples", "measurements", "designs", "reports"],
)
def test_screen(snap_compare: Any, snap_app: PmtLabApp, keys: tuple[str, ...], size: Any) -> None:
    assert snap_compare(snap_app, terminal_size=size, run_before=before(*keys))


@pytest.mark.parametrize("size", [*SIZES, PHONE], ids=lambda s: f"{s[0]}x{s[1]}")
def test_run_screen_during_the_exposure(snap_compare: Any, snap_app: PmtLabApp, size: Any) -> None:
    """The Run screen as the technician sees it 62 s into an 85 s exposure: UV banner on."""

    async def run_before(pilot: Any) -> None:
        await settle(pilot)
        app: PmtLabApp = pilot.app
        steps = PMT_PROTOCOL.steps(FAST)
        model = RunModel(7, "PF-01-01", "running")
        model.steps = [(s.name, s.title or s.name, s.hazard) for s in steps]
        for s in steps:
            model.states[s.name] = "done"
            model.attempts[s.name] = 1
            if s.name == "exposure":
                model.states[s.name] = "running"
                break
        for s in steps:
            model.states.setdefault(s.name, "pending")
        model.current = "exposure"
        model.nominal = nominal_durations(FAST)
        model.protocol_time = 72016.0 + 62.0
        model.progress = Progress("exposure", "exposure", 62.0, 85.0)
        model.masses = [1.021, 1.104, 1.151, 1.166, 1.169]
        model.constancy = "constant: relative change below 0.5 % for 2 weighings"
        model.last_reading = "length irr: 24.3 mm"
        model.printer_uv = True
        app.model = model
        app.uv = model.uv
        app.run_revision += 1
        await pilot.pause()

    assert snap_compare(snap_app, terminal_size=size, run_before=run_before)


async def test_a_slow_sample_list_does_not_change_what_the_keys_pick(
    snap_app: PmtLabApp, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a loaded machine the sample dialog opens late; the keys of the measurements
    snapshot must still pick PF-01-02 (they picked PF-01-01 once: 'down' went to the
    screen below the dialog that was not up yet)."""
    from pmt_lab.tui.screens.measurements import MeasurementsScreen

    original = MeasurementsScreen._samples

    def slow(self: MeasurementsScreen) -> list[tuple[int, str]]:
        time.sleep(3.0)  # in the worker's thread: longer than the old fixed wait (~2 s)
        return original(self)

    monkeypatch.setattr(MeasurementsScreen, "_samples", slow)
    async with snap_app.run_test(size=(80, 24)) as pilot:
        await before("4", "s", "down", "enter")(pilot)
        screen = pilot.app.screen
        assert isinstance(screen, MeasurementsScreen)
        assert screen.sample_label == "PF-01-02"
