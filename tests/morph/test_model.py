"""Patch tests, derivative checks and bending calibration of the forward morph model."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.linalg import spsolve
from shapely.geometry import Point, box

from pmt_lab.morph import energy as en
from pmt_lab.morph.mesh import (
    FilmMesh,
    FloatArray,
    bitmap_regions,
    boundary_edges,
    conforming_mesh,
    hinges,
)
from pmt_lab.morph.solver import FilmModel, SolveReport, SolverOptions, newton, solve

Fun = Callable[[Any], tuple[Any, Any]]

#: every solve here runs on each linear-solver backend (conftest.py)
pytestmark = pytest.mark.usefixtures("linear_solver")


def _fd_check(fun: Fun, x0: Any, eps: float = 1e-6) -> Any:
    """Central differences of a (value, gradient) function at x0 (flat array)."""
    g_fd = np.zeros_like(x0)
    for i in range(len(x0)):
        xp, xm = x0.copy(), x0.copy()
        xp[i] += eps
        xm[i] -= eps
        g_fd[i] = (fun(xp)[0] - fun(xm)[0]) / (2 * eps)
    return g_fd


def test_membrane_film_shrinks_flat_by_s() -> None:
    mesh = conforming_mesh(box(0, 0, 10, 8), None, 1.2)
    model = FilmModel(mesh)
    rng = np.random.default_rng(0)
    x, rep = solve(model, seed_z=0.01 * rng.standard_normal(len(mesh.vertices)))
    assert rep.converged
    d_flat = np.linalg.norm(mesh.vertices[:, None] - mesh.vertices[None], axis=2)
    d_new = np.linalg.norm(x[:, None] - x[None], axis=2)
    mask = d_flat > 0
    np.testing.assert_allclose(d_new[mask] / d_flat[mask], 0.644, rtol=1e-4)
    # flat: every point within a micrometre of the best-fit plane
    c = x - x.mean(axis=0)
    normal = np.linalg.svd(c)[2][2]
    assert np.abs(c @ normal).max() < 1e-3


def test_rod_film_shrinks_by_r() -> None:
    mesh = conforming_mesh(box(0, 0, 6, 6), box(-1, -1, 7, 7), 1.0)
    assert mesh.rod.all()
    x, rep = solve(FilmModel(mesh))
    assert rep.converged
    d_flat = np.linalg.norm(mesh.vertices[0] - mesh.vertices[1:], axis=1)
    d_new = np.linalg.norm(x[0] - x[1:], axis=1)
    np.testing.assert_allclose(d_new / d_flat, 0.963, rtol=1e-5)
    assert rep.max_rod_strain < 1e-5


def test_rod_strip_in_shrinking_membrane_buckles() -> None:
    w, length = 12.0, 30.0
    mesh = conforming_mesh(
        box(0, 0, length, w), box(0, w / 2 - 0.15, length, w / 2 + 0.15), 1.5, 1.2
    )
    assert mesh.unrecovered == 0
    rng = np.random.default_rng(1)
    seed = 1e-3 * rng.standard_normal(len(mesh.vertices))
    x, rep = solve(FilmModel(mesh), seed_z=seed, options=SolverOptions(steps=6))
    assert rep.converged
    c = x - x.mean(axis=0)
    normal = np.linalg.svd(c)[2][2]
    # out of plane by far more than the 1 µm seed, and the rod kept its length
    assert np.ptp(c @ normal) > 2.0
    assert rep.max_rod_strain < 0.01


@pytest.fixture(scope="module")
def solved_strip(linear_solver: str) -> tuple[FilmModel, FloatArray, SolveReport]:
    """A 16 × 8 mm film with a lengthwise rod, shrunk and solved (seeded): model, shape,
    report."""
    w, length = 8.0, 16.0
    mesh = conforming_mesh(box(0, 0, length, w), box(0, w / 2 - 0.2, length, w / 2 + 0.2), 1.5)
    model = FilmModel(mesh)
    rng = np.random.default_rng(2)
    x, rep = solve(model, seed_z=0.05 * rng.standard_normal(len(mesh.vertices)))
    return model, x, rep


def test_converged_shape_does_not_move(
    solved_strip: tuple[FilmModel, FloatArray, SolveReport],
) -> None:
    model, x, rep = solved_strip
    mesh = model.mesh
    assert rep.converged
    x2, its, residual, last, _ = newton(model, x, 20, 0.0, 0.0)
    # 20 more Newton steps move no vertex by more than 0.1 µm
    assert np.linalg.norm(x2 - x, axis=1).max() < 1e-4
    assert residual <= rep.residual * 10 + 1e-9
    # the solver's own check does the same
    _, checked = solve(
        model,
        seed_z=0.05 * np.random.default_rng(2).standard_normal(len(mesh.vertices)),
        options=SolverOptions(check_steps=20),
    )
    assert checked.check_move is not None and checked.check_move < 1e-4


def test_mesh_conforms_to_rods() -> None:
    rods = box(2, 2, 8, 2.4).union(Point(5, 6).buffer(1.0))
    mesh = conforming_mesh(box(0, 0, 10, 10), rods, 1.0, 0.5)
    assert mesh.unrecovered == 0
    tri = mesh.vertices[mesh.faces]
    # several barycentric samples per triangle: all on the triangle's side
    import shapely

    for w in ([0.6, 0.2, 0.2], [0.2, 0.6, 0.2], [0.2, 0.2, 0.6], [1 / 3, 1 / 3, 1 / 3]):
        p = np.einsum("j,mjd->md", np.asarray(w), tri)
        inside = shapely.contains_xy(rods, p[:, 0], p[:, 1])
        assert np.array_equal(inside, mesh.rod)


def test_bitmap_regions_pixel_geometry() -> None:
    image = np.zeros((40, 60), dtype=bool)
    image[10:20, 5:45] = True  # 40 x 10 px block, rows from the top
    region = bitmap_regions(image, 0.05)
    x0, y0, x1, y1 = region.bounds
    assert x1 - x0 == pytest.approx(40 * 0.05, abs=0.051)
    assert y1 - y0 == pytest.approx(10 * 0.05, abs=0.051)
    # y up: rows 10-20 from the top of a 40-row image sit at 1.0-1.5 mm from the bottom
    assert 0.5 * (y0 + y1) == pytest.approx((40 - 15) * 0.05, abs=0.03)


def _random_state(seed: int) -> tuple[FilmMesh, Any, Any]:
    mesh = conforming_mesh(box(0, 0, 4, 3), box(1.5, -1, 2.0, 4), 1.0, 0.8)
    rng = np.random.default_rng(seed)
    x = np.column_stack([0.8 * mesh.vertices, np.zeros(len(mesh.vertices))])
    x += 0.1 * rng.standard_normal(x.shape)
    return mesh, x, rng


def test_energy_gradient_and_hessian_match_finite_differences() -> None:
    mesh, x, _ = _random_state(3)
    model = FilmModel(mesh)
    model.set_shrinkage(0.7)
    e, g, h = model.derivatives(x)
    n = len(x)

    def fun(v: Any) -> tuple[Any, Any]:
        return model.gradient(v.reshape(n, 3))

    g_fd = _fd_check(fun, x.reshape(-1))
    assert np.abs(g_fd - g).max() <= 1e-6 * np.abs(g).max()
    # Hessian columns against differences of the analytic gradient
    rng = np.random.default_rng(4)
    for i in rng.choice(3 * n, 8, replace=False):
        xp, xm = x.reshape(-1).copy(), x.reshape(-1).copy()
        xp[i] += 1e-6
        xm[i] -= 1e-6
        col = (fun(xp)[1] - fun(xm)[1]) / 2e-6
        assert np.abs(col - h[:, i].toarray().ravel()).max() <= 1e-5 * abs(h).max()


def test_bending_terms_match_finite_differences() -> None:
    rng = np.random.default_rng(5)
    x = rng.standard_normal((4, 3))
    hinge = np.array([[0, 1, 2, 3]])
    theta, g, h = en.dihedral_derivatives(x, hinge)
    assert h is not None
    assert theta[0] == pytest.approx(en.dihedral(x, hinge)[0])

    def fun(v: Any) -> tuple[Any, Any]:
        t, gg, _ = en.dihedral_derivatives(v.reshape(4, 3), hinge, hessian=False)
        return t[0], gg[0]

    g_fd = _fd_check(fun, x.reshape(-1))
    np.testing.assert_allclose(g_fd, g[0], atol=1e-8)
    h_fd = np.array(
        [
            (
                fun(x.reshape(-1) + 1e-6 * np.eye(12)[i])[1]
                - fun(x.reshape(-1) - 1e-6 * np.eye(12)[i])[1]
            )
            / 2e-6
            for i in range(12)
        ]
    )
    np.testing.assert_allclose(h_fd, h[0], atol=1e-7)


def _disk_mesh(radius: float, edge: float) -> tuple[FilmMesh, Any, Any, Any, float]:
    mesh = conforming_mesh(Point(0, 0).buffer(radius, quad_segs=32), None, edge)
    hinge, hinge_faces = hinges(mesh.faces)
    plate = np.ones(len(mesh.faces))  # D = 1
    k = en.hinge_stiffness(mesh.vertices, mesh.faces, hinge, hinge_faces, plate)
    weights = en.gauss_weights(
        mesh.vertices, mesh.faces, plate, np.unique(boundary_edges(mesh.faces))
    )
    area = mesh.areas
    covered = float(np.sum(area[hinge_faces[:, 0]] + area[hinge_faces[:, 1]]) / 3.0)
    return mesh, hinge, k, weights, covered


def _plate_energy(mesh: FilmMesh, x: Any, hinge: Any, k: Any, weights: Any) -> float:
    bend, _, _ = en.bend_energy(x, hinge, k, hessian=False)
    gauss, _, _ = en.gauss_energy(x, mesh.faces, weights, hessian=False)
    return bend + gauss


@pytest.mark.parametrize("edge", [0.6, 1.0])
@pytest.mark.parametrize("radius_of_curvature", [20.0, 40.0])
@pytest.mark.parametrize("turn_deg", [0.0, 30.0, 90.0])
def test_bending_matches_plate_theory_on_cylinder(
    radius_of_curvature: float, turn_deg: float, edge: float
) -> None:
    mesh, hinge, k, weights, covered = _disk_mesh(8.0, edge)
    t = np.radians(turn_deg)
    p = mesh.vertices @ np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    u, v = p[:, 0], p[:, 1]
    big_r = radius_of_curvature
    x = np.column_stack([big_r * np.sin(u / big_r), v, big_r * (1 - np.cos(u / big_r))])
    theory = 0.5 / big_r**2 * covered  # D/2 (2H)^2, K = 0
    assert _plate_energy(mesh, x, hinge, k, weights) == pytest.approx(theory, rel=0.10)
    # a developable bend has no angle defect: the Gaussian term adds only the chords'
    # discretisation error (vertices on the cylinder, flat triangles between them)
    gauss, _, _ = en.gauss_energy(x, mesh.faces, weights, hessian=False)
    assert abs(gauss) < 0.01 * theory


@pytest.mark.parametrize("edge", [0.6, 1.0])
@pytest.mark.parametrize("radius_of_curvature", [25.0, 50.0])
def test_bending_matches_plate_theory_on_sphere(radius_of_curvature: float, edge: float) -> None:
    mesh, hinge, k, weights, covered = _disk_mesh(8.0, edge)
    p = mesh.vertices
    big_r = radius_of_curvature
    rho = np.linalg.norm(p, axis=1)
    phi = rho / big_r  # azimuthal-equidistant map onto the sphere
    scale = np.where(rho > 0, big_r * np.sin(phi) / np.maximum(rho, 1e-12), 1.0)
    x = np.column_stack([p * scale[:, None], big_r * (1 - np.cos(phi))])
    nu = en.POISSON
    theory = 0.5 * (2 + 2 * nu) / big_r**2 * covered  # D/2 [(2H)^2 - 2(1-nu)K]
    assert _plate_energy(mesh, x, hinge, k, weights) == pytest.approx(theory, rel=0.10)
    # the hinges alone are far too soft on a sphere: the Gaussian term is what fixes it
    bend, _, _ = en.bend_energy(x, hinge, k, hessian=False)
    assert bend < 0.5 * theory


def test_gauss_term_matches_finite_differences() -> None:
    mesh, x, _ = _random_state(7)
    plate = np.where(mesh.rod, 3.0, 0.002)
    weights = en.gauss_weights(
        mesh.vertices, mesh.faces, plate, np.unique(boundary_edges(mesh.faces))
    )
    assembler = en.Assembler(len(x), [mesh.faces])
    n = len(x)

    def fun(v: Any) -> tuple[Any, Any]:
        e, g, _ = en.gauss_energy(v.reshape(n, 3), mesh.faces, weights, hessian=False)
        return e, assembler.gradient([g])

    _, g_blocks, h_blocks = en.gauss_energy(x, mesh.faces, weights)
    assert h_blocks is not None
    g = assembler.gradient([g_blocks])
    h = assembler.hessian([h_blocks]).toarray()
    g_fd = _fd_check(fun, x.reshape(-1))
    assert np.abs(g_fd - g).max() <= 1e-6 * np.abs(g).max()
    h_fd = np.array(
        [
            (fun(x.reshape(-1) + 1e-6 * e)[1] - fun(x.reshape(-1) - 1e-6 * e)[1]) / 2e-6
            for e in np.eye(3 * n)
        ]
    )
    assert np.abs(h_fd - h).max() <= 1e-5 * np.abs(h).max()
    # energy is the weighted angle defect: zero for any flat state
    flat = np.column_stack([mesh.vertices, np.zeros(n)])
    assert abs(en.gauss_energy(flat, mesh.faces, weights, hessian=False)[0]) < 1e-12
    # the energy-only path (angles without derivatives) gives the same energy
    e_only, g_none, _ = en.gauss_energy(x, mesh.faces, weights, hessian=False, grad_needed=False)
    assert e_only == pytest.approx(en.gauss_energy(x, mesh.faces, weights)[0], rel=1e-12)
    assert g_none.shape == (0, 9)


def test_flat_film_bending_is_positive_semidefinite() -> None:
    """Hinges plus angle defects never make the flat state unstable on their own.

    With the stretching stress-free (no shrinkage yet), the out-of-plane Hessian of a
    rod cross in a membrane disk has exactly the three rigid zero modes (z shift, two
    tilts) and is otherwise positive: the Gaussian term creates no spurious buckling.
    """
    rods = box(-6, -0.3, 6, 0.3).union(box(-0.3, -6, 0.3, 6))
    mesh = conforming_mesh(Point(0, 0).buffer(8.0, quad_segs=16), rods, 1.0, 0.7)
    model = FilmModel(mesh)
    model.set_shrinkage(0.0)
    flat = np.column_stack([mesh.vertices, np.zeros(len(mesh.vertices))])
    _, _, h = model.derivatives(flat)
    z = np.arange(2, h.shape[0], 3)
    values = np.linalg.eigvalsh(h[z][:, z].toarray())
    scale = values.max()
    assert np.all(values > -1e-10 * scale)
    assert np.sum(values < 1e-10 * scale) == 3


@settings(max_examples=15, deadline=None)
@given(
    angles=st.tuples(*[st.floats(-np.pi, np.pi) for _ in range(3)]),
    shift=st.tuples(*[st.floats(-50, 50) for _ in range(3)]),
    seed=st.integers(0, 2**16),
)
def test_energy_is_invariant_under_rigid_motion(
    angles: tuple[float, float, float], shift: tuple[float, float, float], seed: int
) -> None:
    mesh, x, _ = _STATE
    model = _MODEL
    a, b, c = angles
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rx = np.array([[1, 0, 0], [0, np.cos(c), -np.sin(c)], [0, np.sin(c), np.cos(c)]])
    rot = rz @ ry @ rx
    e0, g0 = model.gradient(x)
    e1, g1 = model.gradient(x @ rot.T + np.asarray(shift))
    assert e1 == pytest.approx(e0, rel=1e-9, abs=1e-12)
    # forces rotate with the body
    np.testing.assert_allclose(
        g1.reshape(-1, 3), g0.reshape(-1, 3) @ rot.T, atol=1e-8 * np.abs(g0).max() + 1e-12
    )


_STATE = _random_state(6)
_MODEL = FilmModel(_STATE[0])
_MODEL.set_shrinkage(1.0)


def test_reembed_holds_rods_and_moves_membrane() -> None:
    from pmt_lab.morph.correct import reembed

    # a strip of four triangles: the long sides are rods, diagonals and ends membrane
    flat = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]], dtype=float)
    edges = np.array([[0, 1], [1, 2], [3, 4], [4, 5], [0, 3], [1, 4], [2, 5], [0, 4], [1, 5]])
    rod = np.array([True, True, True, True, False, False, False, False, False])
    length = np.linalg.norm(flat[edges[:, 0]] - flat[edges[:, 1]], axis=1)
    rest = np.where(rod, length, length * 0.9)
    new = reembed(flat, edges, rest, rod)
    got = np.linalg.norm(new[edges[:, 0]] - new[edges[:, 1]], axis=1)
    np.testing.assert_allclose(got[rod], length[rod], rtol=1e-3)
    # the membrane could not all shrink by 10 % with the rods held, but it moved that way
    assert np.all(got[~rod] < length[~rod])


def test_boundary_slivers_are_dropped() -> None:
    from pmt_lab.morph.mesh import _drop_boundary_slivers, face_quality

    # a square fanned around a vertex 1e-7 mm inside its bottom edge: the bottom
    # triangle is a hull sliver; dropping it leaves a manifold mesh of three triangles
    v = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [1.0, 1e-7]])
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    mesh = _drop_boundary_slivers(FilmMesh(v, f, np.zeros(4, dtype=bool)))
    assert len(mesh.faces) == 3
    assert face_quality(mesh.vertices, mesh.faces).min() > 0.1
    # a sliver whose apex is already on the boundary stays (dropping it would pinch)
    v2 = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1e-7], [1.0, 2.0]])
    f2 = np.array([[0, 1, 2], [0, 2, 3]])
    kept = _drop_boundary_slivers(FilmMesh(v2, f2, np.zeros(2, dtype=bool)))
    assert len(kept.faces) == 2


def test_disk_mesh_has_no_boundary_slivers() -> None:
    from pmt_lab.morph.mesh import MIN_BOUNDARY_QUALITY, boundary_edges, face_quality

    # a disk outline (many nearly collinear samples) with crossing rods
    rods = box(-9, -0.13, 9, 0.13).union(box(-0.13, -9, 0.13, 9))
    mesh = conforming_mesh(Point(0, 0).buffer(8.0, quad_segs=64), rods, 1.6, 1.0)
    quality = face_quality(mesh.vertices, mesh.faces)
    # triangles with two corners on the film's edge
    edge_faces = np.isin(mesh.faces, boundary_edges(mesh.faces)).sum(axis=1) >= 2
    assert quality[edge_faces].min() >= MIN_BOUNDARY_QUALITY


def test_gauge_holds_exactly_the_rigid_motions() -> None:
    from pmt_lab.morph.solver import gauge_dofs

    rng = np.random.default_rng(7)
    x = rng.standard_normal((30, 3)) * np.array([10.0, 8.0, 1.0])
    held = gauge_dofs(x)
    assert len(set(held.tolist())) == 6
    # translations and infinitesimal rotations, restricted to the held coordinates
    motions = [np.tile(np.eye(3)[k], (len(x), 1)) for k in range(3)]
    motions += [np.cross(np.eye(3)[k], x) for k in range(3)]
    restricted = np.array([m.reshape(-1)[held] for m in motions])
    assert np.linalg.matrix_rank(restricted, tol=1e-8) == 6


def test_newton_converges_quadratically_at_the_end(
    solved_strip: tuple[FilmModel, FloatArray, SolveReport],
) -> None:
    model, x, rep = solved_strip
    assert rep.converged and rep.residual < 1e-4 and rep.last_step < 1e-5
    # pure Newton from there: two more steps take the residual to rounding level
    _, its, residual, _, _ = newton(model, x, 2, 0.0, 0.0)
    assert its >= 1
    assert residual < max(1e-3 * rep.residual, 1e-10)


@pytest.mark.parametrize("rod_edge", [1.5, 1.0, 0.7, 0.5])
def test_rod_strip_bends_like_a_plate_at_any_rod_edge(rod_edge: float) -> None:
    """A rod one triangle across: with its sides sampled face to face, lengthwise
    bending costs the plate energy D w κ² / 2 per length (staggered sides: up to 8×)."""
    from shapely import affinity
    from shapely.geometry import Polygon

    w, length, big_r, turn = 0.26, 20.0, 20.0, 17.0
    # the top side starts 0.37 mm later: independent resampling would stagger the sides
    rod = Polygon([(-1.0, 0), (length + 1, 0), (length + 1, w), (-0.63, w)])
    film = box(0, -3, length, 3 + w)
    rod = affinity.rotate(rod, turn, origin=(0, 0))
    film = affinity.rotate(film, turn, origin=(0, 0))
    mesh = conforming_mesh(film, rod, 1.6, rod_edge)
    hinge, hinge_faces = hinges(mesh.faces)
    inside = mesh.rod[hinge_faces].all(axis=1)
    k = en.hinge_stiffness(mesh.vertices, mesh.faces, hinge, hinge_faces, np.ones(len(mesh.faces)))
    c, s = np.cos(np.radians(turn)), np.sin(np.radians(turn))
    u = mesh.vertices[:, 0] * c + mesh.vertices[:, 1] * s
    v = -mesh.vertices[:, 0] * s + mesh.vertices[:, 1] * c
    x = np.column_stack([big_r * np.sin(u / big_r), v, big_r * (1 - np.cos(u / big_r))])
    energy = float(np.sum((k * en.dihedral(x, hinge) ** 2)[inside]))
    assert energy == pytest.approx(0.5 / big_r**2 * w * length, rel=0.10)


def test_level_with_flat_undoes_a_rigid_motion() -> None:
    from scipy.spatial.transform import Rotation

    from pmt_lab.morph.solver import level_with_flat

    rng = np.random.default_rng(9)
    flat = rng.uniform(0, 10, (40, 2))
    shape = np.column_stack([flat, 0.1 * rng.standard_normal(40)])
    moved = shape @ Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix().T + [5.0, -2.0, 7.0]
    back = level_with_flat(moved, flat)
    # the same shape (all distances kept), back where it lay flat
    np.testing.assert_allclose(
        np.linalg.norm(back[:, None] - back[None], axis=2),
        np.linalg.norm(shape[:, None] - shape[None], axis=2),
        atol=1e-9,
    )
    assert np.abs(back[:, :2] - flat).max() < 0.1


def test_fibre_term_matches_finite_differences() -> None:
    mesh, x, rng = _random_state(8)
    faces = mesh.faces[mesh.rod]
    angle = rng.uniform(0, np.pi, len(faces))
    direction = np.column_stack([np.cos(angle), np.sin(angle)])
    f = len(faces)
    rest = en.fibre_rest(
        mesh.vertices, faces, direction, np.full(f, 0.9), np.full(f, 0.5), np.full(f, 700.0)
    )
    assembler = en.Assembler(len(x), [faces])
    n = len(x)

    def fun(v: Any) -> tuple[Any, Any]:
        e, g, _ = en.fibre_energy(v.reshape(n, 3), faces, rest, hessian=False)
        return e, assembler.gradient([g])

    _, g_blocks, h_blocks = en.fibre_energy(x, faces, rest)
    assert h_blocks is not None
    g = assembler.gradient([g_blocks])
    h = assembler.hessian([h_blocks]).toarray()
    assert np.abs(_fd_check(fun, x.reshape(-1)) - g).max() <= 1e-6 * np.abs(g).max()
    h_fd = np.array(
        [
            (fun(x.reshape(-1) + 1e-6 * e)[1] - fun(x.reshape(-1) - 1e-6 * e)[1]) / 2e-6
            for e in np.eye(3 * n)
        ]
    )
    assert np.abs(h_fd - h).max() <= 1e-5 * np.abs(h).max()


def _cantilever(rod_edge: float, load: str) -> tuple[float, float]:
    """Tip displacement of a clamped 10 × 0.26 mm rod strip and beam theory's, mm."""
    length, width = 10.0, 0.26
    strip = box(0, -width / 2, length, width / 2)
    mesh = conforming_mesh(strip, strip, rod_edge, rod_edge)
    model = FilmModel(mesh)
    model.set_shrinkage(0.0)
    n = len(mesh.vertices)
    flat = np.column_stack([mesh.vertices, np.zeros(n)])
    _, _, h = model.derivatives(flat)
    clamped = np.flatnonzero(mesh.vertices[:, 0] < 1e-9)
    tip = np.flatnonzero(mesh.vertices[:, 0] > length - 1e-9)
    axis = 1 if load == "bend" else 0
    force = np.zeros(3 * n)
    force[3 * tip + axis] = 1e-3 / len(tip)
    free = np.setdiff1d(np.arange(3 * n), (3 * clamped[:, None] + np.arange(3)).ravel())
    free = free[free % 3 != 2]  # in plane
    u = np.zeros(3 * n)
    u[free] = spsolve(h[free][:, free].tocsc(), force[free])
    m = model.materials
    modulus, thickness = m.rod_modulus, m.thickness * m.swelling
    if load == "bend":
        theory = 1e-3 * length**3 / (3 * modulus * thickness * width**3 / 12)
    else:
        theory = 1e-3 * length / (modulus * thickness * width)
    return float(u[3 * tip + axis].mean()), theory


@pytest.mark.parametrize("rod_edge", [0.4, 1.0, 1.5])
def test_rod_strip_stiffness_against_beam_theory(rod_edge: float) -> None:
    """One-triangle-across rod strips: axial stiffness exact, in-plane bending not locked.

    Plain constant-strain triangles make such a strip 5–32× too stiff in in-plane
    bending (shear locking); the fibre split keeps it within 3–4.5× at any rod edge.
    """
    stretch, stretch_theory = _cantilever(rod_edge, "axial")
    assert stretch == pytest.approx(stretch_theory, rel=0.03)
    bend, bend_theory = _cantilever(rod_edge, "bend")
    assert 2.5 < bend_theory / bend < 4.5
