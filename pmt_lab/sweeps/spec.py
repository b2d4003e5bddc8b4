"""
spec.py
-------

A sweep specification (TOML), validated, and the points it expands to.

A spec names a target (built-in or a mesh file), the forward model's mesh, and for each
design parameter (the names of ``pmt-lab design``'s options) and each material-model
field (:class:`~pmt_lab.morph.material.MaterialModel`) either one value (held fixed), a
list (grid values, or choices when sampling) or ``{min = .., max = ..}`` (a uniform range,
random sampling only; ``log = true`` samples its logarithm). ``sample = "grid"`` takes
every combination; ``sample = "random"`` draws ``samples`` points with ``seed``.

Every point is keyed by a content hash of its target (built-in name or the file's
sha256), its complete parameters (defaults filled in, so a value written out and the
same value left to its default are one point), its material model, the morph settings
and the code version (:func:`code_version`: the package version and a hash of the
design, morph and evaluation sources). Equal keys are the same computation: a resumed
sweep and a second sweep over overlapping points take finished points from the cache.

No Dask here: the spec is read and its points hashed before a cluster is started.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pmt_lab.errors import BadInputError

#: Design parameters a sweep may set: name -> (type, default). The names are those of
#: ``pmt-lab design``'s options (``rings`` and ``diagonal`` apply to built-in targets;
#: ``optimize`` is the adjoint optimiser's iteration count, 0 = off).
DESIGN_PARAMETERS: dict[str, tuple[type, Any]] = {
    "rings": (int, None),
    "diagonal": (float, None),
    "cells": (int, None),
    "cell_size": (float, None),
    "keep_mesh": (bool, False),
    "remesh": (float, None),
    "perimeter": (str, "none"),
    "full_method": (str, "auto"),
    "shrink": (float, 0.45),
    "apex_offset": (float, None),
    "truncate": (float, 0.0),
    "twist": (float, 0.0),
    "rod_width": (float, 0.25),
    "end_mode": (str, "joined"),
    "end_gap": (float, 0.15),
    "partial_placement": (str, "ends"),
    "budget_fill": (float, 0.98),
    "printer": (str, None),
    "optimize": (int, 0),
}
#: Choices of the string-valued design parameters (printer: checked against the profiles).
CHOICES: dict[str, tuple[str, ...]] = {
    "perimeter": ("none", "partial", "full"),
    "full_method": ("auto", "solve", "construction"),
    "end_mode": ("joined", "gapped"),
    "partial_placement": ("ends", "centre"),
}
#: Material-model fields a sweep may not set (``source`` is set to ``sweep``).
FIXED_MODEL_FIELDS = ("source",)

Scalar = float | int | str | bool
Value = Scalar | list[Scalar] | dict[str, Any]


class _Range(BaseModel):
    model_config = ConfigDict(extra="forbid")
    min: float
    max: float
    log: bool = False

    @model_validator(mode="after")
    def _ordered(self) -> _Range:
        if not self.min < self.max:
            raise ValueError(f"min ({self.min}) must be below max ({self.max})")
        if self.log and self.min <= 0:
            raise ValueError("log range needs min > 0")
        return self


class SweepSpec(BaseModel):
    """A validated sweep specification (see the module docstring and docs/sweeps.md).

    Attributes
    ----------
    name
        Name of the sweep (default: the spec file's stem).
    target
        Built-in target name (``dome``, ``saddle``, ``gyroid``) or a mesh file (STL/OBJ/PLY,
        mm; relative paths from the spec's folder).
    sample, samples, seed
        ``grid`` (every combination) or ``random`` (``samples`` points, seeded).
    resolution
        Forward-model mesh: ``coarse``, ``fine`` or a membrane edge length in mm.
    source
        Rods from the exposure ``bitmap`` or the ``crease`` pattern.
    design, model
        Per parameter: one value, a list, or a ``{min, max, log}`` range.
    out
        Results folder (default: ``sweep-NAME`` beside the spec).
    """

    model_config = ConfigDict(extra="forbid")

    name: str | None = None
    target: str
    sample: Literal["grid", "random"] = "grid"
    samples: int | None = Field(None, ge=1, le=100_000)
    seed: int = 0
    resolution: str | float = "coarse"
    source: Literal["bitmap", "crease"] = "bitmap"
    design: dict[str, Value] = Field(default_factory=dict)
    model: dict[str, Value] = Field(default_factory=dict)
    out: str | None = None

    @model_validator(mode="after")
    def _consistent(self) -> SweepSpec:
        if self.sample == "random" and self.samples is None:
            raise ValueError("sample = 'random' needs samples = N")
        if self.sample == "grid" and self.samples is not None:
            raise ValueError("samples is for sample = 'random' (a grid takes every combination)")
        return self


@dataclass(frozen=True)
class Point:
    """One sweep point: what a worker needs to compute it, and its content key.

    Attributes
    ----------
    key
        Content hash (hex sha256) of everything below plus the code version.
    target
        Built-in name or absolute mesh file path.
    target_id
        What identifies the target's content: ``builtin:NAME`` or ``sha256:HEX``.
    design
        Every design parameter (:data:`DESIGN_PARAMETERS`, defaults filled in).
    model
        Material-model record (every field).
    resolution, source
        Forward-model mesh and rod source.
    swept
        The parameters this sweep varies, with this point's values (``model.`` prefix
        for material fields): the columns of the results table.
    """

    key: str
    target: str
    target_id: str
    design: dict[str, Any]
    model: dict[str, Any]
    resolution: str | float
    source: str
    swept: dict[str, Any]


def _loc(error: Any) -> str:
    return ".".join(str(p) for p in error["loc"] if not str(p).startswith("function-"))


def read_spec(path: str | Path) -> tuple[SweepSpec, Path]:
    """Read and validate a spec file; bad input names the key.

    Returns
    -------
    spec, folder
        The spec and the folder relative paths in it are taken from.
    """
    file = Path(path)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInputError(f"sweep spec {file}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInputError(f"sweep spec {file}: cannot read it ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise BadInputError(f"sweep spec {file}: not valid TOML ({exc})") from exc
    return parse_spec(data, str(file)), file.resolve().parent


def parse_spec(data: dict[str, Any], where: str = "sweep spec") -> SweepSpec:
    """Validate a spec given as a dict (the parsed TOML)."""
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        lines = [f"{_loc(e) or '(top level)'}: {e['msg']}" for e in exc.errors()]
        raise BadInputError(f"{where}: " + "; ".join(lines)) from exc
    _check_parameters(spec, where)
    return spec


def _check_value(where: str, name: str, kind: type, value: Any) -> None:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return
    if kind is int and isinstance(value, bool):
        raise BadInputError(f"{where}: {name} = {value!r}: expected {kind.__name__}")
    if kind is int and isinstance(value, str):
        raise BadInputError(f"{where}: {name} = {value!r}: expected int")
    if not isinstance(value, kind):
        raise BadInputError(f"{where}: {name} = {value!r}: expected {kind.__name__}")
    choices = CHOICES.get(name.rsplit(".", 1)[-1])
    if choices is not None and value not in choices:
        raise BadInputError(f"{where}: {name} = {value!r}: choose from {', '.join(choices)}")


def _values(spec: SweepSpec, where: str, name: str, raw: Value, kind: type) -> None:
    """Check one parameter's entry (scalar, list or range) against its type."""
    if isinstance(raw, dict):
        if spec.sample != "random":
            raise BadInputError(f"{where}: {name}: a {{min, max}} range needs sample = 'random'")
        if kind not in (float, int):
            raise BadInputError(f"{where}: {name}: a range needs a numeric parameter")
        try:
            _Range.model_validate(raw)
        except ValidationError as exc:
            lines = [
                f"{name}.{_loc(e)}: {e['msg']}" if _loc(e) else f"{name}: {e['msg']}"
                for e in exc.errors()
            ]
            raise BadInputError(f"{where}: " + "; ".join(lines)) from exc
        return
    items = raw if isinstance(raw, list) else [raw]
    if not items:
        raise BadInputError(f"{where}: {name}: an empty list gives no points")
    for item in items:
        _check_value(where, name, kind, item)


def _check_parameters(spec: SweepSpec, where: str) -> None:
    from pmt_lab.morph import resolution_edges
    from pmt_lab.morph.material import MaterialModel

    for name, raw in spec.design.items():
        if name not in DESIGN_PARAMETERS:
            raise BadInputError(
                f"{where}: design.{name}: unknown design parameter; known: "
                f"{', '.join(DESIGN_PARAMETERS)}"
            )
        _values(spec, where, f"design.{name}", raw, DESIGN_PARAMETERS[name][0])
    fields = MaterialModel.model_fields
    for name, raw in spec.model.items():
        if name not in fields or name in FIXED_MODEL_FIELDS:
            known = [f for f in fields if f not in FIXED_MODEL_FIELDS]
            raise BadInputError(
                f"{where}: model.{name}: unknown material-model field; known: {', '.join(known)}"
            )
        _values(spec, where, f"model.{name}", raw, float)
        for item in [] if isinstance(raw, dict) else raw if isinstance(raw, list) else [raw]:
            _model_record({name: item}, f"{where}: model.{name}")
        if isinstance(raw, dict):
            for bound in ("min", "max"):
                _model_record({name: raw[bound]}, f"{where}: model.{name}.{bound}")
    if isinstance(spec.resolution, str) and spec.resolution not in ("coarse", "fine"):
        raise BadInputError(
            f"{where}: resolution = {spec.resolution!r}: expected coarse, fine or mm"
        )
    try:
        resolution_edges(spec.resolution)  # type: ignore[arg-type]  # str checked above
    except BadInputError as exc:
        raise BadInputError(f"{where}: resolution: {exc}") from exc
    printer = spec.design.get("printer")
    if printer is not None:
        from pmt_lab.design.printer import PRINTERS

        printers: list[Any] = printer if isinstance(printer, list) else [printer]
        for item in printers:
            if item not in PRINTERS:
                raise BadInputError(
                    f"{where}: design.printer = {item!r}: choose from {', '.join(sorted(PRINTERS))}"
                )


def _model_record(values: dict[str, Any], where: str) -> dict[str, Any]:
    from pmt_lab.morph.material import PAPER_MODEL, material_from_record

    record = {**PAPER_MODEL.record(), **values, "source": "sweep"}
    return material_from_record(record, where).record()


@lru_cache(maxsize=1)
def code_version() -> str:
    """The package version and a short hash of the sources a point's result depends on.

    A change to the design, morph, evaluation or sweep-point code is a new version: its
    points are computed afresh rather than taken from a cache computed by other code.
    """
    import pmt_lab

    root = Path(pmt_lab.__file__).parent
    digest = hashlib.sha256()
    for package in ("design", "morph", "evaluation"):
        for file in sorted((root / package).rglob("*.py")):
            digest.update(file.relative_to(root).as_posix().encode())
            digest.update(file.read_bytes())
    for name in ("point.py",):
        digest.update((root / "sweeps" / name).read_bytes())
    return f"{pmt_lab.__version__}+{digest.hexdigest()[:12]}"


def _target_id(spec: SweepSpec, folder: Path) -> tuple[str, str]:
    from pmt_lab.db.store import sha256_file
    from pmt_lab.design.targets import BUILTIN_TARGETS

    if spec.target in BUILTIN_TARGETS:
        return spec.target, f"builtin:{spec.target}"
    path = Path(spec.target)
    if not path.is_absolute():
        path = folder / path
    if not path.is_file():
        raise BadInputError(
            f"sweep spec: target = {spec.target!r}: neither a built-in target "
            f"({', '.join(BUILTIN_TARGETS)}) nor a file ({path} does not exist)"
        )
    return str(path), f"sha256:{sha256_file(path)}"


def _draw(raw: Value, rng: np.random.Generator, kind: type) -> Any:
    if isinstance(raw, dict):
        r = _Range.model_validate(raw)
        if r.log:
            value = math.exp(rng.uniform(math.log(r.min), math.log(r.max)))
        else:
            value = rng.uniform(r.min, r.max)
        return int(round(value)) if kind is int else float(value)
    if isinstance(raw, list):
        return raw[int(rng.integers(len(raw)))]
    return raw


def _combinations(spec: SweepSpec) -> tuple[list[dict[str, Any]], list[str]]:
    """Per point: ``{"design.x": v, "model.y": w}`` (every parameter the spec names),
    and the names of the swept ones (those with more than one value)."""
    entries: dict[str, tuple[Value, type]] = {}
    for name, raw in spec.design.items():
        entries[f"design.{name}"] = (raw, DESIGN_PARAMETERS[name][0])
    for name, raw in spec.model.items():
        entries[f"model.{name}"] = (raw, float)
    swept = [
        name
        for name, (raw, _) in entries.items()
        if isinstance(raw, dict) or (isinstance(raw, list) and len(raw) > 1)
    ]
    if spec.sample == "grid":
        axes = [raw if isinstance(raw, list) else [raw] for raw, _ in entries.values()]
        combos = [dict(zip(entries, values, strict=True)) for values in itertools.product(*axes)]
    else:
        rng = np.random.default_rng(spec.seed)
        assert spec.samples is not None
        combos = [
            {name: _draw(raw, rng, kind) for name, (raw, kind) in entries.items()}
            for _ in range(spec.samples)
        ]
    return combos, swept


def target_request(target: str, design: dict[str, Any]) -> Any:
    """The :class:`~pmt_lab.design.intake.TargetRequest` of a point's target parameters."""
    from pmt_lab.design.intake import TargetRequest

    return TargetRequest(
        target,
        rings=design["rings"],
        diagonal=design["diagonal"],
        cells=design["cells"],
        cell_size=design["cell_size"],
        keep_mesh=bool(design["keep_mesh"]),
        remesh=design["remesh"],
    )


def point_key(payload: dict[str, Any]) -> str:
    """Hex sha256 of a point's canonical JSON (sorted keys, floats as repr)."""
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def expand(spec: SweepSpec, folder: Path) -> list[Point]:
    """The spec's points (grid order or draw order), each with its content key.

    Points that coincide (a random draw from a short list of choices) appear once.
    """
    target, target_id = _target_id(spec, folder)
    combos, swept = _combinations(spec)
    version = code_version()
    resolution: str | float = spec.resolution
    points: list[Point] = []
    seen: set[str] = set()
    for combo in combos:
        design = {name: default for name, (_, default) in DESIGN_PARAMETERS.items()}
        model_values: dict[str, Any] = {}
        for name, value in combo.items():
            group, field = name.split(".", 1)
            if group == "design":
                kind = DESIGN_PARAMETERS[field][0]
                design[field] = float(value) if kind is float else value
            else:
                model_values[field] = float(value)
        if design["printer"] is None:
            from pmt_lab.design.printer import DEFAULT_PRINTER

            design["printer"] = DEFAULT_PRINTER
        try:
            target_request(target, design)
        except BadInputError as exc:
            raise BadInputError(f"sweep spec: design: {exc}") from exc
        model = _model_record(model_values, "sweep spec: model")
        payload = {
            "target": target_id,
            "design": design,
            "model": model,
            "resolution": resolution,
            "source": spec.source,
            "code": version,
        }
        key = point_key(payload)
        if key in seen:
            continue
        seen.add(key)
        points.append(
            Point(
                key=key,
                target=target,
                target_id=target_id,
                design=design,
                model=model,
                resolution=resolution,
                source=spec.source,
                swept={name: combo[name] for name in swept},
            )
        )
    return points
