"""The deviation maps' z-buffer: exact values at pixel centres, no cracks, nearest wins."""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

from pmt_lab.evaluation.zbuffer import rasterise

SIZE, SCALE = 64, 2.0  # 64 px over 32 mm


def _centres() -> tuple[np.ndarray, np.ndarray]:
    """Camera x, y (mm) of every pixel centre, row-major."""
    rows, cols = np.mgrid[0:SIZE, 0:SIZE]
    x = (cols.ravel() + 0.5 - SIZE / 2) / SCALE
    y = (SIZE / 2 - rows.ravel() - 0.5) / SCALE
    return x, y


def _square(points: int, seed: int, half: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    xy = np.vstack([corners, rng.uniform(-half, half, (points, 2))])
    return xy, np.asarray(Delaunay(xy).simplices, dtype=np.int64)


def test_a_linear_field_is_drawn_exactly_at_pixel_centres() -> None:
    xy, faces = _square(300, seed=1)
    cam = np.column_stack([xy, 0.1 * xy[:, 0] - 0.2 * xy[:, 1]])
    values = 3.0 + 0.5 * xy[:, 0] - 0.25 * xy[:, 1]
    value, shade = rasterise(cam, values, faces, SCALE, SIZE)
    x, y = _centres()
    inside = (np.abs(x) < 12.0) & (np.abs(y) < 12.0)
    np.testing.assert_allclose(value[inside], 3.0 + 0.5 * x[inside] - 0.25 * y[inside], atol=1e-9)
    tilt = np.array([0.1, -0.2, 1.0])
    np.testing.assert_allclose(shade[inside], 0.55 + 0.45 / np.linalg.norm(tilt), atol=1e-9)
    assert np.isnan(value[~inside]).all() and np.isnan(shade[~inside]).all()


def test_no_pixel_centre_falls_between_triangles() -> None:
    """Sub-pixel and larger triangles, in random order and orientation: every centre
    inside the square is drawn (shared edges are decided once, from their end points)."""
    x, y = _centres()
    inside = (np.abs(x) < 12.0) & (np.abs(y) < 12.0)
    for points, seed in ((50, 2), (5000, 3), (40000, 4)):
        xy, faces = _square(points, seed)
        rng = np.random.default_rng(seed)
        faces = faces[rng.permutation(len(faces))]
        flip = rng.random(len(faces)) < 0.5
        faces[flip] = faces[flip][:, ::-1]
        cam = np.column_stack([xy, np.zeros(len(xy))])
        value, _ = rasterise(cam, np.ones(len(xy)), faces, SCALE, SIZE)
        assert np.isfinite(value[inside]).all(), points


def test_the_nearest_surface_wins_whatever_the_drawing_order() -> None:
    xy, faces = _square(100, seed=5)
    low = np.column_stack([xy, np.zeros(len(xy))])
    high = low + [0.0, 0.0, 1.0]
    cam = np.vstack([low, high])
    values = np.r_[np.zeros(len(xy)), np.ones(len(xy))]
    for order in (np.vstack([faces, faces + len(xy)]), np.vstack([faces + len(xy), faces])):
        value, _ = rasterise(cam, values, order, SCALE, SIZE)
        drawn = np.isfinite(value)
        assert drawn.sum() > 0.5 * SIZE * SIZE and (value[drawn] == 1.0).all()
