"""The pmt-lab TUI: one app, six screens, the protocol run in a worker.

The app is built with a :class:`~pmt_lab.tui.context.StationContext` (the station passed
in, real or simulated) and never imports a simulator. It opens the station in a worker
that keeps it open for the app's lifetime and leaves it safe on exit, offers unfinished
runs for resume, runs the protocol in an exclusive async worker, and turns the engine's
events into messages that update the shared :class:`~pmt_lab.tui.model.RunModel`.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import io
import logging
import time
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select
from textual import on, work
from textual.app import App
from textual.binding import Binding, BindingType
from textual.reactive import reactive

from pmt_lab.db.models import Design, Run, Sample
from pmt_lab.notify import watch_run
from pmt_lab.protocols.engine import EngineEvent, ProtocolRun
from pmt_lab.protocols.operator import Confirmation
from pmt_lab.protocols.pmt import PROTOCOLS
from pmt_lab.protocols.recorder import FINISHED
from pmt_lab.tui.context import StationContext
from pmt_lab.tui.dialogs import ConfirmDialog, PickDialog, YesNoDialog
from pmt_lab.tui.messages import EngineUpdate, HazardChanged, ProgressTick, RunFinished
from pmt_lab.tui.model import Progress, RunModel
from pmt_lab.tui.operator import TuiOperator
from pmt_lab.tui.screens import (
    DesignsScreen,
    MeasurementsScreen,
    ReportsScreen,
    RunScreen,
    SamplesScreen,
    StationScreen,
)

if TYPE_CHECKING:
    from pmt_lab.station import Station

logger = logging.getLogger(__name__)

#: s between two reads of the watched run from the database.
WATCH_POLL = 2.0

MODE_KEYS = (
    ("1", "run", "Run"),
    ("2", "station", "Station"),
    ("3", "samples", "Samples"),
    ("4", "measurements", "Measure"),
    ("5", "designs", "Designs"),
    ("6", "reports", "Reports"),
)


def load_bitmap(ctx: StationContext, design_id: int | None) -> tuple[NDArray[np.bool_] | None, str]:
    """The exposure bitmap (the design's PNG from the file store) and the design's target."""
    if design_id is None:
        return None, ""
    from PIL import Image

    with ctx.db.read() as session:
        design = session.get(Design, design_id)
        if design is None or "png" not in design.files:
            return None, ""
        sha, target = str(design.files["png"]), design.target
    data = ctx.db.store.read_bytes(sha)
    image = Image.open(io.BytesIO(data)).convert("L")
    return np.asarray(image) > 127, target


class PmtLabApp(App[None]):
    """The bench app.

    Parameters
    ----------
    context
        Database, actor, and how to open the station (built by the composition root).
    offer_resume
        Offer unfinished runs of this station for resume once the station is open.
    """

    TITLE = "pmt-lab"
    CSS_PATH = "app.tcss"
    MODES: ClassVar[dict[str, Any]] = {
        "run": RunScreen,
        "station": StationScreen,
        "samples": SamplesScreen,
        "measurements": MeasurementsScreen,
        "designs": DesignsScreen,
        "reports": ReportsScreen,
    }
    DEFAULT_MODE = "run"
    #: Below 64 columns (a phone's browser) screens get the class ``-narrow``.
    HORIZONTAL_BREAKPOINTS = [(0, "-narrow"), (64, "-wide")]
    BINDINGS: ClassVar[list[BindingType]] = [
        *(
            Binding(key, f"switch_mode('{mode}')", label, show=False)
            for key, mode, label in MODE_KEYS
        ),
        Binding("f5", "pause_run", "Pause/Resume", show=False, priority=True),
        Binding("f8", "abort_run", "Abort run", show=False, priority=True),
        Binding("f", "fast_forward", "Speed", show=False),
        Binding("ctrl+t", "toggle_dark", "Theme", show=False),
        Binding("f1", "help", "Help (every key)", show=False),
        Binding("q", "request_quit", "Quit"),
        Binding("ctrl+q", "request_quit", "Quit", show=False, priority=True),
    ]

    uv: reactive[str] = reactive("")
    """The hazard banner's text; empty when no UV is on."""
    run_revision: reactive[int] = reactive(0)
    """Bumped whenever the run model changed."""
    station_revision: reactive[int] = reactive(0)
    """Bumped when the station opened, or a device's state changed."""
    data_revision: reactive[int] = reactive(0)
    """Bumped when the app wrote to the database (samples, measurements, designs)."""

    def __init__(self, context: StationContext, *, offer_resume: bool = True) -> None:
        super().__init__()
        self.context = context
        self.offer_resume = offer_resume
        self.station: Station | None = None
        self.station_error = ""
        self.model = RunModel()
        self.active_run: ProtocolRun | None = None
        self.operator: TuiOperator | None = None
        self.device_states: dict[str, tuple[str, str, str]] = {}
        """device name → (state, identity/detail, last reading)"""
        self._live_shown: dict[str, Any] | None = None
        self._live_at = 0.0
        self._station_closing = asyncio.Event()
        self._station_open = asyncio.Event()
        self._progress_pending = False
        self._executing = False
        """Whether the protocol worker is executing ``active_run`` (a stopped run is not)."""

    # -- station lifetime -------------------------------------------------------------

    def on_mount(self) -> None:
        self.theme = self.theme or "textual-dark"
        if self.context.watch is None:
            self._station_lifetime()
        else:
            self._start_watching()
        self.set_interval(WATCH_POLL, self._publish_live, name="publish")

    # -- watching a bench another app controls ------------------------------------------

    def _start_watching(self) -> None:
        self.station_error = f"watching only: {self.context.watch}"
        self._station_open.set()
        self._watch_timer = self.set_interval(WATCH_POLL, self._poll_watched, name="watch")
        self._poll_watched()

    @work(group="watch", exclusive=True, exit_on_error=False)
    async def _poll_watched(self) -> None:
        from pmt_lab.tui.watch import watched_model

        model = await asyncio.to_thread(
            watched_model, self.context.db, self.context.actor.station, PROTOCOLS
        )
        if self.context.watch is None or model is None:
            return
        live = await asyncio.to_thread(self._published)
        if live is not None and live.get("run_id") == model.run_id:
            # the controller's live view: the countdown and the prompt it waits on
            countdown = live.get("countdown")
            if countdown and model.current == live.get("step"):
                total = float(countdown["total_s"])
                done = total - float(countdown["left_s"])
                model.progress = Progress(model.current or "", countdown["label"], done, total)
            model.protocol_time = max(model.protocol_time, float(live["protocol_time_s"]))
            model.prompt_text = str(live.get("waiting_for") or "")
            model.prompt = "the prompt at the bench" if model.prompt_text else ""
        self.model = model
        self.uv = model.uv
        self.run_revision += 1

    async def run_action(
        self,
        action: str | Any,
        default_namespace: Any = None,
        namespaces: Any = None,
    ) -> bool:
        """Run an action; a watcher runs only those that change nothing but the view."""
        if self.context.watch is not None and isinstance(action, str):
            from textual.actions import parse
            from textual.screen import ModalScreen, Screen

            prefix, name, _ = parse(action)
            target = self if prefix == "app" else default_namespace or self
            if prefix == "screen":
                target = self.screen
            kind = (
                "app"
                if target is self
                else "dialog"
                if isinstance(target, ModalScreen)
                else "screen"
                if isinstance(target, Screen)
                else "widget"
            )
            from pmt_lab.tui.watch import watcher_may

            if not watcher_may(name, kind):
                self._refuse(name)
                return True
        return await super().run_action(action, default_namespace, namespaces)

    def _published(self) -> dict[str, Any] | None:
        from pmt_lab.bench_lock import read_published, status_path

        bench = self.context.bench
        return None if bench is None else read_published(status_path(bench.path))

    def _publish_live(self) -> None:
        """The controller's Run screen, beside the bench lock, for watchers and dashboards
        (rewritten when it changes, and every 10 s so that it stays fresh)."""
        bench = self.context.bench
        if bench is None or not bench.held or self.context.watch is not None:
            return
        live = self.model.live()
        now = asyncio.get_running_loop().time()
        if live == self._live_shown and now - self._live_at < 10.0:
            return
        self._live_shown, self._live_at = live, now
        from pmt_lab.bench_lock import status_path

        status = {
            "station": self.context.actor.station,
            "simulated": self.context.simulated,
            "held_by": f"{bench.operator} ({bench.via})",
            **live,
        }
        self._write_live(status_path(bench.path), status)

    @work(group="publish", exclusive=True, thread=True, exit_on_error=False)
    def _write_live(self, path: Any, status: dict[str, Any]) -> None:
        from pmt_lab.bench_lock import publish

        try:
            publish(path, status)
        except OSError as exc:  # a full disk must not end the app; the next write retries
            logger.warning("could not publish the bench status to %s: %s", path, exc)
            self._live_shown = None

    def _refuse(self, action: str) -> None:
        bench = self.context.bench
        if (
            self.context.watch is not None
            and not self.context.read_only
            and bench is not None
            and bench.acquire()
        ):
            self.context.watch = None
            self.watch_timer_stop()
            self.station_error = ""
            self._station_open.clear()
            self.model = RunModel()
            self.run_revision += 1
            self.notify("The bench was free: you hold it now (opening the station).")
            self._station_lifetime()
            return
        reason = self.context.watch or ""
        if bench is not None and not bench.held and not self.context.read_only:
            reason = bench.held_by()
            self.context.watch = reason
        logger.info("watcher refused %s: %s", action, reason)
        self.notify(f"Watching only, nothing was done: {reason}.", severity="warning")

    def watch_timer_stop(self) -> None:
        """Stop polling the database for the watched run."""
        timer = getattr(self, "_watch_timer", None)
        if timer is not None:
            timer.stop()

    @work(group="station", exit_on_error=False)
    async def _station_lifetime(self) -> None:
        try:
            async with self.context.open_station() as station:
                self.station = station
                for device in station.devices:
                    self.device_states[device.name] = ("connected", device.detail, "")
                self._station_open.set()
                self.station_revision += 1
                if self.offer_resume:
                    self.call_later(self._offer_resume)
                await self._station_closing.wait()
        except Exception as exc:  # the screen says what failed; the app stays usable
            logger.exception("could not open the station")
            self.station_error = f"{type(exc).__name__}: {exc}"
            self.station_revision += 1
            self.notify(f"station not open: {exc}", severity="error", timeout=15)
        finally:
            self.station = None
            self._station_open.set()

    async def wait_for_station(self) -> Station | None:
        """Wait until the station is open (or failed to open); return it."""
        await self._station_open.wait()
        return self.station

    async def close_station(self) -> None:
        """Stop any run (devices safe), close the station and wait for it to be safe."""
        if self.active_run is not None and self.active_run.status not in FINISHED:
            self.active_run.stop("the TUI was closed")
        protocol = [w for w in self.workers if w.group == "protocol"]
        if protocol:
            await self.workers.wait_for_complete(protocol)
        self._station_closing.set()
        station_workers = [w for w in self.workers if w.group == "station"]
        if station_workers:
            await self.workers.wait_for_complete(station_workers)

    async def _on_exit_app(self) -> None:
        # However the app ends — q, a browser tab closed under pmt-lab serve (the web
        # driver's quit), SIGTERM — a run is stopped resumably and the devices are left
        # safe first; otherwise the cancelled workers would leave the run "running" and
        # the station closed under it.
        if self.context.watch is None and not self._station_closing.is_set():
            try:
                await self.close_station()
            except Exception:  # exiting all the same; the run resumes from its checkpoint
                logger.exception("closing the station on exit failed")
        await super()._on_exit_app()

    @work(group="quit", exclusive=True, exit_on_error=False)
    async def action_request_quit(self) -> None:
        """Quit; an active run is stopped (devices safe, resumable) after a confirmation."""
        if self.active_run is not None and self.active_run.status not in FINISHED:
            sure = await self.push_screen_wait(
                YesNoDialog(
                    "Quit?",
                    f"Run {self.active_run.run_id} is active. Quitting stops it and puts every "
                    "device in its safe state; the run is offered for resume on the next start "
                    "(an interrupted exposure or post-cure is then yours to decide).",
                    "Stop and quit",
                )
            )
            if not sure:
                return
        await self.close_station()
        self.exit()

    # -- runs ---------------------------------------------------------------------------

    def _unfinished_runs(self) -> list[tuple[int, str]]:
        with self.context.db.read() as session:
            rows = session.execute(
                select(Run, Sample.label)
                .outerjoin(Sample, Run.sample_id == Sample.id)
                .where(
                    Run.station == self.context.actor.station,
                    Run.status.not_in(sorted(FINISHED)),
                )
                .order_by(Run.id)
            ).all()
            return [
                (
                    run.id,
                    f"run {run.id}  {label or '-'}  {run.status}  at {run.current_step or 'start'}",
                )
                for run, label in rows
            ]

    @work(group="resume", exclusive=True, exit_on_error=False)
    async def _offer_resume(self, asked: bool = False) -> None:
        if self.run_active():
            if asked:
                self.notify("a run is already active", severity="warning")
            return
        rows = await asyncio.to_thread(self._unfinished_runs)
        if not rows:
            if asked:
                self.notify("no unfinished run on this station")
            return
        run_id = await self.push_screen_wait(
            PickDialog(
                "Unfinished runs",
                "These runs of this station did not finish. Resume one (Enter), or Esc to "
                "leave them for later.",
                rows,
            )
        )
        if run_id is not None:
            await self.resume_run(run_id)

    def run_active(self) -> bool:
        """Whether a run is executing now (a stopped run waits to be resumed: not active)."""
        return (
            self.active_run is not None
            and self._executing
            and self.active_run.status not in FINISHED
        )

    def action_resume_run(self) -> None:
        """Offer this station's unfinished runs (stopped, paused, killed) for resume."""
        self._offer_resume(asked=True)

    def sample_design(self, sample_id: int) -> int | None:
        """The design attached to ``sample_id``, if any."""
        with self.context.db.read() as session:
            sample = session.get(Sample, sample_id)
            return sample.design_id if sample is not None else None

    def _prepare_station(self, sample_id: int | None, pattern: str = "design") -> Station:
        station = self.station
        if station is None:
            raise RuntimeError(self.station_error or "the station is not open")
        design_id = self.sample_design(sample_id) if sample_id is not None else None
        bitmap: NDArray[np.bool_] | None
        if pattern == "calibration":
            from pmt_lab.drivers.printer.calibration import calibration_pattern

            bitmap, target = calibration_pattern(station.printer.profile).design, ""
        else:
            bitmap, target = load_bitmap(self.context, design_id)
        station.printer.bitmap = bitmap
        station.evaluator = None
        if sample_id is not None and target and self.context.evaluator_for is not None:
            station.evaluator = self.context.evaluator_for(sample_id, target)  # type: ignore[assignment]
        return station

    def _sample_label(self, run_id: int) -> str:
        with self.context.db.read() as session:
            run = session.get(Run, run_id)
            sample = session.get(Sample, run.sample_id) if run and run.sample_id else None
            return sample.label if sample is not None else ""

    async def start_run(
        self, sample_id: int, *, calibration: bool = False, params: Any = None
    ) -> ProtocolRun | None:
        """Create a PMT run for ``sample_id`` and execute it in the protocol worker.

        A sample without a design is refused unless ``calibration`` says to expose the
        printer's calibration pattern instead (recorded in the run's parameters).
        """
        if self.run_active():
            self.notify("a run is already active", severity="warning")
            return None
        design_id = await asyncio.to_thread(self.sample_design, sample_id)
        if design_id is None and not calibration:
            self.notify(
                "this sample has no design: attach one on the Designs screen (5), or choose "
                "the calibration pattern",
                severity="error",
            )
            return None
        params = params if params is not None else self.context.params
        if calibration:
            params = type(params).model_validate(
                {**params.model_dump(), "exposure_pattern": "calibration"}
            )
        pattern = str(getattr(params, "exposure_pattern", "design"))
        station = await asyncio.to_thread(self._prepare_station, sample_id, pattern)
        self.operator = TuiOperator(self, self._hands(station))
        run = ProtocolRun.create(
            self.context.protocol,
            params,
            self.context.db,
            self.context.actor,
            sample_id,
            clock=station.clock,
            devices=station,
            operator=self.operator,
        )
        self._begin(run)
        return run

    async def resume_run(self, run_id: int) -> ProtocolRun | None:
        """Open run ``run_id`` where it stopped and execute it."""
        if self.run_active():
            self.notify("a run is already active", severity="warning")
            return None
        with self.context.db.read() as session:
            row = session.get(Run, run_id)
            sample_id = row.sample_id if row is not None else None
            pattern = str((row.parameters or {}).get("exposure_pattern", "design")) if row else ""
        station = await asyncio.to_thread(self._prepare_station, sample_id, pattern)
        hands = self._hands(station)
        self.operator = TuiOperator(self, hands)
        run = ProtocolRun.open(
            PROTOCOLS,
            run_id,
            self.context.db,
            self.context.actor,
            clock=station.clock,
            devices=station,
            operator=self.operator,
        )
        if hands is not None:
            hands.resumed(run.state)
        self._begin(run)
        return run

    def _hands(self, station: Station) -> Any:
        return self.context.hands(station) if self.context.hands is not None else None

    def _begin(self, run: ProtocolRun) -> None:
        self.active_run = run
        self._executing = True
        self.model = RunModel.of(run, self._sample_label(run.run_id))
        run.listeners.append(self._listen)
        if self.context.notifier is not None:
            watch_run(
                run, self.context.notifier, self.model.sample, prompt_idle=self.context.prompt_idle
            )
        self.run_revision += 1
        self._execute(run)

    @work(group="protocol", exclusive=True, exit_on_error=False)
    async def _execute(self, run: ProtocolRun) -> None:
        try:
            status = await run.execute()
        except Exception as exc:
            logger.exception("run %s failed", run.run_id)
            status = "failed"
            self.model.message = f"{type(exc).__name__}: {exc}"
        finally:
            if self.active_run is run:
                self._executing = False
        self.post_message(RunFinished(run.run_id, status, run.state.message))

    def _listen(self, event: EngineEvent) -> None:
        # Called inside the protocol's task: keep it cheap. Progress ticks coalesce.
        if event.kind == "progress":
            self.model.apply(event)
            if not self._progress_pending:
                self._progress_pending = True
                self.post_message(ProgressTick())
            return
        self.post_message(EngineUpdate(event))

    def on_progress_tick(self, _: ProgressTick) -> None:
        self._progress_pending = False
        self.run_revision += 1

    def on_engine_update(self, message: EngineUpdate) -> None:
        before = self.model.uv
        self.model.apply(message.event)
        if message.event.kind == "busy":
            self.set_busy(self.model.busy)
        if message.event.kind == "pause.requested" and message.event.payload.get("uv"):
            self.notify(
                f"Pausing now: {message.event.payload['uv']} is cut short, the UV source "
                "switched off; on resume you decide to repeat the step or scrap the sample",
                severity="warning",
            )
        elif message.event.kind == "pause.requested" and message.event.payload.get("unpausable"):
            self.notify(
                f"Pause requested: it takes effect once {message.event.payload['unpausable']} "
                "has ended",
                severity="warning",
            )
        if self.model.uv != before:
            self.post_message(HazardChanged(self.model.uv))
        self.run_revision += 1

    def on_hazard_changed(self, message: HazardChanged) -> None:
        self.uv = message.text

    @on(RunFinished)
    async def _finished(self, message: RunFinished) -> None:
        self.model.status = message.status
        self.model.message = message.message
        self.run_revision += 1
        self.data_revision += 1
        result = f" — {self.model.result}" if self.model.result else ""
        self.notify(
            f"run {message.run_id} {message.status} {message.message}{result}",
            severity="information" if message.status == "completed" else "warning",
        )
        if self.model.printer_uv:
            # The printer cannot be switched off from here: the technician must look.
            self.uv = "RUN ENDED DURING THE EXPOSURE — the printer may still be exposing"
            self.push_screen(
                ConfirmDialog(
                    Confirmation(
                        "exposure/dark-after-abort",
                        "The run ended while the printer was exposing. Stop the print on "
                        "its touchscreen if it is still running; confirm once the LCD is dark.",
                    ),
                    hazard=True,
                ),
                callback=self._lcd_dark,
            )

    def _lcd_dark(self, answer: bool | None) -> None:
        if answer:
            self.model.printer_uv = False
            self.uv = self.model.uv

    def set_busy(self, label: str) -> None:
        """Name the work the run waits on (empty: none); the Run screen shows it once it
        has taken longer than half a second."""
        self.model.busy = label
        self.model.busy_since = time.monotonic() if label else None
        self.run_revision += 1

    def prompt_shown(self, key: str) -> None:
        """The operator showed a dialog (the Run screen names the pending request)."""
        self.model.prompt = key
        self.run_revision += 1

    def pause_or_resume(self) -> None:
        """Pause the run at its next pause point, or let a paused run go on (a stopped
        run is opened again where it stopped)."""
        stopped = self.active_run
        if stopped is not None and not self.run_active() and stopped.status == "paused":
            self._resume_stopped(stopped.run_id)
            return
        if not self.run_active() or self.active_run is None:
            return
        if self.active_run.status == "paused":
            self.active_run.resume()
        else:
            self.active_run.pause()

    @work(group="resume", exclusive=True, exit_on_error=False)
    async def _resume_stopped(self, run_id: int) -> None:
        await self.resume_run(run_id)

    def action_pause_run(self) -> None:
        """F5, from any screen or prompt: pause after the current prompt or tick; resume
        (a stopped run too)."""
        stopped = self.active_run
        if stopped is not None and not self.run_active() and stopped.status == "paused":
            self.pause_or_resume()
            return
        if not self.run_active():
            self.notify("no active run: r offers unfinished runs for resume")
            return
        in_uv = self.active_run is not None and self.active_run.uv is not None
        self.pause_or_resume()
        if self.active_run is not None and self.active_run.status != "paused" and not in_uv:
            self.notify("pause requested: the run pauses at its next pause point")

    @work(group="abort-dialog", exclusive=True, exit_on_error=False)
    async def action_abort_run(self) -> None:
        """F8, from any screen or prompt: abort the run after a confirmation."""
        if not self.run_active():
            self.notify("no active run")
            return
        sure = await self.push_screen_wait(
            YesNoDialog(
                "Abort the run?",
                "The current step is cancelled and every device is put in its safe state. "
                "An aborted run cannot be resumed.",
                "Abort the run",
            )
        )
        if sure:
            self.abort_run()

    def abort_run(self) -> None:
        """Abort the run: the current step is cancelled, devices go safe."""
        if self.run_active() and self.active_run is not None:
            self.active_run.abort("aborted by the operator")

    # -- misc -----------------------------------------------------------------------------

    def action_fast_forward(self) -> None:
        """Cycle the simulated clock's speed (simulated stations only)."""
        station = self.station
        speeds = self.context.speeds
        clock = station.clock if station is not None else None
        if not speeds or clock is None or not hasattr(clock, "set_speed"):
            self.notify("the clock's speed is fixed on this station")
            return
        current = getattr(clock, "speed", speeds[0])
        faster = [s for s in speeds if s > current]
        clock.set_speed(faster[0] if faster else speeds[0])
        self.station_revision += 1

    def speed_label(self) -> str:
        """``×60`` on a simulated clock that runs faster than the wall."""
        station = self.station
        speed = getattr(station.clock, "speed", None) if station is not None else None
        return f"×{speed:g}" if isinstance(speed, int | float) and speed != 1 else ""

    def mode_keys(self) -> tuple[tuple[str, str, str], ...]:
        """(key, mode, label) of every screen."""
        return MODE_KEYS

    def action_help(self) -> None:
        """F1: every key of the app, by where it works."""
        from pmt_lab.tui.help import HelpScreen, key_table

        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen(key_table(self)))

    def get_system_commands(self, screen: Any) -> Any:
        """Textual's own commands, then the app's actions (new run, pause, resume, …)."""
        from pmt_lab.tui.help import app_commands

        yield from super().get_system_commands(screen)
        yield from app_commands(self)

    def action_toggle_dark(self) -> None:
        """Switch between the dark and light themes."""
        self.theme = "textual-light" if self.theme == "textual-dark" else "textual-dark"

    def now(self) -> dt.datetime:
        """The station clock's time (for records the app writes itself)."""
        station = self.station
        return station.clock.now() if station is not None else dt.datetime.now(dt.UTC)
