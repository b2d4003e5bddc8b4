"""`evaluate` end to end: known deviations, invariance under rigid motion, the files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image
from scipy.spatial.transform import Rotation

from pmt_lab.evaluation import evaluate, synthetic
from pmt_lab.evaluation.maps import VIEWS, deviation_colors, render_view, write_outputs
from pmt_lab.evaluation.registration import Pose

BASE, HEIGHT = 20.0, 8.0
SPHERE = (BASE**2 + HEIGHT**2) / (2 * HEIGHT)
CENTRE = np.array([0.0, 0.0, HEIGHT - SPHERE])


def _offset_cap(offset: float) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    cap = synthetic.spherical_cap(BASE, HEIGHT, spacing=1.0)
    normal = (cap.vertices - CENTRE) / np.linalg.norm(cap.vertices - CENTRE, axis=1)[:, None]
    return trimesh.Trimesh(cap.vertices + offset * normal, cap.faces, process=False), cap


def test_offset_surface_gives_the_known_deviation() -> None:
    """A cap pushed 0.6 mm out along its normals, measured in place: 0.6 mm everywhere,
    0.6 / diagonal in %, signed positive (the cap's normals point outwards)."""
    scan, cap = _offset_cap(0.6)
    if np.mean(cap.face_normals[:, 2]) < 0:
        cap = trimesh.Trimesh(cap.vertices, cap.faces[:, ::-1], process=False)
    result = evaluate(scan, cap, pose=Pose.identity())
    diag = float(np.linalg.norm(cap.extents))
    np.testing.assert_allclose(result.deviation_mm, 0.6, atol=1e-9)
    np.testing.assert_allclose(result.signed_deviation_mm, 0.6, atol=1e-9)
    assert result.stats.mean_pct == pytest.approx(60.0 / diag)
    assert result.stats.max_mm == pytest.approx(0.6)
    assert result.stats.p95_mm == pytest.approx(0.6)
    assert sum(s.n for s in result.shells) == len(scan.vertices)


def test_registration_does_not_remove_a_change_of_shape() -> None:
    """Moved anywhere, the offset cap (a sphere of radius R + 0.6 mm) is registered at
    least as well as in place (0.6 mm), but its different curvature is not erased: a
    shift along the axis turns the offset into a rim-to-apex mismatch of ~0.1 mm."""
    scan, cap = _offset_cap(0.6)
    moved = scan.copy()
    moved.apply_transform(
        Pose(
            Rotation.from_rotvec([0.4, -1.1, 2.0]).as_matrix(), np.array([30.0, -5.0, 12.0])
        ).matrix()
    )
    result = evaluate(moved, cap)
    assert 0.05 < result.stats.mean_mm < 0.6
    assert result.stats.max_mm > 0.3  # at the rim


@settings(
    max_examples=4, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    rotvec=st.tuples(*[st.floats(-3.0, 3.0)] * 3),
    shift=st.tuples(*[st.floats(-200.0, 200.0)] * 3),
)
def test_result_does_not_depend_on_where_the_scan_lies(rotvec, shift) -> None:
    target = synthetic.asymmetric_patch(size=30.0, spacing=1.5)
    rng = np.random.default_rng(9)
    shape = np.array(target.vertices)
    shape[:, 2] += 0.3 * np.sin(shape[:, 0] / 5.0) + rng.normal(0.0, 0.02, len(shape))
    reference = evaluate(trimesh.Trimesh(shape, target.faces, process=False), target)
    pose = Pose(Rotation.from_rotvec(rotvec).as_matrix(), np.array(shift))
    moved = trimesh.Trimesh(pose.apply(shape), target.faces, process=False)
    result = evaluate(moved, target)
    assert result.stats.mean_mm == pytest.approx(reference.stats.mean_mm, rel=1e-3)
    assert result.stats.max_mm == pytest.approx(reference.stats.max_mm, rel=2e-2)


def test_deterministic_for_a_seed() -> None:
    scan, cap = _offset_cap(0.3)
    a = evaluate(scan, cap, seed=3).as_dict()
    b = evaluate(scan, cap, seed=3).as_dict()
    for d in (a, b):
        d.pop("seconds")
        d.pop("timings")
        d["registration"].pop("seconds")
    assert a == b


def test_files_are_written_and_readable(tmp_path: Path) -> None:
    scan, cap = _offset_cap(0.6)
    result = evaluate(scan, cap, pose=Pose.identity())
    files = write_outputs(result, tmp_path / "out", stem="s1")
    assert set(files) == {"ply", "png", "shells_png", "shells_csv", "json"}
    ply = trimesh.load_mesh(files["ply"], process=False)
    np.testing.assert_allclose(ply.vertices, scan.vertices, atol=1e-5)
    scalars = ply.metadata["_ply_raw"]["vertex"]["data"]
    np.testing.assert_allclose(scalars["scalar_deviation_mm"], 0.6, atol=1e-6)
    assert set(scalars.dtype.names) >= {
        "scalar_deviation_pct",
        "scalar_signed_deviation_mm",
        "scalar_edge_distance_mm",
        "red",
    }
    for key in ("png", "shells_png"):
        with Image.open(files[key]) as im:
            assert im.format == "PNG" and im.width > 300
    lines = Path(files["shells_csv"]).read_text().splitlines()
    assert lines[0] == "from_mm,to_mm,n,mean_deviation_mm,mean_deviation_pct"
    summary = json.loads(Path(files["json"]).read_text())
    assert summary["files"] == files
    assert summary["mean_deviation_mm"] == pytest.approx(0.6)


def test_colour_scale_runs_from_blue_at_zero_to_red_at_five_percent() -> None:
    rgba = deviation_colors([0.0, 5.0, 50.0]).astype(int)
    assert rgba[0, 2] > 100 and rgba[0, 0] < 30  # blue
    assert rgba[1, 0] > 100 and rgba[1, 2] < 30  # red
    np.testing.assert_array_equal(rgba[1], rgba[2])  # clipped above 5 %


def test_renderer_covers_a_flat_disk_and_hides_what_is_behind() -> None:
    disk = synthetic.flat_disk(10.0, spacing=2.0)
    low = np.array(disk.vertices)
    high = low + [0.0, 0.0, 1.0]
    v = np.vstack([low, high])
    f = np.vstack([disk.faces, disk.faces + len(low)])
    values = np.r_[np.zeros(len(low)), np.full(len(high), 5.0)]  # the upper disk is red
    image = render_view(v, f, values, VIEWS["top"], np.zeros(3), scale=10.0, size=240, vmax=5.0)
    centre = image[110:130, 110:130]
    assert (centre[..., 0] > 0.4).all() and (centre[..., 2] < 0.2).all()  # red, no gaps
    r = np.hypot(*np.meshgrid(np.arange(240) - 120, np.arange(240) - 120))
    assert (image[r < 95] < 0.999).any(axis=-1).all()  # the disk is filled
    assert (image[r > 105] == 1.0).all()  # and nothing outside it
