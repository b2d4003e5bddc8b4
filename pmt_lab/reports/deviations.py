"""The per-specimen deviation table (a paper's supplementary table) from evaluation rows.

One row per stored evaluation: sample, target, perimeter treatment (from the sample's
design), mean and max deviation in mm and % of the target's bounding-box diagonal, and
the mean deviation in the 2 mm shells from the free edge; a specimen whose scan is the
target's mirror image is marked (``mirrored``; "MIRRORED?" beside the label in text/CSV).
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from pmt_lab.db.models import Design, Evaluation, Sample, Scan


@dataclass(frozen=True)
class SpecimenDeviation:
    """One evaluated specimen."""

    sample: str
    target: str
    perimeter: str
    mean_mm: float
    mean_pct: float
    max_mm: float
    max_pct: float
    shells_pct: tuple[float | None, ...]
    """Mean deviation per 2 mm edge shell, %, rim first."""
    mirrored: bool = False
    """The evaluation found the scan to be the target's mirror image (its chirality)."""


def specimen_deviations(session: Session) -> list[SpecimenDeviation]:
    """Every stored evaluation, oldest first, with its sample's perimeter treatment."""
    rows = session.execute(
        select(Evaluation, Sample.label, Design.parameters)
        .join(Scan, Evaluation.scan_id == Scan.id)
        .join(Sample, Scan.sample_id == Sample.id)
        .outerjoin(Design, Sample.design_id == Design.id)
        .order_by(Evaluation.created_at, Evaluation.id)
    ).all()
    out = []
    for evaluation, label, parameters in rows:
        shells = (evaluation.shells or {}).get("shells", [])
        out.append(
            SpecimenDeviation(
                label,
                evaluation.target,
                str((parameters or {}).get("perimeter", "-")),
                evaluation.mean_deviation_mm,
                evaluation.mean_deviation_pct,
                evaluation.max_deviation_mm,
                evaluation.max_deviation_pct,
                tuple(s.get("mean_deviation_pct") for s in shells),
                bool((evaluation.chirality or {}).get("mirrored", False)),
            )
        )
    return out
