"""
targets.py
----------

Target surfaces: the built-in dome, saddle and gyroid patch, mesh import, validation.

A target is a triangulated disk in mm: one connected, manifold, consistently oriented
component with exactly one boundary loop and no zero-area faces. The tessellation's cell
size follows the target's edge length, so the generators take the number of hexagonal
rings and :func:`remesh` can subdivide an imported mesh down to an edge length.

Built-ins are sized by their bounding-box diagonal (the paper's "about 60 mm" is the
diagonal, not the width: dome and gyroid ≈ 60 mm, saddle ≈ 57 mm).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from pmt_lab.design.geometry import (
    FloatArray,
    IntArray,
    Topology,
    boundary_loops,
    face_components,
    face_normals,
    topology,
)
from pmt_lab.design.tolerances import tol
from pmt_lab.errors import BadInputError

logger = logging.getLogger(__name__)

#: Names accepted by :func:`builtin_target`.
BUILTIN_TARGETS = ("dome", "saddle", "gyroid")


def unknown_target_error(name: str, role: str = "target") -> BadInputError:
    """The message for a target that is neither a mesh file nor a built-in.

    Names the built-ins and, for a near miss (``dom``, ``Dome``, ``sadle``), the one that
    was probably meant.

    Parameters
    ----------
    name
        What the person typed.
    role
        Word used in the message (``target``).
    """
    import difflib

    builtins = ", ".join(BUILTIN_TARGETS)
    message = f"{role} {name}: no such mesh file, and not a built-in target ({builtins})"
    guess = difflib.get_close_matches(name.strip().lower(), BUILTIN_TARGETS, n=1, cutoff=0.6)
    if guess:
        message += f"; did you mean {guess[0]}?"
    return BadInputError(message)


#: A target whose bounding-box diagonal is below this many mm is taken to be in metres.
METRE_SUSPECT_MM = 1.0
#: Plausible bounding-box diagonal range for a PMT target, mm.
PLAUSIBLE_DIAGONAL_MM = (10.0, 400.0)


@dataclass(frozen=True)
class Target:
    """A validated target surface.

    Attributes
    ----------
    name
        ``dome``, ``saddle``, ``gyroid`` or the file name.
    vertices : (n, 3) float
        Positions in mm.
    faces : (m, 3) int
        Counter-clockwise seen from the front side (normals point to the front).
    parameters
        Generator parameters (empty for imported meshes).
    """

    name: str
    vertices: FloatArray
    faces: IntArray
    parameters: dict[str, float | int | str] = field(default_factory=dict)

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal, mm."""
        extent = self.vertices.max(axis=0) - self.vertices.min(axis=0)
        return float(np.linalg.norm(extent))

    @property
    def mean_edge(self) -> float:
        """Mean edge length, mm."""
        topo = topology(self.faces, len(self.vertices))
        d = self.vertices[topo.edges[:, 1]] - self.vertices[topo.edges[:, 0]]
        return float(np.linalg.norm(d, axis=1).mean())


def hex_disk(rings: int) -> tuple[FloatArray, IntArray]:
    """A planar hexagonal patch of unit equilateral triangles.

    Parameters
    ----------
    rings
        Number of rings around the centre vertex (>= 1).

    Returns
    -------
    vertices : (n, 3) float
        In the plane z = 0, centred at the origin, unit edges.
    faces : (6 * rings**2, 3) int
        Counter-clockwise seen from +z.
    """
    if rings < 1:
        raise BadInputError(f"rings must be >= 1, got {rings}")
    index: dict[tuple[int, int], int] = {}
    coords: list[tuple[float, float, float]] = []
    for j in range(-rings, rings + 1):
        for i in range(-rings, rings + 1):
            if abs(i + j) <= rings:
                index[(i, j)] = len(coords)
                coords.append((i + 0.5 * j, j * np.sqrt(3.0) / 2.0, 0.0))
    faces = []
    for j in range(-rings - 1, rings + 1):
        for i in range(-rings - 1, rings + 1):
            for tri in (((i, j), (i + 1, j), (i, j + 1)), ((i + 1, j), (i + 1, j + 1), (i, j + 1))):
                ids = [index.get(corner) for corner in tri]
                if all(k is not None for k in ids):
                    faces.append(tuple(ids))
    return np.asarray(coords, dtype=np.float64), np.asarray(faces, dtype=np.int64)


def _scale_to_diagonal(vertices: FloatArray, diagonal: float) -> FloatArray:
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centred = vertices - 0.5 * (lo + hi)
    return np.asarray(centred * (diagonal / np.linalg.norm(hi - lo)))


def dome(diagonal: float = 60.0, half_angle_deg: float = 40.0, rings: int = 4) -> Target:
    """Spherical cap (Gaussian curvature K > 0), front side convex (normals outward).

    Parameters
    ----------
    diagonal
        Bounding-box diagonal, mm.
    half_angle_deg
        Angle subtended at the sphere centre from the cap's axis to its rim corners, degrees
        (user-facing; 0 < value < 90).
    rings
        Hexagonal rings of the base triangulation (cell size ≈ width / (2 * rings)).
    """
    if not 0.0 < half_angle_deg < 90.0:
        raise BadInputError(f"dome half_angle_deg must be in (0, 90), got {half_angle_deg}")
    flat, faces = hex_disk(rings)
    radius = rings / np.radians(half_angle_deg)  # sphere radius in unit-edge units
    r = np.linalg.norm(flat[:, :2], axis=1)
    phi = np.arctan2(flat[:, 1], flat[:, 0])
    psi = r / radius  # azimuthal-equidistant: geodesic distance from the pole = r
    vertices = np.column_stack(
        [
            radius * np.sin(psi) * np.cos(phi),
            radius * np.sin(psi) * np.sin(phi),
            radius * np.cos(psi),
        ]
    )
    params: dict[str, float | int | str] = {
        "diagonal": diagonal,
        "half_angle_deg": half_angle_deg,
        "rings": rings,
    }
    return Target("dome", _scale_to_diagonal(vertices, diagonal), faces, params)


def saddle(diagonal: float = 57.0, height_ratio: float = 0.25, rings: int = 4) -> Target:
    """Hyperbolic paraboloid ``z = c (x² - y²)`` (Gaussian curvature K < 0).

    Parameters
    ----------
    diagonal
        Bounding-box diagonal, mm.
    height_ratio
        Rise of the saddle above its centre at the rim, as a fraction of the patch radius
        (``c = height_ratio / radius``); 0 < value <= 1.
    rings
        Hexagonal rings of the base triangulation.
    """
    if not 0.0 < height_ratio <= 1.0:
        raise BadInputError(f"saddle height_ratio must be in (0, 1], got {height_ratio}")
    vertices, faces = hex_disk(rings)
    c = height_ratio / rings
    vertices[:, 2] = c * (vertices[:, 0] ** 2 - vertices[:, 1] ** 2)
    params: dict[str, float | int | str] = {
        "diagonal": diagonal,
        "height_ratio": height_ratio,
        "rings": rings,
    }
    return Target("saddle", _scale_to_diagonal(vertices, diagonal), faces, params)


def _gyroid(p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Gyroid level function ``g`` and its gradient at points ``p`` (n, 3)."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    g = np.sin(x) * np.cos(y) + np.sin(y) * np.cos(z) + np.sin(z) * np.cos(x)
    grad = np.column_stack(
        [
            np.cos(x) * np.cos(y) - np.sin(z) * np.sin(x),
            -np.sin(x) * np.sin(y) + np.cos(y) * np.cos(z),
            -np.sin(y) * np.sin(z) + np.cos(z) * np.cos(x),
        ]
    )
    return g, grad


def gyroid(diagonal: float = 60.0, patch_radius: float = 0.22, rings: int = 4) -> Target:
    """A disk-like patch of the gyroid minimal surface (K < 0, mean curvature 0).

    The patch is a graph over the plane through the origin normal to (1, 1, 1) (the
    gyroid's normal at the origin), projected onto ``g = 0`` along that normal.

    Parameters
    ----------
    diagonal
        Bounding-box diagonal, mm.
    patch_radius
        Radius of the hexagonal parameter domain in gyroid periods (2 pi = one unit
        cell); 0 < value <= 0.4, and patches beyond about 0.28 fold over and are refused.
    rings
        Hexagonal rings of the base triangulation.
    """
    if not 0.0 < patch_radius <= 0.4:
        raise BadInputError(f"gyroid patch_radius must be in (0, 0.4], got {patch_radius}")
    flat, faces = hex_disk(rings)
    normal = np.ones(3) / np.sqrt(3.0)
    e1 = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    e2 = np.cross(normal, e1)
    scale = patch_radius * 2.0 * np.pi / rings
    base = scale * (flat[:, :1] * e1 + flat[:, 1:2] * e2)
    t = np.zeros(len(base))
    for _ in range(50):  # Newton along the fixed normal direction
        g, grad = _gyroid(base + t[:, None] * normal)
        slope = grad @ normal
        if np.any(slope <= 0.05):
            raise BadInputError("gyroid patch_radius too large: the patch is no longer a graph")
        step = g / slope
        t -= step
        if np.max(np.abs(step)) < 1e-14:
            break
    points = base + t[:, None] * normal
    # express in a frame whose z axis is the patch normal, so the patch lies flat-ish
    vertices = np.column_stack([points @ e1, points @ e2, points @ normal])
    params: dict[str, float | int | str] = {
        "diagonal": diagonal,
        "patch_radius": patch_radius,
        "rings": rings,
    }
    return Target("gyroid", _scale_to_diagonal(vertices, diagonal), faces, params)


def builtin_target(name: str, **kwargs: float) -> Target:
    """Build a built-in target by name (``dome``, ``saddle``, ``gyroid``)."""
    generators: dict[str, Callable[..., Target]] = {
        "dome": dome,
        "saddle": saddle,
        "gyroid": gyroid,
    }
    if name not in generators:
        raise BadInputError(f"unknown built-in target {name!r}; choose from {BUILTIN_TARGETS}")
    target = generators[name](**kwargs)
    validate(target.vertices, target.faces, name)
    return target


def builtin_mesh(name: str) -> Any:
    """A built-in target as a ``trimesh.Trimesh`` that names itself in messages.

    The mesh's ``metadata["name"]`` is ``"<name> (built-in)"``; the evaluation uses it
    wherever it would name a file.
    """
    import trimesh

    target = builtin_target(name)
    return trimesh.Trimesh(
        target.vertices, target.faces, process=False, metadata={"name": f"{name} (built-in)"}
    )


def load_target(path: str | Path) -> Target:
    """Load and validate a mesh file (STL, OBJ, PLY) as a target in mm.

    Parameters
    ----------
    path
        Mesh file.

    Returns
    -------
    target
        Validated; raises :class:`BadInputError` naming the problem and the file.
    """
    import trimesh

    path = Path(path)
    if not path.exists():
        raise unknown_target_error(str(path))
    if not path.is_file():
        raise BadInputError(f"target {path} is not a file")
    if path.suffix.lower() not in {".stl", ".obj", ".ply"}:
        raise BadInputError(f"{path}: unsupported mesh format {path.suffix!r} (STL, OBJ, PLY)")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds of errors on a bad file
        raise BadInputError(f"{path}: cannot read mesh: {exc}") from exc
    mesh = cast(Any, loaded)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        raise BadInputError(f"{path}: the file holds no triangles")
    # Before merging: NaN/inf coordinates would collapse vertices there and be reported as
    # zero-area faces.
    _check_finite(vertices, str(path))
    vertices, faces = merge_vertices(vertices, faces)
    validate(vertices, faces, str(path))
    return Target(path.name, vertices, faces)


def merge_vertices(vertices: ArrayLike, faces: ArrayLike) -> tuple[FloatArray, IntArray]:
    """Merge coincident vertices (STL stores each triangle's corners separately).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int

    Returns
    -------
    vertices : (k, 3) float
        Unique vertices (only those used by a face).
    faces : (m, 3) int
        Re-indexed faces.
    """
    points = np.asanyarray(vertices, dtype=np.float64)
    tris = np.asanyarray(faces, dtype=np.int64)
    extent = float(np.linalg.norm(np.ptp(points, axis=0))) or 1.0
    grid = np.round(points / (extent * tol.merge)).astype(np.int64)
    _, first, inverse = np.unique(grid, axis=0, return_index=True, return_inverse=True)
    merged = inverse.reshape(-1)[tris]
    used, remap = np.unique(merged, return_inverse=True)
    return points[first][used], remap.reshape(merged.shape).astype(np.int64)


def _check_finite(vertices: FloatArray, source: str) -> None:
    """Raise :class:`BadInputError` naming the first vertex with a NaN or infinite coordinate."""
    bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
    if len(bad):
        raise BadInputError(
            f"{source}: non-finite coordinates (NaN/inf) at vertex {int(bad[0])}"
            f" ({len(bad)} of {len(vertices)} vertices); re-export the mesh"
        )


def validate(vertices: ArrayLike, faces: ArrayLike, source: str) -> None:
    """Check that a mesh is a usable target; raise :class:`BadInputError` if not.

    Checks, in order: finite coordinates, zero-area faces, non-manifold edges,
    connected components, consistent winding, non-manifold (pinched) vertices, the
    number of boundary loops (a disk has exactly one) and Euler characteristic 1, and
    the size in mm (metres are detected and named).

    Parameters
    ----------
    vertices : (n, 3) float
        Positions, expected in mm.
    faces : (m, 3) int
        Triangles.
    source
        Where the mesh came from, for the messages.
    """
    vertices = np.asanyarray(vertices, dtype=np.float64)
    faces = np.asanyarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(faces) == 0:
        raise BadInputError(f"{source}: not a triangle mesh")
    _check_finite(vertices, source)
    _, areas = face_normals(vertices, faces)
    tri = vertices[faces]
    lengths = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
    scale = float(np.mean(lengths)) or 1.0
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
    repeated |= faces[:, 0] == faces[:, 2]
    degenerate = np.flatnonzero(repeated | (areas < tol.degenerate_area * scale**2))
    if len(degenerate):
        raise BadInputError(
            f"{source}: {len(degenerate)} zero-area (degenerate) faces, first is face "
            f"{int(degenerate[0])}; remove them or remesh"
        )
    try:
        topo = topology(faces, len(vertices))
    except ValueError as exc:
        if "more than two" in str(exc):
            raise BadInputError(f"{source}: non-manifold mesh: {exc}") from exc
        labels = _components_by_vertices(faces, len(vertices))
        if labels.max() > 0:
            raise BadInputError(
                f"{source}: {labels.max() + 1} connected components; a target is one piece"
            ) from exc
        raise BadInputError(f"{source}: faces are not consistently oriented: {exc}") from exc
    components = face_components(topo)
    if components.max() > 0:
        raise BadInputError(
            f"{source}: {components.max() + 1} connected components; a target is one piece"
        )
    _check_vertex_fans(topo, len(vertices), source)
    try:
        loops = boundary_loops(topo)
    except ValueError as exc:
        raise BadInputError(f"{source}: non-manifold boundary: {exc}") from exc
    if not loops:
        raise BadInputError(
            f"{source}: closed surface (no boundary); a target is a disk-like patch with one "
            "free edge"
        )
    if len(loops) > 1:
        raise BadInputError(
            f"{source}: open shell with {len(loops) - 1} hole(s) ({len(loops)} boundary loops); "
            "a target is a disk with exactly one boundary loop"
        )
    euler = len(vertices) - len(topo.edges) + len(faces)
    if euler != 1:
        raise BadInputError(f"{source}: Euler characteristic {euler}, a disk has 1 (handles?)")
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if diagonal < METRE_SUSPECT_MM:
        raise BadInputError(
            f"{source}: bounding-box diagonal {diagonal:.4g} — looks like metres; targets are in "
            f"mm (scale by 1000: {diagonal * 1000:.1f} mm)"
        )
    lo, hi = PLAUSIBLE_DIAGONAL_MM
    if not lo <= diagonal <= hi:
        raise BadInputError(
            f"{source}: bounding-box diagonal {diagonal:.4g} mm is outside the plausible range "
            f"{lo:g}–{hi:g} mm for a PMT film"
        )


def _components_by_vertices(faces: IntArray, n: int) -> IntArray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.repeat(faces[:, 0], 2)
    cols = faces[:, 1:].reshape(-1)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    used = np.unique(faces)
    return np.asarray(np.unique(labels[used], return_inverse=True)[1], dtype=np.int64)


def _check_vertex_fans(topo: Topology, n: int, source: str) -> None:
    """Every vertex's faces must form one fan (else two sheets touch at a vertex)."""
    faces = topo.faces
    # faces around a vertex, joined where they share an edge at that vertex
    counts = np.bincount(faces.reshape(-1), minlength=n)
    interior = topo.edges_faces[:, 1] >= 0
    # number of interior edges at each vertex
    e = topo.edges[interior]
    edge_counts = np.bincount(e.reshape(-1), minlength=n)
    # a single fan of k faces has k-1 interior edges (boundary vertex) or k (interior)
    expected = np.where(topo.boundary_vertex, counts - 1, counts)
    bad = np.flatnonzero((counts > 0) & (edge_counts != expected))
    if len(bad):
        raise BadInputError(
            f"{source}: non-manifold vertex {int(bad[0])} ({len(bad)} in all): its faces do not "
            "form one fan"
        )


def remesh(target: Target, edge_length: float) -> Target:
    """Subdivide a target until no edge is longer than ``edge_length`` (mm).

    Only subdivides: the tessellation's cell size follows the mesh, so this is how a
    coarse import gets finer cells. Raises :class:`BadInputError` for a non-positive
    length.
    """
    import trimesh

    if edge_length <= 0:
        raise BadInputError(f"remesh edge_length must be > 0 mm, got {edge_length}")
    vertices, faces = trimesh.remesh.subdivide_to_size(  # type: ignore[no-untyped-call]
        target.vertices, target.faces, max_edge=edge_length, max_iter=20
    )
    vertices, faces = merge_vertices(vertices, faces)
    validate(vertices, faces, target.name)
    params = dict(target.parameters)
    params["remesh_edge_length"] = edge_length
    return Target(target.name, vertices, faces, params)
