"""Registration: principal frames, four proper hypotheses, ICP, the global check."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay
from scipy.spatial.transform import Rotation

from pmt_lab.evaluation import synthetic
from pmt_lab.evaluation.closest import Backend, TriangleIndex, igl_available
from pmt_lab.evaluation.registration import (
    SIGN_HYPOTHESES,
    Pose,
    kabsch,
    principal_frame,
    register,
    rotation_angle,
    score_hypotheses,
    subsample,
    surface_moments,
    verify_pose,
)
from pmt_lab.evaluation.tolerances import tol

TRUE_POSE = Pose(
    Rotation.from_euler("xyz", [20.0, -35.0, 50.0], degrees=True).as_matrix(),
    np.array([15.0, -7.0, 40.0]),
)
BACKENDS: list[Backend] = ["numpy", *(["igl"] if igl_available() else [])]  # type: ignore[list-item]


def _errors(estimate: Pose, truth: Pose, points: np.ndarray) -> tuple[float, float]:
    """Rotation error (degrees) and translation error at the scan centroid (mm)."""
    angle = np.degrees(rotation_angle(estimate.rotation @ truth.rotation.T))
    c = points.mean(axis=0)[None]
    return float(angle), float(np.linalg.norm(estimate.apply(c) - truth.apply(c)))


def _scan_of(target, pose: Pose, noise: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return pose.apply(target.vertices + rng.normal(0.0, noise, target.vertices.shape))


def test_sign_hypotheses_are_proper_rotations_180_degrees_apart() -> None:
    mats = [np.diag(s) for s in SIGN_HYPOTHESES]
    assert all(np.linalg.det(m) == 1.0 for m in mats)
    for i, a in enumerate(mats):
        for b in mats[i + 1 :]:
            assert rotation_angle(a @ b.T) == pytest.approx(np.pi)


def test_surface_moments_are_exact_and_ignore_vertex_density() -> None:
    """A 30 × 12 mm rectangle, irregularly triangulated with points crowded in one
    corner, has centroid (15, 6, 0) and variances 30²/12, 12²/12, 0."""
    rng = np.random.default_rng(1)
    crowd = rng.random((400, 2)) * [6.0, 3.0]
    spread = rng.random((60, 2)) * [30.0, 12.0]
    corners = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 12.0], [0.0, 12.0]])
    xy = np.vstack([corners, crowd, spread])
    faces = Delaunay(xy).simplices
    vertices = np.column_stack([xy, np.zeros(len(xy))])
    centroid, cov, area = surface_moments(vertices, faces)
    assert area == pytest.approx(360.0)
    np.testing.assert_allclose(centroid, [15.0, 6.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(cov, np.diag([75.0, 12.0, 0.0]), atol=1e-9)
    mesh = synthetic.asymmetric_patch(spacing=1.0)
    _, axes, variances = principal_frame(mesh.vertices, mesh.faces)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    assert variances[0] >= variances[1] >= variances[2]


def test_surface_moments_equal_the_per_triangle_formula() -> None:
    """The vertex-weighted BLAS form equals the textbook per-triangle sum, on a curved,
    tilted, far-from-origin surface with an unreferenced vertex."""
    mesh = synthetic.asymmetric_patch(spacing=1.5)
    turn = Rotation.from_rotvec([0.4, -0.9, 0.3]).as_matrix()
    vertices = np.vstack([mesh.vertices @ turn.T + [120.0, -40.0, 75.0], [[1e3, 0.0, 0.0]]])
    faces = np.asarray(mesh.faces)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    s = tri.sum(axis=1)
    centroid = (area[:, None] * s).sum(axis=0) / (3.0 * area.sum())
    second = np.einsum("m,mki,mkj->ij", area, tri, tri) + np.einsum("m,mi,mj->ij", area, s, s)
    cov = second / (12.0 * area.sum()) - np.outer(centroid, centroid)
    got_centroid, got_cov, got_area = surface_moments(vertices, faces)
    assert got_area == pytest.approx(area.sum(), rel=1e-12)
    np.testing.assert_allclose(got_centroid, centroid, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got_cov, cov, rtol=0, atol=1e-8)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(
    rotvec=st.tuples(*[st.floats(-3.0, 3.0)] * 3),
    shift=st.tuples(*[st.floats(-100.0, 100.0)] * 3),
)
def test_kabsch_recovers_any_rigid_motion_and_never_reflects(rotvec, shift) -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(30, 3)) * [10.0, 5.0, 1.0]
    truth = Pose(Rotation.from_rotvec(rotvec).as_matrix(), np.array(shift))
    est = kabsch(src, truth.apply(src))
    np.testing.assert_allclose(est.rotation, truth.rotation, atol=1e-9)
    np.testing.assert_allclose(est.translation, truth.translation, atol=1e-7)
    # A mirrored target still yields a proper rotation (det +1), not the mirror.
    mirrored = kabsch(src, src * [1.0, 1.0, -1.0])
    assert np.linalg.det(mirrored.rotation) == pytest.approx(1.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_known_rigid_transform_plus_noise_is_recovered(backend: Backend) -> None:
    """Acceptance: rotation error < 0.1°, translation error < 0.01 mm."""
    target = synthetic.asymmetric_patch(spacing=0.8)
    scan = _scan_of(target, TRUE_POSE, noise=0.02, seed=1)
    index = TriangleIndex(target.vertices, target.faces, backend=backend)
    reg = register(scan, target.faces, target.vertices, target.faces, index=index)
    rot_err, trans_err = _errors(reg.pose, TRUE_POSE.inverse(), scan)
    assert rot_err < 0.1
    assert trans_err < 0.01
    assert np.linalg.det(reg.pose.rotation) == pytest.approx(1.0)
    # The winner fits to the noise level and no hypothesis scores better; the mirror-
    # like starts end far worse.
    assert reg.mean_distance_mm < 0.03
    losers = [h.score_mm for i, h in enumerate(reg.hypotheses) if i != reg.winner]
    assert min(losers) >= reg.hypotheses[reg.winner].score_mm
    assert max(losers) > 10 * reg.mean_distance_mm
    assert all(h.icp.iterations >= 1 for h in reg.hypotheses)


def test_each_of_the_four_hypotheses_wins_when_it_is_the_right_one() -> None:
    """Turning the scan 180° about a principal axis leaves its principal frame unchanged,
    so the correct sign pattern changes: all four hypotheses must each win once."""
    target = synthetic.asymmetric_patch(spacing=1.0)
    noisy = target.vertices + np.random.default_rng(2).normal(0.0, 0.02, target.vertices.shape)
    centre, axes, _ = principal_frame(target.vertices, target.faces)
    index = TriangleIndex(target.vertices, target.faces)
    winners = []
    for signs in SIGN_HYPOTHESES:
        flip_r = axes @ np.diag(signs) @ axes.T
        flip = Pose(flip_r, centre - flip_r @ centre)
        truth = TRUE_POSE.compose(flip)
        scan = truth.apply(noisy)
        reg = register(scan, target.faces, target.vertices, target.faces, index=index)
        rot_err, trans_err = _errors(reg.pose, truth.inverse(), scan)
        assert rot_err < 0.1 and trans_err < 0.01
        winners.append(reg.winner)
    assert sorted(winners) == [0, 1, 2, 3]


def test_symmetric_target_ties_and_any_winner_is_right() -> None:
    """A round saddle maps onto itself under a quarter turn with z flipped: several
    hypotheses converge to equally good poses, and the winner fits to the noise level."""
    target = synthetic.saddle(half_width=20.0, spacing=1.0)
    scan = _scan_of(target, TRUE_POSE, noise=0.02, seed=3)
    reg = register(scan, target.faces, target.vertices, target.faces)
    scores = sorted(h.score_mm for h in reg.hypotheses if not h.score_is_lower_bound)
    assert len(scores) >= 2
    assert scores[1] < 1.2 * scores[0]  # a genuine tie, not one lucky start
    assert reg.mean_distance_mm < 0.03


def test_dome_scan_with_shape_error_keeps_its_error() -> None:
    """Registration must not hide a real deviation: a dome 3 % flatter stays 3 % flatter."""
    target = synthetic.spherical_cap(spacing=1.0)
    flat = np.array(target.vertices)
    flat[:, 2] *= 0.97
    scan = TRUE_POSE.apply(flat)
    reg = register(scan, target.faces, target.vertices, target.faces)
    assert reg.hypotheses[reg.winner].score_mm == reg.mean_distance_mm or (
        reg.mean_distance_mm <= reg.hypotheses[reg.winner].score_mm
    )
    assert 0.03 < reg.mean_distance_mm < 0.3


def test_global_search_agrees_with_icp() -> None:
    target = synthetic.asymmetric_patch(size=30.0, spacing=1.5)
    scan = _scan_of(target, TRUE_POSE, noise=0.02, seed=4)
    index = TriangleIndex(target.vertices, target.faces)
    reg = register(scan, target.faces, target.vertices, target.faces, index=index)
    check = verify_pose(scan, target.vertices, index, reg.pose, points=200, maxiter=100)
    assert check.agrees
    assert check.same_pose, (check.rotation_difference_deg, check.translation_difference_mm)


def test_global_search_flags_a_wrong_pose() -> None:
    target = synthetic.asymmetric_patch(size=30.0, spacing=1.5)
    scan = _scan_of(target, TRUE_POSE, noise=0.02, seed=5)
    index = TriangleIndex(target.vertices, target.faces)
    wrong = Pose(np.diag([-1.0, -1.0, 1.0]), np.zeros(3)).compose(TRUE_POSE.inverse())
    check = verify_pose(scan, target.vertices, index, wrong, points=200, maxiter=100)
    assert not check.agrees
    assert not check.same_pose
    assert check.score_mm < 0.5 * check.icp_score_mm


def test_pruned_hypotheses_are_bounded_correctly_on_a_dense_scan() -> None:
    """With more vertices than the probe, losing hypotheses are ranked by a lower bound;
    the bound must not exceed their exact all-vertex mean, and the winner is exact."""
    target = synthetic.asymmetric_patch(size=30.0, spacing=1.0)
    dense = synthetic.asymmetric_patch(size=30.0, spacing=0.13)
    assert len(dense.vertices) > 40_000
    scan = _scan_of(dense, TRUE_POSE, noise=0.02, seed=6)
    index = TriangleIndex(target.vertices, target.faces)
    reg = register(scan, dense.faces, target.vertices, target.faces, index=index)
    winner = reg.hypotheses[reg.winner]
    assert not winner.score_is_lower_bound
    pruned = [h for h in reg.hypotheses if h.score_is_lower_bound]
    assert pruned  # the mirror-like starts are far off and never computed in full
    score_ids = subsample(len(scan), tol.score_subsample, 2)
    for h in pruned:
        # A bound of the scoring subsample's exact mean (what the hypotheses are ranked by).
        exact = float(index.query(h.icp.pose.apply(scan[score_ids])).distance.mean())
        assert h.score_points == len(score_ids)
        assert h.score_mm <= exact + 1e-12
        assert h.score_mm > winner.score_mm
    rot_err, trans_err = _errors(reg.pose, TRUE_POSE.inverse(), scan)
    assert rot_err < 0.1 and trans_err < 0.01


# --- the subsample ranking must not change the answer ----------------------------------

_FAST: Backend = "igl" if igl_available() else "numpy"


def _dense_cases() -> list[tuple[trimesh.Trimesh, trimesh.Trimesh]]:
    return [
        (
            synthetic.asymmetric_patch(size=30.0, spacing=1.0),
            synthetic.asymmetric_patch(size=30.0, spacing=0.13),
        ),
        (
            synthetic.saddle(half_width=20.0, spacing=1.0),
            synthetic.saddle(half_width=20.0, spacing=0.18),
        ),
        (synthetic.spherical_cap(spacing=0.8), synthetic.spherical_cap(spacing=0.16)),
    ]


@pytest.mark.parametrize("case", range(3), ids=["asymmetric", "saddle", "dome"])
def test_subsample_ranking_agrees_with_the_all_vertex_ranking(case: int) -> None:
    """On the built-in targets (the saddle and the dome are symmetric: tied hypotheses),
    ranking on a subsample picks the hypothesis the all-vertex ranking picks, or one
    tied with it, and the reported pose and mean deviation are the same."""
    target, dense = _dense_cases()[case]
    flat = np.array(dense.vertices)
    flat[:, 2] *= 0.97  # a real shape error, so that ties are not at the noise floor
    scan = _scan_of(
        trimesh.Trimesh(flat, dense.faces, process=False), TRUE_POSE, noise=0.02, seed=8
    )
    # A quarter of the shipped subsample size on a 40-50 k-vertex scan: a stricter test
    # of the same rule than 40 k of 1 M, at a test's cost.
    points = tol.score_subsample // 4
    assert len(scan) > 3 * points
    index = TriangleIndex(target.vertices, target.faces, backend=_FAST)
    args = (scan, dense.faces, target.vertices, target.faces)
    fast = register(*args, index=index, score_points=points)
    full = register(*args, index=index, score_points=len(scan))
    assert all(h.score_points == len(scan) for h in full.hypotheses)
    exact = {i: h.score_mm for i, h in enumerate(full.hypotheses) if not h.score_is_lower_bound}
    best = min(exact.values())
    if fast.winner != full.winner:
        # Only a tie may be broken differently: both are equally good over all vertices.
        assert exact[fast.winner] <= best * (1.0 + tol.hypothesis_tie_fraction)
    else:
        # The same winner is polished the same way: identical numbers.
        assert fast.mean_distance_mm == full.mean_distance_mm
        np.testing.assert_array_equal(fast.pose.rotation, full.pose.rotation)
    assert fast.mean_distance_mm == pytest.approx(
        full.mean_distance_mm, rel=tol.hypothesis_tie_fraction
    )
    assert fast.closest is not None
    np.testing.assert_allclose(
        fast.closest.distance, index.query(fast.pose.apply(scan)).distance, rtol=0, atol=1e-12
    )


def test_tied_poses_go_to_the_first_hypothesis_whatever_the_visiting_order() -> None:
    target = synthetic.spherical_cap(spacing=1.0)
    index = TriangleIndex(target.vertices, target.faces)
    scan = _scan_of(target, Pose.identity(), noise=0.02, seed=9)
    # A quarter turn about the dome's axis is (up to the triangulation) a symmetry.
    turn = Pose(Rotation.from_euler("z", 90.0, degrees=True).as_matrix(), np.zeros(3))
    poses = [Pose.identity(), turn, Pose.identity()]
    ids = np.arange(len(scan))
    probe = subsample(len(scan), 50, 0)
    for order in ([0, 1, 2], [2, 1, 0], [1, 2, 0]):
        scores, winner, _ = score_hypotheses(scan, poses, index, ids, probe, order)
        assert winner == 0, (order, scores)
        assert scores[0][0] == scores[2][0]


def test_a_difference_the_subsample_cannot_resolve_is_scored_on_every_vertex() -> None:
    """Two poses 2 µm apart: a 50-vertex subsample cannot tell them apart (the exact
    fallback must run and pick the true pose); a large subsample can (no fallback)."""
    target = synthetic.asymmetric_patch(size=30.0, spacing=0.5)
    index = TriangleIndex(target.vertices, target.faces)
    scan = _scan_of(target, Pose.identity(), noise=0.02, seed=10)
    shifted = Pose(np.eye(3), np.array([0.0, 0.0, 0.002]))
    probe = subsample(len(scan), 20, 0)
    every = [float(index.query(p.apply(scan)).distance.mean()) for p in (shifted, Pose.identity())]
    assert every[1] < every[0] * (1.0 - 2 * tol.hypothesis_tie_fraction)  # not a tie
    small = subsample(len(scan), 50, 1)
    scores, winner, found = score_hypotheses(scan, [shifted, Pose.identity()], index, small, probe)
    assert winner == 1
    assert [s[2] for s in scores] == [len(scan), len(scan)]
    assert [s[0] for s in scores] == every
    assert set(found) == {0, 1}
    scores, winner, found = score_hypotheses(
        scan, [shifted, Pose.identity()], index, np.arange(len(scan)), probe
    )
    assert winner == 1 and [s[0] for s in scores] == every
