"""The Run screen: steps and their states, the current step, countdown, balance, controls.

Everything shown comes from the app's :class:`~pmt_lab.tui.model.RunModel`; the screen
redraws when the app bumps ``run_revision``. Pause, resume and abort go to the engine
(abort behind a confirmation); operator prompts arrive as modal dialogs on top.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import ClassVar

from sqlalchemy import select
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.widgets import DataTable, Sparkline, Static

from pmt_lab.db.models import Run, Sample
from pmt_lab.protocols.recorder import FINISHED
from pmt_lab.tui.dialogs import FormDialog, PickDialog
from pmt_lab.tui.run_params import form_fields, parse
from pmt_lab.tui.screens.base import PmtScreen
from pmt_lab.tui.widgets import Countdown
from pmt_lab.tui.widgets.countdown import format_seconds

logger = logging.getLogger(__name__)

#: s of work after which the Run screen names what the run is busy with.
BUSY_AFTER = 0.5

STATE_MARKS = {
    "pending": "·",
    "running": "▶",
    "done": "✔",
    "fault": "✘",
    "interrupted": "!",
    "skipped": "–",
    "failed": "✘",
}


class RunScreen(PmtScreen):
    """Run the PMT protocol on the station."""

    SCREEN_TITLE = "Run"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("n", "new_run", "New run"),
        Binding("p", "pause", "Pause/Resume"),
        Binding("r", "resume", "Resume run"),
        Binding("a", "abort", "Abort"),
    ]

    def __init__(self) -> None:
        super().__init__()
        self._shown: dict[str, str] = {}
        self._cells: dict[str, str] = {}
        self._run_shown: int | None = None
        self._cursor_shown: str | None = None
        self._masses_shown = -1

    def compose_body(self) -> ComposeResult:
        with Horizontal(id="run-layout"):
            yield DataTable(id="steps", cursor_type="row", zebra_stripes=False)
            with Vertical(id="run-detail"):
                yield Static("No run. Press n to start one on a sample.", id="run-status")
                yield Static("", id="step-title")
                yield Static("", id="step-prompt")
                yield Countdown(id="countdown")
                yield Static("", id="protocol-left")
                yield Static("", id="busy")
                yield Static("", id="result")
                yield Static("", id="reading")
                yield Sparkline([], id="mass-curve")
                yield Static("", id="constancy")
                yield Static("", id="run-log")

    def on_mount(self) -> None:
        super().on_mount()
        table = self.query_one("#steps", DataTable)
        table.add_columns(" ", "step")
        self.watch(self.app, "run_revision", self._redraw)
        self.set_interval(0.25, self._show_busy)

    def _show_busy(self) -> None:
        """Work taking longer than :data:`BUSY_AFTER` s is named, with its time so far."""
        model = self.pmt.model
        text = ""
        if model.busy and model.busy_since is not None:
            waited = time.monotonic() - model.busy_since
            if waited > BUSY_AFTER:
                text = f"[reverse] working [/reverse] {model.busy}… {waited:.0f} s"
        self._set("#busy", text)

    def _set(self, selector: str, text: str) -> None:
        # Only what changed is updated: a countdown tick repaints two lines, not the screen.
        if self._shown.get(selector) != text:
            self._shown[selector] = text
            self.query_one(selector, Static).update(text)

    def _redraw(self, _: int) -> None:
        model = self.pmt.model
        table = self.query_one("#steps", DataTable)
        if table.row_count != len(model.steps) or self._run_shown != model.run_id:
            table.clear()
            self._cells.clear()
            self._run_shown = model.run_id
            for name, title, hazard in model.steps:
                label = f"{title} ⚠" if hazard else title
                table.add_row("", label, key=name)
        for name in [step[0] for step in model.steps]:
            state = model.states.get(name, "pending")
            attempt = model.attempts.get(name, 0)
            text = state if attempt <= 1 else f"{state} (#{attempt})"
            if self._cells.get(name) != text:
                self._cells[name] = text
                table.update_cell(name, table.ordered_columns[0].key, STATE_MARKS.get(state, "?"))
        names = [n for n, _, _ in model.steps]
        if model.current in names and self._cursor_shown != model.current:
            self._cursor_shown = model.current
            table.move_cursor(row=names.index(model.current))
        if model.run_id is None:
            status = "No run. Press n to start one on a sample."
        else:
            status = (
                f"Run {model.run_id} · {model.sample or 'no sample'} · {model.status.upper()}"
                f" · protocol time {format_seconds(model.protocol_time)}"
            )
        self._set("#run-status", status)
        titles = {n: t for n, t, _ in model.steps}
        current = titles.get(model.current or "", "")
        hazard = {n: h for n, _, h in model.steps}.get(model.current or "")
        state = model.states.get(model.current or "", "")
        step_text = f"[b]{current}[/b] ({state})" if current else ""
        if hazard:
            step_text += f"   [reverse] {hazard} [/reverse]"
        self._set("#step-title", step_text)
        prompt = ""
        if model.message:
            prompt = model.message
        elif model.prompt and model.status not in FINISHED:
            # the request's own words (as its dialog shows them), not its key
            words = model.prompt_text.strip().split("\n")[0] or model.prompt
            prompt = f"waiting for the technician: {words}"
        self._set("#step-prompt", prompt)
        countdown = self.query_one(Countdown)
        if model.progress is not None and model.progress.step == model.current:
            countdown.show(model.progress.label, model.progress.done, model.progress.total)
        else:
            countdown.clear()
        self._set("#reading", f"last reading: {model.last_reading}" if model.last_reading else "")
        if self._masses_shown != len(model.masses):
            self._masses_shown = len(model.masses)
            spark = self.query_one("#mass-curve", Sparkline)
            spark.data = list(model.masses)
            spark.display = bool(model.masses)
        self._set("#constancy", f"mass constancy {model.constancy}" if model.constancy else "")
        self._set("#run-log", "\n".join(model.log[-3:]))
        left = model.time_left() if model.run_id is not None else 0.0
        self._set(
            "#protocol-left",
            f"whole protocol: {format_seconds(left)} of timed steps left (prompts extra)"
            if model.run_id is not None and model.status not in FINISHED and left > 0
            else "",
        )
        result = ""
        if model.result:
            result = f"[b]Result:[/b] {model.result}; the sample's report: Samples (3)"
        self._set("#result", result)

    def action_pause(self) -> None:
        """Pause at the next pause point, or resume a paused run."""
        self.pmt.action_pause_run()

    def action_resume(self) -> None:
        """Offer the station's unfinished runs for resume."""
        self.pmt.action_resume_run()

    def action_abort(self) -> None:
        """Abort after a confirmation."""
        self.pmt.action_abort_run()

    def _startable_samples(self) -> list[tuple[int, str]]:
        ctx = self.pmt.context
        with ctx.db.read() as session:
            busy = set(
                session.scalars(
                    select(Run.sample_id).where(
                        Run.sample_id.is_not(None), Run.status.not_in(sorted(FINISHED))
                    )
                )
            )
            rows = session.scalars(
                select(Sample)
                .where(Sample.status.not_in(["scrapped", "completed"]))
                .order_by(Sample.id)
            ).all()
            return [
                (
                    s.id,
                    f"{s.label}  ({s.status}"
                    + (f", design {s.design_id})" if s.design_id else ", no design)"),
                )
                for s in rows
                if s.id not in busy
            ]

    @work(group="run-dialog", exclusive=True)
    async def action_new_run(self) -> None:
        """Pick a sample and start the PMT protocol on it."""
        if self.pmt.run_active():
            self.notify("a run is already active", severity="warning")
            return
        if await self.pmt.wait_for_station() is None:
            self.notify("the station is not open", severity="error")
            return
        rows = await asyncio.to_thread(self._startable_samples)
        if not rows:
            self.notify("no sample to run: create one on the Samples screen (3)")
            return
        sample_id = await self.app.push_screen_wait(
            PickDialog("New run", "Run the PMT protocol on which sample?", rows)
        )
        if sample_id is None:
            return
        calibration = False
        if await asyncio.to_thread(self.pmt.sample_design, sample_id) is None:
            answer = await self.app.push_screen_wait(
                PickDialog(
                    "No design",
                    "This sample has no design, so there is nothing to expose. Attach a "
                    "design on the Designs screen (5) first, or expose the printer's "
                    "calibration pattern (no evaluation against a target).",
                    [
                        (0, "cancel: attach a design first"),
                        (1, "expose the calibration pattern"),
                    ],
                )
            )
            if answer != 1:
                self.notify("no run started: attach a design on the Designs screen (5)")
                return
            calibration = True
        base = self.pmt.context.params
        answers = await self.app.push_screen_wait(
            FormDialog(
                "Run parameters",
                "Check the run's parameters (Enter starts the run; Esc cancels).",
                form_fields(base),
                lambda a: r if isinstance(r := parse(a, base), str) else None,
            )
        )
        if answers is None:
            self.notify("no run started")
            return
        params = parse(answers, base)
        assert not isinstance(params, str)
        await self.pmt.start_run(sample_id, calibration=calibration, params=params)
