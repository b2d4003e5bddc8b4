"""The dry run's film: it morphs from what the panel showed, and the scanner sees it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from pmt_lab.morph import MorphResult
from pmt_lab.simulators.coupons import CouponModel
from pmt_lab.simulators.film import DriedFilm, film_frame, scan_film
from tests.printer_profiles import tiny_profile

PROFILE = tiny_profile(
    120,
    80,
    pitch=0.5,
    key="coarse-test",
    machine_name="Coarse test panel",
    transform="mirror-x",
)


def radial_rods() -> NDArray[np.bool_]:
    """Eight 1.5 mm wide spokes of a 30 mm disc, seen from above (80, 120) bool."""
    y, x = np.mgrid[0:80, 0:120]
    dx, dy = (x - 59.5) * 0.5, (y - 39.5) * 0.5
    r = np.hypot(dx, dy)
    angle = np.arctan2(dy, dx)
    spoke = np.abs(((angle + np.pi / 8) % (np.pi / 4)) - np.pi / 8) * r < 0.75
    image: NDArray[np.bool_] = (spoke & (r > 2.0) & (r < 15.0)) | (r < 2.0)
    return image


def test_the_film_sees_the_panel_with_the_profile_transform_undone() -> None:
    design = radial_rods()
    design[5:10, 10:40] = True  # a bar at the upper left: the design is not symmetric
    panel = PROFILE.to_file_grid(design)
    assert not np.array_equal(panel > 0, design)  # the panel is mirrored…
    np.testing.assert_array_equal(film_frame(panel, PROFILE), design)  # …the film is not


@pytest.fixture(scope="module")
def dried() -> MorphResult:
    film = DriedFilm(CouponModel(3), PROFILE, resolution=3.0)
    return film.morph(PROFILE.to_file_grid(radial_rods()))


def test_the_dried_film_keeps_its_rods_and_shrinks_its_membrane(dried: MorphResult) -> None:
    report = dried.report
    assert report.converged
    assert report.rod_ratio == pytest.approx(CouponModel(3).shrinkage("irr"))
    assert report.max_rod_strain < 0.05


def test_the_scan_is_the_films_upper_side_written_as_stl(
    dried: MorphResult, tmp_path: Path
) -> None:
    path, meta = scan_film(
        dried.vertices,
        dried.faces,
        tmp_path / "scans" / "scan.stl",
        seed=4,
    )
    scan = trimesh.load(path, file_type="stl")
    assert isinstance(scan, trimesh.Trimesh)
    assert len(scan.faces) > 1000 and meta["seed"] == 4
    vertices = dried.vertices
    top = vertices[:, 2].max()
    assert scan.vertices[:, 2].max() == pytest.approx(top, abs=0.3)
