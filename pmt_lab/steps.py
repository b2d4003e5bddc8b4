"""The six dimension-tracking steps of Table 1 (pmt-paper-facts.md).

A coupon is measured after each of these steps; reports compute the paper's ratios from
them (swelling = step 2 / step 1, shrinkage = step 6 / step 2). Step numbers are what
CSV files and the database use; names are accepted wherever a person types a step.
"""

from __future__ import annotations

from dataclasses import dataclass

from pmt_lab.errors import BadInputError


@dataclass(frozen=True)
class DimensionStep:
    """One row of Table 1."""

    number: int
    name: str
    description: str
    aliases: tuple[str, ...] = ()


DIMENSION_STEPS = (
    DimensionStep(1, "initial", "initial (2 × 2 cm cut)", ("cut", "parent")),
    DimensionStep(2, "swollen", "after second-monomer immersion", ("immersion", "swelling")),
    DimensionStep(3, "before-uv", "before UV (in PET sandwich)", ("sandwich",)),
    DimensionStep(4, "after-uv", "after UV", ("exposed", "exposure")),
    DimensionStep(5, "washed", "after acetone wash", ("acetone-wash", "wash")),
    DimensionStep(6, "dried", "after drying", ("drying", "dry")),
)
STEP_BY_NUMBER = {step.number: step for step in DIMENSION_STEPS}


def _normalise(text: str) -> str:
    return text.strip().lower().replace("_", "-").replace(" ", "-")


_STEP_BY_NAME = {
    _normalise(alias): step for step in DIMENSION_STEPS for alias in (step.name, *step.aliases)
}


def parse_step(text: str) -> DimensionStep:
    """Return the step named by its number (``"2"``) or name (``"swollen"``).

    Raises
    ------
    BadInputError
        Neither a step number 1–6 nor a known name.
    """
    key = _normalise(text)
    if key.isdecimal() and int(key) in STEP_BY_NUMBER:
        return STEP_BY_NUMBER[int(key)]
    if key in _STEP_BY_NAME:
        return _STEP_BY_NAME[key]
    names = ", ".join(f"{s.number}={s.name}" for s in DIMENSION_STEPS)
    raise BadInputError(f"unknown step {text!r}: use 1–6 or a name ({names})")
