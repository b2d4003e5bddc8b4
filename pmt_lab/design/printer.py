"""
printer.py
----------

The pixel grid a design is rasterised on: resolution, pitch and mirroring.

The design module's view of a printer profile (:mod:`pmt_lab.printers`,
the one place printers are described): it needs only the grid, never the job file
format. Pitch and resolution always come from a profile, never from a constant: the
paper's "51 µm" is the original Photon Mono, while the Photon Mono 2 it names has 35 µm
pixels. The grid is the LCD as seen from above; the profile's own transform (mirroring,
rotation) is applied when the job file is written, so ``mirror_x`` stays off here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from pmt_lab.errors import BadInputError
from pmt_lab.printers import DEFAULT_PROFILE, PROFILES, PrinterProfile


@dataclass(frozen=True)
class PrinterGrid:
    """An LCD exposure grid.

    Attributes
    ----------
    name
        Profile name.
    width_px, height_px
        Panel resolution, pixels (width is the long side).
    pitch
        Pixel pitch, mm.
    mirror_x
        The panel shows the image mirrored left-right (the job image must be flipped).
        Confirm on the real unit with the calibration pattern.
    """

    name: str
    width_px: int
    height_px: int
    pitch: float
    mirror_x: bool = False

    @property
    def size(self) -> tuple[float, float]:
        """Panel width and height, mm."""
        return self.width_px * self.pitch, self.height_px * self.pitch

    @property
    def dpi(self) -> float:
        """Dots per inch for a PNG whose pixels are the panel's."""
        return 25.4 / self.pitch

    def to_dict(self) -> dict[str, object]:
        """JSON-ready copy."""
        return dict(asdict(self))


def grid_of(profile: PrinterProfile) -> PrinterGrid:
    """The exposure grid of a printer profile (square pixels)."""
    if abs(profile.pixel_pitch_x - profile.pixel_pitch_y) > 1e-3 * profile.pixel_pitch_x:
        raise BadInputError(f"printer {profile.key} has non-square pixels; not supported")
    return PrinterGrid(
        profile.key, profile.resolution_x, profile.resolution_y, round(profile.pixel_pitch_x, 9)
    )


PRINTERS: dict[str, PrinterGrid] = {key: grid_of(p) for key, p in PROFILES.items()}

#: The station's default profile.
DEFAULT_PRINTER = DEFAULT_PROFILE


def printer_grid(name: str) -> PrinterGrid:
    """Look up a profile by name; :class:`BadInputError` lists the known ones."""
    try:
        return PRINTERS[name]
    except KeyError:
        raise BadInputError(
            f"unknown printer profile {name!r}; known: {', '.join(sorted(PRINTERS))}"
        ) from None
