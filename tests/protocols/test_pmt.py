"""The PMT protocol on fake devices: exact step/event sequence, mass constancy,
exposure window, post-cure dose and suspension, parameter validation."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from sqlalchemy import select

from pmt_lab.clock import VirtualClock
from pmt_lab.config import load_settings
from pmt_lab.db import Database, open_database
from pmt_lab.db.models import Event, Measurement, Run, Sample
from pmt_lab.db.repository import Actor, create_batch, create_samples
from pmt_lab.protocols.engine import ProtocolRun
from pmt_lab.protocols.mass_constancy import MassConstancy
from pmt_lab.protocols.operator import MeasurementRequest, ScriptedOperator
from pmt_lab.protocols.pmt import PMT_PROTOCOL, PMTParameters
from pmt_lab.protocols.pmt_devices import JobDelivery

ACTOR = Actor("ada", "bench-1")
H = 3600.0


@dataclass
class FakeReading:
    mass: float
    stable: bool = True


class FakeBalance:
    def __init__(self, clock: VirtualClock, tau: float = 3 * H) -> None:
        self.clock = clock
        self.tau = tau

    async def weigh(self, timeout: float | None = None) -> FakeReading:  # noqa: ASYNC109
        t = self.clock.monotonic()
        return FakeReading(0.15 + 0.58 * (1 - math.exp(-t / self.tau)))


class FakeLamp:
    def __init__(self) -> None:
        self.on = False
        self.switched: list[bool] = []

    async def switch_on(self) -> None:
        self.on = True
        self.switched.append(True)

    async def switch_off(self) -> None:
        self.on = False
        self.switched.append(False)


class FakeRadiometer:
    def __init__(self, lamp: FakeLamp, clock: VirtualClock, warmup: float = 0.0) -> None:
        self.lamp, self.clock, self.warmup = lamp, clock, warmup
        self.on_since: float | None = None

    async def irradiance(self) -> float:
        if not self.lamp.on:
            self.on_since = None
            return 0.0
        if self.on_since is None:
            self.on_since = self.clock.monotonic()
        return 15.0 if self.clock.monotonic() - self.on_since < self.warmup else 20.0


class FakePrinter:
    def __init__(self) -> None:
        self.delivered: list[float] = []

    async def deliver_job(self, exposure: float) -> JobDelivery:
        self.delivered.append(exposure)
        return JobDelivery("dome.pm3n", "ab" * 32, exposure, "photon-mono-2", 0.035, 0.035)


class FakeStation:
    def __init__(self, clock: VirtualClock, warmup: float = 0.0) -> None:
        self.balance = FakeBalance(clock)
        self.lamp = FakeLamp()
        self.radiometer = FakeRadiometer(self.lamp, clock, warmup)
        self.printer = FakePrinter()
        self.evaluator: object | None = None
        self.safe_calls = 0

    async def safe_state(self) -> None:
        self.safe_calls += 1
        await self.lamp.switch_off()


def _lengths(request: MeasurementRequest) -> float:
    return 0.33 if request.quantity == "thickness" else 20.0


@pytest.fixture
def db(tmp_path: Path) -> Database:
    database = open_database(
        load_settings(overrides={"database.url": f"sqlite:///{tmp_path / 'st.sqlite'}"}).settings
    )
    with database.write() as session:
        create_samples(session, ACTOR, create_batch(session, ACTOR, "B"), ["S1"])
    return database


def _run(
    db: Database, params: PMTParameters, warmup: float = 0.0
) -> tuple[ProtocolRun, FakeStation]:
    clock = VirtualClock()
    station = FakeStation(clock, warmup)
    operator = ScriptedOperator(measure_default=_lengths, answers={"scan/file": "film.stl"})
    run = ProtocolRun.create(
        PMT_PROTOCOL,
        params,
        db,
        ACTOR,
        1,
        clock=clock,
        devices=station,
        operator=operator,
        suspend_poll=5.0,
    )
    return run, station


async def test_whole_protocol_step_sequence_and_records(db: Database) -> None:
    run, station = _run(db, PMTParameters())
    assert await run.execute() == "completed"
    with db.read() as session:
        events = session.scalars(
            select(Event).where(Event.run_id == run.run_id).order_by(Event.id)
        ).all()
        measurements = session.scalars(select(Measurement).order_by(Measurement.id)).all()
    started = [e.step for e in events if e.kind == "step.started"]
    assert started == [
        "measure_initial",
        "swelling",
        "measure_swollen",
        "sandwich",
        "exposure",
        "measure_exposed",
        "wash",
        "measure_washed",
        "drying",
        "measure_dried",
        "postcure",
        "scan",
    ]
    assert [e.step for e in events if e.kind == "step.completed"] == started
    exposure = [e for e in events if e.step == "exposure"]
    assert [e.kind for e in exposure] == [
        "step.started",
        "job.delivered",
        "operator.confirmed",
        "step.irreversible",
        "operator.confirmed",
        "exposure.recorded",
        "exposure.record",
        "step.completed",
    ]
    record = exposure[-2].payload
    assert record["planned"] == 85.0 and record["measured"] == 85.0
    assert record["pixel_pitch_x"] == 0.035 and record["file_sha256"] == "ab" * 32
    # Swelling: weighings every 30 min until constant after >= 12 h.
    masses = [m for m in measurements if m.quantity == "mass"]
    assert len(masses) >= 24 and all(m.step == 2 and m.instrument == "balance" for m in masses)
    verdicts = [e.payload for e in events if e.kind == "mass_constancy"]
    assert verdicts[-1]["state"] == "constant" and verdicts[-1]["elapsed_h"] >= 12
    # Post-cure: 300 s at 20 mW/cm² → 6 J/cm², lamp off at the end.
    (dose,) = [m for m in measurements if m.quantity == "dose"]
    assert dose.value == pytest.approx(6.0) and dose.unit == "J/cm²"
    assert station.lamp.on is False and station.lamp.switched[-3:] == [True, False, False]
    lengths = [(m.step, m.region) for m in measurements if m.quantity == "length"]
    assert lengths == [
        (1, "irr"),
        (1, "non"),
        (2, "irr"),
        (2, "non"),
        (3, "irr"),
        (4, "irr"),
        (5, "irr"),
        (5, "non"),
        (6, "irr"),
        (6, "non"),
    ]
    assert all(m.operator == "ada" and m.station == "bench-1" for m in measurements)


async def test_sample_status_follows_the_protocol(db: Database) -> None:
    run, _ = _run(db, PMTParameters())
    seen: list[tuple[str | None, str]] = []
    commit = run.recorder.commit

    async def spy(state: Any, **kwargs: Any) -> list[int]:
        ids = await commit(state, **kwargs)
        with db.read() as session:
            (sample,) = session.scalars(select(Sample)).all()
            row = session.get(Run, run.run_id)
            assert row is not None
            if not seen or seen[-1][1] != sample.status:
                seen.append((row.current_step, sample.status))
        return ids

    run.recorder.commit = spy  # type: ignore[method-assign]
    assert await run.execute() == "completed"
    assert [status for _, status in seen] == [
        "registered",
        "swelling",
        "exposed",
        "washed",
        "dried",
        "cured",
        "scanned",
        "done",
    ]
    # each status is written with the step that causes it
    assert seen[1][0] == "swelling" and seen[2][0] == "exposure" and seen[5][0] == "postcure"


async def test_postcure_is_suspended_while_the_lamp_warms_up(db: Database) -> None:
    run, station = _run(db, PMTParameters(), warmup=30.0)
    assert await run.execute() == "completed"
    with db.read() as session:
        kinds = [
            e.kind
            for e in session.scalars(
                select(Event).where(Event.step == "postcure").order_by(Event.id)
            )
        ]
        dose = session.scalars(
            select(Measurement.value).where(Measurement.quantity == "dose")
        ).one()
    assert kinds.index("lamp.on") < kinds.index("run.suspended") < kinds.index("run.unsuspended")
    assert dose > 6.0  # warm-up light counts toward the dose, not toward the 300 s
    assert run.state.steps["postcure"].data["cured_s"] == 300


def test_mass_constancy_rules() -> None:
    rule = MassConstancy(epsilon=0.005, consecutive=2, min_time=12 * H, max_time=48 * H)
    flat = [(t * H, 1.0) for t in range(0, 14)]
    assert rule.evaluate(flat[:5], 0).state == "swelling"  # steady but too early
    assert rule.evaluate(flat, 0).state == "constant"
    rising = [(t * H, 1.0 + 0.01 * t) for t in range(0, 50)]
    assert rule.evaluate(rising, 0).state == "overdue"
    one_jump = [*flat[:-1], (13 * H, 1.02)]
    assert rule.evaluate(one_jump, 0).state == "swelling"
    with pytest.raises(ValueError, match="positive"):
        rule.evaluate([(0, 0.0)], 0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"exposure": 120.0}, "outside the paper's 80–90 s"),
        ({"exposure": 60.0, "exposure_override_reason": "short"}, "at least 10 characters"),
        ({"swelling_min": 20 * H, "swelling_max": 10 * H}, "shorter than swelling_min"),
        ({"weigh_interval": 10.0}, "greater than or equal to 60"),
        ({"irradiance_tolerance": 0.9}, "less than or equal to 0.5"),
        ({"colour": "blue"}, "Extra inputs are not permitted"),
    ],
)
def test_parameter_validation(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        PMTParameters(**kwargs)


async def test_exposure_override_is_recorded(db: Database) -> None:
    params = PMTParameters(exposure=100.0, exposure_override_reason="thicker film, batch 7")
    run, station = _run(db, params)
    assert await run.execute() == "completed"
    assert station.printer.delivered == [100.0]
    with db.read() as session:
        override = session.scalars(select(Event).where(Event.kind == "exposure.override")).one()
    assert override.payload == {"exposure": 100.0, "reason": "thicker film, batch 7"}


async def test_runs_cli_lists_and_shows_a_finished_run(
    db: Database, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from pmt_lab.cli import main

    run, _ = _run(db, PMTParameters())
    assert await run.execute() == "completed"
    url = db.engine.url.render_as_string(hide_password=False)
    assert main(["runs", "list", "--db", url, "--json"]) == 0
    (listed,) = json.loads(capsys.readouterr().out)["runs"]
    assert listed["status"] == "completed" and listed["sample"] == "S1"
    assert main(["runs", "show", str(run.run_id), "--db", url, "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    steps = {s["name"]: s for s in shown["steps"]}
    assert steps["exposure"]["protocol_seconds"] == 85.0
    assert steps["postcure"]["status"] == "done"
    assert [e["kind"] for e in shown["events"][:2]] == ["devices.safe", "run.started"]
    assert main(["runs", "show", "999", "--db", url]) == 2
    assert "no run 999" in capsys.readouterr().err
    assert main(["runs", "list", "--db", url, "--unfinished"]) == 0
    assert capsys.readouterr().out.strip() == "no runs"


def test_every_parameter_is_documented() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    for name in PMTParameters.model_fields:
        assert f"| `{name}` |" in doc, name


async def test_scan_is_evaluated_against_the_target_and_stored(
    db: Database, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import trimesh

    from pmt_lab.db.models import Evaluation, Scan
    from pmt_lab.design.targets import builtin_target
    from pmt_lab.station import StationEvaluator

    dome = builtin_target("dome")
    scanned = trimesh.Trimesh(dome.vertices + [3.0, 1.0, -2.0], dome.faces, process=False)
    scan_path = tmp_path / "film.stl"
    scanned.export(scan_path)
    clock = VirtualClock()
    station = FakeStation(clock)
    station.evaluator = StationEvaluator(db, 1, "dome", ACTOR)
    operator = ScriptedOperator(measure_default=_lengths, answers={"scan/file": str(scan_path)})
    run = ProtocolRun.create(
        PMT_PROTOCOL, PMTParameters(), db, ACTOR, 1, clock=clock, devices=station, operator=operator
    )
    assert await run.execute() == "completed"
    with db.read() as session:
        (evaluation,) = session.scalars(select(Evaluation)).all()
        scan = session.get(Scan, evaluation.scan_id)
        event = session.scalars(select(Event).where(Event.kind == "scan.evaluated")).one()
    assert scan is not None and scan.sample_id == 1
    assert evaluation.mean_deviation_mm < 1e-3 and evaluation.target == "dome"
    assert event.payload["evaluation_id"] == evaluation.id
    assert db.store.read_bytes(scan.file_sha256) == scan_path.read_bytes()

    import json

    from pmt_lab.cli import main

    url = db.engine.url.render_as_string(hide_password=False)
    capsys.readouterr()
    assert main(["report", "deviations", "--db", url, "--format", "json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["specimens"]
    assert row["sample"] == "S1" and row["target"] == "dome"
    assert row["mean_mm"] == pytest.approx(evaluation.mean_deviation_mm)
    assert row["shells_pct"] and all(v is None or v < 0.01 for v in row["shells_pct"])
    assert main(["report", "deviations", "--db", url]) == 0
    text = capsys.readouterr().out
    assert "mean (%)" in text and "S1" in text and "0-2 mm (%)" in text
    assert main(["report", "deviations", "--db", url, "--format", "csv"]) == 0
    assert capsys.readouterr().out.splitlines()[0].startswith("sample,target,perimeter")


@pytest.mark.parametrize(
    ("choice", "status"), [("accept as constant", "completed"), ("abort", "aborted")]
)
async def test_swelling_past_its_maximum_hands_the_decision_over(
    db: Database, choice: str, status: str
) -> None:
    clock = VirtualClock()
    station = FakeStation(clock)
    station.balance.tau = 100 * H  # far from equilibrium: never constant in time
    operator = ScriptedOperator(
        measure_default=_lengths,
        answers={
            "swelling/overdue/*": choice,
            "swelling/accept/*": "lab decision: good enough",
            "scan/file": "film.stl",
        },
    )
    params = PMTParameters(swelling_min=H, swelling_max=2 * H)
    run = ProtocolRun.create(
        PMT_PROTOCOL, params, db, ACTOR, 1, clock=clock, devices=station, operator=operator
    )
    assert await run.execute() == status
    overdue = [k for k in operator.keys() if k.startswith("swelling/overdue/")]
    assert overdue == ["swelling/overdue/3"]  # weighings at 0.5, 1, 1.5, 2 h: the 4th is due
    with db.read() as session:
        verdicts = [
            e.payload["state"]
            for e in session.scalars(
                select(Event).where(Event.kind == "mass_constancy").order_by(Event.id)
            )
        ]
    assert verdicts == ["swelling", "swelling", "swelling", "overdue"]
    assert not station.lamp.on
