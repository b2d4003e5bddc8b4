"""FOLD / SVG / PNG / design.json exports and the ``pmt-lab design`` command."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from pmt_lab.cli import main
from pmt_lab.design.exports import fold_dict, validate_fold, write_all
from pmt_lab.design.targets import hex_disk
from pmt_lab.drivers.printer.anycubic import read_photon
from pmt_lab.printers import get_profile
from tests.design.helpers import small_design


def test_fold_validates_and_matches_the_design() -> None:
    d = small_design("gyroid", "partial")
    fold = fold_dict(d)
    assert validate_fold(fold) == []
    assert fold["file_spec"] == 1.2
    assert fold["frame_classes"] == ["creasePattern"]
    folded = fold["file_frames"][0]
    assert folded["frame_parent"] == 0 and folded["frame_inherit"] is True
    assert np.asarray(folded["vertices_coords"]).shape == (len(d.tessellation.vertices), 3)
    # assignment and fold-angle sign agree on every edge; rods are the mountains
    for a, angle, mat in zip(
        fold["edges_assignment"], fold["edges_foldAngle"], fold["edges_pmt:material"], strict=True
    ):
        assert (a == "M") == (angle < 0)
        assert (a == "V") == (angle > 0)
        if a == "M":
            assert mat == "rod"
        if a == "V":
            assert mat == "membrane"
    assert fold["frame_pmt:shrink"]["membrane"] == 0.644
    # Origami Simulator's importer refuses a FOLD file without these four keys
    assert {"vertices_coords", "edges_vertices", "edges_assignment", "faces_vertices"} <= set(fold)
    assert all(len(f) == 3 for f in fold["faces_vertices"])  # already triangulated
    assert len(fold["edges_pmt:rodFraction"]) == len(fold["edges_vertices"])


def test_fold_validator_finds_problems() -> None:
    fold = fold_dict(small_design("dome"))
    bad = dict(fold)
    bad["faces_vertices"] = [f[::-1] for f in fold["faces_vertices"]]
    assert any("counter-clockwise" in p for p in validate_fold(bad))
    bad = dict(fold)
    bad["edges_foldAngle"] = [-a for a in fold["edges_foldAngle"]]
    assert any("disagrees" in p for p in validate_fold(bad))


def test_write_all_files(tmp_path: Path) -> None:
    d = small_design("saddle", "full")
    written = write_all(d, tmp_path, exposure=86.0)
    job = read_photon(Path(str(written["job"])).read_bytes())
    profile = get_profile("photon-mono-2")
    assert profile.from_file_grid(job.layer_image(0)).astype(bool).tolist() == (
        d.raster.pixels.tolist()
    )  # the LCD shows exactly the design's bitmap
    assert job.layers[0].exposure_time == 86.0 and Path(str(written["job"])).suffix == ".pm3n"
    files = {k: str(v) for k, v in written.items() if v is not None}
    with Image.open(files["png"]) as png:
        assert png.mode == "1"
        assert png.info["dpi"][0] == pytest.approx(25.4 / 0.035, rel=1e-3)
    svg = ET.parse(files["svg"]).getroot()
    ids = {g.get("id") for g in svg.iter("{http://www.w3.org/2000/svg}g")}
    assert {"rods", "mountains", "valleys", "dimensions"} <= ids
    assert svg.get("width", "").endswith("mm")
    report = json.loads(Path(files["report"]).read_text())
    assert report["shrink_ratios"] == {
        "membrane": 0.644,
        "rod": 0.963,
        "swelling": 1.7,
        "source": "paper",
        "note": "",
    }
    assert report["solver"]["developability_residual_rad"] < 1e-9
    assert report["polygon_spread_ratio"] <= report["budget_ratio_limit"]
    assert 0 < report["rod_area_fraction"] < 1
    assert report["raster"]["ring_closed"] is True
    assert "numpy" in report["versions"]
    fold = json.loads(Path(files["fold"]).read_text())
    assert validate_fold(fold) == []


def test_cli_design_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["design", "saddle", "--rings", "2", "--out", str(tmp_path), "--json"])
    assert code == 0
    out, err = capsys.readouterr()
    payload = json.loads(out)
    assert {
        "target",
        "perimeter",
        "printer",
        "pattern_size_mm",
        "solver",
        "files",
        "seconds",
    } <= set(payload)
    assert payload["printer"] == "photon-mono-2"
    assert payload["perimeter_method"] == "solve" and payload["perimeter_fallback"] is None
    assert payload["solver"]["developability_residual_rad"] < 1e-9
    assert set(payload["files"]) == {"png", "fold", "svg", "job", "report"}
    for key in ("png", "fold", "svg", "job", "report"):
        assert Path(payload["files"][key]).is_file()
    assert "design:" in err  # progress on stderr


def _mesh_file(tmp_path: Path, scale: float, name: str, drop_centre: bool = False) -> Path:
    vertices, faces = hex_disk(2)
    vertices = vertices * scale
    vertices[:, 2] = 0.03 * vertices[:, 0] ** 2 / scale
    if drop_centre:
        centre = int(np.argmin(np.linalg.norm(vertices, axis=1)))
        faces = faces[~np.any(faces == centre, axis=1)]
    path = tmp_path / name
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    return path


def test_cli_designs_from_a_mesh_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mesh = _mesh_file(tmp_path, 9.0, "patch.stl")
    code = main(["design", str(mesh), "--out", str(tmp_path / "out"), "--json"])
    assert code == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["target"] == "patch.stl"


@pytest.mark.parametrize(
    ("scale", "name", "drop", "message"),
    [
        (0.009, "metres.stl", False, "looks like metres"),
        (9.0, "holed.ply", True, "hole"),
        (60.0, "huge.stl", False, "larger than the photon-mono-2 panel"),
    ],
)
def test_cli_bad_meshes_exit_2(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    scale: float,
    name: str,
    drop: bool,
    message: str,
) -> None:
    mesh = _mesh_file(tmp_path, scale, name, drop)
    code = main(["design", str(mesh), "--out", str(tmp_path / "out"), "--json"])
    assert code == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert message in err


def test_cli_partial_centre_gapped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["design", "gyroid", "--rings", "2", "--perimeter", "partial", "--end-mode", "gapped"]
    args += ["--partial-placement", "centre", "--out", str(tmp_path), "--json"]
    assert main(args) == 0
    payload = json.loads(capsys.readouterr().out)
    report = json.loads(Path(payload["files"]["report"]).read_text())
    assert report["parameters"]["partial_placement"] == "centre"
    assert report["parameters"]["end_mode"] == "gapped"
    assert report["raster"]["components"] == report["raster"]["expected_components"] > 1


def test_cli_rejects_an_unknown_perimeter(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["design", "dome", "--perimeter", "half"])
    assert exc.value.code == 2


def test_truncated_design_exports_flat_cap_edges(tmp_path: Path) -> None:
    from pmt_lab.design.pipeline import DesignParameters, design
    from tests.design.helpers import small_target

    d = design(
        small_target("saddle"), DesignParameters(truncate=0.2, twist_deg=15.0, apex_offset=0.45)
    )
    fold = fold_dict(d)
    assert validate_fold(fold) == []
    flat = [a for a in fold["edges_assignment"] if a == "F"]
    assert flat and all(
        t == 0
        for a, t in zip(fold["edges_assignment"], fold["edges_foldAngle"], strict=True)
        if a == "F"
    )
    files = write_all(d, tmp_path)
    report = json.loads(Path(str(files["report"])).read_text())
    assert report["parameters"]["truncate"] == 0.2
    assert report["budget_ok"] == (report["polygon_spread_ratio"] <= report["budget_ratio_limit"])
