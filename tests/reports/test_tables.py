"""Table 1 and Table 2 through the CLI on synthetic data drawn around the paper's Table 1."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from pmt_lab.cli import main
from pmt_lab.reports.tables import Summary, table2

# Paper Table 1 (mm) means and SDs for steps 1..6, irr and non (steps 3, 4: irr only).
STEP1 = {"irr": (20.3, 0.4), "non": (19.8, 0.5)}
SWELLING, SHRINK_IRR, SHRINK_NON = 1.70, 0.963, 0.644


def _synthetic_csv(path: Path, n: int = 20, seed: int = 7) -> None:
    """Per-specimen lengths whose ratios scatter around Table 2 (≈1 % relative SD)."""
    rng = np.random.default_rng(seed)
    lines = ["sample,step,region,quantity,value,unit"]
    for i in range(1, n + 1):
        label = f"S-{i:02d}"
        values: dict[tuple[int, str], float] = {}
        for region in ("irr", "non"):
            mean, sd = STEP1[region]
            l1 = rng.normal(mean, sd)
            l2 = l1 * SWELLING * rng.normal(1, 0.01)
            shrink = SHRINK_IRR if region == "irr" else SHRINK_NON
            values[(1, region)], values[(2, region)] = l1, l2
            values[(6, region)] = l2 * shrink * rng.normal(1, 0.01)
            values[(5, region)] = l2 * rng.normal(1.07, 0.02)
        values[(3, "irr")] = values[(2, "irr")] * rng.normal(1, 0.005)
        values[(4, "irr")] = values[(2, "irr")] * rng.normal(0.98, 0.005)
        for (step, region), value in sorted(values.items()):
            lines.append(f"{label},{step},{region},length,{value:.3f},mm")
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def loaded(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'st.sqlite'}"
    assert main(["batches", "create", "PF-1", "--db", url]) == 0
    _synthetic_csv(tmp_path / "table1.csv")
    assert (
        main(
            [
                "measurements",
                "import",
                str(tmp_path / "table1.csv"),
                "--db",
                url,
                "--create-in",
                "PF-1",
            ]
        )
        == 0
    )
    return url


def test_table2_json_reproduces_the_paper(loaded: str, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(["report", "table2", "--db", loaded, "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for region in ("irr", "non"):
        assert out["swelling_ratio"][region]["mean"] == pytest.approx(1.70, abs=0.01)
        assert out["swelling_ratio"][region]["n"] == 20
        assert out["swelling_ratio"][region]["sd"] > 0
    assert out["shrinkage_ratio"]["irr"]["mean"] == pytest.approx(0.963, abs=0.01)
    assert out["shrinkage_ratio"]["non"]["mean"] == pytest.approx(0.644, abs=0.01)
    assert out["strain_differential"]["mean"] == pytest.approx(0.50, abs=0.01)
    assert set(out["strain_differential"]) == {"mean", "sd", "n"}


def test_table1_text_is_readable_with_units(loaded: str, capsys) -> None:
    capsys.readouterr()
    assert main(["report", "table1", "--db", loaded]) == 0
    text = capsys.readouterr().out
    assert "length (mm)" in text and "mean ± SD" in text
    line1 = next(line for line in text.splitlines() if line.startswith("1 initial"))
    assert "(n=20)" in line1 and "20." in line1
    line3 = next(line for line in text.splitlines() if line.startswith("3 before UV"))
    assert line3.rstrip().endswith("—")  # no unexposed readings at step 3


def test_csv_and_json_formats_agree(loaded: str, capsys) -> None:
    capsys.readouterr()
    assert main(["report", "table1", "--db", loaded, "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(rows) == 12 and rows[0].keys() == {
        "step",
        "name",
        "region",
        "mean",
        "sd",
        "n",
        "unit",
    }
    assert main(["report", "table1", "--db", loaded, "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    first = data["steps"][0]["irr"]
    assert float(rows[0]["mean"]) == pytest.approx(first["mean"])
    assert int(rows[0]["n"]) == first["n"] == 20
    assert main(["report", "table2", "--db", loaded, "--format", "csv"]) == 0
    t2 = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [r["ratio"] for r in t2] == ["swelling_ratio"] * 2 + ["shrinkage_ratio"] * 2 + [
        "strain_differential"
    ]


def test_ratios_are_per_specimen_not_of_means() -> None:
    values = {"a": {(2, "irr"): 30.0, (1, "irr"): 10.0}, "b": {(2, "irr"): 20.0, (1, "irr"): 20.0}}
    t = table2(values)
    assert t.swelling_ratio["irr"].mean == pytest.approx(2.0)  # (3 + 1) / 2, not 50 / 30
    assert t.swelling_ratio["non"] == Summary(None, None, 0)


def test_empty_database_reports_dashes(tmp_path: Path, capsys) -> None:
    url = f"sqlite:///{tmp_path / 'empty.sqlite'}"
    assert main(["report", "table2", "--db", url, "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["strain_differential"] == {"mean": None, "sd": None, "n": 0}


def test_deviation_report_on_an_empty_database(tmp_path: Path, capsys) -> None:
    url = f"sqlite:///{tmp_path / 'empty.sqlite'}"
    assert main(["report", "deviations", "--db", url]) == 0
    assert capsys.readouterr().out.strip() == "no evaluated scans yet"
    assert main(["report", "deviations", "--db", url, "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"specimens": []}
