"""
optimize_report.py
------------------

What ``pmt-lab design T --optimize`` writes next to the design: the ``prediction`` and
``optimization`` blocks in design.json, a plot of the objective per iteration
(``optimization.png``) and the predicted film's deviation map on its visible side
(``prediction.png``).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from pmt_lab.morph.optimize import OptimizeResult

logger = logging.getLogger(__name__)


def annotate_report(report_path: Path, result: OptimizeResult) -> None:
    """Add ``prediction`` and ``optimization`` to a written design.json."""
    report: dict[str, Any] = json.loads(report_path.read_text(encoding="utf-8"))
    report["prediction"] = result.prediction.as_dict()
    report["optimization"] = result.optimization_dict()
    report_path.write_text(json.dumps(report, indent=2), encoding="utf-8")


def plot_history(result: OptimizeResult, path: Path) -> Path:
    """Objective and predicted mean deviation per accepted iteration, PNG."""
    from matplotlib.figure import Figure

    rows = result.history
    its = [r["iteration"] for r in rows]
    fig = Figure(figsize=(6.4, 3.6), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    ax.semilogy(its, [max(r["objective"], 1e-12) for r in rows], "o-", label="objective J (%²)")
    ax.set_xlabel("iteration")
    ax.set_ylabel("J, %² of the target diagonal")
    twin = ax.twinx()
    twin.plot(its, [r["mean_deviation_pct"] for r in rows], "s--", color="tab:orange")
    twin.set_ylabel("mean deviation, % (visible side, fixed mesh)", color="tab:orange")
    p = result.prediction
    ax.set_title(
        f"re-meshed prediction: mean {p.mean_deviation_pct:.2f} %, max "
        f"{p.max_deviation_pct:.2f} %, {p.star_flips} flips",
        fontsize=9,
    )
    fig.tight_layout()
    from pmt_lab.evaluation.maps import save_figure

    return save_figure(fig, path)


def write_outputs(result: OptimizeResult, out_dir: Path) -> dict[str, str | None]:
    """Annotate design.json and write the two pictures; returns their paths by role
    (``optimization_plot``, ``prediction_map``; None where it could not be drawn)."""
    annotate_report(out_dir / "design.json", result)
    files: dict[str, str | None] = {
        "optimization_plot": str(plot_history(result, out_dir / "optimization.png"))
    }
    ev = result.evaluation
    files["prediction_map"] = None
    if ev is not None:
        from pmt_lab.evaluation.maps import render_deviation_figure, save_figure

        mesh = ev.scan_mesh
        values = 100.0 * np.asarray(ev.deviation_mm) / float(ev.diagonal_mm)
        fig = render_deviation_figure(
            np.asarray(mesh.vertices),
            np.asarray(mesh.faces),
            values,
            title="predicted film, visible side: deviation from the target",
        )
        files["prediction_map"] = str(save_figure(fig, out_dir / "prediction.png"))
    return files
