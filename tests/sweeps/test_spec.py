"""Sweep specs: validation messages that name the key, points and their content keys."""

from __future__ import annotations

from pathlib import Path

import pytest

from pmt_lab.cli import main
from pmt_lab.errors import BadInputError
from pmt_lab.sweeps.spec import code_version, expand, parse_spec, read_spec

BASE = {"target": "dome", "design": {"rings": 1, "diagonal": 15.0}}


def _spec(**changes: object) -> dict[str, object]:
    data: dict[str, object] = {**BASE, "design": dict(BASE["design"])}  # type: ignore[arg-type]
    data.update(changes)
    return data


@pytest.mark.parametrize(
    ("data", "named"),
    [
        ({"design": {}}, "target"),
        (_spec(colour="red"), "colour"),
        (_spec(sample="lattice"), "sample"),
        (_spec(sample="random"), "samples"),
        (_spec(samples=3), "samples"),
        (_spec(design={"rings": 1, "cell_count": [1, 2]}), "design.cell_count"),
        (_spec(design={"rings": "one"}), "design.rings"),
        (_spec(design={"shrink": [0.4, "x"]}), "design.shrink"),
        (_spec(design={"end_mode": ["joined", "glued"]}), "design.end_mode"),
        (_spec(design={"shrink": {"min": 0.3, "max": 0.4}}), "design.shrink"),
        (_spec(design={"printer": "no-such-printer"}), "design.printer"),
        (_spec(design={"rings": []}), "design.rings"),
        (_spec(model={"rod_modulus": -1.0}), "model.rod_modulus"),
        (_spec(model={"stiffness": 1.0}), "model.stiffness"),
        (_spec(model={"source": "mine"}), "model.source"),
        (
            _spec(sample="random", samples=2, model={"rod_modulus": {"min": 5, "max": 1}}),
            "model.rod_modulus",
        ),
        (_spec(resolution="medium"), "resolution"),
        (_spec(resolution=50.0), "resolution"),
    ],
)
def test_bad_spec_names_the_key(data: dict[str, object], named: str) -> None:
    with pytest.raises(BadInputError, match=named.replace(".", r"\.")):
        parse_spec(data)


def test_bad_spec_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text('target = "dome"\n[design]\nshrnk = [0.4, 0.45]\n', encoding="utf-8")
    assert main(["sweep", str(spec), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "design.shrnk: unknown design parameter" in captured.err
    (tmp_path / "broken.toml").write_text("target = \n", encoding="utf-8")
    assert main(["sweep", str(tmp_path / "broken.toml")]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_mesh_file_target_is_checked(tmp_path: Path) -> None:
    with pytest.raises(BadInputError, match="neither a built-in target"):
        expand(parse_spec({"target": "nothing.stl"}), tmp_path)
    with pytest.raises(BadInputError, match="design: --rings and --diagonal"):
        (tmp_path / "t.stl").write_bytes(b"solid t\nendsolid t\n")
        expand(parse_spec({"target": "t.stl", "design": {"rings": 1}}), tmp_path)


def test_grid_points_and_keys(tmp_path: Path) -> None:
    points = expand(
        parse_spec(_spec(design={"rings": 1, "shrink": [0.4, 0.45], "rod_width": [0.3, 0.35]})),
        tmp_path,
    )
    assert len(points) == 4
    assert [p.swept for p in points][:2] == [
        {"design.shrink": 0.4, "design.rod_width": 0.3},
        {"design.shrink": 0.4, "design.rod_width": 0.35},
    ]
    assert len({p.key for p in points}) == 4
    # a value written out and the same value left to its default are one point
    explicit = expand(
        parse_spec(_spec(design={"rings": 1, "shrink": 0.45, "end_mode": "joined"})), tmp_path
    )
    implicit = expand(parse_spec(_spec(design={"rings": 1, "shrink": 0.45})), tmp_path)
    assert explicit[0].key == implicit[0].key
    # the model is part of the key; an int and a float of one value are one point
    a = expand(parse_spec(_spec(model={"rod_modulus": 700})), tmp_path)[0]
    b = expand(parse_spec(_spec(model={"rod_modulus": 700.0})), tmp_path)[0]
    c = expand(parse_spec(_spec(model={"rod_modulus": 701.0})), tmp_path)[0]
    assert a.key == b.key != c.key
    assert a.model["rod_modulus"] == 700.0 and a.model["source"] == "sweep"


def test_random_sample_is_seeded(tmp_path: Path) -> None:
    data = _spec(
        sample="random",
        samples=5,
        seed=3,
        design={"rings": 1, "shrink": {"min": 0.35, "max": 0.48}, "end_mode": ["joined", "gapped"]},
        model={"membrane_modulus": {"min": 0.2, "max": 0.6, "log": True}},
    )
    first = expand(parse_spec(data), tmp_path)
    again = expand(parse_spec(data), tmp_path)
    other = expand(parse_spec({**data, "seed": 4}), tmp_path)
    assert [p.key for p in first] == [p.key for p in again]
    assert [p.key for p in first] != [p.key for p in other]
    for p in first:
        assert 0.35 <= p.design["shrink"] <= 0.48
        assert 0.2 <= p.model["membrane_modulus"] <= 0.6
        assert p.design["end_mode"] in ("joined", "gapped")


def test_code_version_names_the_package_and_its_sources() -> None:
    import pmt_lab

    version = code_version()
    assert version.startswith(f"{pmt_lab.__version__}+")
    assert len(version.split("+", 1)[1]) == 12


def test_shipped_example_is_valid() -> None:
    spec, folder = read_spec(Path(__file__).parents[2] / "examples" / "sweep-small.toml")
    points = expand(spec, folder)
    assert len(points) == 6
    assert spec.name == "sweep-small"
