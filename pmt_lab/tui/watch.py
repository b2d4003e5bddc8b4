"""Watching a bench that another TUI controls: the run as the database records it.

A watcher (``pmt-lab serve --watch``, or any TUI started while another holds the bench)
never opens the devices. It reads the station's newest run and that run's events from
the database every few seconds and builds the same :class:`~pmt_lab.tui.model.RunModel`
the controller's screens show, so a phone in the lab sees the steps, the status and the
readings of the run at the bench. Progress ticks and open prompts are not stored, so a
watcher shows the countdown from the step's last checkpoint only.

Which actions a watcher may take is decided here too (:func:`watcher_may`): looking
around (switching screens, picking what to view, moving a cursor) yes; anything that
changes the bench or the database no.
"""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy import select

from pmt_lab.db import Database
from pmt_lab.db.models import Event, Run, Sample
from pmt_lab.protocols.engine import EngineEvent, ProtocolDefinition
from pmt_lab.protocols.recorder import FINISHED, RunState
from pmt_lab.tui.model import RunModel

logger = logging.getLogger(__name__)

#: App and screen actions that only change what this watcher sees.
WATCH_ACTIONS = frozenset(
    {
        "switch_mode",
        "request_quit",
        "quit",
        "toggle_dark",
        "help",
        "pick_sample",
        "pick_batch",
        "search",
        "command_palette",
        "focus_next",
        "focus_previous",
        "back",
        "bell",
    }
)


def watcher_may(action: str, target_kind: str) -> bool:
    """Whether a watcher may run ``action`` on a target of kind ``app``, ``screen``,
    ``dialog`` or ``widget``.

    A widget's own actions (cursor, scrolling, editing a search box) and the dialogs that
    an allowed action opened are harmless; app and screen actions must be on the list.
    """
    if target_kind in ("widget", "dialog"):
        return True
    return action in WATCH_ACTIONS


def watched_model(
    db: Database, station: str, protocols: dict[str, ProtocolDefinition]
) -> RunModel | None:
    """The model of ``station``'s run a watcher should see, or ``None`` without runs.

    That is its unfinished run if it has one, else its newest run. Built from the run's
    row and its events, in the order they were recorded.
    """
    with db.read() as session:
        run = (
            session.scalars(
                select(Run)
                .where(Run.station == station, Run.status.not_in(sorted(FINISHED)))
                .order_by(Run.id.desc())
                .limit(1)
            ).first()
            or session.scalars(
                select(Run).where(Run.station == station).order_by(Run.id.desc()).limit(1)
            ).first()
        )
        if run is None:
            return None
        sample = session.get(Sample, run.sample_id) if run.sample_id else None
        events = session.execute(
            select(Event.kind, Event.step, Event.payload)
            .where(Event.run_id == run.id)
            .order_by(Event.id)
        ).all()
        return model_of_record(
            run, sample.label if sample is not None else "", list(events), protocols
        )


def model_of_record(
    run: Run,
    sample: str,
    events: list[Any],
    protocols: dict[str, ProtocolDefinition],
) -> RunModel:
    """A :class:`RunModel` from a run row and its ``(kind, step, payload)`` events."""
    state = RunState.model_validate(run.state or {})
    model = RunModel(run.id, sample, run.status, state.message)
    protocol = protocols.get(run.protocol)
    if protocol is not None:
        try:
            steps = protocol.steps(protocol.parameters.model_validate(run.parameters))
            model.steps = [(s.name, s.title or s.name, s.hazard) for s in steps]
        except ValueError:  # parameters of another version: show the recorded steps only
            model.steps = [(name, name, None) for name in state.steps]
    else:
        model.steps = [(name, name, None) for name in state.steps]
    for kind, step, payload in events:
        model.apply(EngineEvent(kind, step, dict(payload or {}), state.protocol_time))
    for name, _, _ in model.steps:
        step_state = state.steps.get(name)
        if step_state is not None:
            model.states[name] = step_state.status
            model.attempts[name] = step_state.attempts
        else:
            model.states.setdefault(name, "pending")
    model.current = run.current_step
    model.status = run.status
    model.message = state.message
    model.protocol_time = state.protocol_time
    if run.status in FINISHED:
        model.printer_uv = model.lamp_uv = False
    return model
