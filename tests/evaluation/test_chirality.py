"""The mirror-image check: a film folded onto its mirror branch is called so.

An asymmetric target scanned as its mirror image must report ``mirrored: true`` (its
reflection fits exactly, although the best rotation scores a deceptively fair deviation);
the same target scanned as it is, false; the built-in targets, which have mirror
symmetries, never claim a mirror, mirrored or not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from pmt_lab.cli import main
from pmt_lab.commands.evaluate_cmd import _print_summary
from pmt_lab.design.targets import BUILTIN_TARGETS, builtin_mesh
from pmt_lab.evaluation import evaluate, synthetic
from pmt_lab.evaluation.chirality import is_clearly_better
from pmt_lab.evaluation.registration import Pose
from pmt_lab.evaluation.tolerances import tol

POSE = Pose(Rotation.from_rotvec([0.4, -0.2, 0.9]).as_matrix(), np.array([3.0, -4.0, 2.0]))


def _scan(target: trimesh.Trimesh, mirror: bool, seed: int, noise: float = 0.03) -> trimesh.Trimesh:
    """The target, mirrored or not, with scanner noise (mm), in another pose."""
    v = np.array(target.vertices, dtype=np.float64)
    f = np.array(target.faces)
    if mirror:
        v[:, 0] *= -1.0
        f = f[:, ::-1]
    v += np.random.default_rng(seed).normal(0.0, noise, v.shape)
    return trimesh.Trimesh(POSE.apply(v), f, process=False)


@pytest.fixture(scope="module")
def lopsided() -> trimesh.Trimesh:
    return synthetic.asymmetric_patch(50.0, 1.5)


def test_a_mirrored_scan_of_an_asymmetric_target_is_mirrored(lopsided: trimesh.Trimesh) -> None:
    result = evaluate(_scan(lopsided, True, 1), lopsided)
    c = result.chirality
    assert c is not None and c.mirrored
    # The rotation's best is a deceptively fair score; the reflection fits to the noise.
    assert 0.002 * result.diagonal_mm < result.stats.mean_mm < 0.02 * result.diagonal_mm
    assert c.mirror_mean_deviation_mm < 0.05
    assert c.direct_mean_deviation_mm == pytest.approx(result.stats.mean_mm)
    assert c.warning() is not None and "MIRRORED?" in c.warning()  # type: ignore[operator]
    payload = result.as_dict()["chirality"]
    assert payload["mirrored"] is True
    assert payload["mirror_mean_deviation_mm"] == pytest.approx(c.mirror_mean_deviation_mm)
    reflection = np.asarray(payload["mirror_pose"]["reflection"])
    assert np.linalg.det(reflection) == pytest.approx(-1.0)


def test_the_unmirrored_scan_is_not(lopsided: trimesh.Trimesh) -> None:
    result = evaluate(_scan(lopsided, False, 2), lopsided)
    c = result.chirality
    assert c is not None and not c.mirrored
    assert c.mirror_mean_deviation_mm > 5 * result.stats.mean_mm
    assert c.warning() is None


@pytest.mark.parametrize("name", BUILTIN_TARGETS)
@pytest.mark.parametrize("mirror", [False, True])
def test_builtin_symmetric_targets_never_claim_a_mirror(name: str, mirror: bool) -> None:
    target = builtin_mesh(name)
    result = evaluate(_scan(target, mirror, 3), target)
    c = result.chirality
    assert c is not None and not c.mirrored
    # The mirror image of a target with a mirror symmetry is the target: equal fits.
    assert c.mirror_mean_deviation_mm == pytest.approx(c.direct_mean_deviation_mm, rel=0.2)


def test_the_clearly_better_rule() -> None:
    diagonal = 60.0
    gain = tol.mirror_min_gain_fraction * diagonal  # 0.12 mm
    assert is_clearly_better(0.02, 0.30, diagonal)
    assert not is_clearly_better(0.20, 0.30, diagonal)  # ratio 0.67: not clearly better
    assert not is_clearly_better(1e-7, 1e-6, diagonal)  # both exact: no verdict
    assert not is_clearly_better(0.0, 0.9 * gain, diagonal)  # gain below 0.2 % of diagonal
    assert is_clearly_better(0.0, 1.01 * gain, diagonal)


def test_a_given_pose_skips_the_check(lopsided: trimesh.Trimesh) -> None:
    result = evaluate(_scan(lopsided, False, 4), lopsided, pose=POSE.inverse())
    assert result.chirality is None
    assert result.as_dict()["chirality"] is None


def test_cli_json_and_warning(
    lopsided: trimesh.Trimesh, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "lopsided.ply"
    lopsided.export(str(target))
    scan = tmp_path / "mirrored.stl"
    _scan(lopsided, True, 5).export(str(scan))
    args = ["evaluate", str(scan), str(target), "--out", str(tmp_path / "o")]
    assert main([*args, "--json"]) == 0
    captured = capsys.readouterr()
    payload = json.loads(captured.out)
    assert payload["chirality"]["mirrored"] is True
    assert set(payload["chirality"]) >= {"mirrored", "mirror_mean_deviation_mm"}
    assert "warning: MIRRORED?" in captured.err
    _print_summary(payload)  # the text summary of the same object (without a second run)
    assert "mirror    MIRRORED?" in capsys.readouterr().out


def test_stored_evaluation_keeps_the_verdict_and_the_sample_panel_marks_it(
    lopsided: trimesh.Trimesh, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sqlalchemy import select

    from pmt_lab.config import load_settings
    from pmt_lab.db import open_database
    from pmt_lab.db.models import Evaluation, Sample
    from pmt_lab.tui.screens.samples import sample_history

    url = f"sqlite:///{tmp_path / 'lab.sqlite'}"
    assert main(["batches", "create", "PF-1", "--db", url]) == 0
    assert main(["samples", "create", "--batch", "PF-1", "S-01", "--db", url]) == 0
    target = tmp_path / "lopsided.ply"
    lopsided.export(str(target))
    scan = tmp_path / "mirrored.stl"
    _scan(lopsided, True, 6).export(str(scan))
    code = main(
        ["evaluate", str(scan), str(target), "--sample", "S-01", "--db", url]
        + ["--out", str(tmp_path / "o"), "--json"]
    )
    assert code == 0
    capsys.readouterr()
    db = open_database(load_settings(None, {"database.url": url}).settings)
    try:
        with db.read() as session:
            row = session.scalars(select(Evaluation)).one()
            assert row.chirality is not None and row.chirality["mirrored"] is True
            sample = session.scalars(select(Sample).where(Sample.label == "S-01")).one()
            assert "MIRRORED?" in sample_history(session, sample.id)
    finally:
        db.dispose()
    assert main(["report", "deviations", "--db", url]) == 0
    assert "S-01 MIRRORED?" in capsys.readouterr().out
