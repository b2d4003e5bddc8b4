"""Shrink ratios for design from this station's own measurements (Table 2).

A design needs the rod ratio ``r`` (exposed length after drying / swollen length), the
membrane ratio ``s`` (the same, unexposed) and the swelling ratio. The paper gives
0.963, 0.644 and 1.70; a lab whose films behave differently measures coupons through the
Table 1 steps, and Table 2 of those specimens (``pmt_lab.reports.tables``) is the
calibration: ``r`` = mean shrinkage of the irradiated region (step 6 / step 2), ``s`` =
that of the non-irradiated region, swelling = mean step 2 / step 1 over both regions.
A calibration needs at least `MIN_SPECIMENS` specimens with both shrinkage ratios;
otherwise the paper's values are used and the record says why. Nothing is stored: the
ratios are computed from the measurement rows each time (DESIGN.md: reports are never
stored twice), and the design records the ratios it used.
"""

from __future__ import annotations

import logging

from sqlalchemy.orm import Session

from pmt_lab.design.frames import PAPER_SWELLING, ShrinkRatios
from pmt_lab.errors import BadInputError
from pmt_lab.reports.tables import Table2, specimen_values, table2

logger = logging.getLogger(__name__)

#: Specimens with both shrinkage ratios needed before a calibration replaces the paper.
MIN_SPECIMENS = 3


def paper_ratios(reason: str) -> ShrinkRatios:
    """The paper's Table 2 ratios, with the reason they are used."""
    return ShrinkRatios(note=f"paper's Table 2 values: {reason}")


def ratios_from_table2(t2: Table2, where: str, min_specimens: int = MIN_SPECIMENS) -> ShrinkRatios:
    """Shrink ratios from a Table 2, or the paper's when it holds too few specimens.

    Parameters
    ----------
    t2
        Table 2 of the measured specimens.
    where
        The database (redacted URL) the specimens come from, for the record.
    min_specimens
        Specimens with a shrinkage ratio needed in each region.

    Returns
    -------
    ratios : ShrinkRatios
        ``source="calibration"`` with a note giving n and SD, or ``source="paper"`` with
        the reason.

    Raises
    ------
    BadInputError
        The measured ratios are impossible for a design (membrane not below rod, rod
        above 1.2): the measurements need checking, or force the paper's values.
    """
    rod, membrane = t2.shrinkage_ratio["irr"], t2.shrinkage_ratio["non"]
    n = min(rod.n, membrane.n)
    if n < min_specimens or rod.mean is None or membrane.mean is None:
        return paper_ratios(
            f"{where} has {rod.n} specimens with an irradiated and {membrane.n} with a "
            f"non-irradiated shrinkage ratio (steps 2 and 6); a calibration needs "
            f"{min_specimens} of each"
        )
    swell = [s for s in t2.swelling_ratio.values() if s.mean is not None and s.n > 0]
    total = sum(s.n for s in swell)
    swelling = (
        sum(s.n * float(s.mean) for s in swell if s.mean is not None) / total
        if total
        else PAPER_SWELLING
    )

    def sd(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f}"

    note = (
        f"Table 2 of the specimens in {where}: rod (irr) {rod.mean:.4f} ± {sd(rod.sd)} "
        f"(n = {rod.n}), membrane (non) {membrane.mean:.4f} ± {sd(membrane.sd)} "
        f"(n = {membrane.n}), swelling "
        + (f"{swelling:.4f} (n = {total})" if total else f"{PAPER_SWELLING} (paper; none measured)")
    )
    try:
        ratios = ShrinkRatios(
            membrane=membrane.mean,
            rod=rod.mean,
            swelling=swelling,
            source="calibration",
            note=note,
        )
    except BadInputError as exc:
        raise BadInputError(
            f"the calibration from {where} is not usable for a design ({exc}); check the "
            "measurements (`pmt-lab report table2`) or use the paper's values "
            "(`--ratios paper`)"
        ) from None
    logger.info("shrink ratios from the calibration: %s", note)
    return ratios


def calibrated_ratios(
    session: Session, where: str, min_specimens: int = MIN_SPECIMENS
) -> ShrinkRatios:
    """Shrink ratios from the lengths measured in the database (see `ratios_from_table2`)."""
    return ratios_from_table2(table2(specimen_values(session, "length")), where, min_specimens)
