"""Sweeps for the Designs screen: the summaries ``pmt-lab sweep`` leaves beside the store.

Each sweep writes its summary (``sweep.json``) also to ``sweeps/NAME.json`` in the folder
of the station's file store (:data:`pmt_lab.sweeps.command.SWEEPS_DIR`); the best point's
files are in that store. Reading them needs none of the ``sweep`` extra.
"""

from __future__ import annotations

import io
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmt_lab.db.store import FileStore

logger = logging.getLogger(__name__)

#: Folder beside the file store with one summary per sweep (``pmt-lab sweep`` writes it).
SWEEPS_DIR = "sweeps"


@dataclass(frozen=True)
class SweepInfo:
    """One sweep's summary as the Designs screen shows it."""

    name: str
    points: int
    done: int
    failed: int
    best: dict[str, Any] | None
    results: str


def sweeps_dir(store: FileStore) -> Path:
    """Where the sweep summaries of the station with this file store are."""
    return store.root.parent / SWEEPS_DIR


def list_sweeps(store: FileStore) -> list[SweepInfo]:
    """Every readable sweep summary, by name; a damaged one is skipped (logged)."""
    found = []
    folder = sweeps_dir(store)
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            found.append(
                SweepInfo(
                    str(data["name"]),
                    int(data["points"]),
                    int(data["done"]),
                    int(data["failed"]),
                    data.get("best"),
                    str(data.get("results", "")),
                )
            )
        except (OSError, ValueError, KeyError, TypeError) as exc:
            logger.warning("skipping sweep summary %s: %s", path, exc)
    return found


def best_lines(info: SweepInfo) -> list[str]:
    """The best point's parameters and prediction, for the detail panel."""
    lines = [
        f"[b]sweep {info.name}[/b]: {info.points} points, {info.done} done, {info.failed} failed"
    ]
    best = info.best
    if not best:
        lines.append("no point has a prediction")
        return lines
    prediction = best.get("prediction", {})
    values = ", ".join(f"{k.split('.', 1)[-1]} {v}" for k, v in best.get("parameters", {}).items())
    lines.append(f"best point: {values or 'the only point'}")
    mean, peak = prediction.get("mean_deviation_pct"), prediction.get("max_deviation_pct")
    if mean is not None and peak is not None:
        lines.append(f"predicted deviation mean {mean:.2f} %, max {peak:.2f} %")
    lines.append(f"table {info.results}")
    return lines


def best_pixels(store: FileStore, info: SweepInfo) -> NDArray[np.bool_] | None:
    """The best point's exposure bitmap from the file store (None: not there)."""
    from PIL import Image

    path = (info.best or {}).get("files", {}).get("design.png")
    if not path:
        return None
    digest = Path(path).name
    try:
        if digest not in store:
            return None
        data = store.read_bytes(digest)
    except (ValueError, OSError) as exc:
        logger.warning("sweep %s: best design's bitmap unreadable: %s", info.name, exc)
        return None
    return np.asarray(Image.open(io.BytesIO(data)).convert("L")) > 127
