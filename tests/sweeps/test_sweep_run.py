"""A small sweep on a 2-worker LocalCluster, killed midway and resumed.

One module fixture runs the whole story in subprocesses (the client is killed with
SIGKILL, which only a separate process allows): a 6-point sweep (a 15 mm one-ring dome on
the coarse mesh; two of its points have an impossible shrink) is started, killed as soon
as one real point is kept, rerun to the end, and run once more serially (no Dask) with
another cache as the reference. About 15 s of CPU for the points, plus the processes'
start-up.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("distributed")
import pandas as pd  # noqa: E402

# wall time on a loaded 2-core machine is several times the CPU time
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

SPEC = """
name = "kill-test"
target = "dome"
resolution = "coarse"

[design]
rings = 1
diagonal = 15.0
shrink = [0.7, 0.42, 0.45]
rod_width = [0.3, 0.35]
"""
POINTS = 6
#: Longest wait for the first sweep to keep a real point, and for a whole run, s.
WAIT = 600.0


@dataclass
class Story:
    """What the fixture saw."""

    before: dict[str, int]  # key -> mtime_ns of the points kept before the kill
    leaked: list[int]  # processes of the killed sweep still alive after it
    resumed: dict[str, Any]  # the rerun's --json summary
    resumed_stderr: str
    after: dict[str, int]  # key -> mtime_ns of every kept point after the rerun
    table: pd.DataFrame  # the resumed sweep's results table
    serial: pd.DataFrame  # the serial reference's table


def _kept(cache: Path) -> dict[str, int]:
    return {p.stem: p.stat().st_mtime_ns for p in cache.glob("*/*.parquet")}


def _ok_rows(cache: Path) -> int:
    ok = 0
    for path in cache.glob("*/*.parquet"):
        ok += int(pd.read_parquet(path)["status"].iloc[0] == "ok")
    return ok


def _session_pids(sid: int) -> list[int]:
    """Processes of the session ``sid`` (the killed client's workers, if any survive)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":  # fields[3]: session id
            pids.append(int(entry.name))
    return pids


def _sweep(spec: Path, env: dict[str, str], *extra: str) -> list[str]:
    return [sys.executable, "-m", "pmt_lab", "sweep", str(spec), "--json", *extra]


@pytest.fixture(scope="module")
def story(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Story]:
    root = tmp_path_factory.mktemp("sweep")
    (root / "config").mkdir()
    (root / "data").mkdir()
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("PMT_LAB_") and k not in ("PGPASSWORD", "PGPASSFILE")
    }
    env.update(
        XDG_CONFIG_HOME=str(root / "config"),
        XDG_DATA_HOME=str(root / "data"),
        PMT_LAB_STATION__NAME="test-station",
        PMT_LAB_STATION__OPERATOR="tester",
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",
    )
    spec = root / "kill.toml"
    spec.write_text(SPEC, encoding="utf-8")
    cache = root / "cache"
    common = ("--workers", "2", "--dashboard", "none", "--cache", str(cache))
    out = root / "out"
    first = subprocess.Popen(
        _sweep(spec, env, *common, "--out", str(out)),
        env=env,
        cwd=root,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    leaked: list[int] = []
    try:
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline and first.poll() is None:
            if _ok_rows(cache) >= 1:
                break
            time.sleep(0.1)
        assert first.poll() is None, "the first sweep ended before it could be killed"
        assert _ok_rows(cache) >= 1, "the first sweep kept no point in time"
        os.kill(first.pid, signal.SIGKILL)
        first.wait()
        before = _kept(cache)
        # the workers notice their nanny's death and exit on their own
        deadline = time.monotonic() + 60.0
        while _session_pids(first.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        leaked = _session_pids(first.pid)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
        for pid in _session_pids(first.pid):
            os.kill(pid, signal.SIGKILL)
    resumed = subprocess.run(
        _sweep(spec, env, *common, "--out", str(out)),
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert resumed.returncode == 0, resumed.stderr
    serial = subprocess.run(
        _sweep(
            spec,
            env,
            "--serial",
            "--cache",
            str(root / "serial-cache"),
            "--out",
            str(root / "serial"),
        ),
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert serial.returncode == 0, serial.stderr
    yield Story(
        before=before,
        leaked=leaked,
        resumed=json.loads(resumed.stdout),
        resumed_stderr=resumed.stderr,
        after=_kept(cache),
        table=pd.read_parquet(out / "results.parquet"),
        serial=pd.read_parquet(root / "serial" / "results.parquet"),
    )


def test_killed_sweep_resumes_without_recomputing(story: Story) -> None:
    assert not story.leaked, f"workers of the killed sweep still run: {story.leaked}"
    assert 1 <= len(story.before) < POINTS
    summary = story.resumed
    assert summary["points"] == POINTS
    assert summary["cached"] == len(story.before)
    assert summary["computed"] == POINTS - len(story.before)
    assert summary["done"] + summary["failed"] == POINTS
    # the points kept before the kill were neither recomputed nor rewritten
    for key, mtime in story.before.items():
        assert story.after[key] == mtime
    assert len(story.after) == POINTS
    assert "done" in story.resumed_stderr and "remaining" in story.resumed_stderr


def test_resumed_results_equal_a_serial_run(story: Story) -> None:
    columns = ["status", "error", "mean_deviation_pct", "max_deviation_pct", "star_flips"]
    resumed = story.table.set_index("key").sort_index()[columns]
    serial = story.serial.set_index("key").sort_index()[columns]
    pd.testing.assert_frame_equal(resumed, serial, check_exact=False, rtol=1e-9)
    # sorted by predicted deviation, failed points last
    ok = story.table[story.table["status"] == "ok"]["mean_deviation_pct"].tolist()
    assert ok == sorted(ok)
    assert list(story.table["status"]) == ["ok"] * len(ok) + ["failed"] * (POINTS - len(ok))


def test_failed_point_records_its_error_and_the_others_complete(story: Story) -> None:
    table = story.table
    failed = table[table["status"] == "failed"]
    assert len(failed) == 2
    assert set(failed["design.shrink"]) == {0.7}
    for error in failed["error"]:
        assert "shrink must be in (0, 0.5), got 0.7" in error
    done = table[table["status"] == "ok"]
    assert len(done) == 4
    assert done["mean_deviation_pct"].between(0.1, 50).all()
    assert story.resumed["done"] == 4 and story.resumed["failed"] == 2
    best = story.resumed["best"]
    assert best["prediction"]["mean_deviation_pct"] == pytest.approx(
        done["mean_deviation_pct"].min()
    )
    assert set(best["parameters"]) == {"design.shrink", "design.rod_width"}
    assert Path(best["files"]["design.json"]).is_file()
    assert Path(story.resumed["results"]).is_file()
