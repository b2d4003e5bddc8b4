"""
figures.py
----------
Paper-ready figures and tables from evaluation results passed in.

`sample_figure` lays out one sample the way the paper's Figure 3 does: input mesh,
origamized mesh, irradiation pattern, scanned film with its deviation map, plus the
sample's Table 1 row underneath. `deviation_table` builds the supplementary-style table
of ``report deviations``. The report commands (which read the sample database) call
these; nothing here reads a database or a file, and nothing prints.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from pmt_lab.evaluation.maps import COLORMAP, VIEWS, render_view
from pmt_lab.evaluation.tolerances import tol

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from pmt_lab.evaluation.pipeline import EvaluationResult


@dataclass(frozen=True)
class DeviationRow:
    """One specimen of the deviation table.

    Attributes
    ----------
    sample : str
      Sample id or label.
    target : str
      Target name (dome, saddle, gyroid or a file).
    perimeter : str
      Perimeter treatment: none, partial or full.
    mean_mm, mean_pct, max_mm, max_pct : float
      Deviation, mm and % of the target diagonal.
    shells_pct : tuple of float or None
      Mean deviation per 2 mm edge shell, %, rim first.
    """

    sample: str
    target: str
    perimeter: str
    mean_mm: float
    mean_pct: float
    max_mm: float
    max_pct: float
    shells_pct: tuple[float | None, ...]

    @classmethod
    def from_result(
        cls, sample: str, target: str, perimeter: str, result: EvaluationResult
    ) -> DeviationRow:
        """The row of one evaluated specimen."""
        s = result.stats
        return cls(
            sample,
            target,
            perimeter,
            s.mean_mm,
            s.mean_pct,
            s.max_mm,
            s.max_pct,
            tuple(sh.mean_deviation_pct for sh in result.shells),
        )


def deviation_table(rows: Sequence[DeviationRow], shells: int = 5) -> list[list[str]]:
    """The per-specimen deviation table as text cells, header first.

    Parameters
    ----------
    rows : sequence of DeviationRow
      One per specimen.
    shells : int
      Edge shells shown (rim first); the rest are summarised by the mean.

    Returns
    -------
    table : list of list of str
      Header row then one row per specimen, numbers formatted as in a paper.
    """
    width = tol.shell_width
    head = ["sample", "target", "perimeter", "mean (mm)", "mean (%)", "max (mm)", "max (%)"]
    head += [f"{i * width:g}-{(i + 1) * width:g} mm (%)" for i in range(shells)]
    table = [head]
    for r in rows:
        cells = [r.sample, r.target, r.perimeter]
        cells += [f"{r.mean_mm:.2f}", f"{r.mean_pct:.1f}", f"{r.max_mm:.2f}", f"{r.max_pct:.1f}"]
        for i in range(shells):
            value = r.shells_pct[i] if i < len(r.shells_pct) else None
            cells.append("–" if value is None else f"{value:.1f}")
        table.append(cells)
    return table


def format_table(table: Sequence[Sequence[str]]) -> str:
    """Plain-text table with aligned columns (for a terminal or a lab notebook)."""
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    lines = ["  ".join(cell.rjust(w) for cell, w in zip(row, widths, strict=True)) for row in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _mesh_panel(ax: Axes, mesh: trimesh.Trimesh, view: str, title: str, size: int) -> None:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    center = (v.max(axis=0) + v.min(axis=0)) / 2.0
    radius = float(np.linalg.norm(v - center, axis=1).max())
    shade = np.full(len(v), 0.62)
    image = render_view(
        v, mesh.faces, shade, VIEWS[view], center, 0.95 * size / (2 * radius), size, 1.0, "Greys"
    )
    ax.imshow(image, interpolation="nearest")
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()


def _missing_panel(ax: Axes, title: str, why: str) -> None:
    ax.text(0.5, 0.5, why, ha="center", va="center", fontsize=9, wrap=True)
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()


def sample_figure(
    input_mesh: trimesh.Trimesh,
    origamized_mesh: trimesh.Trimesh | None,
    pattern: ArrayLike | None,
    result: EvaluationResult,
    title: str = "",
    row: DeviationRow | None = None,
    view: str = "oblique",
    size: int = 420,
    table1: Sequence[Sequence[str]] | None = None,
) -> Figure:
    """One sample in the paper's Figure 3 layout, with its Table 1 row.

    Panels: (a) input (target) mesh, (b) origamized mesh, (c) irradiation pattern
    (white = exposed), (d) scanned film coloured by deviation, 0 % blue → 5 % red.

    Parameters
    ----------
    input_mesh : trimesh.Trimesh
      The target surface, mm.
    origamized_mesh : trimesh.Trimesh or None
      The tessellated (origamized) target, mm; ``None`` when no design is known (the
      panel says so).
    pattern : (h, w) bool or uint8, or None
      The irradiation bitmap as sent to the printer; ``None`` when no design is known.
    result : EvaluationResult
      The evaluation of the sample's scan.
    title : str
      Figure title (sample id and design).
    row : DeviationRow, optional
      Printed beneath the panels as the sample's table row.
    view : str
      View of the 3D panels (a name from `maps.VIEWS`).
    size : int
      Pixels per 3D panel.
    table1 : sequence of sequence of str, optional
      The sample's Table 1 row as text cells, header first (e.g. one column per step),
      printed beneath the deviation row.

    Returns
    -------
    figure : matplotlib.figure.Figure
      Save it with `maps.save_figure` as PNG or PDF.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    tables = [t for t in (row is not None, table1 is not None) if t]
    height = 4.2 + 0.8 * len(tables)
    fig = Figure(figsize=(13.0, height), dpi=150, layout="constrained")
    grid = fig.add_gridspec(1 + len(tables), 4, height_ratios=[5] + [1] * len(tables))
    axes = [fig.add_subplot(grid[0, i]) for i in range(4)]
    _mesh_panel(axes[0], input_mesh, view, "(a) input mesh", size)
    if origamized_mesh is None:
        _missing_panel(axes[1], "(b) origamized mesh", "no design stored")
    else:
        _mesh_panel(axes[1], origamized_mesh, view, "(b) origamized mesh", size)
    if pattern is None:
        _missing_panel(axes[2], "(c) irradiation pattern", "no design stored")
    else:
        bitmap = np.asanyarray(pattern)
        axes[2].imshow(bitmap.astype(np.float64), cmap="gray", interpolation="nearest")
        axes[2].set_title("(c) irradiation pattern", fontsize=9)
        axes[2].set_axis_off()
    scan = result.scan_mesh
    v = np.asarray(scan.vertices, dtype=np.float64)
    t = np.asarray(result.target_mesh.vertices, dtype=np.float64)
    center = (t.max(axis=0) + t.min(axis=0)) / 2.0
    radius = float(np.linalg.norm(v - center, axis=1).max())
    top = 100.0 * tol.map_max_fraction
    pct = 100.0 * result.deviation_mm / result.diagonal_mm
    image = render_view(
        v, scan.faces, pct, VIEWS[view], center, 0.95 * size / (2 * radius), size, top
    )
    axes[3].imshow(image, interpolation="nearest")
    axes[3].set_title(
        f"(d) scanned film: mean {result.stats.mean_pct:.1f} %, max {result.stats.max_pct:.1f} %",
        fontsize=9,
    )
    axes[3].set_axis_off()
    bar = fig.colorbar(
        ScalarMappable(norm=Normalize(0.0, top), cmap=COLORMAP),
        ax=axes[3],
        shrink=0.8,
        extend="max",
    )
    bar.set_label("deviation (% of diagonal)", fontsize=8)
    line = 1
    if row is not None:
        text_ax = fig.add_subplot(grid[line, :])
        text_ax.set_axis_off()
        cells = deviation_table([row], shells=5)
        text_ax.table(cellText=cells[1:], colLabels=cells[0], loc="center", fontsize=8)
        line += 1
    if table1 is not None:
        t1_ax = fig.add_subplot(grid[line, :])
        t1_ax.set_axis_off()
        t1 = [list(r) for r in table1]
        t1_ax.table(cellText=t1[1:], colLabels=t1[0], loc="center", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def sample_table_row(row: DeviationRow) -> dict[str, Any]:
    """A table row as plain JSON (for CSV/JSON exports of the report)."""
    return {
        "sample": row.sample,
        "target": row.target,
        "perimeter": row.perimeter,
        "mean_deviation_mm": row.mean_mm,
        "mean_deviation_pct": row.mean_pct,
        "max_deviation_mm": row.max_mm,
        "max_deviation_pct": row.max_pct,
        "shells_pct": list(row.shells_pct),
    }
