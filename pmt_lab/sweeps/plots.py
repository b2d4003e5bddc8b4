"""
plots.py
--------

PNG plots of a sweep's results: predicted mean deviation against each swept parameter,
and for each pair of swept parameters a pairwise view (the points at their two values,
coloured by deviation; failed points drawn as crosses).
"""

from __future__ import annotations

import itertools
import logging
from pathlib import Path

import numpy as np
import pandas as pd

logger = logging.getLogger(__name__)

#: Most pairwise views drawn (the first swept parameters' pairs).
MAX_PAIRS = 6


def _label(column: str) -> str:
    from pmt_lab.morph.material import MaterialModel

    group, name = column.split(".", 1)
    unit = ""
    if group == "model":
        unit = MaterialModel.units().get(name, "")
    elif name in ("rod_width", "end_gap", "diagonal", "cell_size", "remesh"):
        unit = "mm"
    elif name == "twist":
        unit = "degrees"
    return f"{name} ({unit})" if unit and unit != "1" else name


def _axis_values(series: pd.Series) -> tuple[np.ndarray, list[str] | None]:
    """Numeric positions of a column's values, and tick labels for a categorical one."""
    numeric = pd.to_numeric(series, errors="coerce")
    if numeric.notna().all() and series.map(lambda v: not isinstance(v, bool | str)).all():
        return numeric.to_numpy(dtype=float), None
    labels = sorted({str(v) for v in series})
    index = {label: i for i, label in enumerate(labels)}
    return np.array([index[str(v)] for v in series], dtype=float), labels


def write_plots(table: pd.DataFrame, swept: list[str], out_dir: Path) -> dict[str, str]:
    """Write the plots into ``out_dir``; return their paths by name.

    Parameters
    ----------
    table
        The results table (:func:`pmt_lab.sweeps.runner.results_table`).
    swept
        Its swept columns.
    out_dir
        Folder for ``deviation_vs_<name>.png`` and ``deviation_<a>__<b>.png``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, str] = {}
    ok = table["status"] == "ok"
    deviation = table["mean_deviation_pct"].to_numpy(dtype=float)
    for column in swept:
        x, labels = _axis_values(table[column])
        fig, ax = plt.subplots(figsize=(5.0, 3.6), dpi=110)
        ax.plot(x[ok], deviation[ok], "o", color="tab:blue", label="predicted")
        if (~ok).any():
            low = np.nanmin(deviation[ok]) if ok.any() else 0.0
            ax.plot(x[~ok], np.full(int((~ok).sum()), low), "x", color="tab:red", label="failed")
            ax.legend(loc="best", fontsize=8)
        if labels is not None:
            ax.set_xticks(range(len(labels)), labels)
        ax.set_xlabel(_label(column))
        ax.set_ylabel("mean deviation (% of diagonal)")
        ax.set_title(f"deviation vs {column.split('.', 1)[1]}", fontsize=10)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        name = column.split(".", 1)[1]
        path = out_dir / f"deviation_vs_{name}.png"
        fig.savefig(path)
        plt.close(fig)
        written[f"vs_{name}"] = str(path)
    for a, b in itertools.islice(itertools.combinations(swept, 2), MAX_PAIRS):
        xa, la = _axis_values(table[a])
        xb, lb = _axis_values(table[b])
        fig, ax = plt.subplots(figsize=(5.4, 4.2), dpi=110)
        if ok.any():
            shown = ax.scatter(
                xa[ok], xb[ok], c=deviation[ok], cmap="viridis_r", s=60, edgecolors="k"
            )
            fig.colorbar(shown, ax=ax, label="mean deviation (% of diagonal)")
        if (~ok).any():
            ax.plot(xa[~ok], xb[~ok], "x", color="tab:red", markersize=9, label="failed")
            ax.legend(loc="best", fontsize=8)
        if la is not None:
            ax.set_xticks(range(len(la)), la)
        if lb is not None:
            ax.set_yticks(range(len(lb)), lb)
        ax.set_xlabel(_label(a))
        ax.set_ylabel(_label(b))
        na, nb = a.split(".", 1)[1], b.split(".", 1)[1]
        ax.set_title(f"deviation over {na} and {nb}", fontsize=10)
        fig.tight_layout()
        path = out_dir / f"deviation_{na}__{nb}.png"
        fig.savefig(path)
        plt.close(fig)
        written[f"{na}__{nb}"] = str(path)
    logger.info("wrote %d sweep plots in %s", len(written), out_dir)
    return written
