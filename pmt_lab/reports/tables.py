"""Table 1 (dimensions through the steps) and Table 2 (ratios) from measurement rows.

Ratios are computed per specimen, then summarised (mean ± sample SD, n), as the paper
does; ratios of the means differ in the third decimal. A specimen with several current
readings of one step and region contributes their mean. Superseded readings are ignored.
"""

from __future__ import annotations

import math
import statistics
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass

from sqlalchemy.orm import Session

from pmt_lab.db.models import Sample
from pmt_lab.db.repository import current_measurements
from pmt_lab.steps import DIMENSION_STEPS, DimensionStep
from pmt_lab.units import CANONICAL_UNITS

REGIONS = ("irr", "non")


@dataclass(frozen=True)
class Summary:
    """Mean, sample standard deviation (``None`` for n < 2) and count."""

    mean: float | None
    sd: float | None
    n: int

    @classmethod
    def of(cls, values: Iterable[float]) -> Summary:
        """Summarise finite values."""
        data = [v for v in values if math.isfinite(v)]
        if not data:
            return cls(None, None, 0)
        sd = statistics.stdev(data) if len(data) > 1 else None
        return cls(statistics.fmean(data), sd, len(data))

    def as_dict(self) -> dict[str, float | int | None]:
        """Return ``{mean, sd, n}``."""
        return asdict(self)


#: specimen label → (step number, region) → value in the canonical unit
SpecimenValues = Mapping[str, Mapping[tuple[int, str], float]]


def specimen_values(
    session: Session, quantity: str = "length", batch_id: int | None = None
) -> dict[str, dict[tuple[int, str], float]]:
    """Collect each specimen's current readings of ``quantity`` by step and region."""
    readings: dict[str, dict[tuple[int, str], list[float]]] = defaultdict(lambda: defaultdict(list))
    batch_of = {}
    if batch_id is not None:
        batch_of = {s.label: s.batch_id for s in session.query(Sample).all()}
    for label, measurement in current_measurements(session, quantity):
        if batch_id is not None and batch_of.get(label) != batch_id:
            continue
        if measurement.region is None:
            continue
        readings[label][(measurement.step, measurement.region)].append(measurement.value)
    return {
        label: {key: statistics.fmean(vals) for key, vals in by_key.items()}
        for label, by_key in readings.items()
    }


@dataclass(frozen=True)
class Table1Row:
    """One step of Table 1."""

    step: DimensionStep
    irr: Summary
    non: Summary


@dataclass(frozen=True)
class Table1:
    """Dimensions through the steps."""

    quantity: str
    unit: str
    rows: list[Table1Row]


def table1(values: SpecimenValues, quantity: str = "length") -> Table1:
    """Summarise every step and region over specimens."""
    rows = []
    for step in DIMENSION_STEPS:
        per_region = {
            region: Summary.of(
                v[(step.number, region)] for v in values.values() if (step.number, region) in v
            )
            for region in REGIONS
        }
        rows.append(Table1Row(step, per_region["irr"], per_region["non"]))
    return Table1(quantity, CANONICAL_UNITS[quantity], rows)


@dataclass(frozen=True)
class Table2:
    """Ratios derived per specimen from Table 1's steps."""

    swelling_ratio: dict[str, Summary]
    shrinkage_ratio: dict[str, Summary]
    strain_differential: Summary

    def as_dict(self) -> dict[str, object]:
        """Return the CLI contract's JSON shape."""
        return {
            "swelling_ratio": {r: s.as_dict() for r, s in self.swelling_ratio.items()},
            "shrinkage_ratio": {r: s.as_dict() for r, s in self.shrinkage_ratio.items()},
            "strain_differential": self.strain_differential.as_dict(),
        }


def _ratio(v: Mapping[tuple[int, str], float], num: int, den: int, region: str) -> float | None:
    a, b = v.get((num, region)), v.get((den, region))
    if a is None or b is None or b == 0:
        return None
    return a / b


def table2(values: SpecimenValues) -> Table2:
    """Swelling (step 2 / 1), shrinkage (6 / 2) per region, strain differential irr/non − 1."""
    swelling = {r: [_ratio(v, 2, 1, r) for v in values.values()] for r in REGIONS}
    shrinkage = {r: [_ratio(v, 6, 2, r) for v in values.values()] for r in REGIONS}
    differential = [
        irr / non - 1.0
        for irr, non in zip(shrinkage["irr"], shrinkage["non"], strict=True)
        if irr is not None and non is not None and non != 0
    ]
    return Table2(
        {r: Summary.of(x for x in swelling[r] if x is not None) for r in REGIONS},
        {r: Summary.of(x for x in shrinkage[r] if x is not None) for r in REGIONS},
        Summary.of(differential),
    )
