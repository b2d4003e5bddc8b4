"""The tiny printer profile the printer, job and simulator tests share.

A real profile's panel is millions of pixels; these tests want a few thousand, with the
Photon Mono 2's 35 µm pitch unless a test says otherwise, so that sizes in mm stay honest.
"""

from __future__ import annotations

from typing import Any

from pmt_lab.printers import PrinterProfile

TINY_PITCH = 0.035
"""Pixel pitch of the tiny panel, mm (the Photon Mono 2's)."""


def tiny_profile(
    resolution_x: int = 64, resolution_y: int = 40, *, pitch: float = TINY_PITCH, **fields: Any
) -> PrinterProfile:
    """A ``pm3n`` v517 profile of ``resolution_x`` × ``resolution_y`` pixels at ``pitch`` mm;
    ``fields`` override any other profile field (``transform``, ``key``…)."""
    values: dict[str, Any] = {
        "key": "tiny",
        "machine_name": "Tiny",
        "resolution_x": resolution_x,
        "resolution_y": resolution_y,
        "display_width": round(resolution_x * pitch, 6),
        "display_height": round(resolution_y * pitch, 6),
        "machine_z": 10.0,
        "file_format": "pm3n",
        "file_version": 517,
    }
    values.update(fields)
    return PrinterProfile(**values)


TINY = tiny_profile()
"""64 × 40 px at 35 µm (2.24 × 1.40 mm)."""
