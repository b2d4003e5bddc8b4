"""
printer.py
----------

The pixel grid a design is rasterised on: resolution, pitch and mirroring.

A stand-in for the device layer's printer profiles (``pmt_lab.drivers``): the design
module needs only the grid, never the job file format. Pitch and resolution always come
from a profile, never from a constant: the paper's "51 µm" is the original Photon Mono,
while the Photon Mono 2 it names has 35 µm pixels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from pmt_lab.errors import BadInputError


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


PRINTERS: dict[str, PrinterGrid] = {
    "photon-mono-2": PrinterGrid("photon-mono-2", 4096, 2560, 0.035),
    "photon-mono": PrinterGrid("photon-mono", 2560, 1620, 0.051),
    "photon-mono-se": PrinterGrid("photon-mono-se", 2560, 1620, 0.051),
}

#: The station's default profile.
DEFAULT_PRINTER = "photon-mono-2"


def printer_grid(name: str) -> PrinterGrid:
    """Look up a profile by name; :class:`BadInputError` lists the known ones."""
    try:
        return PRINTERS[name]
    except KeyError:
        raise BadInputError(
            f"unknown printer profile {name!r}; known: {', '.join(sorted(PRINTERS))}"
        ) from None
