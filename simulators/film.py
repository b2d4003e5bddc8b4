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

from pmt_lab.folders import make_dirs
from pmt_lab.morph import MorphResult, Resolution, morph_bitmap
from pmt_lab.morph.material import MaterialModel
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


#: The bench's film is not the model. Its true effective parameters are drawn per
#: specimen around these centres, which are *not* the material model's defaults (the
#: paper's, or neutral where the paper says nothing): the membrane keeps only part of
#: its prestress after drying, and the exposure leaves the rods with a small rest
#: curvature toward the side away from the LCD. The dry run never prints them; a
#: coupon calibration (``pmt-lab calibrate model``) has to find them.
BENCH_CENTRE = {"membrane_relaxation": 0.55, "rod_rest_curvature": 0.006}
#: One-sigma scatter of those parameters between specimens (relative for the
#: relaxation, absolute 1/mm for the curvature).
BENCH_SCATTER = {"membrane_relaxation": 0.04, "rod_rest_curvature": 0.0008}


def bench_material(
    seed: int,
    *,
    rod_ratio: float | None = None,
    membrane_ratio: float | None = None,
    thickness: float | None = None,
    batch: int = 0,
) -> MaterialModel:
    """The true material of one simulated specimen.

    Parameters
    ----------
    seed
        The specimen's seed (the same seed gives the same film).
    rod_ratio, membrane_ratio, thickness
        The specimen's own shrink ratios and parent thickness (from its coupon model);
        default: the paper's.
    batch
        Seed of the batch: specimens of one batch share a batch offset of half the
        specimen scatter, so a batch's coupons predict its designs better than the
        paper does, but not perfectly.

    Returns
    -------
    MaterialModel
        With ``source`` ``"bench"``.
    """
    offset = np.random.default_rng([batch, 99]).standard_normal(2)
    rng = np.random.default_rng([seed, 7])
    draw = rng.standard_normal(2)
    relax = BENCH_CENTRE["membrane_relaxation"] * (
        1.0 + BENCH_SCATTER["membrane_relaxation"] * (0.5 * offset[0] + draw[0])
    )
    curvature = BENCH_CENTRE["rod_rest_curvature"] + BENCH_SCATTER["rod_rest_curvature"] * (
        0.5 * offset[1] + draw[1]
    )
    values: dict[str, Any] = {
        "membrane_relaxation": float(relax),
        "rod_rest_curvature": float(curvature),
        "source": "bench",
    }
    for key, value in (
        ("rod_ratio", rod_ratio),
        ("membrane_ratio", membrane_ratio),
        ("thickness", thickness),
    ):
        if value is not None:
            values[key] = float(value)
    return MaterialModel(**values)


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

    def material(self) -> MaterialModel:
        """The specimen's true material (:func:`bench_material`), its shrink ratios and
        thickness those of its coupon model."""
        return bench_material(
            self.coupon.seed,
            rod_ratio=self.coupon.shrinkage("irr"),
            membrane_ratio=self.coupon.shrinkage("non"),
            thickness=self.coupon.thickness,
        )

    def morph(
        self, panel: NDArray[np.uint8], progress: Callable[[str], None] | None = None
    ) -> MorphResult:
        """The shape the film exposed to ``panel`` (the printer's panel image) dries into,
        in mm; tens of seconds of computation, reported line by line to ``progress``."""
        return morph_bitmap(
            film_frame(panel, self.profile),
            self.profile.pixel_pitch_x,
            material=self.material(),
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
    make_dirs(path.parent)
    return write_stl(scan, path), dict(scan.metadata)


#: Ray spacing of a coupon's scan, mm (a few thousand points per coupon).
COUPON_SCAN_SPACING_MM = 0.15


def dried_coupons(
    panel: NDArray[np.bool_],
    profile: PrinterProfile,
    material: MaterialModel,
    names: tuple[str, ...] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """The coupons of a coupon plate after drying, on the bench.

    Parameters
    ----------
    panel : (resolution_y, resolution_x) bool
        What the LCD showed, seen from above (:func:`film_frame`).
    profile
        The printer.
    material
        The specimen's true material (:func:`bench_material`).
    names
        Coupons to dry (default: all on the plate).
    progress
        Called with one line per coupon.

    Returns
    -------
    dict
        Coupon name -> (vertices (n, 3) mm, faces (m, 3)).
    """
    from pmt_lab.design.coupons import coupon_plate
    from pmt_lab.morph.calibrate import CouponShape, single_thread

    plate = coupon_plate(profile)
    out = {}
    with single_thread():
        for c in plate.coupons:
            if names is not None and c.name not in names:
                continue
            image, outline = c.crop(panel, profile)
            shape = CouponShape.from_bitmap(c.name, image, profile.pixel_pitch_x, outline)
            x = shape.solve(material, warm=False)
            if progress:
                progress(f"coupon {c.name}: dried ({len(shape.mesh.faces)} triangles)")
            out[c.name] = (x, shape.mesh.faces)
    return out


def scan_coupon(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], *, seed: int
) -> NDArray[np.float64]:
    """Scan points (k, 3) mm of one dried coupon's upper side (the bench scanner)."""
    scan = scan_surface(vertices, faces, seed=seed, spacing_mm=COUPON_SCAN_SPACING_MM)
    return np.asarray(scan.vertices, dtype=np.float64)
