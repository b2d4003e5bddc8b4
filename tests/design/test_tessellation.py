"""The star-tuck tessellation is an oriented manifold disk with the expected structure."""

from __future__ import annotations

import numpy as np
import pytest

from pmt_lab.design import tessellation
from pmt_lab.design.geometry import boundary_loops, fold_angles
from pmt_lab.design.targets import builtin_target
from pmt_lab.design.tessellation import (
    APEX,
    CORNER,
    DIAGONAL,
    FAR_SPOKE,
    GAP_DIAGONAL,
    NEAR_SPOKE,
    OUTLINE,
    SURFACE,
    WALL,
    TessellationParameters,
)
from pmt_lab.errors import BadInputError


@pytest.mark.parametrize("name", ["dome", "saddle", "gyroid"])
def test_oriented_manifold_disk_with_expected_degrees(name: str) -> None:
    target = builtin_target(name, rings=2)
    tess = tessellation.build(target)
    topo = tess.topo  # building the topology already rejects non-manifold / mis-wound faces
    assert len(tess.vertices) - len(topo.edges) + len(tess.faces) == 1
    assert len(boundary_loops(topo)) == 1
    degree = np.bincount(topo.edges.reshape(-1))
    interior = ~topo.boundary_vertex
    # interior apex: twice the number of target faces at its vertex; interior corner: 5
    apex = interior & (tess.vertex_kind == APEX)
    for v in np.flatnonzero(apex):
        owner = tess.vertex_target[v]
        n_faces = int(np.sum(np.any(target.faces == owner, axis=1)))
        assert degree[v] == 2 * n_faces
    assert np.all(degree[interior & (tess.vertex_kind == CORNER)] == 5)


def test_counts_per_face_and_class() -> None:
    target = builtin_target("dome", rings=2)
    tess = tessellation.build(target)
    interior_edges = int(np.sum(target_edges_interior(target)))
    assert np.sum(tess.face_kind == SURFACE) == len(target.faces)
    assert np.sum(tess.face_kind == WALL) == 2 * interior_edges
    assert np.sum(tess.face_kind == DIAGONAL) == 2 * interior_edges
    cls = tess.edge_class
    assert np.sum(cls == OUTLINE) == 3 * len(target.faces)
    assert np.sum(cls == GAP_DIAGONAL) == interior_edges
    assert np.sum(cls == FAR_SPOKE) == 2 * interior_edges


def target_edges_interior(target) -> np.ndarray:
    from pmt_lab.design.geometry import topology

    return topology(target.faces, len(target.vertices)).interior_edge


def test_star_down_initial_fold_signs_per_class() -> None:
    tess = tessellation.build(builtin_target("gyroid", rings=2))
    topo = tess.topo
    theta, _ = fold_angles(tess.vertices, topo.hinge[topo.interior_edge])
    cls = tess.edge_class[topo.interior_edge]
    assert np.all(theta[cls == OUTLINE] < 0)
    assert np.all(theta[cls == NEAR_SPOKE] < 0)
    assert np.all(theta[cls == FAR_SPOKE] > 0)
    # gap diagonals start as nearly closed mountain fins; a few may start just past 180°
    gap = theta[cls == GAP_DIAGONAL]
    assert np.all(np.abs(gap) > np.radians(150))
    assert np.mean(gap < 0) > 0.5


def test_surface_polygons_are_shrunk_faces() -> None:
    target = builtin_target("saddle", rings=1)
    tess = tessellation.build(target, TessellationParameters(shrink=0.3))
    surf = tess.vertices[tess.surface_faces]
    orig = target.vertices[target.faces]
    np.testing.assert_allclose(
        surf - surf.mean(axis=1, keepdims=True),
        0.7 * (orig - orig.mean(axis=1, keepdims=True)),
        atol=1e-12,
    )


def test_boundary_edges_get_no_tuck() -> None:
    target = builtin_target("dome", rings=1)
    tess = tessellation.build(target)
    # every wall sits under an interior target edge: 2 walls per interior edge only
    assert np.sum(tess.face_kind == WALL) == 2 * int(np.sum(target_edges_interior(target)))


def test_parameters_are_range_checked() -> None:
    with pytest.raises(BadInputError, match="shrink"):
        TessellationParameters(shrink=0.6)
    with pytest.raises(BadInputError, match="offset"):
        TessellationParameters(offset=0.0)


def test_without_boundary_stars_the_outline_is_rigid_mountain_edges() -> None:
    tess = tessellation.build(
        builtin_target("saddle", rings=2), TessellationParameters(0.45, 0.45, False)
    )
    topo = tess.topo
    assert len(tess.vertices) - len(topo.edges) + len(tess.faces) == 1
    assert len(boundary_loops(topo)) == 1
    assert not np.any((tess.vertex_kind == APEX) & topo.boundary_vertex)
    outline = tess.edge_class[~topo.interior_edge]
    assert set(outline.tolist()) == {OUTLINE, GAP_DIAGONAL}


def test_truncated_twisted_stars() -> None:
    from pmt_lab.design.solver import solve
    from pmt_lab.design.tessellation import CAP, CAP_OUTLINE, CAP_SPOKE

    target = builtin_target("saddle", rings=2)
    tess = tessellation.build(target, TessellationParameters(0.45, 0.45, True, 0.2, 15.0))
    topo = tess.topo
    assert len(tess.vertices) - len(topo.edges) + len(tess.faces) == 1
    assert len(boundary_loops(topo)) == 1
    interior_apex = np.flatnonzero((tess.vertex_kind == APEX) & ~topo.boundary_vertex)
    degree = np.bincount(topo.edges.reshape(-1))
    for v in interior_apex:  # a cap: one spoke per neighbour
        n_faces = int(np.sum(np.any(target.faces == tess.vertex_target[v], axis=1)))
        assert degree[v] == n_faces
    assert np.sum(tess.vertex_kind == CAP) == np.sum(tess.edge_class == CAP_SPOKE)
    result = solve(tess)
    assert result.developability_residual < 1e-9
    theta, _ = fold_angles(result.vertices, topo.hinge[topo.interior_edge])
    cls = tess.edge_class[topo.interior_edge]
    assert np.max(np.abs(theta[cls == CAP_SPOKE])) < 1e-9  # caps stay flat
    assert np.all(theta[cls == CAP_OUTLINE] > 0)  # cap rims are valleys
    with pytest.raises(BadInputError, match="truncate"):
        TessellationParameters(truncate=0.6)
