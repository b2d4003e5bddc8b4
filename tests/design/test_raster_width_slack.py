"""The raster check's rod-width reading on an unclipped oblique rod (Mono X 6K pixels).

The default dome on the photon-mono-x-6k profile failed its raster check ("rod widths
5.2–9.0 px, expected 7.3 px") although no rod was clipped: a 0.25 mm rod at 21° whose
midpoint sits on a pixel boundary reads 5.25 px. The check's slack covers the pixel grid.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from pmt_lab.design.raster import RASTER_WIDTH_SLACK_PX, _draw_polyline, _midpoint, _width_across

# The rod of the failing dome (panel pixel coordinates), moved by whole pixels.
ROD = np.array([[2608.56912737, 1452.57667762], [2515.41291565, 1416.56195352]])
WIDTH_PX = 0.25 / (198.15 / 5760)  # 0.25 mm on 34.4 µm pixels: 7.27 px


def _reading(pts: np.ndarray) -> float:
    image = Image.new("1", (200, 200), 0)
    _draw_polyline(ImageDraw.Draw(image), pts, WIDTH_PX, True)
    return _width_across(np.asarray(image, dtype=bool), pts, _midpoint(pts))


def test_an_unclipped_oblique_rod_reads_within_the_slack() -> None:
    pts = ROD - np.array([2460.0, 1335.0])
    reading = _reading(pts)
    assert reading < WIDTH_PX - 2.0  # the old slack called this rod clipped
    assert reading >= WIDTH_PX - RASTER_WIDTH_SLACK_PX


def test_every_angle_and_phase_of_a_full_rod_reads_within_the_slack() -> None:
    for angle in np.radians(np.arange(0.0, 91.0, 3.0)):
        for phase in (0.0, 0.25, 0.5, 0.99):
            c = np.array([100.0 + phase, 100.0 + 0.37 * phase])
            d = 45.0 * np.array([np.cos(angle), np.sin(angle)])
            assert _reading(np.array([c - d, c + d])) >= WIDTH_PX - RASTER_WIDTH_SLACK_PX


def test_a_clipped_rod_still_fails() -> None:
    pts = ROD - np.array([2460.0, 1335.0])
    image = Image.new("1", (200, 200), 0)
    _draw_polyline(ImageDraw.Draw(image), pts, WIDTH_PX, True)
    pixels = np.asarray(image, dtype=bool).copy()
    mid = _midpoint(pts)
    normal = np.array([-(pts[1] - pts[0])[1], (pts[1] - pts[0])[0]])
    normal /= np.hypot(*normal)
    for t in np.arange(1.0, 5.0, 0.25):  # cut one side of the rod away near its middle
        for s in np.arange(-3.0, 3.0, 0.25):
            p = mid + t * normal + s * (pts[1] - pts[0]) / np.hypot(*(pts[1] - pts[0]))
            pixels[int(p[1]), int(p[0])] = False
    assert _width_across(pixels, pts, mid) < WIDTH_PX - RASTER_WIDTH_SLACK_PX
