"""The public API on small synthetic bitmaps: bitmap -> shape -> STL."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image, ImageDraw

from pmt_lab.errors import BadInputError
from pmt_lab.morph import morph_bitmap, resolution_edges

PITCH = 0.05

#: every solve here runs on each linear-solver backend (conftest.py)
pytestmark = pytest.mark.usefixtures("linear_solver")


def _radial_rods(n: int = 6, radius_mm: float = 7.0, width_mm: float = 0.4) -> np.ndarray:
    """A disk pattern of radial rods (an e-cone maker), as seen from above the LCD."""
    size = int(2 * radius_mm / PITCH) + 20
    image = Image.new("1", (size, size), 0)
    draw = ImageDraw.Draw(image)
    c = size / 2
    for k in range(n):
        a = 2 * np.pi * k / n
        r0, r1 = 1.5 / PITCH, radius_mm / PITCH
        draw.line(
            [(c + r0 * np.cos(a), c + r0 * np.sin(a)), (c + r1 * np.cos(a), c + r1 * np.sin(a))],
            fill=1,
            width=int(width_mm / PITCH),
        )
    return np.asarray(image, dtype=bool)


def _disk(radius: float, centre: tuple[float, float], n: int = 48) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)])


def test_radial_rods_make_a_cone_and_write_stl(tmp_path: Path) -> None:
    bitmap = _radial_rods()
    h, w = bitmap.shape
    centre = (w * PITCH / 2, h * PITCH / 2)
    result = morph_bitmap(bitmap, PITCH, resolution=1.2, outline_mm=_disk(7.5, centre))
    rep = result.report
    assert rep.converged
    assert rep.rod_faces > 0 and rep.max_rod_strain < 0.02
    # radii kept by the rods, circumference shrunk by the membrane: out of plane
    c = result.vertices - result.vertices.mean(axis=0)
    normal = np.linalg.svd(c)[2][2]
    assert np.ptp(c @ normal) > 1.0
    path = result.write_stl(tmp_path / "film.stl")
    mesh = trimesh.load_mesh(path)
    assert len(mesh.faces) == len(result.faces)
    np.testing.assert_allclose(mesh.bounds, result.trimesh().bounds, atol=1e-4)


def test_file_transform_mirrors_the_film() -> None:
    bitmap = np.zeros((60, 80), dtype=bool)
    bitmap[20:26, 5:40] = True  # a bar in the left half
    plain = morph_bitmap(bitmap, PITCH, resolution=0.8)
    # the printer file holds the mirror image: undoing the transform gives the same film
    undone = morph_bitmap(bitmap[:, ::-1], PITCH, resolution=0.8, file_transform="mirror-x")
    raw = morph_bitmap(bitmap[:, ::-1], PITCH, resolution=0.8)
    assert plain.flat[:, 0].max() < 40 * PITCH + 1.01  # bar + 1 mm default margin
    np.testing.assert_allclose(plain.flat, undone.flat, atol=1e-9)
    assert raw.flat[:, 0].min() > 40 * PITCH - 1.01


def test_bad_inputs() -> None:
    with pytest.raises(BadInputError, match="exposes nothing"):
        morph_bitmap(np.zeros((10, 10), dtype=bool), PITCH)
    with pytest.raises(BadInputError, match="resolution"):
        resolution_edges("medium")  # type: ignore[arg-type]
    with pytest.raises(BadInputError, match="membrane_ratio"):
        morph_bitmap(np.ones((10, 10), dtype=bool), PITCH, membrane_ratio=0.01)


def test_star_flips_count_the_mirror_image() -> None:
    """A design's own folded state has no flipped star; its mirror image flips them all."""
    from pmt_lab.morph import star_flips
    from pmt_lab.morph.mesh import FilmMesh

    class Star:
        flat = np.array([[0.0, 0.0], [1, 0], [0, 1], [-1, 0], [0, -1]])
        folded = np.array([[0.0, 0.0, -0.5], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]])

        def stars(self) -> list[tuple[int, list[int]]]:
            return [(0, [1, 2, 3, 4])]

        def to_bitmap_frame(self, points: np.ndarray) -> np.ndarray:
            return points

    design = Star()
    mesh = FilmMesh(
        Star.flat, np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]]), np.zeros(4, dtype=bool)
    )
    assert star_flips(design, mesh, Star.folded) == (0, 1)
    mirrored = Star.folded * np.array([1.0, 1.0, -1.0])
    assert star_flips(design, mesh, mirrored) == (1, 1)


def test_resolution_pairs() -> None:
    assert resolution_edges("coarse") == (1.6, 1.0)
    assert resolution_edges(2.0) == pytest.approx((2.0, 1.4))
    assert resolution_edges((1.6, 0.5)) == (1.6, 0.5)
    with pytest.raises(BadInputError, match="rod edge"):
        resolution_edges((1.6, 0.01))
