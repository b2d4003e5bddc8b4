"""SIGKILL of the station process mid-exposure and mid-post-cure.

The lamp controller outlives the station program (here: the lamp simulator served by
``pmt-lab sim lamp`` in its own process). A killed station leaves the lamp on — nothing
can run in a process that is gone — so the next start must put it off (safe state on
start-up) before anything else, and the resumed run asks repeat-or-scrap with the lamp
read back off. The simulator's own log shows the order.
"""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select

from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Event, Run
from pmt_lab.db.repository import Actor, create_batch, create_samples

CHILD = Path(__file__).with_name("uv_station_process.py")
PMT_LAB = Path(sys.executable).with_name("pmt-lab")


@pytest.fixture
def lamp_sim(tmp_path: Path) -> Iterator[tuple[str, str, Path]]:
    """``pmt-lab sim lamp`` with its radiometer on loopback; (lamp URL, meter URL, log)."""
    log = tmp_path / "lamp-sim.log"
    with log.open("w") as err:
        proc = subprocess.Popen(
            [
                str(PMT_LAB),
                "-v",
                "sim",
                "lamp",
                "--listen",
                "socket://127.0.0.1:0",
                "--radiometer-listen",
                "socket://127.0.0.1:0",
                "--speed",
                "3600",
            ],
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
        )
        try:
            assert proc.stdout is not None
            urls = [
                re.search(r"on (socket://\S+)", proc.stdout.readline()).group(1)  # type: ignore[union-attr]
                for _ in range(2)
            ]
            yield urls[0], urls[1], log
        finally:
            proc.terminate()
            proc.wait(10)
            if proc.stdout is not None:
                proc.stdout.close()


def _child(url: str, lamp: str, meter: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-P", str(CHILD), url, lamp, meter, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _lines_until(proc: subprocess.Popen[str], prefix: str) -> list[str]:
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line.strip())
        if line.startswith(prefix):
            return lines
    errors = proc.stderr.read() if proc.stderr else ""
    raise AssertionError(f"no {prefix!r} in {lines}; stderr {errors}")


def _lamp_on(url: str) -> bool:
    """The controller's output state, asked on a raw connection (the driver's open()
    would switch it off: that is its start-up safe state)."""
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    with socket.create_connection((host, int(port)), timeout=5) as conn:
        conn.sendall(b"OUTPUT1:STATE?\n")
        answer = conn.makefile("rb").readline().strip()
    assert answer in (b"0", b"1"), answer
    return answer == b"1"


def _sim_log(log: Path) -> list[str]:
    return re.findall(r"\[lamp-sim\] output (ON|OFF)", log.read_text())


@pytest.mark.slow
@pytest.mark.parametrize(("phase", "decide"), [("postcure", "repeat"), ("exposure", "scrap")])
def test_killed_mid_uv_the_next_start_puts_the_lamp_off_then_asks(
    tmp_path: Path, lamp_sim: tuple[str, str, Path], phase: str, decide: str
) -> None:
    lamp, meter, log = lamp_sim
    url = f"sqlite:///{tmp_path / 'kill.sqlite'}"
    db = open_database(load_settings(overrides={"database.url": url}).settings)
    actor = Actor("setup", "setup")
    with db.write() as session:
        create_samples(session, actor, create_batch(session, actor, "B"), ["S1"])

    proc = _child(url, lamp, meter, "--hang-in", phase)
    lines = _lines_until(proc, f"uv {phase}")
    run_id = int(lines[0].split()[1])
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    # a killed process leaves the lamp as it was: nothing runs in a process that is gone
    assert _lamp_on(lamp) == (phase == "postcure")

    resumed = _child(url, lamp, meter, "--resume", str(run_id), "--decide", decide)
    out = _lines_until(resumed, "status")
    _, errors = resumed.communicate(timeout=30)
    assert resumed.returncode == 0, errors
    decision = [line for line in out if line.startswith("decision")]
    assert decision == [f"decision interrupted/{phase} lamp off"]
    assert out[-1] == ("status completed" if decide == "repeat" else "status scrapped")
    assert not _lamp_on(lamp)
    # the simulator's log: on (killed), off at the next start-up, then (repeat) on, off
    assert _sim_log(log) == (["ON", "OFF", "ON", "OFF"] if phase == "postcure" else [])
    with db.read() as session:
        row = session.get(Run, run_id)
        assert row is not None
        kinds = list(
            session.scalars(select(Event.kind).where(Event.run_id == run_id).order_by(Event.id))
        )
    resumed_at = kinds.index("run.resumed")
    assert kinds[resumed_at - 1] == "devices.safe"  # safe state before the run goes on
    assert kinds[resumed_at + 1 : resumed_at + 3] == ["step.interrupted", "operator.chose"]
    db.dispose()
