"""Solved states are developable, rigid and on target; unfolding is exact and checked."""

from __future__ import annotations

import numpy as np
import pytest

from pmt_lab.design import tessellation
from pmt_lab.design.geometry import edge_lengths
from pmt_lab.design.solver import SolverOptions, solve
from pmt_lab.design.tessellation import SURFACE, TessellationParameters
from pmt_lab.design.unfold import global_overlap, unfold
from pmt_lab.errors import BadInputError, WorkFailedError
from tests.design.helpers import small_target, solved


@pytest.mark.parametrize("name", ["dome", "saddle", "gyroid"])
def test_solved_state_is_developable_and_keeps_the_surface(name: str) -> None:
    tess, result = solved(name)
    assert result.developability_residual < 1e-9
    assert result.rigidity_residual < 1e-9
    assert result.fit_max < 1e-3  # mm: surface corners stay on the target
    # surface polygons are congruent to the shrunk target faces
    surf = tess.faces[tess.face_kind == SURFACE]
    pairs = np.concatenate([surf[:, [0, 1]], surf[:, [1, 2]]])
    np.testing.assert_allclose(
        edge_lengths(result.vertices, pairs), edge_lengths(tess.vertices, pairs), rtol=1e-9
    )


def test_the_initial_state_is_not_developable() -> None:
    """The checks can fail: before solving, angle sums are far from 2 pi."""
    tess = tessellation.build(small_target("dome"), TessellationParameters(0.45, 0.45))
    with pytest.raises(WorkFailedError, match="not developable|placements disagree"):
        unfold(tess.vertices, tess.topo)


def test_non_convergence_fails_loudly() -> None:
    tess = tessellation.build(small_target("dome"), TessellationParameters(0.45, 0.45))
    with pytest.raises(WorkFailedError, match="did not converge"):
        solve(tess, SolverOptions(max_iterations=2, fit_iterations=1))


@pytest.mark.parametrize("name", ["dome", "saddle", "gyroid"])
def test_unfold_agrees_and_has_no_flips_or_overlap(name: str) -> None:
    tess, result = solved(name)
    flat = unfold(result.vertices, tess.topo)
    assert flat.disagreement < 1e-9
    assert flat.length_error < 1e-9
    assert flat.min_signed_area > 0
    assert flat.overlap < 1e-9
    flat3 = np.column_stack([flat.vertices, np.zeros(len(flat.vertices))])
    np.testing.assert_allclose(
        edge_lengths(flat3, tess.topo.edges),
        edge_lengths(result.vertices, tess.topo.edges),
        rtol=1e-9,
    )


def test_overlap_check_detects_overlapping_triangles() -> None:
    flat = np.array([[0, 0], [2, 0], [0, 2], [0.5, 0.5], [2.5, 0.5], [0.5, 2.5]], dtype=float)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    assert global_overlap(flat, faces) > 0.05
    apart = flat.copy()
    apart[3:] += 10
    assert global_overlap(apart, faces) == pytest.approx(0.0, abs=1e-12)


def test_solver_options_are_range_checked() -> None:
    with pytest.raises(BadInputError, match="step_clamp"):
        SolverOptions(step_clamp=0.0)
    with pytest.raises(BadInputError, match="max_fold_angle"):
        SolverOptions(max_fold_angle=4.0)


def test_fold_angle_limit_is_enforced_as_an_active_set() -> None:
    from pmt_lab.design.geometry import fold_angles

    tess = tessellation.build(small_target("gyroid"), TessellationParameters(0.45, 0.45))
    free = solve(tess)
    topo = tess.topo
    theta, _ = fold_angles(free.vertices, topo.hinge[topo.interior_edge])
    limit = np.radians(155.0)
    assert np.max(np.abs(theta)) > limit + np.radians(5)  # the limit binds
    limited = solve(tess, SolverOptions(max_fold_angle=limit))
    theta, _ = fold_angles(limited.vertices, topo.hinge[topo.interior_edge])
    assert limited.active_limits > 0
    assert np.max(np.abs(theta)) <= limit + 1e-9
    assert limited.developability_residual < 1e-9


@pytest.mark.parametrize("shrink", [0.1, 0.25])
def test_small_shrink_converges_with_fold_limits(shrink: float) -> None:
    """Narrow gaps close the fins to the 178° limit; the active set must still converge."""
    tess = tessellation.build(small_target("dome"), TessellationParameters(shrink, 0.6))
    result = solve(tess)
    assert result.developability_residual < 1e-9
    assert result.active_limits > 0
    flat = unfold(result.vertices, tess.topo)
    assert flat.disagreement < 1e-9
