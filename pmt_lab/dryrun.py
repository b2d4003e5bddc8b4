"""The simulated dry run: the whole PMT protocol on simulated devices and a virtual clock.

A scripted technician answers every prompt: caliper readings come from a seeded coupon
model around the paper's Table 1; putting the film on the balance places a swelling film
(mass following the diffusion model) on the simulated pan; pressing Print on the
touchscreen makes the printer simulator read and expose the job the station delivered.
Everything goes into the database like a bench run. A killed dry run resumes with
``pmt-lab runs resume ID``: the technician, film and seeds are rebuilt from the run's
records, and virtual time continues from the last checkpoint.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import io
import logging
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session

from pmt_lab import design_cache
from pmt_lab.clock import VirtualClock
from pmt_lab.config import Settings
from pmt_lab.db import Database
from pmt_lab.db.models import Evaluation, Event, Measurement, Run, Sample
from pmt_lab.db.repository import (
    Actor,
    create_batch,
    create_samples,
    find_batch,
    record_event,
    store_file,
)
from pmt_lab.drivers.printer.calibration import calibration_pattern
from pmt_lab.errors import BadInputError
from pmt_lab.film_cache import FilmCache
from pmt_lab.folders import run_scan_folder
from pmt_lab.notify import database_recorder, notifier_from_settings, sample_label, watch_run
from pmt_lab.printers import get_profile
from pmt_lab.protocols.engine import EngineEvent, ProtocolRun
from pmt_lab.protocols.operator import MeasurementRequest, Request, ScriptedOperator
from pmt_lab.protocols.pmt import PMT_PROTOCOL, PROTOCOLS, MeasureStep, PMTParameters
from pmt_lab.protocols.recorder import RunState
from pmt_lab.records import evaluation_fields, mesh_ply_bytes, store_design
from pmt_lab.station import Station, StationEvaluator, simulated_station

logger = logging.getLogger(__name__)

DRY_RUN_BATCH = "DRY-RUN"
DRY_RUN_STATION_SUFFIX = " (dry run)"
CONFIG_EVENT = "dryrun.configured"
MORPH_EVENT = "dryrun.film_morphed"


@dataclass
class DryRunConfig:
    """What a dry run was started with; recorded so that a resume rebuilds the same bench."""

    seed: int = 0
    target: str = "dome"
    perimeter: str = "none"
    usb_folder: str = ""

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dict(self.__dict__)


def _table1_steps() -> dict[str, int]:
    steps = PMT_PROTOCOL.steps(PMTParameters())
    return {s.name: s.table1_step for s in steps if isinstance(s, MeasureStep)}


@dataclass
class ScriptedTechnician:
    """The dry run's person at the bench, acting on the simulators."""

    station: Station
    seed: int
    immersed_at: float | None = None
    exposures: list[Any] = field(default_factory=list)
    scan_folder: Path | None = None
    """Where the scanner's exports go; None for runs without a scan."""
    on_morphed: Callable[[Any], None] | None = None
    """Told of the dried film's shape (the dry run records it)."""
    notes: Callable[[str], None] | None = None
    """Told what the bench is doing during long simulator work (the forward model)."""
    shape: Any = None
    """The dried film once it has morphed: anything with ``vertices`` (n, 3) mm and
    ``faces`` (m, 3) (a :class:`pmt_lab.morph.MorphResult`, or the stored mesh)."""
    _printing: asyncio.Task[Any] | None = None
    film_cache: Any = None
    """Stored films of earlier runs (:class:`pmt_lab.film_cache.FilmCache`), or None."""
    _film_model: asyncio.Future[Any] | None = None
    """The forward model of the exposed film, running in a child process."""
    _film_key: str | None = None

    def __post_init__(self) -> None:
        from pmt_lab.simulators.coupons import CouponModel

        self.coupon = CouponModel(self.seed)
        self.table1 = _table1_steps()

    def _film(self) -> Any:
        from pmt_lab.simulators.physics import SwellingFilm

        assert self.immersed_at is not None
        return SwellingFilm(thickness=self.coupon.thickness, immersed_at=self.immersed_at)

    def _bench(self) -> Any:
        assert self.station.bench is not None, "the scripted technician needs a simulated bench"
        return self.station.bench

    def measure(self, request: MeasurementRequest) -> float:
        """Read the caliper on the coupon model."""
        _, step_name, quantity, region = request.key.split("/")
        return self.coupon.read(self.table1[step_name], quantity, region)

    def immerse(self, request: Request) -> None:
        """Put the film into the monomer."""
        self.immersed_at = self.station.clock.monotonic()

    def place_film(self, request: Request) -> None:
        """Blot the film and put it on the balance pan."""
        self._bench().balance_sim.place_film(self._film())

    def take_film(self, request: Request) -> None:
        """Take the film off the pan (back into the monomer)."""
        self._bench().balance_sim.remove()

    async def press_print(self, request: Request) -> None:
        """Select the newest job on the stick and tap Print; a refusal shows at once."""
        printer = self._bench().printer_sim
        assert printer is not None
        task = asyncio.get_running_loop().create_task(printer.press_print(self._newest_job()))
        lit = asyncio.ensure_future(printer.lit.wait())
        # the printer checks the file before its LCD lights: a refusal shows at once
        await asyncio.wait({task, lit}, return_when=asyncio.FIRST_COMPLETED)
        lit.cancel()
        if task.done():
            task.result()  # raises the printer's refusal: the operator sees no light
        self._printing = task

    async def wait_for_dark(self, request: Request) -> None:
        """Wait until the LCD is dark again."""
        if self._printing is not None:
            self.exposures.append(await self._printing)
            self._printing = None
            if self.scan_folder is not None and self.shape is None:
                # What the film will dry into is settled now: start its model on the
                # other core while the film is washed and dried.
                await self.discard_film()
                self._start_film()

    async def stop_print(self, request: Request) -> None:
        """Tap Stop on the touchscreen: the LCD goes dark."""
        printer = self._bench().printer_sim
        if printer is not None:
            await printer.stop()
        if self._printing is not None and self._printing.done():
            self._printing = None

    def _newest_job(self) -> str:
        """The job the technician selects on the touchscreen: the newest on the stick."""
        printer = self._bench().printer_sim
        assert printer is not None
        files = sorted(printer.files(), key=lambda n: (printer.folder / n).stat().st_mtime)
        if not files:
            raise BadInputError("no job on the simulated USB stick")
        return str(files[-1])

    def _exposed_panel(self) -> Any:
        """The panel image the film received: the last exposure's, or (after a restart,
        when the printer's log is gone) the newest job on the stick read again."""
        if self.exposures and self.exposures[-1].layers[0].pixels is not None:
            return self.exposures[-1].layers[0].pixels
        return self._bench().printer_sim.panel_image(self._newest_job())

    def _start_film(self) -> None:
        """Start the exposed film's forward model in a child process."""
        from pmt_lab.film_cache import film_key
        from pmt_lab.simulators.film import DriedFilm
        from pmt_lab.simulators.film_worker import job_bytes, model_inputs, morph_in_child

        film = DriedFilm(self.coupon, self._bench().printer_sim.profile)
        panel = self._exposed_panel()
        job = job_bytes(film, panel)
        self._film_key = film_key(model_inputs(film, panel))
        loop = asyncio.get_running_loop()
        cached = self.film_cache.find(self._film_key) if self.film_cache is not None else None
        if cached is not None:
            self._film_model = loop.create_future()
            self._film_model.set_result(cached)
        else:
            self._film_model = loop.create_task(morph_in_child(job, self.notes))

    async def discard_film(self) -> None:
        """Stop a forward model still running (a repeated exposure, the end of the run)."""
        task, self._film_model = self._film_model, None
        if task is not None:
            task.cancel()
            await asyncio.wait({task})  # the child is killed; its outcome is not wanted
            if not task.cancelled():
                task.exception()

    async def _dried_shape(self) -> Any:
        if self.shape is None:
            if self._film_model is None:  # resumed after the exposure: no model started yet
                self._start_film()
            assert self._film_model is not None
            self.shape = await self._film_model
            self._film_model = None
            fresh = not hasattr(self.shape, "source_run")
            if fresh and self.film_cache is not None and self._film_key is not None:
                await asyncio.to_thread(self.film_cache.remember, self._film_key, self.shape)
            if self.on_morphed is not None:
                await asyncio.to_thread(self.on_morphed, self.shape)
        return self.shape

    async def place_under_lamp(self, request: Request) -> None:
        """Take the washed, dried film — now morphed into its 3D shape — to the lamp."""
        if self.scan_folder is not None:
            await self._dried_shape()

    async def scan(self, request: Request) -> str:
        """Scan the cured film's upper side and give the exported STL's path."""
        from pmt_lab.simulators.film import scan_film

        assert self.scan_folder is not None, "this dry run has no scanner"
        shape = await self._dried_shape()
        stamp = self.station.clock.now().strftime("%Y%m%d-%H%M%S")
        path = self.scan_folder / f"scan-{stamp}-seed{self.seed}.stl"
        written, _ = await asyncio.to_thread(
            scan_film, shape.vertices, shape.faces, path, seed=self.seed
        )
        return str(written)

    def clear_faults(self, request: Request) -> str:
        """Fix whatever is wrong on the bench (reseat the cable…), then choose retry."""
        bench = self._bench()
        for sim in (bench.balance_sim, bench.lamp_sim, bench.radiometer_sim, bench.printer_sim):
            if sim is not None:
                sim.faults.clear()
        return "retry"

    def operator(self) -> ScriptedOperator:
        """The scripted operator acting as this technician."""
        return ScriptedOperator(
            answers={
                "swelling/immerse": self.immerse,
                "swelling/blot/*": self.place_film,
                "swelling/return/*": self.take_film,
                "exposure/start": self.press_print,
                "exposure/end": self.wait_for_dark,
                "exposure/stop": self.stop_print,
                "postcure/place": self.place_under_lamp,
                "scan/file": self.scan,
                "fault/*": self.clear_faults,
                "safe_state/*": self.clear_faults,
                "interrupted/*": "repeat",
                "repeat/*": "dry run resumed after the process was killed",
            },
            measure_default=self.measure,
        )


def exposure_bitmap(
    db: Database, settings: Settings, actor: Actor, config: DryRunConfig, sample_id: int | None
) -> tuple[NDArray[np.bool_], str]:
    """Design the dry run's target (or take the calibration pattern) and return the bitmap.

    A design is stored with its files (PNG, FOLD, SVG, printer job, design.json) in the
    database and attached to the sample; a resumed run designs again, deterministically.
    A design stored before from the same target, parameters and code is reused
    (:mod:`pmt_lab.design_cache`) instead of solved again.
    """
    if config.target == "calibration-pattern":
        profile = get_profile(settings.printer.profile)
        return calibration_pattern(profile).design, "printer calibration pattern"
    from pmt_lab.design.exports import write_all
    from pmt_lab.design.pipeline import DesignParameters, design
    from pmt_lab.design.targets import BUILTIN_TARGETS, builtin_target, load_target

    target = (
        builtin_target(config.target)
        if config.target in BUILTIN_TARGETS
        else load_target(config.target)
    )
    if config.perimeter not in ("none", "partial", "full"):
        raise BadInputError(f"perimeter {config.perimeter!r}: use none, partial or full")
    params = DesignParameters(
        perimeter=config.perimeter,  # type: ignore[arg-type]
        printer=settings.printer.profile,
    )
    # The same target, parameters and code made a stored design before: reuse it.
    key = design_cache.design_key(
        target.name, mesh_ply_bytes(target.vertices, target.faces), params
    )
    cached = design_cache.find(db, key)
    if cached is not None:
        if sample_id is not None:
            design_cache.attach(db, actor, cached, sample_id, target.name, config.perimeter)
        w, h = cached.pattern_size_mm
        what = f"{target.name} design, {config.perimeter} perimeter, pattern {w:.1f} × {h:.1f} mm"
        return cached.pixels, f"{what} (stored design {cached.design_id}, same inputs)"
    result = design(target, params)
    what = (
        f"{target.name} design, {config.perimeter} perimeter, pattern "
        f"{result.lcd_size[0]:.1f} × {result.lcd_size[1]:.1f} mm"
    )
    if sample_id is not None:
        with tempfile.TemporaryDirectory() as tmp:
            files = write_all(result, Path(tmp))
            design_id = store_design(
                db, actor, result, files, sample_id=sample_id, perimeter=config.perimeter
            )
        design_cache.remember(db, actor, key, design_id, sample_id)
    return result.raster.pixels, what


@dataclass
class DryRunResult:
    """What ``pmt-lab dry-run`` reports."""

    run_id: int
    sample_id: int
    sample_label: str
    status: str
    steps: list[dict[str, Any]]
    measurements: int
    wall_seconds: float
    protocol_seconds: float
    exposure: dict[str, Any] | None
    table1_row: dict[str, dict[str, float]]
    bitmap: str
    evaluation: dict[str, Any] | None = None
    """The ``evaluate`` object of the sample's scan, files in the file store."""
    morph: dict[str, Any] | None = None
    """The simulated film's forward-model report (mesh, solver, strains)."""

    def as_json(self) -> dict[str, Any]:
        """The CLI contract's object."""
        return {
            "run_id": self.run_id,
            "sample_id": self.sample_id,
            "sample": self.sample_label,
            "status": self.status,
            "steps": self.steps,
            "measurements": self.measurements,
            "evaluation": self.evaluation,
            "morph": self.morph,
            "wall_seconds": round(self.wall_seconds, 3),
            "protocol_seconds": round(self.protocol_seconds, 3),
            "exposure": self.exposure,
            "table1": self.table1_row,
            "bitmap": self.bitmap,
        }


def check_target(config: DryRunConfig) -> None:
    """Refuse a target or perimeter that cannot be designed before anything is recorded
    (a bad ``--target`` once left a batch, a sample and events behind)."""
    if config.target == "calibration-pattern":
        return
    from pmt_lab.design.targets import BUILTIN_TARGETS, load_target

    if config.perimeter not in ("none", "partial", "full"):
        raise BadInputError(f"perimeter {config.perimeter!r}: use none, partial or full")
    if config.target not in BUILTIN_TARGETS:
        load_target(config.target)


def _new_sample(db: Database, actor: Actor) -> tuple[int, str]:
    with db.write() as session:
        batch = find_batch(session, DRY_RUN_BATCH) or create_batch(
            session, actor, DRY_RUN_BATCH, notes="samples of simulated dry runs"
        )
        count = len(session.scalars(select(Sample.id).where(Sample.batch_id == batch.id)).all())
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%d-%H%M%S")
        (sample,) = create_samples(session, actor, batch, [f"DRY-{stamp}-{count + 1:03d}"])
        return sample.id, sample.label


def resume_config(db: Database, run_id: int) -> DryRunConfig:
    """The configuration a dry run was started with (for ``runs resume``)."""
    with db.read() as session:
        event = session.scalars(
            select(Event).where(Event.run_id == run_id, Event.kind == CONFIG_EVENT)
        ).first()
    if event is None:
        raise BadInputError(f"run {run_id} is not a dry run; resume it at its station")
    return DryRunConfig(**event.payload)


async def run_dry(
    db: Database,
    settings: Settings,
    actor: Actor,
    *,
    config: DryRunConfig,
    resume_run: int | None = None,
    listener: Callable[[EngineEvent], None] | None = None,
    params: PMTParameters | None = None,
    on_start: Callable[[Station, ProtocolRun], None] | None = None,
    notes: Callable[[str], None] | None = None,
) -> DryRunResult:
    """Run (or resume) a dry run to its end and summarise it.

    ``listener`` receives the engine's events; ``notes`` one-line messages from the
    simulated bench's long work (the film's forward model).
    """
    start = time.perf_counter()
    # the simulated USB stick lives under the data folder (a resume after a reboot finds
    # the job on it; the system's temporary folder may be gone), removed when the run ends
    usb = (
        Path(config.usb_folder)
        if config.usb_folder
        else settings.database.data_dir / "dry-run" / f"usb-{uuid.uuid4().hex[:12]}"
    )
    settings = _seeded(settings, config.seed)
    if resume_run is None:
        await asyncio.to_thread(check_target, config)  # before any record: a bad --target
    sample_id = _new_sample(db, actor)[0] if resume_run is None else None
    bitmap, what = await asyncio.to_thread(exposure_bitmap, db, settings, actor, config, sample_id)
    if resume_run is None:
        clock = VirtualClock(wall_start=dt.datetime.now(dt.UTC))
    else:
        clock = _resumed_clock(db, resume_run)
    scans = config.target != "calibration-pattern"
    async with simulated_station(settings, clock, usb_folder=usb, bitmap=bitmap) as station:
        if sample_id is not None:
            run = ProtocolRun.create(
                PMT_PROTOCOL,
                params or PMTParameters(scan=scans),
                db,
                actor,
                sample_id,
                clock=clock,
                devices=station,
                operator=ScriptedOperator(),
                max_faults=settings.station.max_consecutive_faults,
            )
            config.usb_folder = str(station.printer.usb_folder)
            with db.write() as session:
                record_event(
                    session,
                    actor,
                    CONFIG_EVENT,
                    config.as_dict(),
                    run_id=run.run_id,
                    sample_id=sample_id,
                )
        else:
            assert resume_run is not None
            run = ProtocolRun.open(
                PROTOCOLS,
                resume_run,
                db,
                actor,
                clock=clock,
                devices=station,
                operator=ScriptedOperator(),
                max_faults=settings.station.max_consecutive_faults,
            )
        with db.read() as session:
            row = session.get(Run, run.run_id)
            assert row is not None and row.sample_id is not None
            run_sample = row.sample_id
        technician = ScriptedTechnician(station, config.seed)
        if scans:
            station.evaluator = StationEvaluator(db, run_sample, config.target, actor)
            technician.scan_folder = run_scan_folder(settings.database.data_dir, db.url, run.run_id)
            technician.on_morphed = _film_recorder(db, actor, run.run_id, run_sample)
            technician.film_cache = FilmCache(db, actor, run.run_id, run_sample)
            technician.notes = notes
            if resume_run is not None:
                technician.shape = stored_film(db, run.run_id)
        swelling = run.state.steps.get("swelling")
        if swelling is not None and "immersed_at" in swelling.data:
            technician.immersed_at = float(swelling.data["immersed_at"])
        run.operator = technician.operator()
        if listener is not None:
            run.listeners.append(listener)
        if on_start is not None:
            on_start(station, run)
        notifier = notifier_from_settings(settings.notify, database_recorder(db, actor, clock.now))
        if notifier is not None:
            label = await asyncio.to_thread(sample_label, db, run.run_id)
            watch_run(run, notifier, label, prompt_idle=settings.notify.prompt_idle)
        try:
            status = await run.execute()
        finally:
            await technician.discard_film()
            if notifier is not None:
                await asyncio.to_thread(notifier.close, settings.notify.drain)
    if status != "paused" and usb.parent == settings.database.data_dir / "dry-run":
        shutil.rmtree(usb, ignore_errors=True)  # the run is over: nothing reads the stick
    return summarise(db, run.run_id, status, time.perf_counter() - start, what)


def _film_recorder(
    db: Database, actor: Actor, run_id: int, sample_id: int
) -> Callable[[Any], None]:
    """Record the simulated film's dried shape (report and STL) with the run.

    A bench run cannot know this shape — only its scan — so it is a dry-run event of its
    own kind, next to the configuration, and the STL is kept in the file store for
    comparing the scan with the truth.
    """

    def record(shape: Any) -> None:
        from pmt_lab.simulators.film import DRY_RUN_NOTE

        stl: bytes = shape.trimesh().export(file_type="stl")
        report = shape.report.as_dict()
        report.pop("extra", None)
        with db.write() as session:
            digest = store_file(session, db.store, stl, "dryrun-film", "dried-film.stl")
            record_event(
                session,
                actor,
                MORPH_EVENT,
                {
                    "report": report,
                    "stl": digest,
                    "note": DRY_RUN_NOTE + getattr(shape, "note", ""),
                },
                run_id=run_id,
                sample_id=sample_id,
            )

    return record


def stored_film(db: Database, run_id: int) -> Any:
    """The film a resumed run had already morphed (from the file store), else None: the
    bench keeps its film across a restart of the station's program."""
    import trimesh

    with db.read() as session:
        event = session.scalars(
            select(Event).where(Event.run_id == run_id, Event.kind == MORPH_EVENT)
        ).first()
        if event is None:
            return None
        data = db.store.read_bytes(str(event.payload["stl"]))
    return trimesh.load(io.BytesIO(data), file_type="stl", process=False)


def _seeded(settings: Settings, seed: int) -> Settings:
    """The settings with every simulator seeded from the dry run's seed."""
    update: dict[str, Any] = {}
    for offset, name in enumerate(("balance", "lamp", "radiometer", "caliper")):
        section = getattr(settings, name)
        update[name] = section.model_copy(update={"sim_seed": seed * 10 + offset})
    return settings.model_copy(update=update)


def _resumed_clock(db: Database, run_id: int) -> VirtualClock:
    """The virtual clock of a dry run, at its last checkpoint (a resume continues it)."""
    with db.read() as session:
        run = session.get(Run, run_id)
        if run is None:
            raise BadInputError(f"no run {run_id}; see `pmt-lab runs list`")
        start = float((run.state or {}).get("protocol_time", 0.0))
        return VirtualClock(start=start, wall_start=run.started_at)


def summarise(db: Database, run_id: int, status: str, wall: float, bitmap: str) -> DryRunResult:
    """Collect the run's steps, readings and exposure record from the database."""
    with db.read() as session:
        run = session.get(Run, run_id)
        assert run is not None
        sample = session.get(Sample, run.sample_id)
        assert sample is not None
        steps = RunState.model_validate(run.state or {}).step_summaries()
        measurements = session.scalars(select(Measurement).where(Measurement.run_id == run_id))
        rows = list(measurements)
        exposure_event = session.scalars(
            select(Event).where(Event.run_id == run_id, Event.kind == "exposure.record")
        ).first()
        protocol_time = float((run.state or {}).get("protocol_time", 0.0))
        sample_id, label = sample.id, sample.label
        evaluation = _evaluation_of(db, session, run_id)
        morph_event = session.scalars(
            select(Event).where(Event.run_id == run_id, Event.kind == MORPH_EVENT)
        ).first()
    table1: dict[str, dict[str, float]] = {}
    for m in rows:
        if m.quantity == "length" and m.region is not None:
            table1.setdefault(str(m.step), {})[m.region] = m.value
    return DryRunResult(
        run_id,
        sample_id,
        label,
        status,
        steps,
        len(rows),
        wall,
        protocol_time,
        exposure_event.payload if exposure_event else None,
        table1,
        bitmap,
        evaluation,
        morph_event.payload if morph_event else None,
    )


def _evaluation_of(db: Database, session: Session, run_id: int) -> dict[str, Any] | None:
    """The ``evaluate`` object of the run's scan, with its files' paths in the file store."""
    event = session.scalars(
        select(Event).where(Event.run_id == run_id, Event.kind == "scan.evaluated")
    ).first()
    if event is None or event.payload.get("evaluation_id") is None:
        return None
    row = session.get(Evaluation, int(event.payload["evaluation_id"]))
    if row is None:
        return None
    fields = evaluation_fields(row)
    fields["files"] = {role: str(db.store.path(sha)) for role, sha in fields["files"].items()}
    return {"evaluation_id": row.id, "scan_id": row.scan_id, **fields}
