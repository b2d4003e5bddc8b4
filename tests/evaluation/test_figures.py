"""Figure 3 layout and the deviation table, from results passed in."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from pmt_lab.evaluation import EvaluationResult, evaluate, synthetic
from pmt_lab.evaluation.figures import (
    DeviationRow,
    deviation_table,
    format_table,
    sample_figure,
    sample_table_row,
)
from pmt_lab.evaluation.maps import save_figure


def _result() -> tuple[trimesh.Trimesh, EvaluationResult]:
    target = synthetic.spherical_cap(20.0, 8.0, spacing=1.0)
    v = np.array(target.vertices)
    v[:, 2] = 0.9 * v[:, 2] + 0.2 * np.sin(v[:, 0] / 3.0)
    return target, evaluate(trimesh.Trimesh(v, target.faces, process=False), target)


def test_sample_figure_png_and_pdf(tmp_path: Path) -> None:
    target, result = _result()
    origamized = synthetic.spherical_cap(20.0, 8.0, spacing=4.0)
    yy, xx = np.mgrid[0:300, 0:300]
    pattern = ((xx // 15 + yy // 15) % 2 == 0) & (np.hypot(xx - 150, yy - 150) < 140)
    row = DeviationRow.from_result("S-007", "dome", "full", result)
    fig = sample_figure(target, origamized, pattern, result, title="S-007 dome, full", row=row)
    png = save_figure(fig, tmp_path / "s007.png")
    pdf = save_figure(fig, tmp_path / "s007.pdf")
    with Image.open(png) as im:
        assert im.width > 1000
    assert pdf.read_bytes().startswith(b"%PDF")


def test_deviation_table() -> None:
    _, result = _result()
    row = DeviationRow.from_result("S-1", "dome", "none", result)
    table = deviation_table([row, row], shells=3)
    assert table[0][:3] == ["sample", "target", "perimeter"]
    assert table[0][-1] == "4-6 mm (%)"
    assert len(table) == 3 and table[1][3] == f"{result.stats.mean_mm:.2f}"
    text = format_table(table)
    assert text.splitlines()[1].startswith("--")
    assert sample_table_row(row)["mean_deviation_pct"] == result.stats.mean_pct
