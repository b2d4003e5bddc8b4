"""
raster.py
---------

Rasterise rods onto a printer's pixel grid: a 1-bit bitmap, white = expose, no
anti-aliasing, independent of the job file format.

Rods are drawn in the LCD frame (design frame / r, :mod:`pmt_lab.design.frames`) as
rectangles of the rod width; joined ends and polyline joints get round caps so rods
meeting at a vertex form one solid network; gapped ends stop short of their vertex by at
least the end gap and by as much as the narrowest angle there needs for neighbouring rods
to stay apart. Checks after drawing: the pattern fits the panel, every rod is one
connected component of the expected width, and rods merge only where they are meant to.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw

from pmt_lab.design.frames import ShrinkRatios
from pmt_lab.design.geometry import FloatArray
from pmt_lab.design.materials import Rod
from pmt_lab.design.printer import PrinterGrid
from pmt_lab.errors import BadInputError, WorkFailedError

logger = logging.getLogger(__name__)

EndMode = Literal["joined", "gapped"]
#: Minimum rod width, pixels: thinner rods do not cure reliably through the film.
MIN_ROD_PX = 2.0
#: Clear pixels kept between gapped rod ends.
GAP_CLEARANCE_PX = 2.0


@dataclass(frozen=True)
class RasterOptions:
    """Rod drawing options.

    Attributes
    ----------
    rod_width
        Exposed rod width on the LCD, mm (>= 2 pixels of the grid).
    end_mode
        ``joined``: rods meet at vertices; ``gapped``: each rod stops short of its
        vertices, leaving membrane hinges.
    end_gap
        Minimum gap at a gapped end, mm.
    margin
        Clear border kept inside the panel, mm.
    """

    rod_width: float = 0.25
    end_mode: EndMode = "joined"
    end_gap: float = 0.15
    margin: float = 2.0

    def __post_init__(self) -> None:
        if self.rod_width <= 0:
            raise BadInputError(f"rod_width must be > 0 mm, got {self.rod_width}")
        if self.end_mode not in ("joined", "gapped"):
            raise BadInputError(f"end_mode must be 'joined' or 'gapped', got {self.end_mode!r}")
        if self.end_gap < 0 or self.margin < 0:
            raise BadInputError("end_gap and margin must be >= 0 mm")


@dataclass
class RasterResult:
    """A rasterised design.

    Attributes
    ----------
    pixels : (h, w) bool
        True where the LCD exposes (rods).
    rotated
        The pattern was turned 90° to fit the panel.
    origin_px : (2,) float
        Pixel position of the LCD-frame origin (column, row).
    rods_px : list of (k, 2) float
        Rod polylines in pixel coordinates (column, row), after any gaps.
    components
        Connected components of exposed pixels.
    expected_components
        Rod networks that should be separate (joined: rods sharing vertices; gapped: rods).
    width_px
        (min, max) measured rod width at rod midpoints, pixels.
    dropped
        Rods shorter than their width after their end gaps (not drawn).
    ring_closed
        For a closed perimeter ring: it separates the inside from the outside.
    exposed_fraction
        Exposed pixels over the pattern's bounding-box pixels.
    """

    pixels: NDArray[np.bool_]
    rotated: bool
    origin_px: FloatArray
    rods_px: list[FloatArray]
    components: int
    expected_components: int
    width_px: tuple[float, float]
    dropped: int = 0
    ring_closed: bool | None = None
    exposed_fraction: float = 0.0

    def image(self) -> Image.Image:
        """The bitmap as a PIL mode-"1" image (white = expose)."""
        return Image.fromarray(self.pixels.astype(np.uint8) * 255).convert("1", dither=None)


def rasterise(
    rods: list[Rod],
    flat: FloatArray,
    ratios: ShrinkRatios,
    grid: PrinterGrid,
    options: RasterOptions | None = None,
) -> RasterResult:
    """Draw rods on the printer grid and check the bitmap.

    Parameters
    ----------
    rods
        Rods in the design frame, mm.
    flat : (n, 2) float
        Flat pattern vertices (design frame, mm): the pattern's extent for placement.
    ratios
        Shrink ratios (design -> LCD scale ``1 / r``).
    grid
        Printer pixel grid.
    options
        Drawing options.

    Returns
    -------
    result
        The bitmap and its checks; raises :class:`BadInputError` when the pattern does
        not fit the panel or rods are narrower than :data:`MIN_ROD_PX`, and
        :class:`WorkFailedError` when a bitmap check fails.
    """
    options = options or RasterOptions()
    pitch = grid.pitch
    width_px = options.rod_width / pitch
    if width_px < MIN_ROD_PX:
        raise BadInputError(
            f"rod_width {options.rod_width} mm is {width_px:.1f} px on {grid.name} "
            f"({pitch * 1000:.0f} µm pitch); at least {MIN_ROD_PX:g} px are needed"
        )
    scale = 1.0 / ratios.rod
    lcd = np.asanyarray(flat, dtype=np.float64) * scale
    lo, hi = lcd.min(axis=0), lcd.max(axis=0)
    size = hi - lo + options.rod_width
    panel_w, panel_h = grid.size
    usable = np.array([panel_w, panel_h]) - 2.0 * options.margin
    rotated = False
    if not np.all(size <= usable):
        if np.all(size[::-1] <= usable):
            rotated = True
        else:
            raise BadInputError(
                f"pattern {size[0]:.1f} × {size[1]:.1f} mm (LCD frame) does not fit the "
                f"{grid.name} panel {panel_w:.1f} × {panel_h:.1f} mm with {options.margin:g} mm "
                "margins; make the target smaller"
            )
    centre = 0.5 * (lo + hi)

    def to_px(points: FloatArray) -> FloatArray:
        p = (np.asanyarray(points) * scale - centre) / pitch
        if rotated:
            p = np.column_stack([-p[:, 1], p[:, 0]])
        col = p[:, 0] + 0.5 * grid.width_px
        row = 0.5 * grid.height_px - p[:, 1]
        if grid.mirror_x:
            col = grid.width_px - col
        return np.column_stack([col, row])

    flat_px = to_px(np.asanyarray(flat))
    gaps = _end_gaps(
        rods,
        np.asanyarray(flat),
        width_px,
        options.end_gap / pitch,
        options.end_mode,
        scale / pitch,
    )
    image = Image.new("1", (grid.width_px, grid.height_px), 0)
    draw = ImageDraw.Draw(image)
    rods_px: list[FloatArray] = []
    kept: list[int] = []
    dropped = 0
    for i, rod in enumerate(rods):
        pts = to_px(rod.points)
        if rod.closed:
            pts = np.vstack([pts, pts[:1]])
        else:
            trimmed = _trim(pts, gaps[i][0], gaps[i][1], width_px)
            if trimmed is None:
                dropped += 1
                continue
            pts = trimmed
        rods_px.append(pts)
        kept.append(i)
        round_ends = rod.closed or options.end_mode == "joined"
        _draw_polyline(draw, pts, width_px, round_ends)
    pixels = np.asarray(image, dtype=bool)
    result = _check(pixels, rods, kept, rods_px, width_px, options, flat_px)
    result.rotated = rotated
    result.origin_px = to_px(np.zeros((1, 2)))[0]
    result.dropped = dropped
    bbox = np.ptp(flat_px, axis=0)
    result.exposed_fraction = float(pixels.sum() / max(bbox[0] * bbox[1], 1.0))
    return result


def _end_gaps(
    rods: list[Rod], flat: FloatArray, width_px: float, gap_px: float, mode: EndMode, mm_px: float
) -> list[tuple[float, float]]:
    """Gap (pixels) at each end of each rod.

    Ends at a vertex: the vertex's clearance in gapped mode, 0 in joined mode. Free ends
    (partial perimeter pieces) near a vertex: pulled back so they keep that vertex's
    clearance in either mode, since they are not meant to touch the rods there.
    """
    # vertices closer together than two rod widths act as one vertex: rods ending at
    # either must keep clear of each other (boundary corners can be that close)
    cluster, offset_px = _vertex_clusters(flat, mm_px, 2.0 * width_px + GAP_CLEARANCE_PX)
    # directions of all rods leaving each vertex, to find the narrowest angle there
    leaving: dict[int, list[FloatArray]] = {}
    free: dict[tuple[int, int], tuple[int, float]] = {}
    for i, rod in enumerate(rods):
        if rod.closed:
            # the ring passes through its vertices: both directions count
            n = len(rod.loop)
            for j, v in enumerate(rod.loop):
                for other in (rod.points[(j + 1) % n], rod.points[j - 1]):
                    d = other - rod.points[j]
                    leaving.setdefault(int(cluster[v]), []).append(d / np.linalg.norm(d))
            continue
        for v in rod.through:
            dirs = _through_directions(rod.points, flat[v])
            leaving.setdefault(int(cluster[v]), []).extend(dirs)
        for end, (here, there) in enumerate(((0, 1), (-1, -2))):
            v = rod.ends[end]
            d = rod.points[there] - rod.points[here]
            unit = d / np.linalg.norm(d)
            if v >= 0:
                leaving.setdefault(int(cluster[v]), []).append(unit)
                continue
            dist = np.linalg.norm(flat - rod.points[here], axis=1) * mm_px
            near = int(np.argmin(dist))
            if dist[near] < 4.0 * width_px + gap_px and near not in rod.through:
                free[(i, end)] = (near, float(dist[near]))
                leaving.setdefault(int(cluster[near]), []).append(unit)
    need: dict[int, float] = {}
    for v, dirs in leaving.items():
        if len(dirs) < 2:
            need[v] = gap_px
            continue
        d = np.asarray(dirs)
        cos = np.clip(d @ d.T, -1.0, 1.0)
        np.fill_diagonal(cos, -1.0)
        half = max(0.5 * np.arccos(cos.max()), 1e-3)
        # two rectangles of width w starting at g on rays 2 half apart: their inner start
        # corners are 2 (g sin(half) - (w / 2) cos(half)) apart, which must exceed the
        # clearance plus a pixel of rasterisation growth on each side
        clear = GAP_CLEARANCE_PX + 2.0
        g = (0.5 * width_px * np.cos(half) + 0.5 * clear) / np.sin(half)
        need[v] = max(gap_px, float(g))
    gaps = []
    for i, rod in enumerate(rods):
        pair = []
        for end in (0, 1):
            v = rod.ends[end]
            if rod.closed:
                pair.append(0.0)
            elif v >= 0:
                c = int(cluster[v])
                pair.append(need.get(c, 0.0) + offset_px[v] if mode == "gapped" else 0.0)
            elif (i, end) in free:
                near, dist = free[(i, end)]
                c = int(cluster[near])
                pair.append(max(0.0, need[c] + offset_px[near] + 0.5 * width_px - dist))
            else:
                pair.append(0.0)
        gaps.append((pair[0], pair[1]))
    return gaps


def _vertex_clusters(
    flat: FloatArray, mm_px: float, radius_px: float
) -> tuple[NDArray[np.int64], FloatArray]:
    """Cluster vertices closer than ``radius_px``; returns cluster ids and each vertex's
    distance (pixels) from its cluster's centroid."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    px = np.asanyarray(flat) * mm_px
    pairs = cKDTree(px).query_pairs(radius_px, output_type="ndarray")
    graph = sp.coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs) else ([], ([], [])),
        shape=(len(px), len(px)),
    )
    _, labels = connected_components(graph, directed=False)
    sums = np.zeros((labels.max() + 1, 2))
    np.add.at(sums, labels, px)
    centre = sums / np.bincount(labels)[:, None]
    offset = np.linalg.norm(px - centre[labels], axis=1)
    return np.asarray(labels, dtype=np.int64), np.asarray(offset)


def _through_directions(points: FloatArray, at: FloatArray) -> list[FloatArray]:
    """Unit directions from the polyline vertex closest to ``at`` to its neighbours."""
    j = int(np.argmin(np.linalg.norm(points - at, axis=1)))
    out = []
    for k in (j - 1, j + 1):
        if 0 <= k < len(points):
            d = points[k] - points[j]
            out.append(d / np.linalg.norm(d))
    return out


def _trim(pts: FloatArray, start: float, stop: float, shortest: float) -> FloatArray | None:
    """Shorten a polyline by ``start`` / ``stop`` pixels at its ends; None when less than
    ``shortest`` pixels would be left (a rod shorter than its width is only a dot)."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    total = float(seg.sum())
    if total - start - stop < shortest:
        return None
    if start == 0.0 and stop == 0.0:
        return pts
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    a, b = start, total - stop
    inner = [pts[j] for j in range(1, len(pts) - 1) if a < cum[j] < b]
    ends = [np.array([np.interp(s, cum, pts[:, d]) for d in range(2)]) for s in (a, b)]
    return np.asarray([ends[0], *inner, ends[1]])


def _draw_polyline(draw: ImageDraw.ImageDraw, pts: FloatArray, width: float, caps: bool) -> None:
    half = 0.5 * width
    for p, q in zip(pts[:-1], pts[1:], strict=True):
        d = q - p
        length = float(np.hypot(*d))
        if length == 0:
            continue
        n = np.array([-d[1], d[0]]) / length * half
        corners = [tuple(p + n), tuple(q + n), tuple(q - n), tuple(p - n)]
        draw.polygon([(float(x), float(y)) for x, y in corners], fill=1)
    joints = pts if caps else pts[1:-1]
    for c in joints:
        draw.ellipse([c[0] - half, c[1] - half, c[0] + half, c[1] + half], fill=1)


def _midpoint(pts: FloatArray) -> FloatArray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = 0.5 * cum[-1]
    return np.array([np.interp(s, cum, pts[:, d]) for d in range(2)])


def _check(
    pixels: NDArray[np.bool_],
    rods: list[Rod],
    kept: list[int],
    rods_px: list[FloatArray],
    width_px: float,
    options: RasterOptions,
    flat_px: FloatArray,
) -> RasterResult:
    from scipy import ndimage

    # label only the pattern's neighbourhood: the rest of the panel is dark
    rows, cols = np.nonzero(pixels)
    if len(rows) == 0:
        raise WorkFailedError("raster check failed: nothing is exposed")
    r0, c0 = max(int(rows.min()) - 2, 0), max(int(cols.min()) - 2, 0)
    crop = pixels[r0 : int(rows.max()) + 3, c0 : int(cols.max()) + 3]
    crop_labels, count = ndimage.label(crop, structure=np.ones((3, 3)))
    labels = np.zeros(pixels.shape, dtype=crop_labels.dtype)
    labels[r0 : r0 + crop.shape[0], c0 : c0 + crop.shape[1]] = crop_labels
    # expected networks: union-find over rods sharing a vertex (joined) or none (gapped)
    parent = list(range(len(kept)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    closed = [j for j, i in enumerate(kept) if rods[i].closed]
    if options.end_mode == "joined" or closed:
        owner: dict[int, int] = {}
        for j, i in enumerate(kept):
            rod = rods[i]
            if options.end_mode != "joined" and not rod.closed:
                continue
            verts = [v for v in rod.ends if v >= 0] + list(rod.through)
            if rod.closed:
                verts = []
            for v in verts:
                if v in owner:
                    parent[find(j)] = find(owner[v])
                else:
                    owner[v] = j
        if options.end_mode == "joined" and closed:
            # rods ending on the outline ring touch it
            ring_px = rods_px[closed[0]]
            for j, i in enumerate(kept):
                if rods[i].closed:
                    continue
                for end_pt in (rods_px[j][0], rods_px[j][-1]):
                    if np.min(np.linalg.norm(ring_px - end_pt, axis=1)) < 1e-6:
                        parent[find(j)] = find(closed[0])
    groups: dict[int, int] = {}
    widths = []
    failures = []
    for j, pts in enumerate(rods_px):
        mid = _midpoint(pts) if not rods[kept[j]].closed else pts[0]
        col, row = int(np.floor(mid[0])), int(np.floor(mid[1]))
        label = int(labels[row, col]) if pixels[row, col] else 0
        if label == 0:
            failures.append(f"rod {kept[j]} has no exposed pixel at its midpoint")
            continue
        root = find(j)
        if root in groups and groups[root] != label:
            failures.append(f"rod {kept[j]} is cut off from the rods it should join")
        groups.setdefault(root, label)
        if not rods[kept[j]].closed and np.linalg.norm(pts[-1] - pts[0]) > 4 * width_px:
            widths.append(_width_across(pixels, pts, mid))
    expected = len(set(find(j) for j in range(len(kept))))
    used = set(groups.values())
    if len(used) != len(groups):
        failures.append(
            f"{len(groups) - len(used)} rods or rod networks merged that should be separate"
        )
    if count != len(used):
        failures.append(f"{count} exposed components, {len(used)} expected")
    w_min = min(widths) if widths else 0.0
    w_max = max(widths) if widths else 0.0
    # narrower than drawn means a rod was clipped; wider readings happen where rods
    # meet at small angles, so only the lower bound is a failure (with the slack of the
    # pixel grid, `RASTER_WIDTH_SLACK_PX`)
    if widths and w_min < width_px - RASTER_WIDTH_SLACK_PX:
        failures.append(f"rod widths {w_min:.1f}–{w_max:.1f} px, expected {width_px:.1f} px")
    ring_closed = None
    if closed:
        ring_closed = _ring_separates(rods_px[closed[0]], pixels.shape, width_px, flat_px)
        if not ring_closed:
            failures.append("the perimeter ring does not close")
    if failures:
        raise WorkFailedError("raster check failed: " + "; ".join(failures))
    logger.info(
        "raster: %d components (%d expected), rod width %.1f–%.1f px",
        count,
        expected,
        w_min,
        w_max,
    )
    return RasterResult(
        pixels=pixels,
        rotated=False,
        origin_px=np.zeros(2),
        rods_px=rods_px,
        components=int(count),
        expected_components=expected,
        width_px=(w_min, w_max),
        ring_closed=ring_closed,
    )


RASTER_WIDTH_SLACK_PX = 2.5
"""How much narrower than drawn (pixels) a rod at full width may read before the raster
check calls it clipped. Pillow's polygon fill leaves out pixels whose centres sit on the
far edges (up to about 1 px of an oblique rod's thickness), and `_width_across` tests the
pixel under each 0.25 px step, so each side may stop up to half a pixel diagonal early.
Measured: a 0.25 mm rod on the Mono X 6K (7.27 px) at 21° reads 5.25 px at a midpoint on
a pixel boundary (the default dome failed its raster check there with a 2.0 px slack). A
clipped rod loses far more than 2.5 px."""


def _width_across(pixels: NDArray[np.bool_], pts: FloatArray, mid: FloatArray) -> float:
    """Exposed run length (pixels) across a rod through its midpoint."""
    seg = np.diff(pts, axis=0)
    d = seg[np.argmax(np.linalg.norm(seg, axis=1))]
    normal = np.array([-d[1], d[0]]) / np.hypot(*d)
    run = 0.0
    for sign in (1.0, -1.0):
        for step in np.arange(0.25, 50.0, 0.25):
            p = mid + sign * step * normal
            col, row = int(np.floor(p[0])), int(np.floor(p[1]))
            inside = 0 <= row < pixels.shape[0] and 0 <= col < pixels.shape[1]
            if not (inside and pixels[row, col]):
                run += step - 0.25
                break
    return run


def _ring_separates(
    ring: FloatArray, shape: tuple[int, ...], width_px: float, flat_px: FloatArray
) -> bool:
    """A ring drawn alone splits the background into an inside and the outside."""
    from scipy import ndimage

    image = Image.new("1", (shape[1], shape[0]), 0)
    _draw_polyline(ImageDraw.Draw(image), ring, width_px, True)
    # crop to the ring plus a dark border: the border is "outside"
    lo = np.maximum(np.floor(ring.min(axis=0)).astype(int) - 4, 0)
    hi = np.ceil(ring.max(axis=0)).astype(int) + 5
    background = ~np.asarray(image, dtype=bool)[lo[1] : hi[1], lo[0] : hi[0]]
    labels, _ = ndimage.label(background)
    inside = np.round(flat_px.mean(axis=0)).astype(int) - lo
    return bool(labels[inside[1], inside[0]] != labels[0, 0])
