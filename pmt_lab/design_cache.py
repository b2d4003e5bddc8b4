"""Finished designs found again by the content of what made them (for the dry run).

A design is a pure function of its target mesh, its parameters and the code: the same
three give the same bitmap, FOLD, SVG and job to the byte. A stored design is therefore
reused when a sha256 over all three matches one recorded before (a ``design.cached``
event naming the design), instead of solving it again; its files are already in the file
store, and the exposure bitmap is read back from its PNG. The code is represented by a
hash of every source file of the package, so any change to pmt-lab — a solver, a
default, a printer profile — misses the cache. Nothing here designs or deletes anything.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import io
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select

from pmt_lab import __version__
from pmt_lab.db import Database
from pmt_lab.db.models import Design, Event, Sample
from pmt_lab.db.repository import Actor, record_event

if TYPE_CHECKING:
    from pmt_lab.design.pipeline import DesignParameters

logger = logging.getLogger(__name__)

#: Event kind that records which design a key made.
CACHE_EVENT = "design.cached"


@functools.cache
def code_fingerprint() -> str:
    """sha256 over the path and bytes of every ``.py`` file of the installed package (with
    its ``drivers``, ``protocols`` and ``simulators`` sub-packages, wherever they live)."""
    digest = hashlib.sha256(__version__.encode())
    for package in ("pmt_lab", "pmt_lab.drivers", "pmt_lab.protocols", "pmt_lab.simulators"):
        spec = importlib.util.find_spec(package)
        for folder in (spec.submodule_search_locations or []) if spec is not None else []:
            root = Path(folder)
            for path in sorted(root.rglob("*.py")):
                digest.update(f"{package}/{path.relative_to(root)}".encode())
                digest.update(path.read_bytes())
    return digest.hexdigest()


def design_key(target_name: str, target_ply: bytes, params: DesignParameters) -> str:
    """The content key of a design: target (name and mesh), parameters and code.

    Parameters
    ----------
    target_name
        Built-in name or file stem (it appears in the design's files).
    target_ply
        The target mesh as PLY bytes (``records.mesh_ply_bytes``).
    params
        Every design parameter.
    """
    content = {
        "target": target_name,
        "target_mesh_sha256": hashlib.sha256(target_ply).hexdigest(),
        "parameters": dataclasses.asdict(params),
        "code": code_fingerprint(),
    }
    return hashlib.sha256(json.dumps(content, sort_keys=True, default=str).encode()).hexdigest()


@dataclass(frozen=True)
class CachedDesign:
    """A stored design that a key made."""

    design_id: int
    pixels: NDArray[np.bool_]
    """The exposure bitmap (h, w), True where exposed, as the design's PNG holds it."""
    pattern_size_mm: tuple[float, float]
    files: dict[str, str]
    """sha256 of the design's files by role."""


def find(db: Database, key: str) -> CachedDesign | None:
    """The newest stored design made with ``key`` whose files are all in the store, or None."""
    from PIL import Image

    with db.read() as session:
        events = session.scalars(
            select(Event).where(Event.kind == CACHE_EVENT).order_by(Event.id.desc())
        )
        design_id = next(
            (int(e.payload["design_id"]) for e in events if e.payload.get("key") == key), None
        )
        row = session.get(Design, design_id) if design_id is not None else None
        files = dict(row.files or {}) if row is not None else {}
    if row is None or "png" not in files or "report" not in files:
        return None
    if not all(sha in db.store for sha in files.values()):
        logger.warning("design %d: files missing from the store; designing again", row.id)
        return None
    with Image.open(io.BytesIO(db.store.read_bytes(files["png"]))) as image:
        pixels = np.asarray(image.convert("L")) > 127
    report: dict[str, Any] = json.loads(db.store.read_bytes(files["report"]))
    width, height = report["pattern_size_mm"]
    return CachedDesign(int(row.id), pixels, (float(width), float(height)), files)


def remember(db: Database, actor: Actor, key: str, design_id: int, sample_id: int | None) -> None:
    """Record that ``key`` made design ``design_id``."""
    with db.write() as session:
        record_event(
            session, actor, CACHE_EVENT, {"key": key, "design_id": design_id}, sample_id=sample_id
        )


def attach(
    db: Database, actor: Actor, cached: CachedDesign, sample_id: int, target: str, perimeter: str
) -> None:
    """Make a cached design the sample's design (a ``design.attached`` event, as a new one)."""
    with db.write() as session:
        sample = session.get(Sample, sample_id)
        if sample is None:
            raise LookupError(f"no sample with id {sample_id}")
        sample.design_id = cached.design_id
        record_event(
            session,
            actor,
            "design.attached",
            {
                "design_id": cached.design_id,
                "target": target,
                "perimeter": perimeter,
                "files": cached.files,
                "reused": True,
            },
            sample_id=sample_id,
        )
