"""Calibration pattern: an asymmetric ruler and glyph to check pitch and mirroring on the
real printer with calipers.

The pattern is an "L" of two rulers meeting at the origin (bottom-left as seen from above
the LCD), ticks every 1 mm (longer every 5 and 10 mm) on one side only, numbers every 10 mm,
``X`` and ``Y`` at the ends, and a large ``F`` in the corner. ``F`` reads correctly only when
the profile's orientation is right: mirrored or upside down it shows the transform to put
in the profile. The ruler lengths are quantised to whole pixels; :class:`CalibrationPattern`
gives the exact lengths the technician should measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pmt_lab.printers import PrinterProfile

_FONT = {
    "0": ("01110", "10001", "10011", "10101", "11001", "10001", "01110"),
    "1": ("00100", "01100", "00100", "00100", "00100", "00100", "01110"),
    "2": ("01110", "10001", "00001", "00010", "00100", "01000", "11111"),
    "3": ("11110", "00001", "00001", "01110", "00001", "00001", "11110"),
    "4": ("00010", "00110", "01010", "10010", "11111", "00010", "00010"),
    "5": ("11111", "10000", "11110", "00001", "00001", "10001", "01110"),
    "6": ("00110", "01000", "10000", "11110", "10001", "10001", "01110"),
    "7": ("11111", "00001", "00010", "00100", "01000", "01000", "01000"),
    "8": ("01110", "10001", "10001", "01110", "10001", "10001", "01110"),
    "9": ("01110", "10001", "10001", "01111", "00001", "00010", "01100"),
    "F": ("11111", "10000", "10000", "11110", "10000", "10000", "10000"),
    "X": ("10001", "10001", "01010", "00100", "01010", "10001", "10001"),
    "Y": ("10001", "10001", "01010", "00100", "00100", "00100", "00100"),
}
"""5 × 7 glyphs, rows top to bottom."""


@dataclass(frozen=True)
class CalibrationPattern:
    """The pattern and what to measure.

    Attributes
    ----------
    design : (resolution_y, resolution_x) bool
        As seen from above the LCD; True = expose.
    ruler_x, ruler_y
        Exact distance in mm from the 0 tick to the last tick on each ruler (quantised to the
        pixel grid), measured centre to centre of the tick marks.
    nominal_x, nominal_y
        The nominal ruler lengths in mm.
    glyph_height
        Height of the ``F`` in mm.
    """

    design: NDArray[np.bool_]
    ruler_x: float
    ruler_y: float
    nominal_x: float
    nominal_y: float
    glyph_height: float

    def instructions(self, profile: PrinterProfile) -> str:
        """Plain-text instructions for the technician."""
        return (
            f"Calibration pattern for {profile.machine_name} ({profile.key}).\n"
            f"1. Expose it on a film or photoresist lying on the LCD; look at it from above.\n"
            f"2. The large F must read normally (not mirrored, not upside down), at the "
            f"bottom-left corner where the rulers meet. If it is mirrored left-right set the "
            f"profile transform to mirror-x, upside-down mirror-y, rotated 180° rotate-180.\n"
            f"3. Measure from the 0 tick to the last tick with calipers: X ruler "
            f"{self.ruler_x:.3f} mm, Y ruler {self.ruler_y:.3f} mm (nominal "
            f"{self.nominal_x:g} / {self.nominal_y:g} mm). A pitch error shows as a length "
            f"error: {profile.pixel_pitch_x * 1000:.1f} µm pixels expected.\n"
            f"4. The F is {self.glyph_height:.2f} mm tall.\n"
        )


def _text(image: NDArray[np.bool_], text: str, row: int, col: int, scale: int) -> None:
    """Draw ``text`` with its top-left corner at (row, col), ``scale`` pixels per font dot."""
    for k, char in enumerate(text):
        glyph = np.array([[c == "1" for c in line] for line in _FONT[char]], dtype=bool)
        block = np.kron(glyph, np.ones((scale, scale), dtype=bool))
        r0, c0 = row, col + k * 6 * scale
        r1, c1 = r0 + block.shape[0], c0 + block.shape[1]
        if r0 < 0 or c0 < 0 or r1 > image.shape[0] or c1 > image.shape[1]:
            continue
        image[r0:r1, c0:c1] |= block


#: Public name of the glyph writer (the coupon plate labels its coupons with it).
draw_text = _text


def calibration_pattern(profile: PrinterProfile, margin: float = 8.0) -> CalibrationPattern:
    """Rasterise the calibration pattern on ``profile``'s pixel grid.

    Parameters
    ----------
    profile
        Printer whose pitch and resolution are used.
    margin
        Distance in mm from the LCD edges to the origin.
    """
    h, w = profile.shape
    px, py = profile.pixel_pitch_x, profile.pixel_pitch_y
    design = np.zeros((h, w), dtype=bool)
    usable_x = profile.display_width - 2 * margin - 10
    usable_y = profile.display_height - 2 * margin - 10
    nominal_x = float(max(10, int(usable_x // 10) * 10))
    nominal_y = float(max(10, int(usable_y // 10) * 10))

    def col(mm: float) -> int:
        return int(round(mm / px))

    def row(mm: float) -> int:  # mm measured upwards from the bottom edge
        return h - 1 - int(round(mm / py))

    line = max(1, int(round(0.3 / px)))  # 0.3 mm strokes
    x0, y0 = margin, margin
    # Baselines.
    design[row(y0) - line + 1 : row(y0) + 1, col(x0) : col(x0 + nominal_x) + line] = True
    design[row(y0 + nominal_y) : row(y0) + 1, col(x0) : col(x0) + line] = True
    # Ticks: on the inside of the L only (up from the X ruler, right of the Y ruler).
    for mm in range(int(nominal_x) + 1):
        length = 3.0 if mm % 10 == 0 else 2.0 if mm % 5 == 0 else 1.0
        c = col(x0 + mm)
        design[row(y0 + length) : row(y0) + 1, c : c + line] = True
    for mm in range(int(nominal_y) + 1):
        length = 3.0 if mm % 10 == 0 else 2.0 if mm % 5 == 0 else 1.0
        r = row(y0 + mm)
        design[r - line + 1 : r + 1, col(x0) : col(x0 + length) + line] = True
    scale = max(1, int(round(0.25 / px)))  # font dot 0.25 mm: digits 1.75 mm tall
    for mm in range(10, int(nominal_x) + 1, 10):
        label = str(mm)
        _text(design, label, row(y0 + 6.0), col(x0 + mm) - 3 * scale * len(label), scale)
    for mm in range(10, int(nominal_y) + 1, 10):
        label = str(mm)
        _text(design, label, row(y0 + mm) - 3 * scale, col(x0 + 4.0), scale)
    _text(design, "X", row(y0 + 2.5), col(x0 + nominal_x + 3), scale)
    _text(design, "Y", row(y0 + nominal_y + 4), col(x0) - 2 * scale, scale)
    big = max(1, int(round(1.5 / py)))  # F dots 1.5 mm: 10.5 mm tall
    _text(design, "F", row(y0 + 8 + 7 * big * py), col(x0 + 12), big)
    ruler_x = (col(x0 + nominal_x) - col(x0)) * px
    ruler_y = (row(y0) - row(y0 + nominal_y)) * py
    return CalibrationPattern(design, ruler_x, ruler_y, nominal_x, nominal_y, 7 * big * py)
