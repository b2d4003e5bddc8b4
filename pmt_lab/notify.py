"""Notifications: tell a person when the bench needs one, wherever they are in the lab.

A run listener (:class:`RunNotices`) turns the protocol engine's events into
:class:`Notice` objects — a prompt that waits for an absent technician, a fault that
paused the run, mass constancy reached, a UV phase started or ended, the run finished —
each with the sample, the step and what to do. A :class:`Notifier` delivers them through
apprise (e-mail, Matrix, Slack, ntfy, a JSON web hook, …), one worker thread per URL.

What this module must never do: block, slow or fail a run. The listener only puts a
notice on a queue; delivery, retries with back-off and their records (``notify.retry``,
``notify.failed`` events) happen on the workers' threads. Nor may it show or log a
notification URL whole: URLs carry credentials, and only :func:`redact_url` forms leave
this module. apprise is imported when a notifier is built, not with this module.
"""

from __future__ import annotations

import datetime as dt
import logging
import queue
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from pmt_lab.errors import BadInputError

if TYPE_CHECKING:
    from pmt_lab.config import NotifySection
    from pmt_lab.db import Database
    from pmt_lab.db.repository import Actor
    from pmt_lab.protocols.engine import EngineEvent, ProtocolRun, Step

logger = logging.getLogger(__name__)

#: apprise's notification types, by how urgent the notice is.
LEVELS = ("info", "success", "warning", "failure")

_URL_IN_TEXT = re.compile(r"[a-zA-Z][a-zA-Z0-9+.-]*://\S+")


@dataclass(frozen=True)
class Notice:
    """One message for the technician.

    Parameters
    ----------
    title
        One line: the sample and what happened.
    body
        What the bench is waiting for and what to do, with the step and the station.
    level
        ``info``, ``success``, ``warning`` or ``failure`` (apprise's notify types).
    event
        The engine event kind the notice was made from (``prompt``, ``step.fault``, …).
    step
        The protocol step it concerns, if any.
    run_id
        The run it concerns, if any (its retry records are stored with it).
    sample_id
        The run's sample, if any.
    """

    title: str
    body: str
    level: str = "info"
    event: str = ""
    step: str | None = None
    run_id: int | None = None
    sample_id: int | None = None


def redact_url(url: str) -> str:
    """The apprise URL as it may be shown: its plugin's privacy form, without options.

    ``json://user:pw@host/hook`` → ``json://user:****@host/hook``; a Slack or Matrix token
    becomes ``T...A``. A URL apprise does not know shows only its scheme.
    """
    apprise = _apprise()
    scheme = url.split("://", 1)[0] if "://" in url else "?"
    try:
        plugin = apprise.Apprise.instantiate(url, suppress_exceptions=True)
    except Exception:  # apprise raises various types for malformed URLs
        plugin = None
    if not plugin:
        return f"{scheme}://<redacted>"
    return str(plugin.url(privacy=True)).split("?", 1)[0]


def scrub_error(text: str) -> str:
    """A delivery error as it may be logged: any URL in it replaced."""
    return _URL_IN_TEXT.sub("<url>", text).strip()


class _ScrubURLs(logging.Filter):
    """Rewrites apprise's own log records so that no URL in them is shown whole."""

    def filter(self, record: logging.LogRecord) -> bool:
        record.msg = scrub_error(record.getMessage())
        record.args = None
        return True


def _apprise() -> Any:
    """apprise, imported now, with its logger made safe to show (URLs scrubbed)."""
    import apprise

    apprise_logger = logging.getLogger("apprise")
    if not any(isinstance(f, _ScrubURLs) for f in apprise_logger.filters):
        apprise_logger.addFilter(_ScrubURLs())
    return apprise


Record = Callable[[Notice, str, dict[str, Any]], None]
"""Stores a delivery record: ``(notice, kind, payload)`` → an event row."""

Send = Callable[[Notice], str | None]
"""Delivers one notice to one destination; returns ``None`` or why it failed."""


class _Destination:
    """One URL's queue and worker thread: notices go out in order, retried on failure."""

    def __init__(self, name: str, send: Send, notifier: Notifier) -> None:
        self.name = name
        self.send = send
        self.notifier = notifier
        self.queue: queue.Queue[Notice | None] = queue.Queue()
        self.thread = threading.Thread(target=self._work, name=f"notify-{name}", daemon=True)
        self.thread.start()

    def _work(self) -> None:
        while True:
            notice = self.queue.get()
            try:
                if notice is None:
                    return
                self._deliver(notice)
            finally:
                self.queue.task_done()

    def _deliver(self, notice: Notice) -> None:
        settings = self.notifier
        delay = settings.retry_delay
        attempt = 1
        while True:
            started = time.monotonic()
            try:
                error = self.send(notice)
            except Exception as exc:  # a broken plugin must not end this worker
                error = f"{type(exc).__name__}: {exc}"
            if error is None:
                logger.info("notified %s: %s", self.name, notice.title)
                settings.delivered.append((self.name, notice))
                return
            error = scrub_error(error) or "delivery failed"
            seconds = round(time.monotonic() - started, 3)
            if attempt > settings.retries or settings.stopping.is_set():
                logger.error(
                    "notification to %s given up after %d attempts: %s (%s)",
                    self.name,
                    attempt,
                    notice.title,
                    error,
                )
                settings.record_safely(
                    notice,
                    "notify.failed",
                    {"to": self.name, "attempts": attempt, "error": error, "title": notice.title},
                )
                return
            logger.warning(
                "notification to %s failed (attempt %d, %.3f s): %s; retrying in %g s",
                self.name,
                attempt,
                seconds,
                error,
                delay,
            )
            settings.record_safely(
                notice,
                "notify.retry",
                {
                    "to": self.name,
                    "attempt": attempt,
                    "error": error,
                    "retry_in_s": delay,
                    "title": notice.title,
                },
            )
            if settings.stopping.wait(delay):
                # the program is ending: one last try now instead of waiting out the delay
                attempt = settings.retries
            attempt += 1
            delay = min(delay * 2.0, settings.retry_max_delay)


class Notifier:
    """Delivers notices to every destination, each on its own worker thread.

    Parameters
    ----------
    destinations
        ``(shown name, send)`` per destination; the name is what logs and records show
        (a redacted URL).
    record
        Stores ``notify.retry`` / ``notify.failed`` records (called on a worker thread);
        ``None`` only logs them.
    retries
        Retries after the first failed attempt before a notice is given up.
    retry_delay
        Wait before the first retry, s; doubled with each retry up to ``retry_max_delay``.
    retry_max_delay
        Longest wait between two attempts, s.
    """

    def __init__(
        self,
        destinations: Sequence[tuple[str, Send]],
        *,
        record: Record | None = None,
        retries: int = 5,
        retry_delay: float = 5.0,
        retry_max_delay: float = 300.0,
    ) -> None:
        self.record = record
        self.retries = retries
        self.retry_delay = retry_delay
        self.retry_max_delay = retry_max_delay
        self.stopping = threading.Event()
        self.delivered: deque[tuple[str, Notice]] = deque(maxlen=1000)
        """``(destination, notice)`` of the last 1000 deliveries that succeeded, in order."""
        self._destinations = [_Destination(name, send, self) for name, send in destinations]
        self._closed = False

    @property
    def destinations(self) -> list[str]:
        """The destinations' shown (redacted) names."""
        return [d.name for d in self._destinations]

    def submit(self, notice: Notice) -> None:
        """Queue ``notice`` for every destination; returns at once, never raises."""
        if self._closed:
            logger.warning("notifier closed; not sent: %s", notice.title)
            return
        for destination in self._destinations:
            destination.queue.put(notice)

    def record_safely(self, notice: Notice, kind: str, payload: dict[str, Any]) -> None:
        """Store a delivery record; a database problem is logged, never raised."""
        if self.record is None:
            return
        try:
            self.record(notice, kind, payload)
        except Exception:
            logger.exception("could not record %s for %s", kind, notice.title)

    def close(self, timeout: float = 10.0) -> int:
        """Let queued notices go out for at most ``timeout`` s, then stop.

        A notice still failing when the time is up gets one last attempt and is then given
        up (recorded ``notify.failed``). Returns how many notices were still queued when
        the workers were left (they are daemon threads and die with the program).
        """
        if self._closed:
            return 0
        self._closed = True
        deadline = time.monotonic() + timeout
        for destination in self._destinations:
            destination.queue.put(None)
        for destination in self._destinations:
            destination.thread.join(max(0.0, deadline - time.monotonic()))
        if any(d.thread.is_alive() for d in self._destinations):
            self.stopping.set()
            for destination in self._destinations:
                destination.thread.join(max(1.0, deadline - time.monotonic()))
        left = sum(max(0, d.queue.qsize() - 1) for d in self._destinations if d.thread.is_alive())
        if left:
            logger.warning("%d notification(s) not sent before the program ended", left)
        return left


def apprise_sender(url: str) -> Send:
    """A :data:`Send` for one apprise URL.

    Raises
    ------
    BadInputError
        apprise does not know the URL (the message shows only its redacted form).
    """
    apprise = _apprise()
    plugin = apprise.Apprise.instantiate(url, suppress_exceptions=True)
    if not plugin:
        raise BadInputError(
            f"notify.urls: {redact_url(url)} is not a notification URL apprise knows "
            "(see https://github.com/caronc/apprise/wiki for the forms)"
        )
    service = apprise.Apprise()
    service.add(plugin)

    def send(notice: Notice) -> str | None:
        messages: list[str] = []

        def log(entry: Any, _plugin: Any) -> None:
            messages.append(str(getattr(entry, "message", entry)))

        result = service.notify(
            body=notice.body,
            title=notice.title,
            notify_type=notice.level if notice.level in LEVELS else "info",
            log_callback=log,
            log_level=logging.WARNING,
        )
        if result:
            return None
        return scrub_error("; ".join(messages[-2:])) or "delivery failed"

    return send


def database_recorder(db: Database, actor: Actor, clock: Callable[[], dt.datetime]) -> Record:
    """A :data:`Record` that appends delivery records to the audit log (run and sample
    of the notice), stamped with ``clock()``."""
    from pmt_lab.db.repository import record_event

    def record(notice: Notice, kind: str, payload: dict[str, Any]) -> None:
        with db.write() as session:
            record_event(
                session,
                actor,
                kind,
                {**payload, "event": notice.event},
                run_id=notice.run_id,
                sample_id=notice.sample_id,
                step=notice.step,
                time=clock(),
            )

    return record


def notifier_from_settings(section: NotifySection, record: Record | None = None) -> Notifier | None:
    """The notifier for the config's ``notify`` section, or ``None`` with no URLs.

    Raises
    ------
    BadInputError
        A URL apprise does not know.
    """
    if not section.urls:
        return None
    destinations = [(redact_url(url), apprise_sender(url)) for url in section.urls]
    return Notifier(
        destinations,
        record=record,
        retries=section.retries,
        retry_delay=section.retry_delay,
        retry_max_delay=section.retry_max_delay,
    )


# -- which engine events a person must hear about ----------------------------------------

#: Events after which the technician is known to be at the bench (they just answered).
_ANSWERS = frozenset(
    {"operator.confirmed", "operator.chose", "operator.entered", "measurement", "run.started"}
)
_FINISHED = {
    "run.completed": ("finished", "success", "Take the sample out; the run is complete."),
    "run.aborted": ("aborted", "warning", "The devices are in their safe state."),
    "run.scrapped": ("ended: sample scrapped", "warning", "The devices are in their safe state."),
    "run.stopped": (
        "stopped (resumable)",
        "warning",
        "The devices are in their safe state; resume the run at the station.",
    ),
}


@dataclass
class RunNotices:
    """Turns one run's engine events into notices (pure: no I/O, no clock of its own).

    Parameters
    ----------
    steps
        The protocol's steps in order (titles, and which steps are non-repeatable).
    sample
        The sample's label, as the technician knows it.
    station
        The station's name.
    run_id
        The run's id.
    sample_id
        The run's sample's id.
    prompt_idle
        A prompt becomes a notice only if nobody answered a prompt, and no notice went
        out, for this long (protocol s): the person at the bench needs no message.
    """

    steps: Sequence[Step]
    sample: str
    station: str
    run_id: int
    sample_id: int | None = None
    prompt_idle: float = 300.0
    _last_contact: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self._titles = {s.name: (s.title or s.name) for s in self.steps}

    def _title(self, step: str | None) -> str:
        return self._titles.get(step or "", step or "")

    def _next(self, step: str | None) -> str:
        names = [s.name for s in self.steps]
        if step in names and names.index(step) + 1 < len(names):
            following = self.steps[names.index(step) + 1]
            return following.title or following.name
        return ""

    def _notice(self, event: EngineEvent, what: str, body: str, level: str = "info") -> Notice:
        self._last_contact = event.protocol_time
        where = f"run {self.run_id} at {self.station}"
        sample = self.sample or f"run {self.run_id}"
        return Notice(
            title=f"{sample}: {what}",
            body=f"{body}\n({where})",
            level=level,
            event=event.kind,
            step=event.step,
            run_id=self.run_id,
            sample_id=self.sample_id,
        )

    def notice(self, event: EngineEvent) -> Notice | None:
        """The notice ``event`` calls for, or ``None``."""
        kind, payload, step = event.kind, event.payload, event.step
        title = self._title(step)
        if kind in _ANSWERS:
            self._last_contact = event.protocol_time
            return None
        if kind == "prompt":
            idle = None if self._last_contact is None else event.protocol_time - self._last_contact
            if idle is not None and idle < self.prompt_idle:
                return None
            text = str(payload.get("text", "")) or "the station is waiting for an answer"
            return self._notice(event, f"{title} needs you", f"{title}: {text}")
        if kind == "step.fault":
            return self._notice(
                event,
                f"FAULT in {title}, run paused",
                f"{title}: {payload.get('error', '')}. The devices are in their safe state. "
                "Clear the fault, then choose retry or abort at the station.",
                "failure",
            )
        if kind == "devices.safe_failed":
            return self._notice(
                event,
                "DEVICES NOT CONFIRMED SAFE",
                f"{payload.get('error', '')}. Switch the lamp off at its controller, then "
                "answer the prompt at the station.",
                "failure",
            )
        if kind == "mass_constancy" and payload.get("state") == "constant":
            following = self._next(step)
            return self._notice(
                event,
                f"mass constant ({title})",
                f"{title}: {payload.get('reason', 'the mass is constant')}."
                + (f" Next: {following}." if following else ""),
                "success",
            )
        if kind == "step.irreversible":
            return self._notice(
                event,
                f"{title} started",
                f"{title}: {payload.get('what', 'started')}. Keep clear of the UV until it "
                "has ended.",
                "warning",
            )
        if kind == "step.completed" and not self._repeatable(step):
            following = self._next(step)
            return self._notice(
                event,
                f"{title} ended",
                f"{title} ended." + (f" Next: {following}." if following else ""),
            )
        if kind in _FINISHED:
            what, level, advice = _FINISHED[kind]
            reason = str(payload.get("reason", ""))
            return self._notice(
                event,
                f"run {what}",
                (f"Run {what}: {reason}. " if reason else f"Run {what}. ") + advice,
                level,
            )
        return None

    def _repeatable(self, step: str | None) -> bool:
        return next((s.repeatable for s in self.steps if s.name == step), True)


def watch_run(
    run: ProtocolRun, notifier: Notifier, sample: str, *, prompt_idle: float = 300.0
) -> RunNotices:
    """Subscribe ``notifier`` to ``run``'s events; returns the rules that decide.

    The listener costs the run a dictionary lookup and a queue put per event.
    """
    rules = RunNotices(
        run.steps,
        sample,
        run.recorder.actor.station,
        run.run_id,
        run.recorder.sample_id,
        prompt_idle,
    )

    def listener(event: EngineEvent) -> None:
        notice = rules.notice(event)
        if notice is not None:
            notifier.submit(notice)

    run.listeners.append(listener)
    return rules


def sample_label(db: Database, run_id: int) -> str:
    """The label of run ``run_id``'s sample, or ``""``."""
    from pmt_lab.db.models import Run, Sample

    with db.read() as session:
        row = session.get(Run, run_id)
        sample = session.get(Sample, row.sample_id) if row is not None and row.sample_id else None
        return sample.label if sample is not None else ""
