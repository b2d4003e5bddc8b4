"""The full perimeter: by the solve where it gives a valid design, else by construction."""

from __future__ import annotations

import numpy as np
import pytest

from pmt_lab.design import tessellation
from pmt_lab.design.exports import fold_dict, report_dict, validate_fold
from pmt_lab.design.geometry import boundary_loops, fold_angles, topology
from pmt_lab.design.materials import held_flat
from pmt_lab.design.pipeline import Design, DesignParameters, design
from pmt_lab.design.solver import Problem, SolverOptions
from pmt_lab.design.tessellation import APEX, TessellationParameters
from pmt_lab.errors import WorkFailedError
from tests.design.helpers import small_design, small_target


def _solved_full() -> Design:
    # the one-ring dome: every boundary vertex has two faces, the solve finds a valid state
    return small_design("dome", "full", rings=1)


def test_split_boundary_stars_give_one_tuck_per_boundary_gap() -> None:
    target = small_target("saddle", 2)
    tess = tessellation.build(
        target, TessellationParameters(0.45, 0.6, True, split_boundary_stars=True)
    )
    apex = (tess.vertex_kind == APEX) & tess.topo.boundary_vertex
    # one boundary apex per (boundary vertex, interior edge at it)
    ttopo = topology(target.faces, len(target.vertices))
    ends = ttopo.edges[ttopo.interior_edge]
    expected = int(np.sum(ttopo.boundary_vertex[ends]))
    assert int(apex.sum()) == expected
    for a in np.flatnonzero(apex).tolist():
        assert int(np.sum((tess.faces == a).any(axis=1))) == 2  # a wall and a diagonal
    assert len(boundary_loops(tess.topo)) == 1  # still a disk


def test_full_perimeter_by_the_solve_keeps_flat_boundary_tucks_and_lengths() -> None:
    d = _solved_full()
    assert d.perimeter_method == "solve" and d.perimeter_fallback is None
    tess = d.tessellation
    boundary_apex = (tess.vertex_kind == APEX) & tess.topo.boundary_vertex
    assert boundary_apex.any()  # the boundary tucks are kept ...
    flat = held_flat(tess, "full") & tess.topo.interior_edge
    theta, _ = fold_angles(d.solution.vertices, tess.topo.hinge[flat])
    assert np.max(np.abs(theta)) < 1e-9  # ... and solved flat (fold angle 0)
    assert d.solution.developability_residual < 1e-9
    assert d.solution.perimeter_residual < 1e-9
    assert all(d.materials.assignment[e] == "F" for e in np.flatnonzero(flat).tolist())
    for seg in d.materials.segments:
        assert len(seg.vertices) == 3  # corner, boundary apex, corner
        assert seg.l1 == pytest.approx(seg.lt, rel=1e-9)  # l1 = lt: straight outline
        assert seg.k == 1.0 and seg.feasible
    rings = [r for r in d.materials.rods if r.closed]
    assert len(rings) == 1 and d.raster.ring_closed
    assert set(rings[0].loop) == set(boundary_loops(tess.topo)[0].tolist())
    assert validate_fold(fold_dict(d)) == []
    report = report_dict(d, {})
    assert report["perimeter_method"] == "solve" and report["parameters"]["split_boundary_stars"]


def test_full_perimeter_falls_back_to_construction_and_says_why() -> None:
    d = small_design("gyroid", "full")
    assert d.perimeter_method == "construction"
    assert d.perimeter_fallback and "solve" in d.perimeter_fallback
    report = report_dict(d, {})
    assert report["perimeter_method"] == "construction"
    assert report["perimeter_fallback"] == d.perimeter_fallback
    assert report["parameters"]["boundary_stars"] is False


def test_full_method_solve_fails_loudly_instead_of_falling_back() -> None:
    params = DesignParameters(perimeter="full", full_method="solve")
    with pytest.raises(WorkFailedError):
        design(small_target("saddle", 2), params)


def test_full_method_construction_skips_the_solve() -> None:
    params = DesignParameters(perimeter="full", full_method="construction")
    d = design(small_target("dome", 1), params)
    assert d.perimeter_method == "construction" and d.perimeter_fallback is None


def test_perimeter_continuation_reaches_the_rows() -> None:
    """The continuation's end point meets fold angle 0 and angle sum pi exactly."""
    d = _solved_full()
    problem = Problem(d.tessellation, SolverOptions(full_perimeter=True))
    rows = problem.perimeter(problem.normalise(d.solution.vertices), False)
    assert all(np.max(np.abs(r)) < 1e-9 for r, _ in rows)


def test_perimeter_rows_keep_full_rank_at_the_solution() -> None:
    """Fold 0 + angle sum pi stay independent where they are met (Gauss–Newton converges
    quadratically); the earlier "apex on the line + angle sum pi" pair had a vanishing
    angle-sum gradient there."""
    d = _solved_full()
    problem = Problem(d.tessellation, SolverOptions(full_perimeter=True))
    x = problem.normalise(d.solution.vertices)
    rows = problem.perimeter(x, True)
    k = sum(len(r) for r, _ in rows)
    jac = np.zeros((k, 3 * problem.n))
    offset = 0
    for r, coo in rows:
        assert coo is not None
        np.add.at(jac, (coo[0] + offset, coo[1]), coo[2])
        offset += len(r)
    singular = np.linalg.svd(jac, compute_uv=False)
    assert singular.min() > 1e-3 * singular.max()
