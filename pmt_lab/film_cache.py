"""The dry run's simulated film found again by the content of what made it.

The film's forward model is a pure function of its inputs — the panel image the printer
showed, the specimen (its shrinkage ratios, thickness and seed), the printer profile and
the mesh resolution (:func:`pmt_lab.simulators.film_worker.model_inputs`) — and of the
code. So the key of a dried film is the sha256 of those inputs and of the package's source
(:func:`pmt_lab.design_cache.code_fingerprint`); a dry run whose key was seen before takes
the stored shape (float64 vertices and faces in the file store, as the model gave them,
so its scan and evaluation come out the same) instead of solving again, and says so in
its film note. Another seed, target, calibration or any code change misses. Nothing
here computes or deletes anything.
"""

from __future__ import annotations

import hashlib
import io
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select

from pmt_lab.db import Database
from pmt_lab.db.models import Event
from pmt_lab.db.repository import Actor, record_event, store_file
from pmt_lab.design_cache import code_fingerprint

logger = logging.getLogger(__name__)

#: Event kind recording which stored shape a film key gave.
CACHE_EVENT = "dryrun.film_cached"


def film_key(inputs: bytes) -> str:
    """The content key of a film model's inputs (with the code)."""
    return hashlib.sha256(inputs + code_fingerprint().encode()).hexdigest()


@dataclass
class _Report:
    values: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return dict(self.values)


@dataclass
class CachedFilm:
    """A dried film taken from the store: what the dry run needs of a ``MorphResult``."""

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    report: _Report
    source_run: int | None
    note: str = field(default="")

    def trimesh(self) -> Any:
        """The dried film as a ``trimesh.Trimesh`` (mm)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


@dataclass
class FilmCache:
    """Stored dried films of earlier dry runs, for one run (who records, which run)."""

    db: Database
    actor: Actor
    run_id: int
    sample_id: int

    def find(self, key: str) -> CachedFilm | None:
        """The stored film made with ``key`` (newest), or None."""
        with self.db.read() as session:
            events = session.scalars(
                select(Event).where(Event.kind == CACHE_EVENT).order_by(Event.id.desc())
            )
            hit = next((e for e in events if e.payload.get("key") == key), None)
            payload = dict(hit.payload) if hit is not None else None
            source = hit.run_id if hit is not None else None
        if payload is None or str(payload["shape"]) not in self.db.store:
            return None
        with np.load(io.BytesIO(self.db.store.read_bytes(str(payload["shape"])))) as data:
            vertices = np.asarray(data["vertices"], dtype=np.float64)
            faces = np.asarray(data["faces"], dtype=np.int64)
        note = (
            f" (the film's model reused from run {source}: same exposed bitmap, specimen and code)"
        )
        return CachedFilm(vertices, faces, _Report(payload["report"]), source, note)

    def remember(self, key: str, shape: Any) -> None:
        """Keep ``shape`` (a ``MorphResult``) under ``key``."""
        buffer = io.BytesIO()
        np.savez(buffer, vertices=shape.vertices, faces=shape.faces)
        report = shape.report.as_dict()
        report.pop("extra", None)
        with self.db.write() as session:
            digest = store_file(
                session, self.db.store, buffer.getvalue(), "dryrun-film", "film.npz"
            )
            record_event(
                session,
                self.actor,
                CACHE_EVENT,
                {"key": key, "shape": digest, "report": report},
                run_id=self.run_id,
                sample_id=self.sample_id,
            )
