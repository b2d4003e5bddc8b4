"""The recorder: every reading, event and checkpoint of a run goes to the database first.

A step records what it saw *before* it acts on it. Each call is one transaction that
writes the reading or event together with the run's new state, so a process killed at
any instant leaves either both or neither: on resume, the step's checkpointed data says
exactly which readings exist, and none is taken twice or lost.

Database work runs on one worker thread so that it never blocks the event loop and
writes keep their order.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, Field
from sqlalchemy.orm import Session

from pmt_lab.db import Database
from pmt_lab.db.models import Measurement, Run, Sample
from pmt_lab.db.repository import Actor, record_event

logger = logging.getLogger(__name__)

T = TypeVar("T")

StepStatus = Literal["pending", "running", "done", "interrupted", "skipped", "failed"]
RunStatus = Literal[
    "created", "running", "paused", "suspended", "aborted", "failed", "completed", "scrapped"
]
FINISHED: frozenset[str] = frozenset({"aborted", "completed", "scrapped"})


class StepState(BaseModel):
    """Persisted state of one step."""

    status: StepStatus = "pending"
    data: dict[str, Any] = Field(default_factory=dict)
    """Step-local checkpoint data (readings taken so far, phase, …)."""
    attempts: int = 0
    started_at: float | None = None
    """Protocol time (s) when the current attempt started."""
    finished_at: float | None = None
    """Protocol time (s) when the step finished."""
    earlier: list[dict[str, Any]] = Field(default_factory=list)
    """The data of this step's earlier attempts, oldest first: a repeated step starts with
    empty :attr:`data`, and what the abandoned attempts did (a UV dose…) stays here."""


class RunState(BaseModel):
    """Persisted state of a run: every step's state and the protocol time reached."""

    steps: dict[str, StepState] = Field(default_factory=dict)
    protocol_time: float = 0.0
    """Protocol time (s) at the last checkpoint; a resumed run continues from it."""
    wall_time: dt.datetime | None = None
    """Wall time of the last checkpoint (to add the time a dead process missed)."""
    message: str = ""
    """Why the run is paused, suspended, failed or aborted."""

    def step(self, name: str) -> StepState:
        """Return (creating if needed) the state of step ``name``."""
        return self.steps.setdefault(name, StepState())

    def step_summaries(self) -> list[dict[str, Any]]:
        """``[{name, status, attempts, protocol_seconds}]`` in step order, for reports.

        ``protocol_seconds`` is the finished attempt's duration, ``None`` until it ends.
        """
        return [
            {
                "name": name,
                "status": s.status,
                "attempts": s.attempts,
                "protocol_seconds": None
                if s.finished_at is None or s.started_at is None
                else round(s.finished_at - s.started_at, 3),
            }
            for name, s in self.steps.items()
        ]


@dataclass
class MeasurementRecord:
    """A reading to store with the checkpoint that accounts for it."""

    step: int
    quantity: str
    value: float
    unit: str
    region: str | None = None
    instrument: str = "manual"
    note: str = ""
    time: dt.datetime | None = None


@dataclass
class EventRecord:
    """An event to append with a checkpoint."""

    kind: str
    payload: dict[str, Any] = field(default_factory=dict)
    step: str | None = None
    time: dt.datetime | None = None


class Recorder:
    """Writes one run's events, readings and state, each write one transaction.

    Parameters
    ----------
    db
        The open sample database.
    actor
        Operator and station recorded with everything.
    run_id
        The run row this recorder writes.
    """

    def __init__(self, db: Database, actor: Actor, run_id: int) -> None:
        self.db = db
        self.actor = actor
        self.run_id = run_id
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"recorder-{run_id}")
        with db.read() as session:
            run = session.get(Run, run_id)
            if run is None:
                raise LookupError(f"no run {run_id}")
            self.sample_id = run.sample_id

    async def _call(self, fn: Callable[[], T]) -> T:
        loop = asyncio.get_running_loop()
        # shielded: a run cancelled (paused in a UV phase, stopped, aborted) while its write
        # waits for the worker thread must not drop that write from the queue
        return await asyncio.shield(loop.run_in_executor(self._executor, fn))

    def close(self) -> None:
        """Finish pending writes and stop the worker thread."""
        self._executor.shutdown(wait=True)

    async def load(self) -> tuple[RunState, str, str | None]:
        """Return the persisted state, status and current step."""

        def read() -> tuple[RunState, str, str | None]:
            with self.db.read() as session:
                run = session.get(Run, self.run_id)
                assert run is not None
                return RunState.model_validate(run.state or {}), run.status, run.current_step

        return await self._call(read)

    async def commit(
        self,
        state: RunState,
        *,
        status: RunStatus | None = None,
        current_step: str | None = None,
        events: list[EventRecord] | None = None,
        measurements: list[MeasurementRecord] | None = None,
        sample_status: str | None = None,
        time: dt.datetime | None = None,
    ) -> list[int]:
        """Write readings, events and the run's new state in one transaction.

        Returns the ids of the measurements written.
        """
        snapshot = state.model_dump(mode="json")

        def write() -> list[int]:
            with self.db.write() as session:
                return self._write(
                    session,
                    snapshot,
                    status,
                    current_step,
                    events or [],
                    measurements or [],
                    sample_status,
                    time,
                )

        return await self._call(write)

    def _write(
        self,
        session: Session,
        snapshot: dict[str, Any],
        status: str | None,
        current_step: str | None,
        events: list[EventRecord],
        measurements: list[MeasurementRecord],
        sample_status: str | None,
        time: dt.datetime | None,
    ) -> list[int]:
        run = session.get(Run, self.run_id, with_for_update=True)
        assert run is not None
        now = time or dt.datetime.now(dt.UTC)
        rows = [
            Measurement(
                sample_id=self.sample_id,
                run_id=self.run_id,
                step=m.step,
                quantity=m.quantity,
                region=m.region,
                value=m.value,
                unit=m.unit,
                instrument=m.instrument,
                operator=self.actor.operator,
                station=self.actor.station,
                time=m.time or now,
                recorded_at=now,
                source="run",
                note=m.note,
            )
            for m in measurements
        ]
        session.add_all(rows)
        session.flush()
        for e in events:
            payload = dict(e.payload)
            if rows and "measurement_ids" not in payload:
                payload["measurement_ids"] = [r.id for r in rows]
            record_event(
                session,
                self.actor,
                e.kind,
                payload,
                run_id=self.run_id,
                sample_id=self.sample_id,
                step=e.step,
                time=e.time or now,
            )
        run.state = snapshot
        if status is not None:
            run.status = status
            if status in FINISHED:
                run.finished_at = now
        if current_step is not None:
            run.current_step = current_step
        run.updated_at = now
        if sample_status is not None and self.sample_id is not None:
            sample = session.get(Sample, self.sample_id)
            if sample is not None:
                sample.status = sample_status
        return [r.id for r in rows]
