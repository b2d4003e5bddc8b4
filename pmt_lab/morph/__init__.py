"""Forward morph model: the 3D shape a patterned film takes after shrinkage.

Pipeline: rod/membrane regions (from a design's crease pattern or from the exposed
bitmap) -> conforming flat mesh -> neo-Hookean stretching + hinge bending with the
measured moduli -> continuation in shrinkage with Newton on the exact Hessian ->
dried shape, report, STL. Core code: never imports textual, a simulator or the CLI.

Public API
----------
``morph_bitmap(bitmap, pixel_pitch_mm, *, rod_ratio=0.963, membrane_ratio=0.644,
thickness_mm=0.33, resolution="coarse", outline_mm=None, progress=None, ...)``
    -> :class:`MorphResult`
``morph_design(design_dir, *, resolution="coarse", source="bitmap", progress=None, ...)``
    -> :class:`MorphResult` (ratios from the design, deviation vs its target, star flips)
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import MultiPolygon, Polygon

from pmt_lab.errors import BadInputError, WorkFailedError
from pmt_lab.morph.material import (
    PAPER_MODEL,
    MaterialModel,
    material_from_record,
)
from pmt_lab.morph.mesh import FilmMesh, bitmap_regions, conforming_mesh, polyline_rods
from pmt_lab.morph.solver import (
    FilmMaterials,
    FilmModel,
    SolveReport,
    SolverOptions,
    solve,
)

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]
Resolution = Literal["coarse", "fine"] | float | tuple[float, float]
#: Named resolutions: (membrane edge, rod-boundary edge), mm in the swollen frame.
RESOLUTIONS: dict[str, tuple[float, float]] = {"coarse": (1.6, 1.0), "fine": (1.0, 0.7)}
#: Designed-shape seed amplitude: the flat film starts at this fraction of the design's
#: heights (the symmetry-breaking bias toward the designed side).
SEED_FRACTION = 0.05

__all__ = [
    "FilmMaterials",
    "MaterialModel",
    "MorphReport",
    "MorphResult",
    "SolverOptions",
    "morph_bitmap",
    "morph_design",
    "resolution_edges",
]


def resolution_edges(resolution: Resolution) -> tuple[float, float]:
    """(membrane edge, rod edge) in mm for a named resolution, a membrane edge length
    (rod edge 0.7 × it) or a (membrane, rod) pair."""
    if isinstance(resolution, str):
        if resolution not in RESOLUTIONS:
            raise BadInputError(
                f"resolution must be 'coarse', 'fine' or an edge length in mm, got {resolution!r}"
            )
        return RESOLUTIONS[resolution]
    if isinstance(resolution, tuple):
        edge, rod_edge = (float(v) for v in resolution)
    else:
        edge = float(resolution)
        rod_edge = 0.7 * edge
    if not 0.2 <= edge <= 10.0:
        raise BadInputError(f"resolution edge length must be in [0.2, 10] mm, got {edge}")
    if not 0.1 <= rod_edge <= 10.0:
        raise BadInputError(f"rod edge length must be in [0.1, 10] mm, got {rod_edge}")
    return edge, rod_edge


@dataclass
class MorphReport:
    """Numbers of one forward run (JSON-ready via :meth:`as_dict`).

    Attributes
    ----------
    energy, iterations, residual, last_step, converged
        Solver end state (N·mm, count, N, mm, flag).
    max_rod_strain
        Largest |principal strain| of a rod triangle.
    membrane_stretch
        (min, max) membrane principal stretch relative to its shrunk rest shape.
    star_flips, stars
        Star apexes on the other side than designed, and stars checked (0 without a
        design).
    seconds
        Wall time of meshing + solve, s.
    vertices, faces, rod_faces
        Mesh size.
    edge_length_mm
        Mean flat edge length, mm (swollen frame).
    rod_ratio, membrane_ratio, thickness_mm
        Parameters used.
    mirror_branch
        More than half the stars flipped: the film most likely took the mirror image of
        the designed state (the energy is mirror-symmetric; only the seed picks a side).
    unrecovered_segments
        Rod/membrane boundary segments the mesher could not make edges (small angles);
        their few triangles are labelled by centroid.
    mean_deviation_pct, max_deviation_pct
        Against the target (evaluation metric), None without a target.
    check_move_mm
        Largest vertex move of ``SolverOptions.check_steps`` further Newton steps from
        the converged shape, mm (None: not checked); ``extra["check_seconds"]`` holds
        that check's (wall, CPU) seconds, which ``seconds`` includes.
    linear_solver
        Factorisation the Newton steps used: ``cholmod`` or ``superlu``.
    material
        The material model used (:meth:`MaterialModel.record`: every assumption, with
        its ``source``).
    """

    energy: float
    iterations: int
    residual: float
    last_step: float
    converged: bool
    max_rod_strain: float
    membrane_stretch: tuple[float, float]
    star_flips: int
    stars: int
    seconds: float
    vertices: int
    faces: int
    rod_faces: int
    edge_length_mm: float
    rod_ratio: float
    membrane_ratio: float
    thickness_mm: float
    unrecovered_segments: int = 0
    mirror_branch: bool = False
    mean_deviation_pct: float | None = None
    max_deviation_pct: float | None = None
    check_move_mm: float | None = None
    linear_solver: str = ""
    material: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready copy."""
        d = asdict(self)
        d["membrane_stretch"] = list(self.membrane_stretch)
        return d


@dataclass
class MorphResult:
    """A dried film.

    Attributes
    ----------
    vertices : (n, 3) float64
        Dried shape, mm (centred at its centroid).
    faces : (m, 3) int
        Triangles.
    flat : (n, 2) float64
        Flat (swollen, bitmap-frame) positions, mm.
    rod : (m,) bool
        Rod triangles.
    report
        Solver and shape numbers.
    model
        The film model at its dried shrinkage (its mesh is ``flat``/``faces``): what
        the adjoint optimiser (:mod:`.optimize`) re-solves warm.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    flat: NDArray[np.float64]
    rod: NDArray[np.bool_]
    report: MorphReport
    model: FilmModel | None = field(default=None, repr=False)

    def trimesh(self) -> Any:
        """The dried film as a ``trimesh.Trimesh`` (mm)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def write_stl(self, path: str | Path) -> Path:
        """Write the dried film as binary STL (mm)."""
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        self.trimesh().export(out, file_type="stl")
        return out


def _polygon(points: ArrayLike) -> Polygon:
    p = np.asanyarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise BadInputError(f"outline must be (k >= 3, 2) mm, got shape {p.shape}")
    poly = Polygon(p)
    if not poly.is_valid or poly.area <= 0:
        raise BadInputError("outline polygon is self-intersecting or empty")
    return poly


def _run(
    film: Polygon | MultiPolygon,
    rods: MultiPolygon,
    materials: MaterialModel,
    resolution: Resolution,
    seed: Callable[[FilmMesh], NDArray[np.float64]],
    options: SolverOptions | None,
    progress: Progress | None,
) -> tuple[FilmMesh, NDArray[np.float64], SolveReport, float, FilmModel]:
    start = time.perf_counter()
    edge, rod_edge = resolution_edges(resolution)
    mesh = conforming_mesh(film, rods, edge, rod_edge)
    if progress:
        progress(
            f"mesh: {len(mesh.vertices)} vertices, {len(mesh.faces)} triangles "
            f"({int(mesh.rod.sum())} rod), edge {edge:g} mm"
        )
    model = FilmModel(mesh, materials)
    x, report = solve(model, seed(mesh), options, progress)
    return mesh, x, report, time.perf_counter() - start, model


def _clip(rods: MultiPolygon, film: Polygon | MultiPolygon) -> MultiPolygon:
    import shapely

    clipped = shapely.intersection(rods, film)
    parts = [g for g in getattr(clipped, "geoms", [clipped]) if isinstance(g, Polygon)]
    return MultiPolygon([p for p in parts if p.area > 0])


def _report(
    mesh: FilmMesh, solved: SolveReport, materials: MaterialModel, seconds: float
) -> MorphReport:
    return MorphReport(
        energy=solved.energy,
        iterations=solved.iterations,
        residual=solved.residual,
        last_step=solved.last_step,
        converged=solved.converged,
        max_rod_strain=solved.max_rod_strain,
        membrane_stretch=solved.membrane_stretch,
        star_flips=0,
        stars=0,
        seconds=seconds,
        vertices=len(mesh.vertices),
        faces=len(mesh.faces),
        rod_faces=int(mesh.rod.sum()),
        edge_length_mm=mesh.edge_length,
        rod_ratio=materials.rod_ratio,
        membrane_ratio=materials.membrane_ratio,
        thickness_mm=materials.thickness,
        unrecovered_segments=mesh.unrecovered,
        check_move_mm=solved.check_move,
        linear_solver=solved.linear_solver,
        material=materials.record(),
        extra={"check_seconds": list(solved.check_seconds)}
        if solved.check_move is not None
        else {},
    )


def morph_bitmap(
    bitmap: ArrayLike,
    pixel_pitch_mm: float,
    *,
    rod_ratio: float | None = None,
    membrane_ratio: float | None = None,
    thickness_mm: float | None = None,
    swelling: float | None = None,
    material: MaterialModel | None = None,
    resolution: Resolution = "coarse",
    outline_mm: ArrayLike | None = None,
    margin_mm: float = 1.0,
    file_transform: str | None = None,
    bias: float = 1.0,
    seed: int = 0,
    options: SolverOptions | None = None,
    progress: Progress | None = None,
) -> MorphResult:
    """Morph the film an exposure bitmap makes.

    Parameters
    ----------
    bitmap : (h, w) bool
        True where the LCD exposed, as seen from above the LCD (row 0 at the top).
    pixel_pitch_mm
        Pixel pitch, mm.
    rod_ratio, membrane_ratio
        ``r`` and ``s`` (default: the material model's; paper 0.963, 0.644).
    thickness_mm
        Parent film thickness, mm (default: the material model's; paper 0.33); rest
        thickness is ``thickness * swelling * ratio`` per material.
    swelling
        Swollen / parent length (default: the material model's; paper 1.70).
    material
        Everything else the model assumes (moduli, effective rod width, membrane
        relaxation, rod rest curvature); default: the paper's values. The four
        arguments above, when given, replace its fields.
    resolution
        ``coarse`` (1.6 mm edges), ``fine`` (1.0 mm) or a membrane edge length, mm.
    outline_mm : (k, 2) float, optional
        The film's outline in the bitmap frame (mm, x right, y up, origin at the
        image's lower-left corner). Default: the convex hull of the exposed pixels
        grown by ``margin_mm`` — the bitmap itself does not show where unexposed film
        ends, so pass the real outline (e.g. a design's) when it is known.
    margin_mm
        Growth of the default outline, mm.
    file_transform
        The bitmap is in a printer file's grid: undo this profile transform
        (``mirror-x``, ``mirror-y``, ``rotate-180``) first.
    bias
        Symmetry-breaking seed: a shallow cap of ``bias * 0.05 mm`` per 10 mm of
        film radius; its sign picks the branch (positive: centre up).
    seed
        Seed of the 1 µm noise added to the cap.
    options
        Solver settings.
    progress
        Called with one-line progress messages.

    Returns
    -------
    result
        Dried shape (mm, centred), flat mesh and report (no target: deviation None).
    """
    image = np.asanyarray(bitmap).astype(bool)
    if file_transform is not None:
        transforms = {
            "none": image,
            "mirror-x": image[:, ::-1],
            "mirror-y": image[::-1, :],
            "rotate-180": image[::-1, ::-1],
        }
        if file_transform not in transforms:
            raise BadInputError(f"unknown file_transform {file_transform!r}")
        image = transforms[file_transform]
    materials = _with_process(
        material or PAPER_MODEL,
        rod_ratio=rod_ratio,
        membrane_ratio=membrane_ratio,
        thickness=thickness_mm,
        swelling=swelling,
    )
    if progress:
        progress("vectorising the bitmap")
    rods = bitmap_regions(image, pixel_pitch_mm)
    if outline_mm is not None:
        film: Polygon | MultiPolygon = _polygon(outline_mm)
    else:
        if rods.is_empty:
            raise BadInputError("the bitmap exposes nothing and no outline was given")
        film = rods.convex_hull.buffer(margin_mm)
    rng = np.random.default_rng(seed)

    def cap(mesh: FilmMesh) -> NDArray[np.float64]:
        v = mesh.vertices
        c = v.mean(axis=0)
        r2 = np.sum((v - c) ** 2, axis=1)
        radius = float(np.sqrt(r2.max()))
        z = bias * 0.005 * radius * (1.0 - r2 / radius**2)
        return np.asarray(z + 1e-3 * rng.standard_normal(len(v)))

    mesh, x, solved, seconds, model = _run(
        film, rods, materials, resolution, cap, options, progress
    )
    report = _report(mesh, solved, materials, seconds)
    return MorphResult(x - x.mean(axis=0), mesh.faces, mesh.vertices, mesh.rod, report, model)


def morph_design(
    design_dir: str | Path,
    *,
    resolution: Resolution = "coarse",
    source: Literal["bitmap", "crease"] = "bitmap",
    thickness_mm: float | None = None,
    swelling: float | None = None,
    material: MaterialModel | None = None,
    evaluate: bool = True,
    options: SolverOptions | None = None,
    progress: Progress | None = None,
    seed_sign: float = 1.0,
) -> MorphResult:
    """Morph a design folder's film and compare it with the design.

    Parameters
    ----------
    design_dir
        Output folder of ``pmt-lab design``.
    resolution
        As in :func:`morph_bitmap`.
    source
        ``bitmap``: rods from the exposure PNG (what the LCD shows); ``crease``: rods
        from the FOLD's rod edges buffered by the design's rod width (partial-perimeter
        pieces over their rod fraction from the segment corners).
    thickness_mm, swelling
        Parent thickness (mm; default: the material model's) and swelling ratio
        (default: the design's).
    material
        The material model (default: the one design.json records, else the paper's);
        the design's shrink ratios replace its ratios.
    evaluate
        Compute the deviation from the design's target (evaluation metric).
    options, progress
        As in :func:`morph_bitmap`.
    seed_sign
        Sign of the imperfection seed: +1 starts toward the designed side, −1 toward
        its mirror image (the branch study of the inverse design).

    Returns
    -------
    result
        Dried shape, report with star flips and (when ``evaluate``) mean/max deviation
        in % of the target's bounding-box diagonal; ``report.extra["evaluation"]`` holds
        the :class:`pmt_lab.evaluation.EvaluationResult`.
    """
    from pmt_lab.morph.design_io import load_design

    design = load_design(design_dir)
    ratios = design.report["shrink_ratios"]
    if material is None:
        recorded = design.report.get("material_model")
        material = (
            PAPER_MODEL
            if recorded is None
            else material_from_record(recorded, f"{design.path}/design.json material_model")
        )
    materials = _with_process(
        material,
        rod_ratio=design.rod_ratio,
        membrane_ratio=design.membrane_ratio,
        thickness=thickness_mm,
        swelling=swelling if swelling is not None else ratios.get("swelling"),
    )
    outline = _polygon(design.outline()).buffer(0)
    if design.report.get("parameters", {}).get("perimeter") == "full":
        # the outline ring is centred on the outline: the film reaches its outer edge
        outline = outline.buffer(0.5 * design.rod_width, join_style="mitre")
    if source == "bitmap":
        if design.bitmap is None:
            raise BadInputError(f"{design.path}: design.png is missing (try source='crease')")
        rods = bitmap_regions(design.bitmap, design.pitch)
    elif source == "crease":
        rods = polyline_rods(design.rod_polylines(), design.rod_width)
    else:
        raise BadInputError(f"source must be 'bitmap' or 'crease', got {source!r}")
    designed_heights = _designed_heights(design)

    def seed(mesh: FilmMesh) -> NDArray[np.float64]:
        return seed_sign * SEED_FRACTION * designed_heights(mesh.vertices)

    # rods are clipped to the film: round caps at outline corners would graze it
    rods = _clip(rods, outline)
    mesh, x, solved, seconds, model = _run(
        outline, rods, materials, resolution, seed, options, progress
    )
    report = _report(mesh, solved, materials, seconds)
    flips, stars = star_flips(design, mesh, x)
    report.star_flips, report.stars = flips, stars
    report.mirror_branch = stars > 0 and 2 * flips > stars
    result = MorphResult(x - x.mean(axis=0), mesh.faces, mesh.vertices, mesh.rod, report, model)
    if evaluate:
        target = design_target(design.report)
        if target is not None:
            from pmt_lab.evaluation import evaluate as evaluate_scan

            if progress:
                progress("deviation from the target")
            ev = evaluate_scan(result.trimesh(), target, allow_mismatch=True)
            report.mean_deviation_pct = float(ev.stats.mean_pct)
            report.max_deviation_pct = float(ev.stats.max_pct)
            report.extra["evaluation"] = ev
    return result


def _with_process(material: MaterialModel, **values: float | None) -> MaterialModel:
    """``material`` with the given (not None) process values replaced, validated."""
    given = {k: float(v) for k, v in values.items() if v is not None}
    return material.with_values(**given) if given else material


def design_target(report: dict[str, Any]) -> Any:
    """The design's target as a ``trimesh.Trimesh`` (built-in targets), else None."""
    import trimesh

    from pmt_lab.design.targets import BUILTIN_TARGETS, builtin_target

    name = report["target"]["name"]
    if name not in BUILTIN_TARGETS:
        logger.warning("target %s is not built in: no deviation", name)
        return None
    params = {
        k: (int(v) if k == "rings" else float(v))
        for k, v in report["target"].get("parameters", {}).items()
    }
    target = builtin_target(name, **params)
    return trimesh.Trimesh(target.vertices, target.faces, process=False)


def _designed_heights(design: Any) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """Heights of the designed state above its best-fit plane, signed so that +z of
    the flat film is the side the crease pattern's counter-clockwise faces face."""
    folded = design.folded
    centre = folded.mean(axis=0)
    _, _, vt = np.linalg.svd(folded - centre, full_matrices=False)
    normal = vt[2]
    tri = folded[design.faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).sum(axis=0)
    if float(face_n @ normal) < 0:
        normal = -normal

    def heights(points: NDArray[np.float64]) -> NDArray[np.float64]:
        y = design.designed_point(points)
        return np.asarray((y - centre) @ normal)

    return heights


def star_flips(design: Any, mesh: FilmMesh, x: NDArray[np.float64]) -> tuple[int, int]:
    """Stars whose apex ended on the other side of its corner ring than designed.

    Side = sign of (apex − ring centroid) · (ring normal), the ring ordered
    counter-clockwise in the flat pattern, in the designed and the morphed state.
    """
    from scipy.spatial import cKDTree

    stars = design.stars()
    if not stars:
        return 0, 0
    tree = cKDTree(mesh.vertices)

    def side(points: NDArray[np.float64]) -> float:
        apex, ring = points[0], points[1:]
        nrm = np.zeros(3)
        for p, q in zip(ring, np.roll(ring, -1, axis=0), strict=True):
            nrm += np.cross(p, q)
        return float(np.sign((apex - ring.mean(axis=0)) @ nrm))

    flips = 0
    for apex, ring in stars:
        idx = [apex, *ring]
        _, near = tree.query(design.to_bitmap_frame(design.flat[idx]))
        if side(design.folded[idx]) != side(x[near]):
            flips += 1
    return flips, len(stars)


def _check_finite(x: NDArray[np.float64]) -> None:
    if not np.all(np.isfinite(x)):
        raise WorkFailedError("morph produced non-finite positions")
