"""The printer simulator reads the stick with the station's own readers and logs exposures."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from pmt_lab.clock import VirtualClock
from pmt_lab.drivers.errors import PrinterError, PrinterFileError
from pmt_lab.drivers.printer.job import ExposureFlow, build_job
from pmt_lab.drivers.transport import NEWLINE, LineChannel, SerialTransport
from pmt_lab.simulators.faults import Fault
from pmt_lab.simulators.printer import PrinterConsole, PrinterSimulator
from pmt_lab.simulators.server import serve_socket
from tests.printer_profiles import tiny_profile

PROFILE = tiny_profile(60, 40)


@pytest.fixture
def stick(tmp_path: Path) -> Path:
    folder = tmp_path / "stick"
    folder.mkdir()
    return folder


def bitmap() -> np.ndarray:
    image = np.zeros(PROFILE.shape, dtype=bool)
    image[5:20, 10:30] = True
    return image


async def test_accepted_job_is_exposed_for_its_stored_time(stick: Path) -> None:
    clock = VirtualClock()
    printer = PrinterSimulator(stick, clock, PROFILE)
    job = build_job(PROFILE, bitmap(), 85.0, "sample-1")
    (stick / job.filename).write_bytes(job.data)
    log = await printer.press_print(job.filename)
    assert log.exposed_for == pytest.approx(85.0)
    assert log.planned_exposure == 85.0
    assert log.file_sha256 == job.sha256
    assert log.layers[0].lit_pixels == int(bitmap().sum())
    assert clock.monotonic() == pytest.approx(85.0)
    assert printer.exposures == [log]


@pytest.mark.parametrize("transform", ["none", "mirror-x", "mirror-y", "rotate-180"])
async def test_the_panel_image_undone_by_the_profile_is_the_design(
    stick: Path, transform: str
) -> None:
    """What the film receives (the logged panel image, profile transform undone) is the
    design as seen from above, whatever the machine's orientation."""
    profile = PROFILE.model_copy(update={"transform": transform})
    printer = PrinterSimulator(stick, VirtualClock(), profile)
    job = build_job(profile, bitmap(), 85.0, "sample-1")
    (stick / job.filename).write_bytes(job.data)
    log = await printer.press_print(job.filename)
    pixels = log.layers[0].pixels
    assert pixels is not None and pixels.shape == PROFILE.shape
    np.testing.assert_array_equal(profile.from_file_grid(pixels) > 0, bitmap())


async def test_sl1_is_read_too(stick: Path) -> None:
    printer = PrinterSimulator(stick, VirtualClock(), PROFILE)
    job = build_job(PROFILE, bitmap(), 80.0, "s", file_format="sl1")
    (stick / job.filename).write_bytes(job.data)
    assert (await printer.press_print(job.filename)).exposed_for == pytest.approx(80.0)


async def test_malformed_and_mismatched_files_are_refused(stick: Path) -> None:
    printer = PrinterSimulator(stick, VirtualClock(), PROFILE)
    job = build_job(PROFILE, bitmap(), 85.0, "broken")
    (stick / "broken.pm3n").write_bytes(job.data[:-10])
    other = PROFILE.model_copy(update={"resolution_x": 64, "display_width": 2.24})
    wrong = build_job(other, np.zeros(other.shape, dtype=bool), 85.0, "wrong")
    (stick / "wrong.pm3n").write_bytes(wrong.data)
    (stick / "other.pwmb").write_bytes(job.data)
    (stick / ".hidden.pm3n.tmp").write_bytes(b"partial")
    assert printer.files() == ["broken.pm3n", "wrong.pm3n"]
    with pytest.raises(PrinterFileError):
        await printer.press_print("broken.pm3n")
    with pytest.raises(PrinterFileError) as info:
        await printer.press_print("wrong.pm3n")
    assert info.value.code == "RESOLUTION"
    with pytest.raises(PrinterError) as missing:
        await printer.press_print("other.pwmb")
    assert missing.value.code == "NO_FILE"
    assert [r.filename for r in printer.rejections] == ["broken.pm3n", "wrong.pm3n"]
    assert printer.exposures == []


async def test_busy_fault(stick: Path) -> None:
    printer = PrinterSimulator(stick, VirtualClock(), PROFILE)
    job = build_job(PROFILE, bitmap(), 85.0)
    (stick / job.filename).write_bytes(job.data)
    printer.faults.inject(Fault.BUSY, count=1)
    with pytest.raises(PrinterError) as info:
        await printer.press_print(job.filename)
    assert info.value.code == "BUSY"
    assert (await printer.press_print(job.filename)).exposed_for == pytest.approx(85.0)


async def test_watch_auto_prints_new_files(stick: Path) -> None:
    clock = VirtualClock()
    printer = PrinterSimulator(stick, clock, PROFILE)
    watcher = asyncio.create_task(printer.watch(auto_print=True, poll=1.0))
    try:
        job = build_job(PROFILE, bitmap(), 30.0, "auto")
        (stick / job.filename).write_bytes(job.data)
        # the job is read on a worker thread; then the LCD lights and virtual time runs
        await asyncio.wait_for(printer.lit.wait(), timeout=10.0)
        for _ in range(50):
            await asyncio.sleep(0)
            if printer.exposures:
                break
        assert [log.filename for log in printer.exposures] == ["auto.pm3n"]
    finally:
        watcher.cancel()
        with pytest.raises(asyncio.CancelledError):
            await watcher


async def test_dry_run_of_the_exposure_flow_against_the_simulator(stick: Path) -> None:
    """The station's flow and the simulated printer on one virtual clock."""
    clock = VirtualClock()
    printer = PrinterSimulator(stick, clock, PROFILE)
    pending: list[asyncio.Task[object]] = []

    async def operator(question: str) -> bool:
        if "press Print" in question:
            pending.append(asyncio.create_task(printer.press_print("run.pm3n")))
            await asyncio.sleep(0)
        return True

    flow = ExposureFlow(clock, operator, stick)
    job = build_job(PROFILE, bitmap(), 85.0, "run")
    flow.deliver(job)
    record = await flow.expose(job)
    await asyncio.gather(*pending)
    assert record.measured_exposure == pytest.approx(85.0)
    assert printer.exposures[0].file_sha256 == record.file_sha256


async def test_console_over_a_socket(stick: Path) -> None:
    printer = PrinterSimulator(stick, VirtualClock(), PROFILE)
    job = build_job(PROFILE, bitmap(), 5.0, "c")
    (stick / job.filename).write_bytes(job.data)
    server = await serve_socket(PrinterConsole(printer))
    transport = SerialTransport(server.url, "printer-console")
    channel = LineChannel(transport, NEWLINE, 1.0)
    await transport.open()
    try:
        assert await channel.query("LIST") == "FILE c.pm3n"
        assert await channel.receive() == "OK"
        assert await channel.query("PRINT c.pm3n") == "OK"
        assert (await channel.receive()).startswith("DONE c.pm3n 5.000")
        assert await channel.query("STATUS") == "STATUS idle"
        assert (await channel.query("PRINT nothing.pm3n")).startswith("ERROR NO_FILE")
        assert (await channel.query("HELLO")).startswith("ERROR SYNTAX")
    finally:
        await transport.close()
        await server.close()
