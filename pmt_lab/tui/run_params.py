"""The run parameters a technician sets in New run, in the units they think in.

The form shows the protocol's parameters (exposure in s, intervals in min, long waits in
h) and turns the answers back into a :class:`~pmt_lab.protocols.pmt.PMTParameters`, whose
validators decide: an error names the field, the value and the allowed range, and the
dialog keeps what was typed.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from pydantic import BaseModel, ValidationError

logger = logging.getLogger(__name__)

#: (parameter, label, seconds per displayed unit; 0 for a text)
FIELDS: tuple[tuple[str, str, float], ...] = (
    ("exposure", "exposure (s)", 1.0),
    ("exposure_override_reason", "why, if not 80–90 s", 0.0),
    ("weigh_interval", "weigh every (min)", 60.0),
    ("swelling_min", "swell at least (h)", 3600.0),
    ("wash", "acetone wash (min)", 60.0),
    ("drying", "drying (h)", 3600.0),
    ("postcure", "post-cure (s)", 1.0),
    ("irradiance", "irradiance (mW/cm²)", 1.0),
)


def form_fields(params: BaseModel) -> list[tuple[str, str, str, Sequence[str] | None]]:
    """The FormDialog's fields, filled with ``params`` in display units."""
    fields: list[tuple[str, str, str, Sequence[str] | None]] = []
    for name, label, unit in FIELDS:
        value = getattr(params, name)
        shown = "" if value is None else (str(value) if unit == 0 else f"{value / unit:g}")
        fields.append((name, label, shown, None))
    return fields


def parse(answers: dict[str, str], base: BaseModel) -> BaseModel | str:
    """The parameters the answers give (others as in ``base``), or why not (one line)."""
    values = base.model_dump()
    labels = {name: label for name, label, _ in FIELDS}
    for name, label, unit in FIELDS:
        text = answers.get(name, "").strip()
        if unit == 0:
            values[name] = text or None
            continue
        try:
            values[name] = float(text.replace(",", ".")) * unit
        except ValueError:
            return f"{label}: {text!r} is not a number"
    try:
        return type(base).model_validate(values)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        name = labels.get(where, where)
        message = str(first["msg"]).removeprefix("Value error, ")
        if where in labels:
            unit = dict((n, u) for n, _, u in FIELDS)[where]
            message = _in_units(message, unit)
        return f"{name}: {message}" if name else message


def _in_units(message: str, unit: float) -> str:
    """``greater than or equal to 3600`` in h → ``… to 1 (h)``: the range in the form's unit."""
    words = message.split()
    out = []
    for word in words:
        try:
            number = float(word)
        except ValueError:
            out.append(word)
            continue
        out.append(f"{number / unit:g}" if unit not in (0.0, 1.0) else word)
    return " ".join(out)
