"""
material.py
-----------

Everything the forward model assumes about the film, as one validated record.

:class:`MaterialModel` holds the moduli, the film's thickness and swelling, the shrink
ratios and the poorly known effective parameters (how wide a rod really cures, how much
of the membrane's prestress survives drying, whether the exposure leaves a
through-thickness gradient). The defaults are the paper's values where the paper states
one and the neutral value (no effect) where it does not; every field says its unit and
where its default comes from. A calibration from coupons
(:mod:`pmt_lab.reports.model_calibration`) replaces the uncertain ones. Every design.json
and every morph report records the model it was computed with (:meth:`record`), so a
prediction can always be traced to its assumptions.

Core code: no simulator, no CLI. Validation errors name the field, the value and the
allowed range (:func:`material_from_record` turns them into :class:`BadInputError`).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from pmt_lab.errors import BadInputError

#: Paper values (pmt-paper-facts.md): Table 2 shrink ratios, parent thickness (measured
#: 0.33 ± 0.02 mm, n = 10), swelling ratio, Table 3 moduli.
PAPER_ROD_RATIO = 0.963
PAPER_MEMBRANE_RATIO = 0.644
PAPER_THICKNESS = 0.33
PAPER_SWELLING = 1.70
PAPER_ROD_MODULUS = 770.0
PAPER_MEMBRANE_MODULUS = 0.38
#: In-plane bending stiffness of the fibre-strip rods relative to beam theory, measured
#: on a clamped 10 × 0.26 mm strip at rod edges 0.4–1.5 mm (docs/morph.md).
FIBRE_STRIP_IN_PLANE_BENDING = (3.0, 4.3)


def _field(
    default: float,
    unit: str,
    source: str,
    description: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
) -> Any:
    return Field(
        default,
        description=description,
        json_schema_extra={"unit": unit, "source": source},
        gt=gt,
        ge=ge,
        le=le,
    )


class MaterialModel(BaseModel):
    """The forward model's assumptions about the film (paper defaults).

    Attributes
    ----------
    rod_ratio
        ``r``: dried / swollen length of exposed film (rods), dimensionless. Paper
        Table 2: 0.963. Usually replaced by the database's Table 2 calibration.
    membrane_ratio
        ``s``: dried / swollen length of unexposed film (membrane), dimensionless.
        Paper Table 2: 0.644.
    swelling
        Swollen / parent length, dimensionless. Paper Table 2: 1.70.
    thickness
        Parent (dry, unswollen) film thickness, mm. Paper: measured 0.33 ± 0.02 mm.
        Each material's rest thickness is ``thickness * swelling * ratio``.
    rod_modulus
        Young's modulus of the rods (MMA/TEGDMA), MPa. Paper Table 3: 770 ± 160 MPa.
    membrane_modulus
        Young's modulus of the membrane (EA/tBA), MPa. Paper Table 3: 0.38 ± 0.05 MPa.
    rod_width_factor
        Effective rod width on the film over the rod width on the LCD, dimensionless.
        Light spread and monomer diffusion can cure a rod wider than its pixels; the
        paper never states the cured width. Assumed 1. The model applies it as a
        stiffness factor on the rod triangles at a fixed mesh (rod stretching and
        out-of-plane bending both scale with the width; a true in-plane bending
        stiffness would scale with its cube, which the fibre strips do not resolve).
    membrane_relaxation
        Fraction of the membrane's elastic prestress that survives drying,
        dimensionless (1: purely elastic). The EA/tBA network's glass transition is
        near room temperature, so its stress may relax during the 24 h drying. Assumed
        1. The model applies it to the membrane's stretching modulus only (its bending
        keeps ``membrane_modulus``). In a static model it acts like a softer membrane in
        plane: with the rods it sets the tension-to-stiffness ratio that decides how far
        tucks close.
    rod_rest_curvature
        Through-thickness bias: isotropic rest curvature of the dried rod material,
        1/mm (an exposure that cures the LCD side more than the far side shrinks the
        two faces differently). Positive: a free rod curls with its ends toward +z,
        the side away from the LCD. Assumed 0 (paper: no statement). Applied as a rest
        angle on every hinge between two rod triangles, ramped in with the shrinkage.
        Nonzero values break the model's mirror symmetry.
    rod_in_plane_bending
        In-plane bending stiffness of the model's rods relative to beam theory
        ``Y h w³ / 12``, dimensionless: a property of the rod discretisation (fibre
        strips: measured 3.0–4.3 at rod edges 0.4–1.5 mm), recorded with each
        prediction, not adjustable. Only that measured range is accepted.
    source
        Where these values come from: ``paper`` or ``calibration N`` (the database
        row of a coupon calibration).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    rod_ratio: float = _field(
        PAPER_ROD_RATIO, "1", "paper Table 2", "dried/swollen length of rods", ge=0.1, le=1.5
    )
    membrane_ratio: float = _field(
        PAPER_MEMBRANE_RATIO,
        "1",
        "paper Table 2",
        "dried/swollen length of membrane",
        ge=0.1,
        le=1.5,
    )
    swelling: float = _field(
        PAPER_SWELLING, "1", "paper Table 2", "swollen/parent length", ge=1.0, le=5.0
    )
    thickness: float = _field(
        PAPER_THICKNESS,
        "mm",
        "paper: measured 0.33 ± 0.02 mm",
        "parent film thickness",
        ge=0.01,
        le=5.0,
    )
    rod_modulus: float = _field(
        PAPER_ROD_MODULUS, "MPa", "paper Table 3", "rod Young's modulus", gt=0.0, le=1e5
    )
    membrane_modulus: float = _field(
        PAPER_MEMBRANE_MODULUS,
        "MPa",
        "paper Table 3",
        "membrane Young's modulus",
        gt=0.0,
        le=1e3,
    )
    rod_width_factor: float = _field(
        1.0,
        "1",
        "assumed (paper: not stated)",
        "effective rod width on the film / on the LCD",
        ge=0.2,
        le=5.0,
    )
    membrane_relaxation: float = _field(
        1.0,
        "1",
        "assumed (purely elastic)",
        "fraction of membrane prestress kept after drying",
        ge=0.01,
        le=10.0,
    )
    rod_rest_curvature: float = _field(
        0.0,
        "1/mm",
        "assumed (no through-thickness gradient)",
        "isotropic rest curvature of rods, + toward the side away from the LCD",
        ge=-1.0,
        le=1.0,
    )
    rod_in_plane_bending: float = _field(
        3.2,
        "1",
        "measured: fibre-strip cantilever (docs/morph.md)",
        "rod in-plane bending stiffness / beam theory (discretisation, not adjustable)",
        ge=FIBRE_STRIP_IN_PLANE_BENDING[0],
        le=FIBRE_STRIP_IN_PLANE_BENDING[1],
    )
    source: str = Field("paper", description="paper, or calibration N (database row)")

    @classmethod
    def units(cls) -> dict[str, str]:
        """Unit of every numeric field (``"1"``: dimensionless)."""
        out = {}
        for name, info in cls.model_fields.items():
            extra = info.json_schema_extra
            if isinstance(extra, dict) and "unit" in extra:
                out[name] = str(extra["unit"])
        return out

    @classmethod
    def sources(cls) -> dict[str, str]:
        """Where each numeric field's default comes from."""
        out = {}
        for name, info in cls.model_fields.items():
            extra = info.json_schema_extra
            if isinstance(extra, dict) and "source" in extra:
                out[name] = str(extra["source"])
        return out

    def record(self) -> dict[str, Any]:
        """JSON-ready copy (what design.json and morph reports keep)."""
        return self.model_dump()

    def with_values(self, **values: Any) -> MaterialModel:
        """A validated copy with some fields replaced (bad values: BadInputError)."""
        return material_from_record({**self.model_dump(), **values})


def material_from_record(record: dict[str, Any], where: str = "material model") -> MaterialModel:
    """Validate a recorded material model (e.g. design.json's ``material_model``).

    Raises
    ------
    BadInputError
        A field is unknown or out of range; the message names field, value and range.
    """
    try:
        return MaterialModel.model_validate(record)
    except ValidationError as exc:
        lines = []
        for error in exc.errors():
            name = ".".join(str(p) for p in error["loc"])
            info = MaterialModel.model_fields.get(name)
            bounds = []
            for item in info.metadata if info is not None else []:
                for attr, word in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
                    limit = getattr(item, attr, None)
                    if limit is not None:
                        bounds.append(f"{word} {limit}")
            allowed = f" (allowed: {' and '.join(bounds)})" if bounds else ""
            lines.append(f"{name} = {error.get('input')!r}: {error['msg']}{allowed}")
        raise BadInputError(f"{where}: " + "; ".join(lines)) from exc


PAPER_MODEL = MaterialModel()
