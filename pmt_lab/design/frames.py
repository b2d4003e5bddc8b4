"""
frames.py
---------

Shrink ratios, the frames a design passes through, and the material budget.

Frames (all lengths mm):

* **design frame** — the solved 3D state and its unfolding, the flat crease pattern.
  Surface polygons have the target's size here; flat and 3D edge lengths are equal.
* **LCD frame** — what the printer exposes. The bitmap is exposed on the *swollen*
  film; afterwards exposed regions (rods) shrink to ``r`` and unexposed regions
  (membrane) to ``s`` of their swollen length. The rods must end at their design
  length, so a length ``L`` in the design frame is drawn as ``L / r`` on the LCD:
  ``x_lcd = x_design / r``. The membrane then shrinks to ``s / r`` (about 0.67) of its
  design length: the tension that closes the tucks.
* **parent film** — before swelling the film is ``1 / swelling`` of its swollen size,
  so a coupon must be at least ``lcd_size / swelling`` (plus handling margin).

Budget: a uniformly shrinking membrane gives back a linear factor of at most ``1 / s``
(about 1.55), so the surface polygons may lie at most ``1 / s`` times further apart on the
LCD than on the target (:func:`polygon_spread_ratio`). The pipeline picks the apex depth
for a spread of ``budget_fill / s`` (none, partial) or the least material the solve
reaches (full: the rod ring holds the outline). The paper's bounding-box ratio
(:func:`pattern_ratio`; its gyroid patterns measure about 1.58 and 1.39) is reported.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from pmt_lab.design.geometry import FloatArray
from pmt_lab.errors import BadInputError

#: The paper's Table 2 ratios (per-specimen means).
PAPER_MEMBRANE_SHRINK = 0.644
PAPER_ROD_SHRINK = 0.963
PAPER_SWELLING = 1.70


@dataclass(frozen=True)
class ShrinkRatios:
    """Linear size ratios of the film through the process.

    Attributes
    ----------
    membrane
        ``s``: unexposed (membrane) length after drying / swollen length (0 < s < r).
    rod
        ``r``: exposed (rod) length after drying / swollen length (s < r <= 1.2).
    swelling
        Swollen / parent length (>= 1).
    source
        Where the values come from: ``paper`` or ``calibration`` (Table 2 of the
        specimens measured in the sample database, ``pmt_lab.reports.calibration``).
    note
        How they were chosen, for the record (specimen counts and the database, or why
        the paper's values were used).
    """

    membrane: float = PAPER_MEMBRANE_SHRINK
    rod: float = PAPER_ROD_SHRINK
    swelling: float = PAPER_SWELLING
    source: str = "paper"
    note: str = ""

    def __post_init__(self) -> None:
        if not 0.0 < self.membrane < self.rod:
            raise BadInputError(
                f"membrane shrink ratio must be in (0, rod={self.rod}), got {self.membrane}"
            )
        if not self.rod <= 1.2:
            raise BadInputError(f"rod shrink ratio must be <= 1.2, got {self.rod}")
        if self.swelling < 1.0:
            raise BadInputError(f"swelling ratio must be >= 1, got {self.swelling}")

    @property
    def budget_ratio(self) -> float:
        """Largest LCD-to-target diagonal ratio the membrane can give back, ``1 / s``."""
        return 1.0 / self.membrane

    def to_dict(self) -> dict[str, float | str]:
        """JSON-ready copy."""
        return dict(asdict(self))


def design_to_lcd(points: ArrayLike, ratios: ShrinkRatios) -> FloatArray:
    """Map design-frame lengths (mm) to the swollen film the LCD exposes.

    Parameters
    ----------
    points : (n, d) float
        Design-frame coordinates, mm.
    ratios
        Shrink ratios.

    Returns
    -------
    lcd : (n, d) float
        ``points / r``, mm.
    """
    return np.asarray(np.asanyarray(points, dtype=np.float64) / ratios.rod)


def lcd_to_final(length: ArrayLike, ratios: ShrinkRatios, rod: bool) -> FloatArray:
    """Length after drying of an LCD-frame length, for rod or membrane material."""
    factor = ratios.rod if rod else ratios.membrane
    return np.asarray(np.asanyarray(length, dtype=np.float64) * factor)


def pattern_ratio(lcd_size: tuple[float, float], target_diagonal: float) -> float:
    """LCD pattern bounding-box diagonal over the target's bounding-box diagonal."""
    return float(np.hypot(*lcd_size) / target_diagonal)


def polygon_spread_ratio(
    corners_flat: ArrayLike, corners_3d: ArrayLike, ratios: ShrinkRatios
) -> float:
    """How far apart the surface polygons lie on the LCD compared with the target.

    The RMS distance of the surface-polygon corners from their centroid on the LCD
    (``flat / r``) over the same in the solved 3D state. The shrinking membrane between
    the polygons must bring them from the first to the second, and it gives back at most
    ``1 / s``: this is the material budget's measure. Unlike the bounding-box ratio it
    does not count the free boundary flaps (nothing has to pull them in) nor the target's
    depth.

    Parameters
    ----------
    corners_flat : (c, 2) float
        Corners in the flat pattern, design frame, mm.
    corners_3d : (c, 3) float
        The same corners in the solved state, mm.
    ratios
        Shrink ratios (``r`` maps the design frame to the LCD).
    """
    flat = design_to_lcd(corners_flat, ratios)
    solid = np.asanyarray(corners_3d, dtype=np.float64)
    spread_flat = np.sqrt(np.mean(np.sum((flat - flat.mean(axis=0)) ** 2, axis=1)))
    spread_3d = np.sqrt(np.mean(np.sum((solid - solid.mean(axis=0)) ** 2, axis=1)))
    return float(spread_flat / spread_3d)
