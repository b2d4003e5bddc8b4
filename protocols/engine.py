"""The protocol engine: runs a protocol's steps, persists every checkpoint, survives anything.

A :class:`ProtocolDefinition` is a named, versioned list of :class:`Step` objects with a
pydantic parameter model. :class:`ProtocolRun` executes it against an injected clock,
the station's devices, an operator and a :class:`~pmt_lab.protocols.recorder.Recorder`.

Rules the engine enforces:

- start-up, abort, and any exception put every device in its safe state first;
- every reading is stored (with the checkpoint that accounts for it) before it is used;
- a run resumes where it stopped; a step whose effect cannot be repeated silently (an
  exposure, a post-cure) found half-done on resume is recorded as *interrupted* and the
  operator decides: repeat it (with a reason) or scrap the sample;
- pause, resume and abort are engine operations; suspenders pause a timed wait while a
  condition holds (balance unstable, irradiance out of tolerance, device lost).

This module never imports a user interface: faces observe a run through listeners.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator, Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Protocol, TypeVar

from pydantic import BaseModel

from pmt_lab.clock import Clock, SystemClock, VirtualClock
from pmt_lab.db import Database
from pmt_lab.db.models import Run
from pmt_lab.db.repository import Actor
from pmt_lab.protocols.operator import (
    Choice,
    Confirmation,
    MeasurementRequest,
    Operator,
    OperatorDeclined,
    Request,
    TextRequest,
)
from pmt_lab.protocols.recorder import (
    FINISHED,
    EventRecord,
    MeasurementRecord,
    Recorder,
    RunState,
    RunStatus,
    StepState,
)

logger = logging.getLogger(__name__)

T = TypeVar("T")

#: Protocol time (s) between checkpoints of a long wait: a crash repeats at most this much.
CHECKPOINT_EVERY = 300.0

#: Step-data key set once a non-repeatable step's physical effect has begun.
IRREVERSIBLE = "irreversible_started"


class Devices(Protocol):
    """What the engine itself needs of the station's devices."""

    async def safe_state(self) -> None:
        """Put every device in its safe state (lamp off, verified)."""


class RunAborted(Exception):
    """The run was aborted by the operator or the engine."""


class RunScrapped(Exception):
    """The operator scrapped the sample; the run ends."""


class UvInterrupted(Exception):
    """A pause cut a UV phase short: the source is off, the step is interrupted."""


class FaultLimitReached(Exception):
    """A step faulted :attr:`ProtocolRun.max_faults` times in a row: the run stops,
    safe and paused, instead of retrying without end."""


#: Faults of one step in a row after which the run stops paused (the default of
#: ``station.max_consecutive_faults``): a fault that is not cleared — a folder gone, a
#: config outside a device's limits — would otherwise be retried for ever by a scripted
#: operator, with the clock standing still and the event log growing.
MAX_CONSECUTIVE_FAULTS = 3


#: Why a UV phase was cut short when it was the operator's pause.
PAUSED_UV = "paused by the operator"


@dataclass
class UvPhase:
    """A phase in which a UV source is on (an exposure, a post-cure).

    Whatever ends it early — pause, stop, abort, a fault, an exception — switches the
    source off at once (``source_off``, which verifies it) and records how much UV the
    film got (``dose``) before anything else happens.
    """

    what: str
    task: asyncio.Task[Any]
    source_off: Callable[[bool], Awaitable[dict[str, Any]]]
    """Switch the source off and verify it; return what was verified (for the record).
    Its argument says whether the operator may be asked to help (a pause or a fault:
    the run goes on with them; not when the run is being stopped or aborted, perhaps
    by a program that is exiting, where nobody may answer)."""
    dose: Callable[[], tuple[dict[str, Any], MeasurementRecord | None]]
    """The dose (or exposure time) delivered until the source went off: the event's
    payload and the reading to store with it (if any)."""
    interrupt: str | None = None
    """Set when a pause cut the phase short."""


class Suspender(Protocol):
    """A condition under which a timed wait must not go on."""

    name: str

    async def check(self) -> str | None:
        """Return why the wait must be suspended, or ``None`` when all is well."""


@dataclass(frozen=True)
class EngineEvent:
    """What listeners (TUI, CLI progress) hear; not all of it is stored."""

    kind: str
    step: str | None = None
    payload: dict[str, Any] = field(default_factory=dict)
    protocol_time: float = 0.0
    """Protocol time (s) when it happened."""


Listener = Callable[[EngineEvent], None]


class Step:
    """One step of a protocol. Subclasses implement :meth:`run`.

    ``run`` must be restartable from ``ctx.data``: whatever it recorded before a crash
    is in the data it checkpointed with the reading, and it must not record it again.
    """

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    repeatable: ClassVar[bool] = True
    """False for steps whose physical effect cannot be repeated unnoticed (exposure,
    post-cure): found interrupted after :meth:`StepContext.mark_irreversible`, the
    operator must decide whether to repeat it or scrap the sample."""
    hazard: ClassVar[str | None] = None
    """What is dangerous while the step runs (e.g. ``"UV"``), for banners."""
    sample_status_while: ClassVar[str | None] = None
    """The sample's status while the step runs (recorded when it starts), if any."""
    sample_status_after: ClassVar[str | None] = None
    """The sample's status once the step is done (recorded with its completion)."""

    async def run(self, ctx: StepContext) -> None:
        """Carry the step out."""
        raise NotImplementedError


@dataclass(frozen=True)
class ProtocolDefinition:
    """A named, versioned protocol: its parameter model and its steps."""

    name: str
    version: str
    parameters: type[BaseModel]
    build_steps: Callable[[BaseModel], Sequence[Step]]

    def steps(self, params: BaseModel) -> list[Step]:
        """Return the steps for these parameters; names must be unique."""
        steps = list(self.build_steps(params))
        names = [s.name for s in steps]
        if len(set(names)) != len(names):
            raise ValueError(f"protocol {self.name}: step names repeat: {names}")
        return steps


class StepContext:
    """Everything a step may use: clock, devices, operator, parameters, its own data."""

    def __init__(self, run: ProtocolRun, step: Step, state: StepState) -> None:
        self._run = run
        self.step = step
        self.state = state
        self.clock = run.clock
        self.devices = run.devices
        self.operator = run.operator
        self.params = run.params

    @property
    def data(self) -> dict[str, Any]:
        """The step's checkpointed data (restored on resume)."""
        return self.state.data

    def data_of(self, step: str) -> dict[str, Any]:
        """Another step's checkpointed data (read only: an earlier step's readings)."""
        state = self._run.state.steps.get(step)
        return dict(state.data) if state is not None else {}

    async def checkpoint(self, **updates: Any) -> None:
        """Update the step's data and persist it."""
        self.state.data.update(updates)
        await self._run.commit()

    async def event(self, kind: str, **payload: Any) -> None:
        """Record an event of this step."""
        await self._run.commit(events=[EventRecord(kind, payload, self.step.name)])

    async def record(
        self, measurement: MeasurementRecord, kind: str = "reading", **updates: Any
    ) -> int:
        """Store one reading, its event and the data update in one transaction.

        Returns the measurement's id.
        """
        self.state.data.update(updates)
        measurement.time = measurement.time or self.clock.now()
        payload = {
            "quantity": measurement.quantity,
            "value": measurement.value,
            "unit": measurement.unit,
            "region": measurement.region,
            "instrument": measurement.instrument,
        }
        ids = await self._run.commit(
            events=[EventRecord(kind, payload, self.step.name)], measurements=[measurement]
        )
        return ids[0]

    async def measure(
        self,
        request: MeasurementRequest,
        table1_step: int,
        instrument: str = "manual",
        **updates: Any,
    ) -> float:
        """Ask the operator for a reading and record it (with ``updates``) at once."""
        value = await self.ask(self.operator.measure(request), request)
        await self.record(
            MeasurementRecord(
                table1_step, request.quantity, value, request.unit, request.region, instrument
            ),
            kind="measurement",
            **updates,
        )
        return value

    async def confirm(self, key: str, text: str) -> None:
        """Ask the operator to confirm, and record that they did."""
        request = Confirmation(key, text)
        await self.ask(self.operator.confirm(request), request)
        await self.event("operator.confirmed", key=key)

    async def choose(self, key: str, text: str, options: Sequence[str]) -> str:
        """Ask the operator to choose, and record the choice."""
        request = Choice(key, text, tuple(options))
        answer = await self.ask(self.operator.choose(request), request)
        await self.event("operator.chose", key=key, choice=answer)
        return answer

    async def enter_text(
        self, key: str, text: str, *, value: str = "", kind: Literal["text", "file"] = "text"
    ) -> str:
        """Ask for a short text (a reason, a file's path), and record it."""
        request = TextRequest(key, text, value=value, kind=kind)
        answer = await self.ask(self.operator.enter_text(request), request)
        await self.event("operator.entered", key=key, text=answer)
        return answer

    async def ask(self, request: Awaitable[T], about: Request | None = None) -> T:
        """Await an operator answer; honours pause before and after.

        ``about`` is the request being asked: listeners hear its key and text with the
        ``prompt`` event (a notifier tells the technician what the bench is waiting for).
        """
        await self._run.pause_point()
        details = {} if about is None else {"key": about.key, "text": about.text}
        self._run.emit("prompt", self.step.name, **details)
        answer = await request
        await self._run.pause_point()
        return answer

    async def confirm_now(self, key: str, text: str) -> None:
        """Ask for a confirmation that must not wait for a pause (stopping a UV source),
        and record it; listeners hear the prompt as for :meth:`confirm`."""
        request = Confirmation(key, text)
        self._run.emit("prompt", self.step.name, key=key, text=text)
        await self.operator.confirm(request)
        await self.event("operator.confirmed", key=key)

    async def hold_while(self, suspender: Suspender) -> float:
        """Suspend while ``suspender`` holds; return the protocol time spent suspended."""
        return await self._run.hold_while(suspender, self)

    async def mark_irreversible(self, what: str) -> None:
        """Record that the step's effect has begun (e.g. UV on): no silent repeat now."""
        self.state.data[IRREVERSIBLE] = True
        await self._run.commit(
            events=[EventRecord("step.irreversible", {"what": what}, self.step.name)]
        )

    def progress(self, done: float, total: float, label: str = "") -> None:
        """Tell listeners how far a timed phase is (not stored)."""
        self._run.emit("progress", self.step.name, done=done, total=total, label=label)

    @contextlib.asynccontextmanager
    async def uv_phase(
        self,
        what: str,
        *,
        source_off: Callable[[bool], Awaitable[dict[str, Any]]],
        dose: Callable[[], tuple[dict[str, Any], MeasurementRecord | None]],
    ) -> AsyncIterator[None]:
        """A phase with a UV source on: a pause ends it at once, source off first.

        Inside, :meth:`ProtocolRun.pause` does not wait for the phase to end: it cancels
        the phase, ``source_off`` switches the source off (verified), a ``uv.interrupted``
        event records the dose so far (``dose``), and the step leaves as interrupted
        (:class:`UvInterrupted`); the run pauses and, on resume, the operator decides to
        repeat the step or scrap the sample. A stop, an abort or a fault inside the phase
        switches the source off and records the dose the same way before the engine goes
        on with its own handling.
        """
        run = self._run
        task = asyncio.current_task()
        assert task is not None
        phase = UvPhase(what, task, source_off, dose)
        run.uv = phase
        if run.pause_requested:
            phase.interrupt = PAUSED_UV  # asked just before the source came on
            task.cancel()
        try:
            yield
        except BaseException as exc:
            run.uv = None
            cancelled = isinstance(exc, asyncio.CancelledError)
            if phase.interrupt is not None and cancelled:
                task.uncancel()
            why = phase.interrupt or (
                "stopped or aborted" if cancelled else f"{type(exc).__name__}: {exc}"
            )
            await self._end_uv(phase, why, ask=phase.interrupt is not None or not cancelled)
            if phase.interrupt is not None and cancelled:
                raise UvInterrupted(f"{what}: {why}") from None
            raise
        finally:
            run.uv = None

    async def _end_uv(self, phase: UvPhase, why: str, *, ask: bool) -> None:
        """Source off (verified), then the record of the interrupted dose."""
        try:
            verified = await phase.source_off(ask)
        except Exception as exc:  # the engine's safe state asks the operator next
            logger.error("run %s: %s: source off failed: %s", self._run.run_id, phase.what, exc)
            verified = {"source_off_error": f"{type(exc).__name__}: {exc}"}
        delivered, reading = phase.dose()
        if reading is not None:
            reading.note = reading.note or f"interrupted ({why})"
        payload = {"what": phase.what, "why": why, **delivered, **verified}
        await self._run.commit(
            events=[EventRecord("uv.interrupted", payload, self.step.name)],
            measurements=[reading] if reading is not None else None,
        )

    @contextlib.asynccontextmanager
    async def busy(self, label: str) -> AsyncIterator[None]:
        """Work the run waits on (an evaluation, a slow device): listeners show it."""
        self._run.emit("busy", self.step.name, label=label)
        try:
            yield
        finally:
            self._run.emit("busy", self.step.name, label="")

    @contextlib.asynccontextmanager
    async def no_pause(self, why: str) -> AsyncIterator[None]:
        """A phase that must run to its end (e.g. UV on): a pause waits until after it."""
        self._run.unpausable = why
        try:
            yield
        finally:
            self._run.unpausable = None
        await self._run.pause_point()

    async def wait(
        self,
        seconds: float,
        *,
        label: str,
        key: str,
        suspenders: Sequence[Suspender] = (),
        tick: float = 1.0,
        on_tick: Callable[[float], Any] | None = None,
        pausable: bool = True,
    ) -> float:
        """Wait ``seconds`` of protocol time in ticks, checkpointing the time waited.

        Time while a suspender holds is not counted. Resumed after a crash, the wait goes
        on from the last checkpointed tick (stored under ``key`` in the step's data).

        Returns the protocol time spent suspended.
        """
        waited = float(self.data.get(key, 0.0))
        suspended = 0.0
        last_saved = waited
        while waited < seconds:
            for suspender in suspenders:
                suspended += await self._run.hold_while(suspender, self)
            if pausable:
                await self._run.pause_point()
            step = min(tick, seconds - waited)
            await self.clock.sleep(step)
            waited += step
            if on_tick is not None:
                result = on_tick(step)
                if asyncio.iscoroutine(result):
                    await result
            self.progress(waited, seconds, label)
            if waited - last_saved >= max(CHECKPOINT_EVERY, tick) or waited >= seconds:
                await self.checkpoint(**{key: waited})
                last_saved = waited
        return suspended


class ProtocolRun:
    """One execution of a protocol, persisted at every checkpoint.

    Create with :meth:`create` (a new run row) or :meth:`open` (an existing run, to
    resume), then ``await execute()``.
    """

    def __init__(
        self,
        protocol: ProtocolDefinition,
        params: BaseModel,
        recorder: Recorder,
        state: RunState,
        status: str,
        *,
        clock: Clock,
        devices: Devices,
        operator: Operator,
        suspend_poll: float = 5.0,
        suspend_limit: float = 600.0,
        max_faults: int = MAX_CONSECUTIVE_FAULTS,
    ) -> None:
        if max_faults < 1:
            raise ValueError(f"max_faults must be at least 1, got {max_faults}")
        self.max_faults = max_faults
        """Faults of one step in a row (this session) after which the run stops paused."""
        self._faults: dict[str, int] = {}
        self.protocol = protocol
        self.params = params
        self.recorder = recorder
        self.state = state
        self.status = status
        self.clock = clock
        self.devices = devices
        self.operator = operator
        self.steps = protocol.steps(params)
        self.listeners: list[Listener] = []
        self.unpausable: str | None = None
        self.uv: UvPhase | None = None
        """The UV phase in progress, if any (a pause ends it at once)."""
        self.suspend_poll = suspend_poll
        self.suspend_limit = suspend_limit
        self._resume = asyncio.Event()
        self._resume.set()
        self._pause_requested = False
        self._task: asyncio.Task[str] | None = None
        self._abort_reason: str | None = None
        self._stop_reason: str | None = None

    # -- construction -------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        protocol: ProtocolDefinition,
        params: BaseModel,
        db: Database,
        actor: Actor,
        sample_id: int | None,
        **kwargs: Any,
    ) -> ProtocolRun:
        """Create a new run row and return a run ready to execute."""
        with db.write() as session:
            run = Run(
                protocol=protocol.name,
                protocol_version=protocol.version,
                sample_id=sample_id,
                operator=actor.operator,
                station=actor.station,
                status="created",
                started_at=kwargs["clock"].now(),
                updated_at=kwargs["clock"].now(),
                parameters=params.model_dump(mode="json"),
                state=RunState().model_dump(mode="json"),
            )
            session.add(run)
            session.flush()
            run_id = run.id
        return cls(protocol, params, Recorder(db, actor, run_id), RunState(), "created", **kwargs)

    @classmethod
    def open(
        cls,
        protocols: dict[str, ProtocolDefinition],
        run_id: int,
        db: Database,
        actor: Actor,
        **kwargs: Any,
    ) -> ProtocolRun:
        """Load an existing run to resume it; its protocol must be known."""
        with db.read() as session:
            row = session.get(Run, run_id)
            if row is None:
                raise LookupError(f"no run {run_id}")
            name, version, params, state, status = (
                row.protocol,
                row.protocol_version,
                row.parameters,
                row.state,
                row.status,
            )
        protocol = protocols.get(name)
        if protocol is None:
            raise LookupError(f"run {run_id} uses protocol {name!r}, which this station lacks")
        if protocol.version != version:
            raise LookupError(
                f"run {run_id} was started with {name} {version}; this station "
                f"has {protocol.version}"
            )
        clock = kwargs.get("clock")
        run_state = RunState.model_validate(state or {})
        if isinstance(clock, VirtualClock) and clock.monotonic() < run_state.protocol_time:
            # A dry run's time stands still while its process is dead.
            kwargs["clock"] = VirtualClock(start=run_state.protocol_time, wall_start=clock.epoch)
        elif isinstance(clock, SystemClock):
            # On the bench, the time a dead process missed has passed all the same.
            missed = 0.0
            if run_state.wall_time is not None:
                missed = max(0.0, (clock.now() - run_state.wall_time).total_seconds())
            kwargs["clock"] = SystemClock(start=run_state.protocol_time + missed)
        return cls(
            protocol,
            protocol.parameters.model_validate(params),
            Recorder(db, actor, run_id),
            run_state,
            status,
            **kwargs,
        )

    @property
    def run_id(self) -> int:
        """The run's database id."""
        return self.recorder.run_id

    # -- listeners and persistence --------------------------------------------------------

    def emit(self, kind: str, step: str | None = None, **payload: Any) -> None:
        """Tell every listener; a failing listener is logged, never fatal."""
        event = EngineEvent(kind, step, payload, self.clock.monotonic())
        for listener in list(self.listeners):
            try:
                listener(event)
            except Exception:  # a broken display must not break the run
                logger.exception("run %s: listener failed on %s", self.run_id, kind)

    async def commit(
        self,
        *,
        status: RunStatus | None = None,
        current_step: str | None = None,
        events: list[EventRecord] | None = None,
        measurements: list[MeasurementRecord] | None = None,
        sample_status: str | None = None,
    ) -> list[int]:
        """Persist the run state (with readings and events) in one transaction."""
        self.state.protocol_time = self.clock.monotonic()
        self.state.wall_time = self.clock.now()
        for e in events or []:
            e.time = e.time or self.clock.now()
        ids = await self.recorder.commit(
            self.state,
            status=status,
            current_step=current_step,
            events=events,
            measurements=measurements,
            sample_status=sample_status,
            time=self.clock.now(),
        )
        if status is not None:
            self.status = status
            self.emit("status", current_step, status=status, message=self.state.message)
        for e in events or []:
            self.emit(e.kind, e.step, **e.payload)
        return ids

    # -- operations -----------------------------------------------------------------------

    @property
    def pause_requested(self) -> bool:
        """Whether a pause was asked for and has not been resumed."""
        return self._pause_requested

    def pause(self) -> None:
        """Ask the run to pause at its next pause point; inside a UV phase, at once (the
        source is switched off first)."""
        self._pause_requested = True
        self._resume.clear()
        uv = self.uv
        if uv is not None and uv.interrupt is None and not uv.task.done():
            uv.interrupt = PAUSED_UV
            uv.task.cancel()
        self.emit(
            "pause.requested",
            None,
            unpausable=self.unpausable,
            uv=uv.what if uv is not None else None,
        )

    def resume(self) -> None:
        """Let a paused run go on."""
        self._pause_requested = False
        self._resume.set()

    def abort(self, reason: str = "aborted by the operator") -> None:
        """Abort the run: the current step is cancelled, devices go to their safe state."""
        self._abort_reason = reason
        self._resume.set()
        if self._task is not None and not self._task.done():
            self._task.cancel()

    def stop(self, reason: str = "the station program was closed") -> None:
        """Stop the run without ending it: devices go to their safe state and the run stays
        resumable (as after a killed process); an interrupted exposure or post-cure is
        decided by the operator on resume, never repeated silently."""
        self._stop_reason = reason
        self._resume.set()
        if self._task is not None and not self._task.done():
            self._task.cancel()

    async def pause_point(self) -> None:
        """Pause here if a pause was asked for (not inside an unpausable phase)."""
        if self._abort_reason is not None:
            raise RunAborted(self._abort_reason)
        if not self._pause_requested or self.unpausable or self.uv is not None:
            return
        self.state.message = "paused by the operator"
        await self.commit(status="paused", events=[EventRecord("run.paused")])
        await self._resume.wait()
        if self._abort_reason is not None:
            raise RunAborted(self._abort_reason)
        self.state.message = ""
        await self.commit(status="running", events=[EventRecord("run.resumed")])

    async def hold_while(self, suspender: Suspender, ctx: StepContext) -> float:
        """Suspend while ``suspender`` holds; return the protocol time spent suspended."""
        reason = await suspender.check()
        if reason is None:
            return 0.0
        start = self.clock.monotonic()
        self.state.message = reason
        await self.commit(
            status="suspended",
            events=[
                EventRecord(
                    "run.suspended", {"suspender": suspender.name, "reason": reason}, ctx.step.name
                )
            ],
        )
        while reason is not None:
            if self.clock.monotonic() - start >= self.suspend_limit:
                choice = await ctx.choose(
                    f"suspended/{ctx.step.name}/{suspender.name}",
                    f"{reason} (for {self.clock.monotonic() - start:.0f} s). "
                    "Keep waiting or abort?",
                    ("keep waiting", "abort"),
                )
                if choice == "abort":
                    raise RunAborted(f"aborted while suspended: {reason}")
                start = self.clock.monotonic()
            await self.clock.sleep(self.suspend_poll)
            reason = await suspender.check()
        held = self.clock.monotonic() - start
        self.state.message = ""
        await self.commit(
            status="running",
            events=[EventRecord("run.unsuspended", {"suspender": suspender.name}, ctx.step.name)],
        )
        return held

    async def execute(self) -> str:
        """Run (or resume) to the end; return the final status."""
        if self.status in FINISHED:
            return self.status
        self._task = asyncio.create_task(self._execute())
        if isinstance(self.clock, VirtualClock):
            self.clock.register(self._task)
        try:
            return await asyncio.shield(self._task)
        finally:
            self.recorder.close()

    async def _safe(self, why: str) -> None:
        """Put every device in its safe state; if that fails, the operator must act."""
        while True:
            try:
                await self.devices.safe_state()
                break
            except Exception as exc:  # the lamp may be on: nothing goes on until it is off
                logger.error("run %s: safe state failed (%s): %s", self.run_id, why, exc)
                await self.commit(
                    events=[EventRecord("devices.safe_failed", {"why": why, "error": str(exc)})]
                )
                choice = await self.operator.choose(
                    Choice(
                        f"safe_state/{why}",
                        f"COULD NOT CONFIRM THE DEVICES ARE SAFE: {exc}. Switch the lamp off at "
                        "its controller, then retry, or confirm it is off by hand.",
                        ("retry", "switched off by hand"),
                    )
                )
                if choice == "switched off by hand":
                    await self.commit(
                        events=[EventRecord("devices.safe", {"why": why, "manual": True})]
                    )
                    return
        await self.commit(events=[EventRecord("devices.safe", {"why": why})])

    async def _execute(self) -> str:
        resumed = self.status != "created"
        await self._safe("start-up")
        await self.commit(
            status="running",
            events=[
                EventRecord(
                    "run.resumed" if resumed else "run.started",
                    {"protocol": self.protocol.name, "version": self.protocol.version},
                )
            ],
        )
        try:
            for step in self.steps:
                if self.state.step(step.name).status in ("done", "skipped"):
                    continue
                await self._run_step(step)
        except asyncio.CancelledError:
            if self._stop_reason is None or self._abort_reason is not None:
                return await self._end("aborted", "abort", self._abort_reason or "aborted")
            return await self._stop_here(self._stop_reason)
        except OperatorDeclined as exc:
            # a decision only the operator can make (retry or abort, repeat or scrap) was
            # put off: nothing goes on, and nothing is decided for them
            return await self._stop_here(f"decision put off ({exc})")
        except RunAborted as exc:
            return await self._end("aborted", "abort", self._abort_reason or str(exc) or "aborted")
        except RunScrapped as exc:
            return await self._end("scrapped", "scrap", str(exc), sample_status="scrapped")
        except FaultLimitReached as exc:
            return await self._stop_here(str(exc))
        return await self._end("completed", "end of run", None, sample_status="done")

    async def _stop_here(self, reason: str) -> str:
        """Safe and paused, resumable: the run is not over."""
        return await self._end(
            "paused",
            "stop",
            reason,
            event="run.stopped",
            message=f"stopped: {reason}; resume to go on",
        )

    async def _end(
        self,
        status: RunStatus,
        why: str,
        reason: str | None,
        *,
        event: str | None = None,
        message: str | None = None,
        sample_status: str | None = None,
    ) -> str:
        """Put the devices safe, then record how the run left off (``run.<status>`` with
        its reason unless ``event`` says otherwise); return the status."""
        await self._safe(why)
        self.state.message = message if message is not None else (reason or "")
        payload = {} if reason is None else {"reason": reason}
        await self.commit(
            status=status,
            events=[EventRecord(event or f"run.{status}", payload)],
            sample_status=sample_status,
        )
        return status

    async def _run_step(self, step: Step) -> None:
        state = self.state.step(step.name)
        if state.status in ("running", "interrupted") and self._irreversibly_started(step, state):
            await self._decide_interrupted(step, state)
        while True:
            first = state.status == "pending"
            state.status = "running"
            if first or state.started_at is None:
                state.attempts += 1
                state.started_at = self.clock.monotonic()
            await self.commit(
                current_step=step.name,
                sample_status=step.sample_status_while,
                events=[
                    EventRecord(
                        "step.started" if first else "step.resumed",
                        {"attempt": state.attempts, "title": step.title},
                        step.name,
                    )
                ],
            )
            ctx = StepContext(self, step, state)
            try:
                await step.run(ctx)
            except (RunAborted, RunScrapped, asyncio.CancelledError):
                raise
            except UvInterrupted as exc:
                await self._paused_mid_uv(step, state, str(exc))
                continue
            except OperatorDeclined as exc:
                await self._fault(step, state, f"operator declined: {exc}")
                continue
            except Exception as exc:  # device faults and the like: safe, pause, decide
                logger.warning("run %s step %s failed: %s", self.run_id, step.name, exc)
                await self._fault(step, state, f"{type(exc).__name__}: {exc}")
                continue
            state.status = "done"
            state.finished_at = self.clock.monotonic()
            self._faults.pop(step.name, None)
            await self.commit(
                sample_status=step.sample_status_after,
                events=[
                    EventRecord(
                        "step.completed",
                        {
                            "protocol_seconds": round(
                                state.finished_at - (state.started_at or 0.0), 3
                            )
                        },
                        step.name,
                    )
                ],
            )
            return

    async def _fault(self, step: Step, state: StepState, message: str) -> None:
        await self._safe(f"fault in {step.name}")
        self.state.message = message
        await self.commit(
            status="paused", events=[EventRecord("step.fault", {"error": message}, step.name)]
        )
        faults = self._faults[step.name] = self._faults.get(step.name, 0) + 1
        if faults >= self.max_faults:
            raise FaultLimitReached(
                f"{step.name} faulted {faults} times in a row (limit {self.max_faults}): "
                f"{message}; clear the cause, then resume"
            )
        ctx = StepContext(self, step, state)
        choice = await ctx.choose(
            f"fault/{step.name}",
            f"{step.title or step.name}: {message}. Devices are in their safe state. "
            "Retry once the fault is cleared, or abort the run?",
            ("retry", "abort"),
        )
        if choice == "abort":
            raise RunAborted(f"aborted after fault in {step.name}: {message}")
        self.state.message = ""
        await self.commit(status="running")
        if self._irreversibly_started(step, state):
            await self._decide_interrupted(step, state)

    async def _paused_mid_uv(self, step: Step, state: StepState, why: str) -> None:
        """A pause ended a UV phase (source off, dose recorded): stay paused, then the
        operator decides on resume whether to repeat the step or scrap the sample."""
        state.status = "interrupted"
        self.state.message = (
            f"paused during {step.title or step.name}: the UV source is off; resume to "
            "repeat the step or scrap the sample"
        )
        await self.commit(
            status="paused", events=[EventRecord("run.paused", {"during": why}, step.name)]
        )
        await self._resume.wait()
        if self._abort_reason is not None:
            raise RunAborted(self._abort_reason)
        self.state.message = ""
        await self.commit(status="running", events=[EventRecord("run.resumed")])
        await self._decide_interrupted(step, state)

    @staticmethod
    def _irreversibly_started(step: Step, state: StepState) -> bool:
        return not step.repeatable and bool(state.data.get(IRREVERSIBLE))

    async def _decide_interrupted(self, step: Step, state: StepState) -> None:
        await self.commit(
            events=[
                EventRecord(
                    "step.interrupted",
                    {"attempt": state.attempts, "data": dict(state.data)},
                    step.name,
                )
            ]
        )
        state.status = "interrupted"
        ctx = StepContext(self, step, state)
        choice = await ctx.choose(
            f"interrupted/{step.name}",
            f"{step.title or step.name} was interrupted and cannot simply go on. Repeat it "
            "on this sample, or scrap the sample?",
            ("repeat", "scrap"),
        )
        if choice == "scrap":
            raise RunScrapped(f"{step.name} interrupted; sample scrapped by the operator")
        reason = await ctx.enter_text(f"repeat/{step.name}", f"Why repeat {step.name}?")
        state.earlier.append(state.data)
        state.data = {}
        state.status = "pending"
        state.started_at = None
        await self.commit(events=[EventRecord("step.repeat", {"reason": reason}, step.name)])
