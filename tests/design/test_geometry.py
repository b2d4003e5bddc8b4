"""Angles, fold angles and the solver's constraint Jacobians against finite differences."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pmt_lab.design import tessellation
from pmt_lab.design.geometry import corner_angles, fold_angles, topology
from pmt_lab.design.solver import Problem, SolverOptions
from pmt_lab.design.targets import Target, hex_disk
from pmt_lab.design.tessellation import TessellationParameters
from tests.design.helpers import finite_difference

seeds = st.integers(min_value=0, max_value=2**31 - 1)


def _hinge(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u, v = np.zeros(3), np.array([1.0, 0.0, 0.0])
    p = np.array([rng.uniform(0.2, 0.8), rng.uniform(0.5, 1.0), rng.uniform(-0.5, 0.5)])
    q = np.array([rng.uniform(0.2, 0.8), -rng.uniform(0.5, 1.0), rng.uniform(-0.5, 0.5)])
    return np.array([u, v, p, q]), np.array([[0, 1, 2, 3]])


def test_fold_angle_sign_follows_fold_valley_positive() -> None:
    # faces (u, v, p) and (v, u, q) both face +z when flat
    flat = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0]], dtype=float)
    hinge = np.array([[0, 1, 2, 3]])
    assert abs(fold_angles(flat, hinge)[0][0]) < 1e-12
    valley = flat.copy()
    valley[2:, 2] = 0.5  # both wings rise towards their normals
    mountain = flat.copy()
    mountain[2:, 2] = -0.5
    assert fold_angles(valley, hinge)[0][0] > 0.5
    assert fold_angles(mountain, hinge)[0][0] < -0.5
    nearly_closed = flat.copy()
    nearly_closed[2] = [0.5, -0.999, 0.05]  # wing p folded over onto q: close to 180°
    assert fold_angles(nearly_closed, hinge)[0][0] > np.radians(170)


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_fold_angle_gradient_matches_finite_differences(seed: int) -> None:
    x, hinge = _hinge(seed)
    _, grad = fold_angles(x, hinge, gradient=True)
    assert grad is not None
    fd = finite_difference(lambda y: fold_angles(y.reshape(-1, 3), hinge)[0], x)
    np.testing.assert_allclose(grad.reshape(1, -1), fd, atol=1e-6, rtol=1e-5)


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_corner_angle_gradient_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(3, 3))
    faces = np.array([[0, 1, 2]])
    angles, grad = corner_angles(x, faces, gradient=True)
    assert grad is not None
    assert abs(angles.sum() - np.pi) < 1e-12
    for k in range(3):
        fd = finite_difference(lambda y, k=k: corner_angles(y.reshape(-1, 3), faces)[0][:, k], x)
        analytic = np.zeros((1, 9))
        for j in range(3):
            vertex = (k + j) % 3
            analytic[0, 3 * vertex : 3 * vertex + 3] = grad[0, k, j]
        np.testing.assert_allclose(analytic, fd, atol=1e-6, rtol=1e-5)


def _random_problem(seed: int, full: bool) -> tuple[Problem, np.ndarray]:
    rng = np.random.default_rng(seed)
    vertices, faces = hex_disk(1)
    vertices = vertices * 5.0
    vertices[:, 2] = rng.uniform(-0.8, 0.8, size=len(vertices))
    target = Target("random", vertices, faces)
    shrink = float(rng.uniform(0.2, 0.45))
    truncate = float(rng.choice([0.0, 0.15, 0.25]))
    params = TessellationParameters(
        shrink,
        float(rng.uniform(0.3, 0.8)),
        True,
        truncate,
        float(rng.uniform(-20, 20)),
        split_boundary_stars=full and bool(rng.integers(2)),
    )
    tess = tessellation.build(target, params)
    problem = Problem(tess, SolverOptions(full_perimeter=full))
    x = problem.normalise(tess.vertices) + rng.normal(scale=0.02, size=tess.vertices.shape)
    # a few active fold-limit rows too
    problem.active = set(rng.choice(len(problem.creases), size=4, replace=False).tolist())
    if full and rng.integers(2):  # mid-continuation: the perimeter rows' goals shifted
        k = len(problem.perimeter_creases) + len(problem.boundary_apexes)
        problem.perimeter_shift = rng.normal(scale=0.1, size=k)
    return problem, x


@settings(max_examples=8, deadline=None)
@given(seeds, st.booleans())
def test_constraint_jacobian_matches_finite_differences(seed: int, full: bool) -> None:
    """The stacked hard rows (developability, rigidity, flat caps, fold limits, perimeter)."""
    problem, x = _random_problem(seed, full)
    _, jac = problem.hard(x)
    assert jac is not None

    def residual(y: np.ndarray) -> np.ndarray:
        return problem.hard(y.reshape(-1, 3), jacobian=False)[0]

    fd = finite_difference(residual, x, h=1e-6)
    np.testing.assert_allclose(jac.toarray(), fd, atol=2e-6, rtol=1e-5)


def test_topology_rejects_a_non_manifold_edge() -> None:
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    try:
        topology(faces, 5)
    except ValueError as exc:
        assert "more than two" in str(exc)
    else:
        raise AssertionError("a three-face edge was accepted")
