"""Mountain/valley, rods, perimeter modes, frames and the 1-bit raster."""

from __future__ import annotations

import numpy as np
import pytest

from pmt_lab.design.frames import ShrinkRatios, design_to_lcd, lcd_to_final
from pmt_lab.design.materials import assign
from pmt_lab.design.printer import PRINTERS, printer_grid
from pmt_lab.design.raster import RasterOptions, rasterise
from pmt_lab.design.tessellation import CLASS_NAMES
from pmt_lab.errors import BadInputError, WorkFailedError
from tests.design.helpers import small_design


def test_one_sign_per_crease_class_and_mountains_are_rods() -> None:
    d = small_design("gyroid")
    assert d.materials.class_signs == {
        "outline": "M",
        "near_spoke": "M",
        "far_spoke": "V",
        "gap_diagonal": "M",
    }
    theta = d.materials.fold_angle
    for e, a in enumerate(d.materials.assignment):
        assert (a == "M") == (theta[e] < 0) or a == "B"
    crease_rods = [r for r in d.materials.rods if r.kind == "crease"]
    mountains = sum(a == "M" for a in d.materials.assignment)
    outline_boundary = int(
        np.sum(~d.tessellation.topo.interior_edge & (d.tessellation.edge_class == 0))
    )
    assert len(crease_rods) == mountains + outline_boundary


def test_a_flipped_star_is_reported() -> None:
    d = small_design("dome")
    solved = d.solution.vertices.copy()
    tess = d.tessellation
    apex = int(np.flatnonzero((tess.vertex_kind == 1) & ~tess.topo.boundary_vertex)[0])
    # push one interior apex through the surface to the front side
    normal = np.array([0.0, 0.0, 1.0])
    solved[apex] += 2.5 * tess.target.mean_edge * normal
    with pytest.raises(WorkFailedError, match="flipped"):
        assign(tess, solved, d.flat.vertices, d.parameters.ratios)


def test_partial_rod_fraction_matches_the_length_budget_per_segment() -> None:
    d = small_design("saddle", "partial")
    s, r = d.parameters.ratios.membrane, d.parameters.ratios.rod
    assert d.materials.segments
    for seg in d.materials.segments:
        # drawn on the LCD at l1 / r; rod part shrinks by r, membrane part by s
        l1_lcd = seg.l1 / r
        after = r * seg.k_raw * l1_lcd + s * (1 - seg.k_raw) * l1_lcd
        assert after == pytest.approx(seg.lt, rel=1e-12)
        assert seg.k == pytest.approx(np.clip(seg.k_raw, 0, 1))
        assert seg.feasible == (-1e-9 <= seg.k_raw <= 1 + 1e-9)
        # the research note's form with both ratios: k = (lt / l1_lcd - s) / (r - s)
        assert seg.k_raw == pytest.approx((seg.lt / l1_lcd - s) / (r - s))


def test_perimeter_modes_change_the_outline_rods() -> None:
    none = small_design("saddle", "none")
    full = small_design("saddle", "full")
    assert not any(r.kind == "perimeter" for r in none.materials.rods)
    rings = [r for r in full.materials.rods if r.closed]
    assert len(rings) == 1
    loop = rings[0].loop
    assert len(loop) == len(set(loop)) and len(loop) >= 3
    assert full.raster.ring_closed is True
    assert not np.array_equal(none.raster.pixels, full.raster.pixels)
    # the full ring exposes the whole outline; without a perimeter the chains through
    # the boundary apexes stay membrane
    assert _outline_exposed(full) == 1.0
    assert _outline_exposed(none) < 0.75
    assert len(full.materials.segments) != len(none.materials.segments)


def _outline_exposed(d) -> float:
    """Fraction of outline-edge midpoints that are exposed pixels."""
    from pmt_lab.design.geometry import boundary_loops

    loop = boundary_loops(d.tessellation.topo)[0]
    ratios, grid = d.parameters.ratios, d.grid
    flat = d.flat.vertices / ratios.rod
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    centre = 0.5 * (lo + hi)
    hits = []
    for a, b in zip(loop, np.roll(loop, -1), strict=True):
        mid = 0.5 * (flat[a] + flat[b]) - centre
        p = mid / grid.pitch
        if d.raster.rotated:
            p = np.array([-p[1], p[0]])
        col = int(np.floor(p[0] + 0.5 * grid.width_px))
        row = int(np.floor(0.5 * grid.height_px - p[1]))
        hits.append(bool(d.raster.pixels[row, col]))
    return float(np.mean(hits))


def test_frames_map_design_lengths_to_the_lcd_and_back() -> None:
    ratios = ShrinkRatios()
    lcd = design_to_lcd(np.array([[10.0, 0.0]]), ratios)
    assert lcd[0, 0] == pytest.approx(10.0 / 0.963)
    assert lcd_to_final(lcd[0, 0], ratios, rod=True) == pytest.approx(10.0)
    assert lcd_to_final(lcd[0, 0], ratios, rod=False) == pytest.approx(10.0 * 0.644 / 0.963)
    assert ratios.budget_ratio == pytest.approx(1 / 0.644)
    with pytest.raises(BadInputError, match="membrane shrink"):
        ShrinkRatios(membrane=0.99)


def test_design_meets_the_material_budget() -> None:
    d = small_design("gyroid")
    limit = d.parameters.ratios.budget_ratio
    assert d.budget_ok and d.spread_ratio <= limit
    # the chosen offset is the trial closest to the aim among those within the limit
    aim = 0.98 * limit
    within = [r for _, r in d.budget_trials if np.isfinite(r) and r <= limit]
    assert abs(d.spread_ratio - aim) == pytest.approx(min(abs(r - aim) for r in within))


def test_raster_rods_are_single_components_of_the_expected_width() -> None:
    d = small_design("saddle", "none", "gapped")
    assert d.raster.components == d.raster.expected_components
    assert d.raster.components == len(d.raster.rods_px)  # gapped: every rod on its own
    width = d.parameters.rod_width / d.grid.pitch
    assert d.raster.width_px[0] >= width - 2
    joined = small_design("saddle", "none", "joined")
    assert joined.raster.components == joined.raster.expected_components == 1


def test_raster_is_one_bit_on_the_panel_grid() -> None:
    d = small_design("dome")
    image = d.raster.image()
    assert image.mode == "1"
    assert image.size == (d.grid.width_px, d.grid.height_px)
    values = np.unique(np.asarray(image.convert("L")))
    assert set(values.tolist()) <= {0, 255}


def test_raster_refuses_a_pattern_larger_than_the_panel() -> None:
    d = small_design("dome")
    big = d.flat.vertices * 3.0
    with pytest.raises(BadInputError, match="does not fit"):
        rasterise(d.materials.rods, big, d.parameters.ratios, printer_grid("photon-mono"))


def test_raster_refuses_rods_thinner_than_two_pixels() -> None:
    d = small_design("dome")
    with pytest.raises(BadInputError, match="at least 2 px"):
        rasterise(
            d.materials.rods,
            d.flat.vertices,
            d.parameters.ratios,
            printer_grid("photon-mono-2"),
            RasterOptions(rod_width=0.05),
        )


def test_mirroring_flips_the_bitmap() -> None:
    from dataclasses import replace

    d = small_design("dome")
    grid = printer_grid("photon-mono-2")
    plain = rasterise(d.materials.rods, d.flat.vertices, d.parameters.ratios, grid)
    mirrored = rasterise(
        d.materials.rods, d.flat.vertices, d.parameters.ratios, replace(grid, mirror_x=True)
    )
    # the mirrored image is the plain one flipped left-right, up to a pixel of rounding
    flipped = plain.pixels[:, ::-1]
    agree = np.mean(mirrored.pixels == np.roll(flipped, 1, axis=1))
    agree = max(agree, np.mean(mirrored.pixels == flipped))
    assert agree > 0.999


def test_printer_profiles() -> None:
    assert PRINTERS["photon-mono-2"].size == pytest.approx((143.36, 89.6))
    assert PRINTERS["photon-mono"].pitch == 0.051
    with pytest.raises(BadInputError, match="unknown printer"):
        printer_grid("ender-3")
    assert set(CLASS_NAMES) >= {"outline", "near_spoke", "far_spoke", "gap_diagonal"}


def test_full_perimeter_segments_keep_their_length() -> None:
    d = small_design("gyroid", "full")
    assert d.perimeter_method == "construction"  # the solve gives no valid design here
    assert not np.any((d.tessellation.vertex_kind == 1) & d.tessellation.topo.boundary_vertex)
    for seg in d.materials.segments:
        assert seg.l1 == pytest.approx(seg.lt, rel=1e-9)  # l1 = lt: rigid outline edges
        assert seg.k == 1.0 and seg.feasible


def test_raster_detects_rods_that_merge() -> None:
    from pmt_lab.design.materials import Rod

    d = small_design("dome")
    # two parallel rods one rod width apart: drawn separately (gapped) they must touch
    w = d.parameters.rod_width * d.parameters.ratios.rod
    x0 = float(d.flat.vertices[:, 0].max()) + 5.0  # clear of the pattern's vertices
    rods = [
        Rod(np.array([[x0, 0.0], [x0 + 5.0, 0.0]]), (-1, -1)),
        Rod(np.array([[x0, 0.6 * w], [x0 + 5.0, 0.6 * w]]), (-1, -1)),
    ]
    with pytest.raises(WorkFailedError, match="merged"):
        rasterise(
            rods, d.flat.vertices, d.parameters.ratios, d.grid, RasterOptions(end_mode="gapped")
        )
