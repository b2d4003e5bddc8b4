"""
coupons.py
----------

The coupon plate: canonical test patterns whose dried shapes calibrate the forward
model (``pmt-lab printer coupon-plate``, ``pmt-lab calibrate model``).

Each coupon is a small film piece with a known rod pattern, chosen so that one
effective parameter dominates its shape:

* ``strip-1``, ``strip-2``, ``strip-3``: a 24 × 4 mm membrane strip with one straight
  rod along its middle, 8, 15 and 22 pixels wide (0.28 / 0.53 / 0.77 mm on a 35 µm
  LCD). The shrinking membrane compresses the rod; how far the strip curls, and to which
  side, measures the rods' rest curvature (through-thickness bias) against the
  membrane's tension.
* ``disk``: a 16 mm disk with six radial rods that stop 1.5 mm short of the centre:
  radii are held, the circumference shrinks, the disk becomes an e-cone whose height is
  set by the membrane's tension against the rods' bending.
* ``star``: a hexagon with six rods from a joined centre to its corners — a single
  star tuck with a solid junction.

The plate puts the coupons side by side on the LCD, each with its number exposed beside
it (outside its outline: the technician cuts each coupon along its outline after the
wash, before drying, and scans it on its own). Geometry is in the bitmap frame of the
whole panel (mm, x right, y up, origin at the image's lower-left corner), as
:func:`pmt_lab.morph.morph_bitmap` reads it. Core code: no simulator, no CLI.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box
from shapely.ops import unary_union

from pmt_lab.drivers.printer.calibration import draw_text
from pmt_lab.errors import BadInputError
from pmt_lab.printers import PrinterProfile

#: Straight strips: outline (length × width) and rod widths in pixels.
STRIP_SIZE_MM = (12.0, 4.0)
STRIP_ROD_PX = (8, 15, 22)
#: Disk and star: radius, rod width, and the disk's central gap.
DISK_RADIUS_MM = 8.0
DISK_GAP_MM = 1.5
STAR_RADIUS_MM = 8.0
RADIAL_ROD_MM = 0.35
#: Free space around each coupon on the plate, mm.
SPACING_MM = 4.0
#: The coupons, in label order.
COUPON_NAMES = ("strip-1", "strip-2", "strip-3", "disk", "star")


@dataclass(frozen=True)
class Coupon:
    """One coupon on the plate.

    Attributes
    ----------
    name
        ``strip-1`` … ``star`` (:data:`COUPON_NAMES`).
    label
        The number exposed beside it (1 …).
    kind
        ``strip``, ``disk`` or ``star``.
    outline : (k, 2) float
        The film piece's outline in the panel's bitmap frame, mm (swollen, as exposed).
    rods
        The exposed rod regions inside the outline, same frame.
    """

    name: str
    label: int
    kind: str
    outline: NDArray[np.float64]
    rods: MultiPolygon

    def bounds_px(
        self, profile: PrinterProfile, margin_mm: float = 1.0
    ) -> tuple[int, int, int, int]:
        """(row0, row1, col0, col1) of the panel image around the outline, pixels."""
        x0, y0 = self.outline.min(axis=0) - margin_mm
        x1, y1 = self.outline.max(axis=0) + margin_mm
        px, py = profile.pixel_pitch_x, profile.pixel_pitch_y
        rows = profile.resolution_y
        return (
            max(0, int(np.floor(rows - y1 / py))),
            min(rows, int(np.ceil(rows - y0 / py))),
            max(0, int(np.floor(x0 / px))),
            min(profile.resolution_x, int(np.ceil(x1 / px))),
        )

    def crop(
        self, panel: NDArray[np.bool_], profile: PrinterProfile
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """This coupon's part of a panel image (seen from above) and its outline in the
        crop's bitmap frame (mm, origin at the crop's lower-left corner)."""
        r0, r1, c0, c1 = self.bounds_px(profile)
        image = np.asarray(panel, dtype=bool)[r0:r1, c0:c1]
        origin = np.array(
            [c0 * profile.pixel_pitch_x, (profile.resolution_y - r1) * profile.pixel_pitch_y]
        )
        return image, self.outline - origin

    def to_dict(self) -> dict[str, object]:
        """JSON-ready description (outline in mm, panel frame)."""
        return {
            "name": self.name,
            "label": self.label,
            "kind": self.kind,
            "outline_mm": np.round(self.outline, 4).tolist(),
            "rod_area_mm2": round(float(self.rods.area), 4),
        }


@dataclass(frozen=True)
class CouponPlate:
    """The coupon plate on one printer.

    Attributes
    ----------
    design : (resolution_y, resolution_x) bool
        As seen from above the LCD; True = expose.
    coupons
        The coupons, in label order.
    """

    design: NDArray[np.bool_]
    coupons: tuple[Coupon, ...]

    def coupon(self, name: str) -> Coupon:
        """The coupon called ``name``."""
        for c in self.coupons:
            if c.name == name:
                return c
        raise BadInputError(f"no coupon {name!r} on the plate (coupons: {', '.join(COUPON_NAMES)})")

    def instructions(self, profile: PrinterProfile) -> str:
        """Plain-text instructions for the technician."""
        lines = [
            f"Coupon plate for {profile.machine_name} ({profile.key}).",
            "1. Take a film through the PMT protocol's steps as for a design: measure, swell "
            "to constant mass, sandwich, expose this job, wash.",
            "2. After the wash cut each coupon along its outline (the exposed number sits "
            "outside it, to the right); dry and post-cure them side by side.",
            "3. Scan each coupon on its own from above, the side that faced away from the "
            "LCD toward the scanner.",
            "4. pmt-lab calibrate model --sample ID --scan strip-1=FILE ... fits the forward "
            "model to the scans and keeps them with the sample.",
            "",
            "coupons (outline in mm on the LCD, origin at the lower-left corner):",
        ]
        for c in self.coupons:
            (x0, y0), (x1, y1) = c.outline.min(axis=0), c.outline.max(axis=0)
            lines.append(
                f"  {c.label}  {c.name:<8} {c.kind:<6} x {x0:6.2f}–{x1:6.2f}, y {y0:6.2f}–{y1:6.2f}"
            )
        return "\n".join(lines) + "\n"


def _rectangle(cx: float, cy: float, w: float, h: float) -> Polygon:
    return box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)


def _canonical(pitch: float) -> list[tuple[str, str, Polygon, MultiPolygon]]:
    """(name, kind, outline, rods) centred at the origin."""
    out: list[tuple[str, str, Polygon, MultiPolygon]] = []
    length, width = STRIP_SIZE_MM
    for k, px in enumerate(STRIP_ROD_PX, start=1):
        rod = _rectangle(0.0, 0.0, length - 2.0, px * pitch)
        out.append(
            (f"strip-{k}", "strip", _rectangle(0.0, 0.0, length, width), MultiPolygon([rod]))
        )
    disk = Point(0.0, 0.0).buffer(DISK_RADIUS_MM, quad_segs=12)
    spokes = []
    for k in range(6):
        a = k * np.pi / 3 + np.pi / 6
        u = np.array([np.cos(a), np.sin(a)])
        line = LineString([DISK_GAP_MM * u, (DISK_RADIUS_MM - 1.0) * u])
        spokes.append(line.buffer(RADIAL_ROD_MM / 2, cap_style="flat"))
    out.append(("disk", "disk", disk, MultiPolygon(spokes)))
    corners = [
        STAR_RADIUS_MM * np.array([np.cos(k * np.pi / 3), np.sin(k * np.pi / 3)]) for k in range(6)
    ]
    hexagon = Polygon(corners)
    arms = unary_union(
        [
            LineString([(0.0, 0.0), (1.0 - 0.8 / STAR_RADIUS_MM) * c]).buffer(
                RADIAL_ROD_MM / 2, cap_style="flat"
            )
            for c in corners
        ]
    )
    star = arms if isinstance(arms, MultiPolygon) else MultiPolygon([arms])
    out.append(("star", "star", hexagon, star))
    return out


def coupon_plate(profile: PrinterProfile) -> CouponPlate:
    """Rasterise the canonical coupons on ``profile``'s pixel grid.

    The coupons go left to right in rows from the panel's upper-left corner, each with
    its number exposed to its right, outside its outline.

    Raises
    ------
    BadInputError
        The panel is too small for the plate.
    """
    pitch = profile.pixel_pitch_x
    width, height = profile.display_width, profile.display_height
    image = np.zeros(profile.shape, dtype=bool)
    coupons = []
    x, y_top, row_height = SPACING_MM, height - SPACING_MM, 0.0
    scale = max(1, round(0.25 / pitch))  # font dot of ~0.25 mm: 1.75 mm tall digits
    for label, (name, kind, outline, rods) in enumerate(_canonical(pitch), start=1):
        x0, y0, x1, y1 = outline.bounds
        w, h = x1 - x0, y1 - y0
        if x + w + 3.0 + SPACING_MM > width:
            x, y_top, row_height = SPACING_MM, y_top - row_height - SPACING_MM, 0.0
        if y_top - h < SPACING_MM:
            raise BadInputError(
                f"{profile.key}: the coupon plate does not fit a {width:g} × {height:g} mm panel"
            )
        dx, dy = x - x0, y_top - y1
        placed = shapely.affinity.translate(outline, dx, dy)
        placed_rods = shapely.affinity.translate(rods, dx, dy)
        _fill(image, placed_rods, profile)
        col = int(round((x + w + 1.0) / pitch))
        row = int(round((height - (y_top - h / 2)) / profile.pixel_pitch_y)) - 7 * scale // 2
        draw_text(image, str(label), row, col, scale)
        coupons.append(
            Coupon(
                name,
                label,
                kind,
                np.asarray(placed.exterior.coords[:-1], dtype=np.float64),
                placed_rods
                if isinstance(placed_rods, MultiPolygon)
                else MultiPolygon([placed_rods]),
            )
        )
        x += w + 3.0 + SPACING_MM
        row_height = max(row_height, h)
    return CouponPlate(image, tuple(coupons))


def _fill(image: NDArray[np.bool_], region: MultiPolygon, profile: PrinterProfile) -> None:
    """Expose the pixels whose centres lie inside ``region`` (panel bitmap frame)."""
    px, py = profile.pixel_pitch_x, profile.pixel_pitch_y
    rows = profile.resolution_y
    x0, y0, x1, y1 = region.bounds
    c0, c1 = max(0, int(x0 / px) - 1), min(profile.resolution_x, int(x1 / px) + 2)
    r0, r1 = max(0, int(rows - y1 / py) - 1), min(rows, int(rows - y0 / py) + 2)
    cols = np.arange(c0, c1)
    rr = np.arange(r0, r1)
    xs, ys = np.meshgrid((cols + 0.5) * px, (rows - rr - 0.5) * py)
    inside = shapely.contains_xy(region, xs, ys)
    image[r0:r1, c0:c1] |= inside
