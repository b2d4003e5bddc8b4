"""A TUI that watches: the run another TUI controls, read from the database; every action
refused with who holds the bench; the bench taken once it is free."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import select

from pmt_lab.bench_lock import BenchLock, lock_path, publish, read_published, status_path
from pmt_lab.db.models import Run, Sample
from pmt_lab.protocols.engine import ProtocolRun
from pmt_lab.protocols.operator import ScriptedOperator
from pmt_lab.protocols.pmt import PMT_PROTOCOL
from pmt_lab.protocols.recorder import EventRecord
from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.dialogs import PickDialog
from tests.tui.conftest import ACTOR, FAST, Bench
from tests.tui.test_run import accept_parameters, dialog, wait_for


class _Safe:
    async def safe_state(self) -> None:
        pass


async def _run_at_the_bench(bench: Bench) -> int:
    """A run of PF-01-01 in its swelling, as the controlling TUI recorded it."""
    db = bench.context.db
    with db.read() as session:
        sample_id = session.scalars(select(Sample.id).where(Sample.label == "PF-01-01")).one()
    run = ProtocolRun.create(
        PMT_PROTOCOL,
        FAST,
        db,
        ACTOR,
        sample_id,
        clock=bench.clock,
        devices=_Safe(),
        operator=ScriptedOperator(),
    )
    run.state.step("measure_initial").status = "done"
    run.state.step("swelling").status = "running"
    await run.commit(
        status="running",
        current_step="swelling",
        events=[
            EventRecord("run.started"),
            EventRecord("step.started", {"attempt": 1}, "swelling"),
            EventRecord(
                "weighing",
                {"quantity": "mass", "value": 1.2345, "unit": "g", "region": None},
                "swelling",
            ),
        ],
    )
    run.recorder.close()
    return run.run_id


def _notifications(app: PmtLabApp) -> list[str]:
    return [str(n.message) for n in app._notifications]


async def test_a_watcher_shows_the_run_and_refuses_to_act(bench: Bench, tmp_path: Path) -> None:
    run_id = await _run_at_the_bench(bench)
    path = lock_path(tmp_path, ACTOR.station)
    holder = BenchLock(path, "ada", "browser 10.0.0.7")
    assert holder.acquire()
    mine = BenchLock(path, "bob", "terminal")
    assert not mine.acquire()
    bench.context.bench = mine
    bench.context.watch = mine.held_by()
    opened: list[bool] = []
    real_open = bench.context.open_station

    def open_station() -> Any:
        opened.append(True)
        return real_open()

    bench.context.open_station = open_station
    # what the controller publishes beside the lock: its live countdown and prompt
    publish(
        status_path(path),
        {
            "run_id": run_id,
            "step": "swelling",
            "countdown": {"label": "until weighing 2", "left_s": 600.0, "total_s": 14400.0},
            "waiting_for": None,
            "protocol_time_s": 20000.0,
        },
    )
    app = PmtLabApp(bench.context, offer_resume=False)
    async with app.run_test(size=(100, 32)) as pilot:
        for _ in range(50):
            await pilot.pause(0.05)
            if app.model.run_id == run_id and app.model.progress is not None:
                break
        assert app.model.run_id == run_id
        assert app.model.progress is not None
        assert (app.model.progress.label, app.model.progress.done) == ("until weighing 2", 13800)
        assert app.model.protocol_time == 20000.0
        assert app.model.sample == "PF-01-01"
        assert app.model.states["measure_initial"] == "done"
        assert app.model.current == "swelling"
        assert app.model.last_reading.startswith("1.2345 g")
        assert app.station is None and not opened
        await pilot.press("n")
        await pilot.press("f5")
        await pilot.pause()
        refused = [m for m in _notifications(app) if m.startswith("Watching only")]
        assert len(refused) == 2
        assert "the bench is held by ada (browser 10.0.0.7) since" in refused[0]
        await pilot.press("2")
        await pilot.pause()
        assert app.current_mode == "station"
        with bench.context.db.read() as session:
            assert session.scalars(select(Run.id)).all() == [run_id]
        # the holder leaves: the next action takes the bench instead of being refused
        holder.release()
        await pilot.press("1")
        await pilot.press("n")
        await pilot.pause()
        assert vars(bench.context)["watch"] is None and mine.held
        assert "you hold it now" in _notifications(app)[-1]
        assert await app.wait_for_station() is not None and opened
        await app.close_station()
    mine.release()


async def test_a_read_only_watcher_never_takes_the_bench(bench: Bench) -> None:
    bench.context.watch = "this session was opened read-only (--watch)"
    app = PmtLabApp(bench.context, offer_resume=False)
    async with app.run_test(size=(100, 32)) as pilot:
        await pilot.press("n")
        await pilot.pause()
        assert app.station is None
        assert _notifications(app)[-1] == (
            "Watching only, nothing was done: this session was opened read-only (--watch)."
        )


async def test_the_controller_publishes_its_run_screen_for_watchers_and_dashboards(
    bench: Bench, tmp_path: Path
) -> None:
    lock = BenchLock(lock_path(tmp_path, ACTOR.station), "ada", "browser 10.0.0.7")
    assert lock.acquire()
    bench.context.bench = lock
    app = PmtLabApp(bench.context, offer_resume=False)
    published = status_path(lock.path)
    async with app.run_test(size=(100, 32)) as pilot:
        await wait_for(pilot, lambda: app.station is not None, "the station")
        await pilot.press("n")
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the sample list")
        await pilot.press("enter")
        await accept_parameters(pilot, app)
        await wait_for(
            pilot, lambda: getattr(dialog(app), "key", "").startswith("measure/"), "a prompt"
        )
        await wait_for(
            pilot,
            lambda: (read_published(published) or {}).get("waiting_for") is not None,
            "the published prompt",
            limit=10.0,
        )
        live = read_published(published)
        assert live is not None
        assert live["run_id"] == app.model.run_id and live["sample"] == "PF-01-01"
        assert live["held_by"] == "ada (browser 10.0.0.7)" and live["simulated"] is True
        assert live["step"] == "measure_initial" and live["status"] == "running"
        assert "thickness of the unexposed coupon" in live["waiting_for"]
        await app.close_station()
    lock.release()
    assert not published.exists()
