"""A station process whose post-cure lamp and radiometer live in another process (the lamp
simulator served on loopback sockets, as a real controller outlives the station program),
for the SIGKILL tests of UV safety.

Usage: ``python uv_station_process.py DB_URL LAMP_URL METER_URL [--hang-in PHASE]
[--resume RUN] [--decide repeat|scrap]``.

- New run (no ``--resume``): runs the PMT protocol for sample 1 on a virtual clock with a
  scripted technician and prints ``run <id>``; with ``--hang-in exposure`` it prints
  ``uv exposure`` once the LCD is exposing and then never confirms its end; with
  ``--hang-in postcure`` it prints ``uv postcure`` after the fifth radiometer reading and
  then the next reading never returns. Either way the test kills it there.
- ``--resume RUN``: opens the run again (start-up puts the devices safe first); at the
  repeat-or-scrap question it prints ``decision <key> lamp <on|off>`` with the lamp state
  read back from the controller, answers ``--decide``, and prints ``status <status>`` at
  the end.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys

from pmt_lab.clock import VirtualClock
from pmt_lab.config import LampSection, RadiometerSection, load_settings
from pmt_lab.db import open_database
from pmt_lab.db.repository import Actor
from pmt_lab.drivers.connect import lamp_from_config, radiometer_from_config
from pmt_lab.protocols.engine import EngineEvent, ProtocolRun
from pmt_lab.protocols.operator import Choice, MeasurementRequest, ScriptedOperator
from pmt_lab.protocols.pmt import PMT_PROTOCOL, PROTOCOLS, PMTParameters
from pmt_lab.protocols.pmt_devices import JobDelivery
from pmt_lab.station import StationLamp, StationRadiometer

ACTOR = Actor("ada", "kill-bench")
PARAMS = PMTParameters(weigh_interval=3 * 3600.0, wash=600.0, drying=3600.0)


def say(text: str) -> None:
    """One line to the test, at once."""
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


class Reading:
    def __init__(self, mass: float) -> None:
        self.mass = mass
        self.stable = True


class Balance:
    def __init__(self, clock: VirtualClock) -> None:
        self.clock = clock

    async def weigh(self, timeout: float | None = None) -> Reading:  # noqa: ASYNC109
        return Reading(0.15 + 0.58 * (1 - math.exp(-self.clock.monotonic() / 7200.0)))


class Printer:
    async def deliver_job(self, exposure: float) -> JobDelivery:
        return JobDelivery("dome.pm3n", "ab" * 32, exposure, "photon-mono-2", 0.035, 0.035)

    async def stop_exposure(self) -> bool:
        return False


class HangingRadiometer(StationRadiometer):
    """The radiometer whose sixth reading never returns (``hang``)."""

    def __init__(self, driver: object, hang: bool) -> None:
        super().__init__(driver)  # type: ignore[arg-type]
        self.hang = hang
        self.reads = 0

    async def irradiance(self) -> float:
        self.reads += 1
        if self.hang and self.reads == 6:
            say("uv postcure")
            await asyncio.Event().wait()
        return await super().irradiance()


class Station:
    def __init__(self, clock: VirtualClock, lamp: object, meter: object, hang: bool) -> None:
        self.balance = Balance(clock)
        self.lamp = StationLamp(lamp, 0.7)  # type: ignore[arg-type]
        self.radiometer = HangingRadiometer(meter, hang)
        self.printer = Printer()
        self.evaluator = None

    async def safe_state(self) -> None:
        await self.lamp.switch_off()


class Technician(ScriptedOperator):
    """Reads the lamp back at the repeat-or-scrap question before answering it."""

    lamp: object = None

    async def choose(self, request: Choice) -> str:
        if request.key.startswith("interrupted/"):
            on = await self.lamp.is_on()  # type: ignore[attr-defined]
            say(f"decision {request.key} lamp {'on' if on else 'off'}")
        return await super().choose(request)


def lengths(request: MeasurementRequest) -> float:
    return 0.33 if request.quantity == "thickness" else 20.0


async def main(args: argparse.Namespace) -> None:
    settings = load_settings(overrides={"database.url": args.db}).settings
    db = open_database(settings)
    lamp = lamp_from_config(LampSection(url=args.lamp))
    meter = radiometer_from_config(RadiometerSection(url=args.meter))
    await lamp.open()
    await meter.open()
    clock = VirtualClock()
    station = Station(clock, lamp, meter, args.hang_in == "postcure")

    async def never(request: object) -> None:
        say("uv exposure")
        await asyncio.Event().wait()

    answers: dict[str, object] = {
        "interrupted/*": args.decide,
        "repeat/*": "station process was killed",
        "scan/file": "film.stl",
    }
    if args.hang_in == "exposure":
        answers["exposure/end"] = never
    operator = Technician(answers=answers, measure_default=lengths)  # type: ignore[arg-type]
    operator.lamp = lamp
    if args.resume is None:
        run = ProtocolRun.create(
            PMT_PROTOCOL, PARAMS, db, ACTOR, 1, clock=clock, devices=station, operator=operator
        )
        say(f"run {run.run_id}")
    else:
        run = ProtocolRun.open(
            PROTOCOLS, args.resume, db, ACTOR, clock=clock, devices=station, operator=operator
        )

    def listen(event: EngineEvent) -> None:
        if event.kind in ("lamp.on", "uv.interrupted", "step.interrupted"):
            say(f"event {event.kind} {event.step}")

    run.listeners.append(listen)
    status = await run.execute()
    say(f"status {status}")
    await lamp.close()
    await meter.close()
    db.dispose()


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("db")
    parser.add_argument("lamp")
    parser.add_argument("meter")
    parser.add_argument("--hang-in", choices=["exposure", "postcure"])
    parser.add_argument("--resume", type=int)
    parser.add_argument("--decide", default="repeat", choices=["repeat", "scrap"])
    asyncio.run(main(parser.parse_args()))
