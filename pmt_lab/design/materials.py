"""
materials.py
------------

Mountain/valley assignment, rods and membrane, and the perimeter treatment.

Mountains (negative fold angle) become rods, valleys and facets membrane. The assignment
comes from the solved fold-angle signs and must give each crease class one sign
(surface outline M, near spoke M, far spoke V, gap diagonal M); a class with both signs
means a star flipped in the solve, which is an error.

Perimeter (the pattern's outline between two surface-polygon corners passes through a
boundary apex: a *segment* of flat length ``l1`` whose ends are ``lt`` apart in 3D):

* ``none``: the segment is membrane, ``l2 = s l1``.
* ``partial``: a rod over a fraction ``k`` of the segment so that
  ``r k l1 + s (1 - k) l1 = lt`` after drying (lengths in the LCD frame are ``l / r``,
  see :mod:`pmt_lab.design.frames`, so in design-frame terms
  ``k = (lt / l1 - s / r) / (1 - s / r)``); segments needing ``k`` outside [0, 1] are
  flagged and clamped.
* ``full``: every segment and every outline edge is rod: one closed ring. By the solve
  the boundary tucks are flat (their creases ``F``, see :func:`held_flat`) with the
  apex on the straight outline, so ``l1 = lt``; by construction the outline has no
  boundary apexes at all.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmt_lab.design.frames import ShrinkRatios
from pmt_lab.design.geometry import FloatArray, IntArray, boundary_loops, fold_angles
from pmt_lab.design.tessellation import (
    APEX,
    CLASS_NAMES,
    FLAT_CLASSES,
    OUTLINE,
    Tessellation,
)
from pmt_lab.errors import BadInputError, WorkFailedError

logger = logging.getLogger(__name__)

Perimeter = Literal["none", "partial", "full"]
PERIMETER_MODES: tuple[Perimeter, ...] = ("none", "partial", "full")
Placement = Literal["ends", "centre"]
#: Round-off allowed on k's range [0, 1] (rigid outline edges give k = 1 to ~1e-14).
FEASIBLE_SLACK = 1e-9


@dataclass(frozen=True)
class Rod:
    """A rod: a polyline of exposed material in the design frame.

    Attributes
    ----------
    points : (k, 2) float
        Polyline vertices, mm (design frame).
    ends : (2,) int
        Tessellation vertex at each end, ``-1`` for a free end (a partial rod piece
        ending inside a segment); unused for closed rods.
    closed
        The polyline is a closed ring (full perimeter).
    kind
        ``crease`` (a mountain) or ``perimeter``.
    loop
        Tessellation vertices of a closed ring, in order.
    through
        Tessellation vertices an open rod passes through (a partial perimeter piece
        crossing its segment's boundary apex): gapped rods ending there keep clear.
    """

    points: FloatArray
    ends: tuple[int, int]
    closed: bool = False
    kind: str = "crease"
    loop: tuple[int, ...] = ()
    through: tuple[int, ...] = ()

    @property
    def length(self) -> float:
        """Polyline length, mm."""
        pts = np.vstack([self.points, self.points[:1]]) if self.closed else self.points
        return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


@dataclass(frozen=True)
class Segment:
    """One perimeter segment: outline chain corner -> boundary apex -> corner.

    Attributes
    ----------
    vertices : (k,) int
        Outline vertices of the segment in outline order: corner, boundary apex, corner
        (with boundary stars, split or not) or the two ends of a rigid outline edge (full
        perimeter by construction).
    l1
        Flat (design-frame) chain length, mm.
    lt
        3D distance of the chain's ends in the solved state, mm.
    k
        Rod fraction used (clamped to [0, 1]); 1 for ``full``, 0 for ``none``.
    k_raw
        Rod fraction the budget formula asks for before clamping.
    feasible
        ``0 <= k_raw <= 1``.
    """

    vertices: tuple[int, ...]
    l1: float
    lt: float
    k: float
    k_raw: float
    feasible: bool


@dataclass
class Materials:
    """Material assignment of a solved design.

    Attributes
    ----------
    assignment : (e,) str
        FOLD assignment per tessellation edge: ``M``, ``V`` or ``B``.
    fold_angle : (e,) float
        Fold angle per edge, rad (0 on the boundary).
    rods
        Rod polylines.
    segments
        Perimeter segments with their rod fractions.
    perimeter
        The perimeter mode.
    class_signs
        Per crease class, the single sign found (``M`` / ``V``).
    """

    assignment: list[str]
    fold_angle: FloatArray
    rods: list[Rod]
    segments: list[Segment]
    perimeter: Perimeter
    class_signs: dict[str, str] = field(default_factory=dict)


def assign(
    tess: Tessellation,
    solved: ArrayLike,
    flat: ArrayLike,
    ratios: ShrinkRatios,
    perimeter: Perimeter = "none",
    placement: Placement = "ends",
) -> Materials:
    """Assign mountain/valley, rods and the perimeter treatment.

    Parameters
    ----------
    tess
        The tessellation.
    solved : (n, 3) float
        Solved 3D positions, mm.
    flat : (n, 2) float
        Flat crease pattern, mm (design frame).
    ratios
        Shrink ratios (``s`` and ``r`` set the partial rod fraction).
    perimeter
        ``none``, ``partial`` or ``full``.
    placement
        Partial rods: ``ends`` (two pieces of ``k l1 / 2`` from the segment's ends) or
        ``centre`` (one piece centred on the segment).

    Returns
    -------
    materials
        Assignment, rods and segments; raises :class:`WorkFailedError` when a crease
        class has mixed signs.
    """
    if perimeter not in PERIMETER_MODES:
        raise BadInputError(f"perimeter must be one of {PERIMETER_MODES}, got {perimeter!r}")
    if placement not in ("ends", "centre"):
        raise BadInputError(f"placement must be 'ends' or 'centre', got {placement!r}")
    solved = np.asanyarray(solved, dtype=np.float64)
    flat = np.asanyarray(flat, dtype=np.float64)
    topo = tess.topo
    interior = topo.interior_edge
    theta = np.zeros(len(topo.edges))
    theta[interior], _ = fold_angles(solved, topo.hinge[interior])
    flat_edge = held_flat(tess, perimeter)
    theta[flat_edge] = 0.0  # held at 0 by the solve; round-off must not make them M/V
    class_signs = crease_class_signs(tess, theta, flat_edge)
    assignment = np.where(
        ~interior, "B", np.where(flat_edge, "F", np.where(theta < 0, "M", "V"))
    ).tolist()

    rods: list[Rod] = []
    full = perimeter == "full"
    for e in np.flatnonzero(interior & ~flat_edge & (theta < 0)).tolist():
        a, b = topo.edges[e]
        rods.append(Rod(flat[[a, b]], (int(a), int(b))))
    loop = boundary_loops(topo)[0]
    on_outline = tess.edge_class == OUTLINE
    if not full:
        # surface-polygon edges on the outline are rods too (closed rod triangles)
        for e in np.flatnonzero(~interior & on_outline).tolist():
            a, b = topo.edges[e]
            rods.append(Rod(flat[[a, b]], (int(a), int(b))))
    segments = outline_segments(tess, loop, solved, flat, ratios, perimeter)
    if full:
        ring = tuple(int(v) for v in loop)
        rods.append(Rod(flat[loop], (-1, -1), closed=True, kind="perimeter", loop=ring))
    elif perimeter == "partial":
        for seg in segments:
            rods.extend(_partial_rods(seg, flat, placement))
    logger.info(
        "materials: %d rods, %d perimeter segments (%s), classes %s",
        len(rods),
        len(segments),
        perimeter,
        class_signs,
    )
    return Materials(assignment, theta, rods, segments, perimeter, class_signs)


def held_flat(tess: Tessellation, perimeter: Perimeter = "none") -> NDArray[np.bool_]:
    """(e,) bool: creases the solve holds at fold angle 0 (FOLD ``F``, membrane).

    The triangulation spokes of truncated caps and, for the full perimeter, every
    crease at a boundary apex (each boundary tuck is solved flat).
    """
    flat = np.isin(tess.edge_class, FLAT_CLASSES)
    if perimeter == "full":
        topo = tess.topo
        boundary_apex = topo.boundary_vertex & (tess.vertex_kind == APEX)
        flat |= topo.interior_edge & boundary_apex[topo.edges].any(axis=1)
    return np.asarray(flat)


def crease_class_signs(
    tess: Tessellation, theta: FloatArray, flat: NDArray[np.bool_] | None = None
) -> dict[str, str]:
    """The single assignment (``M`` / ``V``) of each crease class.

    Parameters
    ----------
    tess
        The tessellation.
    theta : (e,) float
        Fold angle per edge (rad; boundary edges ignored).
    flat : (e,) bool, optional
        Creases held flat by the solve (not counted); default: the flat classes.

    Returns
    -------
    signs
        Class name -> ``M`` or ``V``; raises :class:`WorkFailedError` naming the class
        when it holds both (a star flipped).
    """
    interior = tess.topo.interior_edge
    if flat is None:
        flat = held_flat(tess)
    signs: dict[str, str] = {}
    for cls, name in enumerate(CLASS_NAMES):
        if cls in FLAT_CLASSES:
            continue
        sel = interior & ~flat & (tess.edge_class == cls)
        if not np.any(sel):
            continue
        mountains = int(np.sum(theta[sel] < 0))
        valleys = int(np.sum(theta[sel] > 0))
        if mountains and valleys:
            raise WorkFailedError(
                f"crease class {name} has {mountains} mountains and {valleys} valleys: a star "
                f"flipped in the solve ({_flipped_stars(tess, theta, sel, cls)})"
            )
        signs[name] = "M" if mountains else "V"
    return signs


def _flipped_stars(
    tess: Tessellation, theta: FloatArray, selected: NDArray[np.bool_], cls: int
) -> str:
    """Which target vertices own the creases of a class that folded the wrong way."""
    from pmt_lab.design.solver import CLASS_SIGN

    wrong = selected & (np.sign(theta) != CLASS_SIGN[cls]) & (theta != 0)
    ends = tess.topo.edges[wrong]
    apex_end = np.where(tess.vertex_kind[ends[:, 0]] != 0, ends[:, 0], ends[:, 1])
    owners = np.unique(tess.vertex_target[apex_end])
    shown = ", ".join(
        f"{int(v)} at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm"
        for v, p in zip(owners[:4].tolist(), tess.target.vertices[owners[:4]], strict=True)
    )
    more = f" and {len(owners) - 4} more" if len(owners) > 4 else ""
    return f"stars of target vertices {shown}{more} folded the wrong way"


def check_solved(tess: Tessellation, solved: ArrayLike, perimeter: Perimeter = "none") -> None:
    """Raise :class:`WorkFailedError` when a solved state has a flipped star."""
    topo = tess.topo
    theta = np.zeros(len(topo.edges))
    theta[topo.interior_edge], _ = fold_angles(
        np.asanyarray(solved, dtype=np.float64), topo.hinge[topo.interior_edge]
    )
    crease_class_signs(tess, theta, held_flat(tess, perimeter))


def outline_segments(
    tess: Tessellation,
    loop: IntArray,
    solved: FloatArray,
    flat: FloatArray,
    ratios: ShrinkRatios,
    perimeter: Perimeter,
) -> list[Segment]:
    """Perimeter segments (corner, boundary apex, corner) along the outline loop."""
    segments = []
    n = len(loop)
    # rod fraction from r k l1 + s (1 - k) l1 = lt in LCD terms (l1 drawn as l1 / r)
    q = ratios.membrane / ratios.rod

    def make(chain: tuple[int, ...]) -> Segment:
        pts = flat[list(chain)]
        l1 = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
        lt = float(np.linalg.norm(solved[chain[-1]] - solved[chain[0]]))
        k_raw = (lt / l1 - q) / (1.0 - q)
        k = {"none": 0.0, "full": 1.0}.get(perimeter, float(np.clip(k_raw, 0.0, 1.0)))
        feasible = -FEASIBLE_SLACK <= k_raw <= 1.0 + FEASIBLE_SLACK
        return Segment(chain, l1, lt, k, k_raw, bool(feasible))

    has_apex = bool(np.any(tess.vertex_kind[loop] == APEX))
    for i in range(n):
        here = int(loop[i])
        if has_apex:
            if tess.vertex_kind[here] == APEX:
                segments.append(make((int(loop[i - 1]), here, int(loop[(i + 1) % n]))))
        elif tess.edge_class[_edge_index(tess, here, int(loop[(i + 1) % n]))] != OUTLINE:
            # without boundary stars the segments between polygons are single gap diagonals
            segments.append(make((here, int(loop[(i + 1) % n]))))
    return segments


def _edge_index(tess: Tessellation, a: int, b: int) -> int:
    edges = tess.topo.edges
    lo, hi = min(a, b), max(a, b)
    return int(np.flatnonzero((edges[:, 0] == lo) & (edges[:, 1] == hi))[0])


def _sub_polyline(points: FloatArray, start: float, stop: float) -> FloatArray:
    """Part of a polyline between two arc lengths (mm)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    inner = [points[j] for j in range(1, len(points) - 1) if start < cum[j] < stop]
    ends = [np.array([np.interp(s, cum, points[:, d]) for d in range(2)]) for s in (start, stop)]
    return np.asarray([ends[0], *inner, ends[1]])


def _partial_rods(seg: Segment, flat: FloatArray, placement: Placement) -> list[Rod]:
    if seg.k <= 0.0:
        return []
    chain = flat[list(seg.vertices)]
    a, b = seg.vertices[0], seg.vertices[-1]
    length = seg.l1 * seg.k
    if seg.k >= 1.0:
        return [Rod(chain, (a, b), kind="perimeter", through=tuple(seg.vertices[1:-1]))]
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(chain, axis=0), axis=1))])

    def piece(start: float, stop: float, ends: tuple[int, int]) -> Rod:
        inside = tuple(
            int(v) for v, c in zip(seg.vertices[1:-1], cum[1:-1], strict=True) if start < c < stop
        )
        return Rod(_sub_polyline(chain, start, stop), ends, kind="perimeter", through=inside)

    if placement == "centre":
        mid = 0.5 * seg.l1
        return [piece(mid - 0.5 * length, mid + 0.5 * length, (-1, -1))]
    half = 0.5 * length
    return [piece(0.0, half, (a, -1)), piece(seg.l1 - half, seg.l1, (-1, b))]


def rod_area_fraction(rods: list[Rod], width: float, pattern_area: float) -> float:
    """Approximate rod area (length x width, design frame) over the pattern area."""
    return float(sum(r.length for r in rods) * width / pattern_area)
