"""Adjoint sensitivities of the film's equilibrium to its flat pattern: the mixed
derivatives against central differences, rest data rebuilt in place, the objective's
registration, the visible side, and a Taylor test on re-solved equilibria."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point

from pmt_lab.evaluation.registration import Pose
from pmt_lab.morph import adjoint as adj
from pmt_lab.morph import energy as en
from pmt_lab.morph.material import MaterialModel
from pmt_lab.morph.mesh import conforming_mesh, polyline_rods
from pmt_lab.morph.objective import ShapeObjective, _rotation
from pmt_lab.morph.solver import FilmModel, SolverOptions, solve
from pmt_lab.morph.visible import depth_buffer, visible_area, visible_faces


def _film(radius: float = 6.0, edge: float = 1.6, material: Any = None) -> FilmModel:
    """A disk with a rod cross and a rod ring piece: rods, membrane, fibres, junctions."""
    lines = [
        np.array([[-0.8 * radius, 0.0], [0.8 * radius, 0.0]]),
        np.array([[0.0, -0.8 * radius], [0.0, 0.8 * radius]]),
        np.array([[0.3 * radius, 0.5 * radius], [0.6 * radius, 0.1 * radius]]),
    ]
    mesh = conforming_mesh(
        Point(0, 0).buffer(radius, 24), polyline_rods(lines, 0.3), edge, 0.7 * edge
    )
    model = FilmModel(mesh, material)
    model.set_shrinkage(1.0)
    return model


@pytest.fixture(scope="module")
def film() -> FilmModel:
    return _film()


def _bumped(model: FilmModel, rng: np.random.Generator) -> np.ndarray:
    v = model.mesh.vertices
    z = 0.8 * np.exp(-np.sum(v**2, axis=1) / 20.0) + 0.05 * rng.standard_normal(len(v))
    x = np.column_stack([0.8 * v, z])
    return x + 0.02 * rng.standard_normal(x.shape)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 0.02]))
def test_mixed_product_matches_central_differences_of_the_pairing(
    seed: int, curvature: float
) -> None:
    """Also with the material model's rod rest curvature (rest-angle hinges whose
    angle depends on the flat pattern too) and a bending modulus of its own."""
    model = _film(material=MaterialModel(rod_rest_curvature=curvature, membrane_relaxation=0.5))
    rng = np.random.default_rng(seed)
    x = _bumped(model, rng)
    lam = rng.standard_normal(x.shape)
    edges = adj.fibre_edges(model)
    flat0 = model.mesh.vertices.copy()
    analytic = adj.mixed_product(model, x, lam, edges)
    direction = rng.standard_normal(flat0.shape)
    h = 1e-5
    adj.set_flat(model, flat0 + h * direction, edges)
    plus = adj.pairing(model, x, lam)
    adj.set_flat(model, flat0 - h * direction, edges)
    minus = adj.pairing(model, x, lam)
    adj.set_flat(model, flat0, edges)
    numeric = (plus - minus) / (2 * h)
    exact = float(np.sum(analytic * direction))
    assert exact == pytest.approx(numeric, rel=1e-5, abs=1e-8 * np.abs(analytic).sum())


def test_each_energy_term_enters_the_mixed_product(film: FilmModel) -> None:
    """Per vertex and coordinate, against central differences, on rod, membrane and
    junction vertices alike (a term left out would show on its own vertices)."""
    rng = np.random.default_rng(3)
    x = _bumped(film, rng)
    lam = rng.standard_normal(x.shape)
    edges = adj.fibre_edges(film)
    flat0 = film.mesh.vertices.copy()
    analytic = adj.mixed_product(film, x, lam, edges)
    rod_vertex = int(film.mesh.faces[film.mesh.rod][0, 0])
    picks = [rod_vertex, *rng.choice(len(flat0), 6, replace=False).tolist()]
    h = 1e-5
    for v in picks:
        for axis in range(2):
            step = np.zeros_like(flat0)
            step[v, axis] = h
            adj.set_flat(film, flat0 + step, edges)
            plus = adj.pairing(film, x, lam)
            adj.set_flat(film, flat0 - step, edges)
            minus = adj.pairing(film, x, lam)
            numeric = (plus - minus) / (2 * h)
            assert analytic[v, axis] == pytest.approx(numeric, rel=1e-5, abs=1e-6)
    adj.set_flat(film, flat0, edges)


def test_set_flat_rebuilds_the_models_own_rest_data(film: FilmModel) -> None:
    fresh = _film()
    edges = adj.fibre_edges(film)
    moved = film.mesh.vertices * 1.01 + np.array([0.3, -0.2])
    adj.set_flat(film, moved, edges)
    fresh_moved = FilmModel(type(fresh.mesh)(moved.copy(), fresh.mesh.faces, fresh.mesh.rod))
    fresh_moved.set_shrinkage(1.0)
    np.testing.assert_allclose(film.rest.inv_metric, fresh_moved.rest.inv_metric, rtol=1e-12)
    np.testing.assert_allclose(film.stiffness, fresh_moved.stiffness, rtol=1e-12)
    np.testing.assert_allclose(film.gauss, fresh_moved.gauss, rtol=1e-12)
    # fibres keep their edge (a fresh model may pick the other of two equally long ones)
    same = adj.fibre_edges(fresh_moved) == edges
    assert same.mean() > 0.8
    np.testing.assert_allclose(
        film.fibre.weights[same], fresh_moved.fibre.weights[same], atol=1e-12
    )
    # the angle-defect weights the mixed product differentiates are the model's
    np.testing.assert_allclose(
        en.gauss_weights(film.mesh.vertices, film.mesh.faces, adj.plate(film), film.boundary),
        film.gauss,
        rtol=1e-12,
    )
    adj.set_flat(film, fresh.mesh.vertices, edges)


def _cap(radius: float = 30.0, size: float = 9.0, n: int = 40) -> tuple[Any, Any]:
    u = np.linspace(-size, size, n)
    gx, gy = np.meshgrid(u, u)
    z = radius - np.sqrt(radius**2 - gx**2 - gy**2)
    v = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    f = np.vstack(
        [
            np.column_stack([a.ravel(), b.ravel(), d.ravel()]),
            np.column_stack([a.ravel(), d.ravel(), c.ravel()]),
        ]
    )
    return v, f


def test_registration_inside_the_objective_finds_a_rigidly_moved_target() -> None:
    tv, tf = _cap()
    rng = np.random.default_rng(0)
    pts = tv[rng.choice(len(tv), 300, replace=False)]
    rot = _rotation(np.array([0.05, -0.03, 0.2]))
    moved = (pts - 0.4) @ rot.T
    obj = ShapeObjective(tv, tf, np.ones(len(moved)), Pose.identity())
    value = obj(moved)
    assert value.value < 1e-8 and value.max_pct < 1e-3
    # the gradient vanishes at a perfect fit and is rigid-motion balanced elsewhere
    bent = moved.copy()
    bent[:, 2] += 0.05 * np.sin(bent[:, 0])
    g = obj(bent).gradient
    assert np.linalg.norm(g.sum(axis=0)) < 1e-4 * np.abs(g).sum()


def test_the_visible_side_hides_a_fin_under_the_surface() -> None:
    # a square sheet (two triangles) above a smaller square (the fin) under it
    top = np.array([[0, 0, 1.0], [4, 0, 1.0], [4, 4, 1.0], [0, 4, 1.0]])
    below = np.array([[1, 1, 0.0], [3, 1, 0.0], [3, 3, 0.0], [1, 3, 0.0]])
    v = np.vstack([top, below])
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    seen = visible_faces(v, f, view=np.array([0.0, 0.0, 1.0]))
    assert seen.tolist() == [True, True, False, False]
    # seen from below it is the other way round
    seen_below = visible_faces(v, f, view=np.array([0.0, 0.0, -1.0]))
    assert seen_below[2] and seen_below[3]
    # what the scanner sees: the top's projected area, the fin none; a range mesh on top
    buffer = depth_buffer(v, f, view=np.array([0.0, 0.0, 1.0]), spacing=0.1)
    area = visible_area(v, f, buffer)
    assert area[:2].sum() == pytest.approx(16.0, rel=0.06) and area[2:].sum() == 0.0
    points, tris = buffer.range_mesh(0.3)
    np.testing.assert_allclose(points[:, 2], 1.0)
    assert len(tris) > 2000


def test_taylor_remainder_of_the_reduced_objective_falls_at_second_order() -> None:
    """J(X + hδ) on re-solved equilibria against J + h dJ·δ (adjoint): the remainder
    falls like h² — an error in any sensitivity would leave it at first order."""
    model = _film(radius=6.0, edge=1.6)
    model.set_shrinkage(0.0)
    rng = np.random.default_rng(5)
    v = model.mesh.vertices
    seed = 0.05 * (1.0 - np.sum((v - v.mean(axis=0)) ** 2, axis=1) / 36.0)
    x, report = solve(model, seed, SolverOptions())
    assert report.converged
    # a plane: its closest point is smooth in the position (a triangulated curved
    # target's is only C¹, which would blur the second-order remainder)
    tv = np.array([[-40.0, -40.0, 0.0], [40.0, -40.0, 0.0], [40.0, 40.0, 0.0], [-40, 40, 0.0]])
    tf = np.array([[0, 1, 2], [0, 2, 3]])
    obj = ShapeObjective(tv, tf, np.ones(len(x)), Pose.identity(), diagonal=15.0)
    solver = adj.EquilibriumSolver(model, xtol=1e-10, gtol=1e-10)
    edges = adj.fibre_edges(model)
    eq = solver.solve(x)
    assert eq.converged
    base = obj(eq.x)
    lam = solver.adjoint(eq, base.gradient)
    grad = -adj.mixed_product(model, eq.x, lam, edges)
    flat0 = model.mesh.vertices.copy()
    direction = rng.standard_normal(flat0.shape)
    slope = float(np.sum(grad * direction))
    pose = base.pose

    def reduced(h: float) -> float:
        adj.set_flat(model, flat0 + h * direction, edges)
        moved = solver.solve(eq.x)
        assert moved.converged
        obj.pose = pose
        return obj(moved.x).value

    steps = (1e-2, 2.5e-3)
    remainders = [abs(reduced(h) - base.value - h * slope) for h in steps]
    central = (reduced(1e-3) - reduced(-1e-3)) / 2e-3
    adj.set_flat(model, flat0, edges)
    # second order: a quarter of h leaves ~1/16 of the remainder (first order: 1/4)
    assert remainders[0] / remainders[1] > 8.0
    assert slope == pytest.approx(central, rel=2e-3)
    assert solver.stability_margin(eq) > 0.0
