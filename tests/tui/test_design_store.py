"""The Designs screen stores what its worker computed the same way the CLI does."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Design, Event, Sample
from pmt_lab.db.repository import Actor, create_batch, create_samples
from pmt_lab.errors import BadInputError
from pmt_lab.tui.screens.designs import design_and_store

ACTOR = Actor("ada", "bench-1")


def test_worker_design_is_stored_with_its_target_mesh(tmp_path: Path) -> None:
    settings = load_settings(overrides={"database.url": f"sqlite:///{tmp_path / 'st.sqlite'}"})
    db = open_database(settings.settings)
    with db.write() as session:
        create_samples(session, ACTOR, create_batch(session, ACTOR, "B"), ["S1"])
    with pytest.raises(BadInputError, match="no sample 'S9'"):
        design_and_store(db, ACTOR, "dome", "none", "photon-mono-2", "S9")
    answer = design_and_store(db, ACTOR, "dome", "none", "photon-mono-2", "S1")
    with db.read() as session:
        (row,) = session.scalars(select(Design)).all()
        sample = session.scalars(select(Sample)).one()
        events = [e.kind for e in session.scalars(select(Event)).all()]
        assert row.id == answer["design_id"] and sample.design_id == row.id
        assert row.target == "dome" and row.printer_profile == "photon-mono-2"
        assert row.target_mesh_hash is not None and row.target_mesh_hash in db.store
        assert {"png", "fold", "svg", "report"} <= set(row.files)
        assert row.parameters["perimeter"] == "none"
    assert "design.attached" in events
