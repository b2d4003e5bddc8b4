"""Notifications: which engine events reach a person, delivery through apprise to a local
HTTP endpoint of the test's own, retries that never hold up the run, redaction."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from pmt_lab.config import effective_values, load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Event
from pmt_lab.db.repository import Actor
from pmt_lab.dryrun import DryRunConfig, run_dry
from pmt_lab.notify import Notice, Notifier, RunNotices, redact_url
from pmt_lab.protocols.engine import EngineEvent, ProtocolRun
from pmt_lab.protocols.pmt import PMTParameters, build_steps
from pmt_lab.station import Station

ACTOR = Actor("ada", "bench-1")


class Endpoint:
    """A JSON web hook on 127.0.0.1 that keeps what apprise posts to it.

    ``respond(n)`` decides the HTTP status of the n-th request (1-based) and may block.
    """

    def __init__(self) -> None:
        self.received: list[dict[str, Any]] = []
        self.statuses: list[int] = []
        self.respond: Callable[[int], int] = lambda n: 200
        endpoint = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                n = len(endpoint.statuses) + 1
                endpoint.statuses.append(0)
                status = endpoint.respond(n)
                endpoint.statuses[n - 1] = status
                if status == 200:
                    endpoint.received.append(body)
                self.send_response(status)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        # rto: apprise's read timeout, long enough for a test that holds a request open
        return f"json://127.0.0.1:{self.server.server_port}/hook?rto=30"

    def titles(self) -> list[str]:
        return [r["title"].split(": ", 1)[1] for r in self.received]


@pytest.fixture
def endpoint() -> Iterator[Endpoint]:
    server = Endpoint()
    yield server
    server.server.shutdown()
    server.server.server_close()


def _settings(tmp_path: Path, endpoint: Endpoint, **notify: Any) -> Any:
    overrides = {
        "database.url": f"sqlite:///{tmp_path / 'n.sqlite'}",
        "database.data_dir": str(tmp_path),
        "notify.urls": [endpoint.url],
        "notify.retry_delay": 0.05,
        **{f"notify.{k}": v for k, v in notify.items()},
    }
    return load_settings(overrides=overrides).settings


#: What a calibration-pattern dry run must tell the technician, in order: each blot-and-
#: weigh after a 30 min interval, then the moments the protocol needs a person.
SWELLING = "Swelling in the second monomer"
EXPECTED = [
    *[f"{SWELLING} needs you"] * 24,
    f"mass constant ({SWELLING})",
    "LCD exposure (405 nm) started",
    "LCD exposure (405 nm) ended",
    "Acetone wash needs you",
    "Drying needs you",
    "Post-cure (405 nm flood lamp) started",
    "Post-cure (405 nm flood lamp) ended",
    "run finished",
]


async def test_dry_run_sends_the_expected_notifications_in_order(
    tmp_path: Path, endpoint: Endpoint
) -> None:
    settings = _settings(tmp_path, endpoint)
    db = open_database(settings)
    result = await run_dry(
        db, settings, ACTOR, config=DryRunConfig(seed=1, target="calibration-pattern")
    )
    assert result.status == "completed"
    assert endpoint.titles() == EXPECTED
    first = endpoint.received[0]
    assert first["title"].startswith(f"{result.sample_label}: ")
    assert "blot it dry and place it on the balance" in first["message"]
    assert f"run {result.run_id} at bench-1" in first["message"]
    constant = endpoint.received[24]
    assert constant["type"] == "success"
    assert "Next: Measure the swollen film." in constant["message"]
    assert endpoint.received[25]["type"] == "warning"
    assert endpoint.received[-1]["type"] == "success"
    with db.read() as session:
        kinds = set(session.scalars(select(Event.kind).where(Event.run_id == result.run_id)))
    assert not kinds & {"notify.retry", "notify.failed"}


async def test_a_failing_endpoint_neither_stops_nor_holds_up_the_run(
    tmp_path: Path, endpoint: Endpoint
) -> None:
    """The first delivery hangs until the run has ended, then fails twice: the run ends
    on its own time, the retries are recorded, and every notice arrives, in order."""
    run_over = threading.Event()

    def respond(n: int) -> int:
        if n == 1:
            assert run_over.wait(60), "the run waited for the notification"
            return 500
        return 503 if n == 2 else 200

    endpoint.respond = respond
    settings = _settings(tmp_path, endpoint, drain=30.0)
    db = open_database(settings)

    first_pending_at_the_end: list[bool] = []

    def on_start(station: Station, run: ProtocolRun) -> None:
        def listener(event: EngineEvent) -> None:
            if event.kind == "run.completed":
                first_pending_at_the_end.append(endpoint.statuses[:1] == [0])
                run_over.set()

        run.listeners.append(listener)

    result = await run_dry(
        db,
        settings,
        ACTOR,
        config=DryRunConfig(seed=1, target="calibration-pattern"),
        on_start=on_start,
    )
    assert result.status == "completed"
    # the whole 36 h protocol ran while the first notification was still being delivered
    assert first_pending_at_the_end == [True]
    assert endpoint.statuses[:3] == [500, 503, 200]
    assert endpoint.titles() == EXPECTED
    with db.read() as session:
        retries = session.scalars(
            select(Event).where(Event.run_id == result.run_id, Event.kind == "notify.retry")
        ).all()
        payloads = [r.payload for r in retries]
    assert [p["attempt"] for p in payloads] == [1, 2]
    assert [p["retry_in_s"] for p in payloads] == [0.05, 0.1]
    assert all(p["event"] == "prompt" and p["to"].startswith("json://127.0.0.1:") for p in payloads)
    assert all("HTTP" in p["error"] or "500" in p["error"] or "503" in p["error"] for p in payloads)


def test_a_notice_given_up_is_recorded_and_the_next_one_still_goes_out() -> None:
    records: list[tuple[str, dict[str, Any]]] = []
    sent: list[str] = []

    def send(notice: Notice) -> str | None:
        if notice.title == "bad":
            return "HTTP 500 from https://secret-token@hooks.example/abc"
        sent.append(notice.title)
        return None

    notifier = Notifier(
        [("test://x", send)],
        record=lambda notice, kind, payload: records.append((kind, payload)),
        retries=2,
        retry_delay=0.01,
    )
    notifier.submit(Notice("bad", "body"))
    notifier.submit(Notice("good", "body"))
    assert notifier.close(10.0) == 0
    assert sent == ["good"]
    assert [kind for kind, _ in records] == ["notify.retry", "notify.retry", "notify.failed"]
    assert records[-1][1]["attempts"] == 3
    assert all("secret-token" not in p["error"] and "<url>" in p["error"] for _, p in records)


def _event(kind: str, t: float, step: str | None = None, **payload: Any) -> EngineEvent:
    return EngineEvent(kind, step, payload, t)


def test_a_prompt_is_sent_only_when_nobody_has_been_at_the_bench() -> None:
    rules = RunNotices(build_steps(PMTParameters()), "S-1", "bench-1", 7, 3, prompt_idle=300.0)
    assert rules.notice(_event("run.started", 0.0)) is None
    assert rules.notice(_event("prompt", 0.0, "measure_initial", text="measure")) is None
    assert rules.notice(_event("measurement", 20.0, "measure_initial")) is None
    assert rules.notice(_event("prompt", 299.0, "swelling", text="immerse")) is None
    notice = rules.notice(_event("prompt", 2120.0, "swelling", key="k", text="blot it"))
    assert notice is not None
    assert notice.title == "S-1: Swelling in the second monomer needs you"
    assert notice.body.startswith("Swelling in the second monomer: blot it")
    assert (notice.run_id, notice.sample_id, notice.step) == (7, 3, "swelling")
    # a prompt right after a notice (the fault's own choice) is not sent twice
    fault = rules.notice(_event("step.fault", 3000.0, "swelling", error="BalanceError: lost"))
    assert fault is not None and fault.level == "failure"
    assert "BalanceError: lost" in fault.body and "retry or abort" in fault.body
    assert rules.notice(_event("prompt", 3000.0, "swelling", text="retry?")) is None
    # mass constancy that is not yet reached is no news
    assert rules.notice(_event("mass_constancy", 3100.0, "swelling", state="changing")) is None
    # steps that may be repeated end without a notice; UV steps do not
    assert rules.notice(_event("step.completed", 3200.0, "wash")) is None
    ended = rules.notice(_event("step.completed", 3300.0, "exposure"))
    assert ended is not None and "Next: Measure after UV." in ended.body
    unsafe = rules.notice(_event("devices.safe_failed", 3400.0, error="lamp not answering"))
    assert unsafe is not None and unsafe.level == "failure"
    stopped = rules.notice(_event("run.stopped", 3500.0, reason="the TUI was closed"))
    assert stopped is not None and "the TUI was closed" in stopped.body


def test_urls_are_redacted_in_config_show_and_validation_errors(tmp_path: Path) -> None:
    assert redact_url("json://user:hunter2@127.0.0.1:9/hook?x=1") == (
        "json://user:****@127.0.0.1:9/hook"
    )
    slack = redact_url("slack://TAAAAAAAA/BBBBBBBBB/CCCCCCCCCCCCCCCCCCCCCCCC/#lab")
    assert "AAAAAAAA" not in slack and "CCCCCCCC" not in slack
    assert redact_url("nonsense://hunter2") == "nonsense://<redacted>"
    config = tmp_path / "c.toml"
    config.write_text('[notify]\nurls = ["json://ada:hunter2@127.0.0.1:9/hook"]\n')
    rows = {name: shown for name, shown, _ in effective_values(load_settings(config))}
    assert rows["notify.urls"] == "json://ada:****@127.0.0.1:9/hook"
    config.write_text('[notify]\nurls = "json://ada:hunter2@127.0.0.1:9/hook"\n')
    with pytest.raises(Exception) as caught:
        load_settings(config)
    assert "hunter2" not in str(caught.value) and "notify.urls" in str(caught.value)


PMT_LAB = [sys.executable, "-m", "pmt_lab"]


def _cli(tmp_path: Path, urls: list[str], *args: str) -> subprocess.CompletedProcess[str]:
    config = tmp_path / "c.toml"
    config.write_text(
        f"[station]\nname = 'bench-9'\n[notify]\nurls = {json.dumps(urls)}\n"
        f"[database]\ndata_dir = '{tmp_path}'\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("PMT_LAB_")}
    return subprocess.run(
        [*PMT_LAB, "--config", str(config), "notify", "test", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )


def test_notify_test_sends_one_and_says_where(tmp_path: Path, endpoint: Endpoint) -> None:
    done = _cli(tmp_path, [endpoint.url], "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == {
        "sent": [endpoint.url.split("?")[0]],
        "failed": [],
    }
    assert [r["title"] for r in endpoint.received] == ["pmt-lab test from bench-9"]


def test_notify_test_failures_and_bad_urls(tmp_path: Path, endpoint: Endpoint) -> None:
    endpoint.respond = lambda n: 500
    done = _cli(tmp_path, [f"json://ada:hunter2@127.0.0.1:{endpoint.server.server_port}/x"])
    assert done.returncode == 1
    assert "FAILED" in done.stderr and "hunter2" not in done.stderr
    done = _cli(tmp_path, ["nonsense://hunter2"])
    assert done.returncode == 2
    assert "not a notification URL" in done.stderr and "hunter2" not in done.stderr
    done = _cli(tmp_path, [])
    assert done.returncode == 2 and "notify.urls is empty" in done.stderr
