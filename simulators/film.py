"""The film on the bench after exposure, wash and drying: the 3D shape it has morphed into.

The dry run's scripted technician carries the film from the printer to the lamp and the
scanner. What the film *is* after drying follows from what the printer's LCD really showed
it (:attr:`ExposedLayer.pixels`, the profile's transform undone) and from the specimen's
true shrinkage ratios (:class:`~pmt_lab.simulators.coupons.CouponModel`): the forward
morph model (:mod:`pmt_lab.morph`) turns that bitmap into a surface, and the simulated
scanner (:mod:`pmt_lab.simulators.scanner`) sees its upper side. Nothing here reads the
design the station meant to expose, so a wrong job, a mirrored profile or a short
exposure shows up in the evaluation, as it would at the bench.

Used by the dry run and tests; runtime code never imports it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmt_lab.morph import MorphResult, Resolution, morph_bitmap
from pmt_lab.printers import PrinterProfile
from pmt_lab.simulators.coupons import CouponModel
from pmt_lab.simulators.scanner import scan_surface, write_stl

logger = logging.getLogger(__name__)

#: Membrane edge of the dry run's forward-model mesh, mm: coarser than ``coarse`` (1.6 mm)
#: so that the default dry run stays well under a minute (the paper-size dome's bitmap
#: gives ~8 k triangles here); ``docs/morph.md`` has the accuracy at each size.
DRY_RUN_RESOLUTION: Resolution = 2.2
#: Ray spacing of the dry run's scan, mm: ~60 k vertices on the dome, against a few
#: hundred thousand at the scanner's default (0.07 mm); the evaluation takes ~2 s.
DRY_RUN_SCAN_SPACING_MM = 0.15
DRY_RUN_NOTE = (
    f"simulated film: forward model on a {DRY_RUN_RESOLUTION} mm mesh and a "
    f"{DRY_RUN_SCAN_SPACING_MM} mm scan, coarser than the accuracy benchmark "
    "(docs/morph.md)"
)


def film_frame(panel: NDArray[np.uint8], profile: PrinterProfile) -> NDArray[np.bool_]:
    """What the film on the LCD received, seen from above: (h, w) True where exposed.

    Parameters
    ----------
    panel : (resolution_y, resolution_x) uint8
        The panel image as the printer showed it (its file grid).
    profile
        The printer; its transform (mirroring, rotation) is undone.
    """
    return profile.from_file_grid(panel) > 0


@dataclass
class DriedFilm:
    """The specimen after wash and drying.

    Parameters
    ----------
    coupon
        The specimen's true dimensions (its rod and membrane shrinkage ratios).
    profile
        The printer that exposed it (pixel pitch, orientation of its panel).
    resolution
        Mesh resolution of the forward model.
    """

    coupon: CouponModel
    profile: PrinterProfile
    resolution: Resolution = DRY_RUN_RESOLUTION

    def morph(
        self, panel: NDArray[np.uint8], progress: Callable[[str], None] | None = None
    ) -> MorphResult:
        """The shape the film exposed to ``panel`` (the printer's panel image) dries into,
        in mm; tens of seconds of computation, reported line by line to ``progress``."""
        return morph_bitmap(
            film_frame(panel, self.profile),
            self.profile.pixel_pitch_x,
            rod_ratio=self.coupon.shrinkage("irr"),
            membrane_ratio=self.coupon.shrinkage("non"),
            thickness_mm=self.coupon.thickness,
            resolution=self.resolution,
            seed=self.coupon.seed,
            progress=progress,
        )


def scan_film(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], path: Path, *, seed: int
) -> tuple[Path, dict[str, Any]]:
    """Scan the dried film's upper side as the bench scanner does; write the STL.

    Parameters
    ----------
    vertices : (n, 3) float
        The dried film, mm.
    faces : (m, 3) int
        Its triangles.
    path
        The STL to write (its folder is created).
    seed
        Seed of the scanner's depth noise.

    Returns
    -------
    path, metadata
        The file written and the scan's counts (rays, hits, grazing holes…).
    """
    scan = scan_surface(vertices, faces, seed=seed, spacing_mm=DRY_RUN_SCAN_SPACING_MM)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_stl(scan, path), dict(scan.metadata)
