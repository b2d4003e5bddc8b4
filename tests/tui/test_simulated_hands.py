"""The simulated bench offers its scan at the scan prompt, and nothing elsewhere."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pmt_lab.commands.tui_cmd import SimulatedHands
from pmt_lab.protocols.operator import Request, TextRequest
from pmt_lab.tui.dialogs import TextDialog


class NoStation:
    """Stands in for the station: these tests never reach a device."""


async def test_the_scan_prompt_is_offered_the_simulated_scan(tmp_path: Path) -> None:
    hands = SimulatedHands(NoStation(), 0, tmp_path / "scans")  # type: ignore[arg-type]
    scanned: list[str] = []

    async def scan(request: Request) -> str:
        scanned.append(request.key)
        return str(tmp_path / "scans" / "scan-1.stl")

    hands.technician.scan = scan  # type: ignore[method-assign]
    offered = await hands.suggested_text(TextRequest("scan/file", "Scan the film"))
    assert offered == str(tmp_path / "scans" / "scan-1.stl") and scanned == ["scan/file"]
    assert await hands.suggested_text(TextRequest("repeat/exposure", "Why?")) is None


async def test_without_a_scan_folder_nothing_is_offered() -> None:
    hands = SimulatedHands(NoStation(), 0)  # type: ignore[arg-type]
    assert await hands.suggested_text(TextRequest("scan/file", "Scan the film")) is None


def test_the_text_dialog_starts_with_the_offered_text() -> None:
    dialog: Any = TextDialog(TextRequest("scan/file", "Scan the film"), "/scans/a.stl")
    assert dialog.initial == "/scans/a.stl"


async def test_a_real_station_reads_the_configured_caliper() -> None:
    """On a real station the Measurements screen's caliper is the one in the config."""
    from pmt_lab.commands.tui_cmd import ConfiguredCaliper, build_context
    from pmt_lab.config import load_settings
    from pmt_lab.simulators.caliper import CaliperSimulator
    from pmt_lab.simulators.server import serve_socket

    server = await serve_socket(CaliperSimulator(34.3, seed=1))
    try:
        settings = load_settings(
            overrides={"caliper.url": server.url, "balance.url": "socket://127.0.0.1:9"}
        ).settings
        context = build_context(settings, None, "tester", simulated=False, speed=1.0)  # type: ignore[arg-type]
        reader = context.caliper(None)
        assert isinstance(reader, ConfiguredCaliper)
        assert abs(await reader.read() - 34.3) < 0.06
    finally:
        await server.close()
    manual = load_settings(overrides={"caliper.url": "manual"}).settings
    assert build_context(manual, None, "t", simulated=False, speed=1.0).caliper is None  # type: ignore[arg-type]
