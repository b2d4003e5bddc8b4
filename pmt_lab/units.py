"""The station's one table of units.

Values are stored and computed in the canonical unit of their quantity (mm, g, s,
mW/cm², J/cm²); this table says which other spellings a person may type and the factor
that converts them. Anything else is refused, never guessed.
"""

from __future__ import annotations

from pmt_lab.errors import BadInputError

#: quantity → canonical unit
CANONICAL_UNITS = {
    "length": "mm",
    "thickness": "mm",
    "mass": "g",
    "irradiance": "mW/cm²",
    "exposure": "s",
    "dose": "J/cm²",
}

#: quantity → accepted spelling → factor to the canonical unit
ACCEPTED_UNITS: dict[str, dict[str, float]] = {
    "length": {"mm": 1.0, "cm": 10.0, "µm": 1e-3, "um": 1e-3},
    "thickness": {"mm": 1.0, "µm": 1e-3, "um": 1e-3},
    "mass": {"g": 1.0, "mg": 1e-3},
    "irradiance": {"mW/cm²": 1.0, "mW/cm2": 1.0, "W/m²": 0.1, "W/m2": 0.1},
    "exposure": {"s": 1.0, "min": 60.0},
    "dose": {"J/cm²": 1.0, "J/cm2": 1.0, "mJ/cm²": 1e-3, "mJ/cm2": 1e-3},
}


def to_canonical(quantity: str, value: float, unit: str) -> tuple[float, str]:
    """Convert ``value`` in ``unit`` to the canonical unit of ``quantity``.

    Raises
    ------
    BadInputError
        Unknown quantity, or a unit this quantity does not accept.
    """
    if quantity not in ACCEPTED_UNITS:
        raise BadInputError(
            f"unknown quantity {quantity!r}: use one of {', '.join(ACCEPTED_UNITS)}"
        )
    factors = ACCEPTED_UNITS[quantity]
    unit = unit.strip()
    if unit not in factors:
        raise BadInputError(f"unit {unit!r} is not a unit of {quantity}: use {', '.join(factors)}")
    return value * factors[unit], CANONICAL_UNITS[quantity]
