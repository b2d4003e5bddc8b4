"""``pmt-lab serve``: the TUI in headless Chromium, the access token, one controller.

The browser test needs Debian's chromium and chromium-driver; without them it is skipped,
unless PMT_LAB_REQUIRE_CHROMIUM=1 (CI), where a missing browser is a failure.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

import pytest

from pmt_lab.bench_lock import BenchLock, lock_path, publish, status_path
from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.repository import Actor, create_batch, create_samples
from pmt_lab.serve import is_loopback
from tests.tui.webdriver import (
    ARROW_DOWN,
    CHROMIUM,
    DRIVER,
    ENTER,
    KEEP_TERMINAL_OUTPUT,
    Browser,
    chromium_required,
    find,
    free_port,
)

pytestmark = pytest.mark.slow

PMT_LAB = [sys.executable, "-m", "pmt_lab"]
STATION = "bench-7"
#: Escape sequences of the terminal stream (CSI, OSC, and two-byte ones).
ESCAPES = re.compile(r"\x1b\[[0-9;?<>=]*[ -/]*[@-~]|\x1b\][^\x07\x1b]*(\x07|\x1b\\)|\x1b[@-_]")


def _config(tmp_path: Path) -> Path:
    config = tmp_path / "config.toml"
    config.write_text(f"[station]\nname = '{STATION}'\n[database]\ndata_dir = '{tmp_path}'\n")
    return config


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith(("PMT_LAB_", "PMT_SERVE"))}


def _listening(port: int) -> bool:
    with socket.socket() as probe:
        return probe.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., int]]:
    """Start ``pmt-lab serve`` on a free loopback port; return the port."""
    started: list[subprocess.Popen[bytes]] = []
    logs: list[IO[bytes]] = []

    def start(*args: str) -> int:
        port = free_port()
        log = open(tmp_path / f"serve-{port}.log", "wb")  # noqa: SIM115
        logs.append(log)
        process = subprocess.Popen(
            # -v: the requests are logged, so that the log can be checked for the token
            [*PMT_LAB, "-v", "--config", str(_config(tmp_path)), "serve", "--port", str(port)]
            + list(args),
            stdout=log,
            stderr=subprocess.STDOUT,
            env=_env(),
        )
        started.append(process)
        deadline = time.monotonic() + 60
        while not _listening(port):
            assert process.poll() is None, (tmp_path / f"serve-{port}.log").read_text()
            assert time.monotonic() < deadline, "pmt-lab serve did not listen"
            time.sleep(0.2)
        return port

    yield start
    for process in started:
        process.terminate()
        try:
            process.wait(20)
        except subprocess.TimeoutExpired:
            process.kill()
    for log in logs:
        log.close()


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Browser]:
    chromium, driver = find(CHROMIUM), find(DRIVER)
    if chromium is None or driver is None:
        if chromium_required():
            pytest.fail(
                "PMT_LAB_REQUIRE_CHROMIUM=1 but chromium or chromedriver is missing "
                "(apt-get install chromium chromium-driver)"
            )
        pytest.skip("needs chromium and chromedriver (apt-get install chromium chromium-driver)")
    session = Browser(chromium, driver, tmp_path / "chromium-profile")
    yield session
    session.close()


def _new_sample(tmp_path: Path) -> str:
    settings = load_settings(_config(tmp_path)).settings
    db = open_database(settings)
    actor = Actor("ada", f"{STATION} (simulated)")
    with db.write() as session:
        batch = create_batch(session, actor, "B-SERVE")
        create_samples(session, actor, batch, ["S-SERVE-1"])
    db.dispose()
    return "S-SERVE-1"


class Screen:
    """What the page's terminal received, as text without escape sequences."""

    def __init__(self, browser: Browser, folder: Path) -> None:
        self.browser = browser
        self.folder = folder
        self.seen = 0

    def text(self) -> str:
        chunks = self.browser.run("return window.pmtTerminal || [];")
        return ESCAPES.sub("", "".join(chunks))

    def wait_for(self, wanted: str, timeout: float = 60.0) -> str:
        """Wait until the regular expression ``wanted`` matches after what was already
        waited for."""
        deadline = time.monotonic() + timeout
        pattern = re.compile(wanted)
        while True:
            text = self.text()
            found = pattern.search(text, self.seen)
            if found is not None:
                self.seen = found.end()
                return text
            if time.monotonic() > deadline:
                self.browser.screenshot(self.folder / "served-failed.png")
                tail = text[-1500:]
                raise AssertionError(f"{wanted!r} never appeared in the page; last:\n{tail}")
            time.sleep(0.2)

    def type(self, keys: str) -> None:
        self.browser.type_into(".xterm-helper-textarea", keys)


@pytest.mark.timeout(300)
def test_the_served_tui_in_headless_chromium(
    tmp_path: Path, serve: Callable[..., int], browser: Browser
) -> None:
    """The Run screen in the browser on the simulated station; a run started from the
    page counts down the swelling's first weighing interval."""
    sample = _new_sample(tmp_path)
    port = serve("--simulated", "--speed", "60")
    browser.before_page_scripts(KEEP_TERMINAL_OUTPUT)
    browser.open(f"http://127.0.0.1:{port}/")
    screen = Screen(browser, tmp_path)
    # the station bar's label: SIMULATED STATION (with the clock's speed once it is open)
    screen.wait_for(r"SIMULATED (×60 )?STATION")
    screen.wait_for(r"No run\. Press n to start one on a sample\.")
    browser.screenshot(tmp_path / "served-run-screen.png")
    screen.type("n")
    screen.wait_for(sample)
    screen.type(ENTER)
    # the sample has no design: expose the printer's calibration pattern
    screen.wait_for("expose the calibration pattern")
    screen.type(ARROW_DOWN + ENTER)
    screen.wait_for("Run parameters")  # the run's parameters, as offered
    screen.type(ENTER)
    for answer, prompt in (
        ("0.2", "thickness of the unexposed coupon"),
        ("20", "length of the irradiated coupon"),
        ("20", "length of the unexposed coupon"),
    ):
        screen.wait_for(prompt)
        screen.type(answer + ENTER)
    screen.wait_for("Immerse the film")
    screen.type(ENTER)
    text = screen.wait_for(r"until weighing 1: \d+ min \d\d s left of 30 min 00 s")
    assert "Swelling in the second monomer" in text
    assert "SIMULATED ×60 · run 1 RUNNING" in text
    shot = tmp_path / "served-countdown.png"
    browser.screenshot(shot)
    assert shot.stat().st_size > 10_000
    assert (tmp_path / "served-run-screen.png").stat().st_size > 10_000
    assert (tmp_path / "logs" / "served.log").exists()  # the served app's warnings


def test_a_second_tui_watches_and_is_told_who_holds_the_bench(tmp_path: Path) -> None:
    settings = load_settings(_config(tmp_path)).settings
    path = lock_path(settings.database.data_dir, f"{STATION} (simulated)")
    first = BenchLock(path, "ada", "browser 10.0.0.7")
    second = BenchLock(path, "bob", "terminal")
    assert first.acquire() and first.held
    assert not second.acquire()
    assert second.held_by().startswith("the bench is held by ada (browser 10.0.0.7) since ")
    first.release()
    assert second.acquire()
    second.release()


def test_a_non_loopback_bind_without_a_token_is_refused(tmp_path: Path) -> None:
    done = subprocess.run(
        [*PMT_LAB, "--config", str(_config(tmp_path)), "serve", "--host", "0.0.0.0"],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=60,
    )
    assert done.returncode == 2
    assert "--host 0.0.0.0 is not a loopback address" in done.stderr
    assert "pmt-lab serve --new-token" in done.stderr
    assert not (tmp_path / "secrets.toml").exists()
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("10.0.0.7")


def _get(url: str, cookie: str = "") -> tuple[int, str, dict[str, str]]:
    class NoRedirect(urllib.request.HTTPRedirectHandler):
        def redirect_request(self, *args: object, **kwargs: object) -> None:
            return None

    opener = urllib.request.build_opener(NoRedirect)
    request = urllib.request.Request(url, headers={"Cookie": cookie} if cookie else {})
    try:
        with opener.open(request, timeout=30) as response:
            return response.status, response.read().decode(), dict(response.headers)
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode(), dict(exc.headers)


def test_the_token_is_printed_once_stored_privately_and_checked(
    tmp_path: Path, serve: Callable[..., int]
) -> None:
    created = subprocess.run(
        [*PMT_LAB, "--config", str(_config(tmp_path)), "serve", "--new-token"],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=60,
    )
    assert created.returncode == 0, created.stderr
    token = re.search(r"\?token=(\S+)", created.stdout).group(1)  # type: ignore[union-attr]
    secret = tmp_path / "secrets.toml"
    assert oct(secret.stat().st_mode & 0o777) == "0o600"
    assert token in secret.read_text()
    port = serve("--watch")
    base = f"http://127.0.0.1:{port}/"
    status, body, _ = _get(base)
    assert status == 403 and "access token" in body
    status, _, _ = _get(base + "?token=wrong")
    assert status == 403
    status, _, headers = _get(base + f"?token={token}")
    assert status == 302 and headers["Location"] == "/"
    assert f"pmt_lab_token={token}" in headers["Set-Cookie"]
    assert "HttpOnly" in headers["Set-Cookie"]
    status, body, _ = _get(base, cookie=f"pmt_lab_token={token}")
    assert status == 200 and "textual-terminal" in body
    assert f"ws://127.0.0.1:{port}/ws" in body
    log = (tmp_path / f"serve-{port}.log").read_text()
    assert token not in log and "GET /?token=<redacted> " in log
    shown = json.dumps(
        subprocess.run(
            [*PMT_LAB, "--config", str(_config(tmp_path)), "config", "show"],
            capture_output=True,
            text=True,
            env=_env(),
            timeout=60,
        ).stdout
    )
    assert token not in shown


def test_status_gives_a_dashboard_the_live_bench(tmp_path: Path) -> None:
    command = [*PMT_LAB, "--config", str(_config(tmp_path)), "status"]
    idle = subprocess.run([*command, "--json"], capture_output=True, text=True, env=_env())
    assert json.loads(idle.stdout)["bench"] is None
    live = {
        "station": f"{STATION} (simulated)",
        "held_by": "ada (browser 10.0.0.7)",
        "run_id": 4,
        "sample": "S-1",
        "status": "running",
        "step": "swelling",
        "step_title": "Swelling in the second monomer",
        "countdown": {"label": "until weighing 3", "left_s": 720.0, "total_s": 1800.0},
        "waiting_for": None,
    }
    publish(status_path(lock_path(tmp_path, f"{STATION} (simulated)")), live)
    shown = subprocess.run([*command, "--json"], capture_output=True, text=True, env=_env())
    bench = json.loads(shown.stdout)["bench"]
    assert {k: bench[k] for k in live} == live
    text = subprocess.run(command, capture_output=True, text=True, env=_env()).stdout
    assert (
        "bench     held by ada (browser 10.0.0.7): run 4 S-1 RUNNING, Swelling in the second "
        "monomer: until weighing 3, 12 min left"
    ) in text
