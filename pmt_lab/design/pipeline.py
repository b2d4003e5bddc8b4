"""
pipeline.py
-----------

One design from target to bitmap: tessellate, solve, unfold, assign materials, fit the
material budget, rasterise. :func:`design` returns everything the exports need; it
writes nothing.

Full perimeter: first by the solve (boundary stars split into one tuck per gap, each
held flat with its apex on the straight outline by fold-angle-0 and angle-sum-pi rows in
the same Gauss–Newton solve, reached by continuation from the free-boundary solution);
when that does not give a valid design, by construction (no boundary stars: the outline
is rigid polygon edges and gap diagonals, ``l1 = lt`` edge by edge). ``Design.
perimeter_method`` and ``perimeter_fallback`` record which and why. On the built-in
targets the solve does not give one: flattening every boundary tuck leaves the
neighbouring interior stars no developable state near the target (their diagonal
triangles collapse, or a star flips), so construction is what they get.

Budget fit: the developable states of a star-tuck tessellation form a family and the
solver lands on the one nearest its start, so the initial apex offset selects the apex
depth and with it the flat material (deeper tucks, more material). The pipeline
searches the offset (bisection on the monotone LCD-to-target diagonal ratio) until
the ratio is ``budget_fill / s`` within 1 %, or uses a fixed offset when one is given.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from pmt_lab.design import tessellation as tessellation_mod
from pmt_lab.design.frames import (
    ShrinkRatios,
    design_to_lcd,
    pattern_ratio,
    polygon_spread_ratio,
)
from pmt_lab.design.materials import Materials, Perimeter, Placement, assign, check_solved
from pmt_lab.design.printer import DEFAULT_PRINTER, PrinterGrid, printer_grid
from pmt_lab.design.raster import EndMode, RasterOptions, RasterResult, rasterise

if TYPE_CHECKING:
    from pmt_lab.morph.material import MaterialModel
from pmt_lab.design.solver import SolveResult, SolverOptions, solve
from pmt_lab.design.targets import Target
from pmt_lab.design.tessellation import Tessellation, TessellationParameters
from pmt_lab.design.unfold import FlatPattern, unfold
from pmt_lab.errors import BadInputError, WorkFailedError

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: Solves the apex-offset search may spend on the material budget.
MAX_BUDGET_TRIALS = 7
#: Continuation steps of the solve-based full perimeter.
PERIMETER_STEPS = 4
#: Full perimeter: aimed polygon spread as a fraction of 1/s (below what the solve
#: reaches: the search ends at the shallowest tucks that solve).
FULL_FILL = 0.6
#: Apex offset (mean edges) of the solve-based full perimeter when none is given.
FULL_SOLVE_OFFSET = 0.6

FullMethod = Literal["auto", "solve", "construction"]
FULL_METHODS: tuple[FullMethod, ...] = ("auto", "solve", "construction")


@dataclass(frozen=True)
class DesignParameters:
    """Everything that decides a design besides the target.

    Attributes
    ----------
    perimeter
        ``none``, ``partial`` or ``full``.
    printer
        Printer profile name.
    shrink
        Tessellation shrink (surface polygons scaled by ``1 - shrink``).
    apex_offset
        Initial apex depth in mean edges; ``None`` searches it for the budget.
    budget_fill
        Aimed LCD-to-target diagonal ratio as a fraction of the budget ``1 / s``.
    ratios
        Shrink ratios (paper values unless a calibration provides others).
    rod_width, end_mode, end_gap
        Rod drawing, see :class:`RasterOptions` (mm on the LCD).
    placement
        Partial perimeter rods: ``ends`` or ``centre``.
    max_fold_angle_deg
        Fold-angle limit, degrees.
    boundary_chain_ratio
        Perimeter none/partial: chord over length of each outline segment
        (corner -> boundary apex -> corner) in the solved state. Boundary apexes are not
        held by developability, so this sets how deeply the boundary tucks fold; the
        partial rod fraction is feasible only above ``s / r`` (0.669 with the paper's
        ratios), and 0.72 gives ``k`` of about 0.15.
    truncate, twist_deg
        Truncated interior stars (cap size as a fraction of the edge; 0 = plain star)
        and the cap's twist, degrees; see :class:`TessellationParameters`.
    full_method
        Full perimeter: ``solve`` (split boundary tucks held flat by the solve; an
        error when that gives no valid design), ``construction`` (no boundary stars)
        or ``auto`` (solve, falling back to construction, the reason recorded).
    material
        The forward model's material assumptions
        (:class:`~pmt_lab.morph.material.MaterialModel`), recorded in design.json for
        every morph of the design; None: the paper's. Its ratios are replaced by
        ``ratios`` when recorded.
    """

    perimeter: Perimeter = "none"
    printer: str = DEFAULT_PRINTER
    shrink: float = 0.45
    apex_offset: float | None = None
    budget_fill: float = 0.98
    ratios: ShrinkRatios = field(default_factory=ShrinkRatios)
    rod_width: float = 0.25
    end_mode: EndMode = "joined"
    end_gap: float = 0.15
    placement: Placement = "ends"
    max_fold_angle_deg: float = 178.0
    boundary_chain_ratio: float = 0.72
    truncate: float = 0.0
    twist_deg: float = 0.0
    full_method: FullMethod = "auto"
    material: MaterialModel | None = None

    def __post_init__(self) -> None:
        if self.full_method not in FULL_METHODS:
            raise BadInputError(
                f"full_method must be one of {FULL_METHODS}, got {self.full_method!r}"
            )
        if not 0.5 <= self.budget_fill <= 1.0:
            raise BadInputError(f"budget_fill must be in [0.5, 1], got {self.budget_fill}")
        if not 0.0 < self.boundary_chain_ratio < 1.0:
            raise BadInputError(
                f"boundary_chain_ratio must be in (0, 1), got {self.boundary_chain_ratio}"
            )
        if not 90.0 < self.max_fold_angle_deg <= 180.0:
            raise BadInputError(
                f"max_fold_angle_deg must be in (90, 180], got {self.max_fold_angle_deg}"
            )


@dataclass
class Design:
    """A finished design (in memory)."""

    target: Target
    parameters: DesignParameters
    grid: PrinterGrid
    tessellation: Tessellation
    solution: SolveResult
    flat: FlatPattern
    materials: Materials
    raster: RasterResult
    apex_offset: float
    budget_trials: list[tuple[float, float]]
    timings: dict[str, float]
    perimeter_method: str = "solve"
    perimeter_fallback: str | None = None
    #: What :func:`pmt_lab.design.remedies.design_with_remedies` changed to get it.
    remedies: list[str] = field(default_factory=list)

    @property
    def lcd_size(self) -> tuple[float, float]:
        """Pattern bounding box on the LCD (swollen film), mm."""
        extent = np.ptp(design_to_lcd(self.flat.vertices, self.parameters.ratios), axis=0)
        return float(extent[0]), float(extent[1])

    @property
    def pattern_ratio(self) -> float:
        """LCD pattern diagonal over target bounding-box diagonal."""
        return pattern_ratio(self.lcd_size, self.target.diagonal)

    @property
    def spread_ratio(self) -> float:
        """Surface-polygon spread on the LCD over the target's (the budget's measure)."""
        return _spread(self.tessellation, self.solution, self.flat, self.parameters.ratios)

    @property
    def budget_ok(self) -> bool:
        """The polygons lie no further apart than the membrane gives back (1/s)."""
        return self.spread_ratio <= self.parameters.ratios.budget_ratio


def _solve_at(
    target: Target, params: DesignParameters, offset: float, chain: float | None
) -> tuple[Tessellation, SolveResult, FlatPattern]:
    # full perimeter by construction: no boundary stars, the outline is rigid rod edges
    boundary_stars = params.perimeter != "full"
    tess = tessellation_mod.build(
        target,
        TessellationParameters(
            params.shrink, offset, boundary_stars, params.truncate, params.twist_deg
        ),
    )
    options = SolverOptions(
        max_fold_angle=float(np.radians(params.max_fold_angle_deg)),
        boundary_chain_ratio=chain if boundary_stars else None,
    )
    result = solve(tess, options)
    check_solved(tess, result.vertices)  # a flipped star counts as a failed solve
    flat = unfold(result.vertices, tess.topo)
    return tess, result, flat


def solve_full_perimeter(
    target: Target, params: DesignParameters, offset: float
) -> tuple[Tessellation, SolveResult, FlatPattern]:
    """The full perimeter by the solve, at one apex offset.

    Split boundary stars (one tuck per boundary gap); first solved with the boundary
    apexes free, then the perimeter rows (fold angle 0 on each boundary tuck's crease,
    angle sum pi at its apex: the tuck flat, its apex on the straight outline) are
    brought in by continuation. Raises :class:`WorkFailedError` when that does not
    converge, flips a star or does not unfold.
    """
    tess = tessellation_mod.build(
        target,
        TessellationParameters(
            params.shrink,
            offset,
            True,
            params.truncate,
            params.twist_deg,
            split_boundary_stars=True,
        ),
    )
    limit = float(np.radians(params.max_fold_angle_deg))
    free = solve(tess, SolverOptions(max_fold_angle=limit))
    options = SolverOptions(
        max_fold_angle=limit, full_perimeter=True, perimeter_steps=PERIMETER_STEPS
    )
    result = solve(tess, options, start=free.vertices)
    result.iterations += free.iterations
    check_solved(tess, result.vertices, "full")
    flat = unfold(result.vertices, tess.topo)
    return tess, result, flat


Solved = tuple[float, Tessellation, SolveResult, FlatPattern, list[tuple[float, float]]]


def _try_full_solve(
    target: Target, params: DesignParameters, say: Progress
) -> tuple[Solved | None, str | None]:
    """The full perimeter by the solve, or ``None`` and why not (``full_method="auto"``).

    With ``full_method="solve"`` a failure is raised instead. The solve runs at the given
    apex offset or :data:`FULL_SOLVE_OFFSET` (no budget search: each attempt costs a
    continuation); a searched design must also meet the material budget.
    """
    offset = params.apex_offset if params.apex_offset is not None else FULL_SOLVE_OFFSET
    say(f"solving the full perimeter (boundary tucks flat) at apex offset {offset:.2f}")
    try:
        tess, solution, flat = solve_full_perimeter(target, params, offset)
        ratio = _spread(tess, solution, flat, params.ratios)
        limit = params.ratios.budget_ratio
        if params.apex_offset is None and ratio > limit:
            raise WorkFailedError(
                f"material budget: polygon spread {ratio:.3f} exceeds 1/s = {limit:.3f}"
            )
    except WorkFailedError as exc:
        if params.full_method == "solve":
            raise
        reason = f"the solve gave no valid design ({exc})"
        logger.info("full perimeter by construction: %s", reason)
        say("full perimeter by the solve gave no valid design: by construction instead")
        return None, reason
    return (offset, tess, solution, flat, [(offset, ratio)]), None


def _crowded_boundary(target: Target) -> int:
    """Boundary vertices with three or more faces (where the solved full perimeter fails).

    A boundary tuck held flat contributes only its gap angle to the polygon corner at its
    inner end; with two faces at the boundary vertex the inner star can make up the rest,
    with three or more its triangles collapse (measured on every paper-size target).
    """
    from pmt_lab.design.geometry import topology

    topo = topology(target.faces, len(target.vertices))
    faces_at = np.bincount(target.faces.reshape(-1), minlength=len(target.vertices))
    return int(np.sum(topo.boundary_vertex & (faces_at >= 3)))


def _ratio(target: Target, flat: FlatPattern, ratios: ShrinkRatios) -> float:
    extent = np.ptp(design_to_lcd(flat.vertices, ratios), axis=0)
    return pattern_ratio((float(extent[0]), float(extent[1])), target.diagonal)


def _spread(
    tess: Tessellation, solution: SolveResult, flat: FlatPattern, ratios: ShrinkRatios
) -> float:
    corners = tess.corners
    return polygon_spread_ratio(flat.vertices[corners], solution.vertices[corners], ratios)


def budget_aim(params: DesignParameters) -> float:
    """The polygon spread the apex-offset search aims at.

    None and partial: ``budget_fill / s``, as much tuck material as the membrane can
    pull in. Full: :data:`FULL_FILL` of that, i.e. the shallowest tucks the solve
    reaches: the closed rod ring keeps the outline at its target length, so the tucks
    only have to make the surface developable, and less material means less for the
    membrane to gather.
    """
    fill = FULL_FILL if params.perimeter == "full" else params.budget_fill
    return fill * params.ratios.budget_ratio


def _next_offset(trials: list[tuple[float, float]], goal: float, lo: float, hi: float) -> float:
    """Secant step through the two latest converged trials, kept inside (lo, hi).

    The ratio is close to linear in the offset, so this usually lands within the 1 %
    tolerance on the third solve; it falls back to bisection when the secant leaves the
    bracket.
    """
    good = [(o, r) for o, r in trials if np.isfinite(r)]
    if len(good) >= 2:
        (o1, r1), (o2, r2) = good[-2], good[-1]
        if abs(r2 - r1) > 1e-9:
            guess = o2 + (goal - r2) * (o2 - o1) / (r2 - r1)
            margin = 0.05 * (hi - lo)
            if lo + margin < guess < hi - margin:
                return float(guess)
    return 0.5 * (lo + hi)


def fit_budget(
    target: Target, params: DesignParameters, progress: Progress | None = None
) -> tuple[float, Tessellation, SolveResult, FlatPattern, list[tuple[float, float]]]:
    """Search the apex offset whose design meets the material budget.

    With boundary stars the search first holds the boundary tucks at
    ``boundary_chain_ratio``; when no offset converges that way (small meshes) it
    searches again with the boundary apexes free.

    Returns
    -------
    offset, tessellation, solution, flat, trials
        The chosen offset, its solved design and all ``(offset, ratio)`` tried
        (ratio ``nan`` where the solve failed).
    """
    chains: list[float | None] = [None]
    if params.perimeter != "full":
        chains = [params.boundary_chain_ratio, None]
    trials: list[tuple[float, float]] = []
    for chain in chains:
        found = _search(target, params, chain, trials, progress)
        if found is not None:
            return (*found, trials)
        logger.info("budget search with boundary chain ratio %s found nothing", chain)
    limit = params.ratios.budget_ratio
    shown = ", ".join(f"{o:.2f}→{r:.2f}" for o, r in trials)
    raise WorkFailedError(
        f"material budget: no apex depth gives a polygon spread within "
        f"1/s = {limit:.3f} (tried {shown}); raise shrink (now {params.shrink})"
    )


def _search(
    target: Target,
    params: DesignParameters,
    chain: float | None,
    trials: list[tuple[float, float]],
    progress: Progress | None,
) -> tuple[float, Tessellation, SolveResult, FlatPattern] | None:
    goal = budget_aim(params)
    limit = params.ratios.budget_ratio
    lo, hi = 0.25, 1.0
    mine: list[tuple[float, float]] = []
    best: tuple[float, Tessellation, SolveResult, FlatPattern, float] | None = None
    offset = 0.45
    for _ in range(MAX_BUDGET_TRIALS):
        if progress:
            held = "boundary tucks held" if chain is not None else "boundary apexes free"
            progress(f"solving at apex offset {offset:.3f} ({held})")
        try:
            tess, result, flat = _solve_at(target, params, offset, chain)
        except WorkFailedError as exc:
            logger.info("offset %.3f: %s", offset, exc)
            if progress:
                progress(f"apex offset {offset:.3f}: no valid design ({_short(exc)})")
            mine.append((offset, float("nan")))
            if len(mine) >= 3 and not any(np.isfinite(r) for _, r in mine):
                break  # three starts and none solves: this way of holding the boundary fails
            if params.perimeter == "full" and any(
                np.isfinite(r) and r <= limit and o > offset for o, r in mine
            ):
                break  # full aims at the shallowest tucks: the last start that solved
            # failing below a converged trial means too shallow, above one too deep
            if any(np.isfinite(r) and o > offset for o, r in mine):
                lo = offset
            elif any(np.isfinite(r) and o < offset for o, r in mine):
                hi = offset
            else:
                lo = offset
            offset = 0.5 * (lo + hi)
            continue
        ratio = _spread(tess, result, flat, params.ratios)
        mine.append((offset, ratio))
        if progress:
            progress(
                f"apex offset {offset:.3f}: polygon spread {ratio:.3f} (aim {goal:.3f}, "
                f"limit 1/s {limit:.3f})"
            )
        if ratio <= limit and (best is None or abs(ratio - goal) < abs(best[4] - goal)):
            best = (offset, tess, result, flat, ratio)
        if abs(ratio - goal) <= 0.01 * goal:
            break
        converged = [r for _, r in mine if np.isfinite(r)]
        if len(converged) >= 2 and abs(converged[-1] - converged[-2]) < 0.005 * goal:
            break  # the ratio has reached a plateau in the offset: deeper starts do not help
        if ratio > goal:
            hi = offset
        else:
            lo = offset
        offset = _next_offset(mine, goal, lo, hi)
    trials.extend(mine)
    return None if best is None else best[:4]


def _short(exc: Exception) -> str:
    """The first clause of an error message, for a progress line."""
    text = str(exc)
    return text.split(":")[0] if len(text) > 90 else text


def design(target: Target, params: DesignParameters, progress: Progress | None = None) -> Design:
    """Run the design pipeline on a validated target.

    Parameters
    ----------
    target
        Validated target (mm).
    params
        Design parameters.
    progress
        Called with one-line progress messages.

    Returns
    -------
    design
        Everything the exports need.
    """
    grid = printer_grid(params.printer)
    say = progress or (lambda message: None)
    timings: dict[str, float] = {}
    # fits the panel at all? the pattern is about budget_fill / s times the target
    extent = np.sort(np.ptp(target.vertices, axis=0))[::-1][:2]
    estimate = extent * params.budget_fill * params.ratios.budget_ratio
    panel = np.sort(np.asarray(grid.size))[::-1]
    if np.any(estimate > panel):
        raise BadInputError(
            f"target {target.name} ({extent[0]:.1f} × {extent[1]:.1f} mm) needs a pattern of "
            f"about {estimate[0]:.0f} × {estimate[1]:.0f} mm, larger than the {grid.name} panel "
            f"({panel[0]:.1f} × {panel[1]:.1f} mm)"
        )
    t0 = time.perf_counter()
    method, fallback = "solve", None
    solved: Solved | None = None
    if params.perimeter == "full":
        method = "construction"
        crowded = _crowded_boundary(target)
        if params.full_method == "auto" and crowded:
            fallback = (
                f"{crowded} boundary vertices have three or more faces: holding their tucks "
                "flat leaves the next ring of polygon corners short of 360° (see "
                "docs/design.md), so the solve is not tried"
            )
            say(f"full perimeter by construction ({crowded} crowded boundary vertices)")
        elif params.full_method != "construction":
            solved, fallback = _try_full_solve(target, params, say)
            method = "solve" if solved is not None else "construction"
    if solved is not None:
        offset, tess, solution, flat, trials = solved
    elif params.apex_offset is None:
        say("solving for developability and the material budget")
        offset, tess, solution, flat, trials = fit_budget(target, params, progress)
    else:
        say("solving for developability")
        offset = params.apex_offset
        chain = params.boundary_chain_ratio if params.perimeter != "full" else None
        try:
            tess, solution, flat = _solve_at(target, params, offset, chain)
        except WorkFailedError:
            if chain is None:
                raise
            logger.info("boundary chain ratio not reachable at offset %.3f: apexes free", offset)
            tess, solution, flat = _solve_at(target, params, offset, None)
        trials = [(offset, _spread(tess, solution, flat, params.ratios))]
        if trials[0][1] > params.ratios.budget_ratio:
            logger.warning(
                "apex offset %.3f: polygon spread %.3f exceeds the material budget 1/s = "
                "%.3f (recorded as budget_ok = false)",
                offset,
                trials[0][1],
                params.ratios.budget_ratio,
            )
    timings["solve_and_unfold"] = time.perf_counter() - t0
    say(f"assigning rods and membrane ({params.perimeter} perimeter)")
    t1 = time.perf_counter()
    materials = assign(
        tess, solution.vertices, flat.vertices, params.ratios, params.perimeter, params.placement
    )
    timings["materials"] = time.perf_counter() - t1
    say(f"rasterising on {grid.name} ({grid.pitch * 1000:.0f} µm)")
    t2 = time.perf_counter()
    raster = rasterise(
        materials.rods,
        flat.vertices,
        params.ratios,
        grid,
        RasterOptions(params.rod_width, params.end_mode, params.end_gap),
    )
    timings["raster"] = time.perf_counter() - t2
    timings["total"] = time.perf_counter() - t0
    return Design(
        target=target,
        parameters=params,
        grid=grid,
        tessellation=tess,
        solution=solution,
        flat=flat,
        materials=materials,
        raster=raster,
        apex_offset=offset,
        budget_trials=trials,
        timings=timings,
        perimeter_method=method,
        perimeter_fallback=fallback,
    )
