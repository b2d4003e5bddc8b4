"""`pmt-lab sweep --scheduler`: the points run on an existing cluster's worker.

A scheduler and one worker are started as `dask` processes on the loopback interface;
the sweep's points have an impossible shrink (each fails within milliseconds, on the
worker), which keeps the test to the processes' start-up. A second sweep whose points
overlap takes them from the shared cache without a cluster.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("distributed")

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[str]:
    """Address of a running scheduler with one single-threaded worker."""
    file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    scheduler = subprocess.Popen(
        [
            *dask,
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(file),
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = None
    try:
        deadline = time.monotonic() + 120
        while not file.is_file() and time.monotonic() < deadline:
            assert scheduler.poll() is None, "the scheduler did not start"
            time.sleep(0.1)
        address = str(json.loads(file.read_text())["address"])
        worker = subprocess.Popen(
            [
                *dask,
                "worker",
                "--scheduler-file",
                str(file),
                "--nthreads",
                "1",
                "--nworkers",
                "1",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        yield address
    finally:
        if worker is not None:
            _stop(worker)
        _stop(scheduler)


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pmt_lab", "sweep", *args, "--json"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=500,
    )


def test_points_run_on_the_clusters_worker_and_sweeps_share_them(
    cluster: str, tmp_path: Path
) -> None:
    (tmp_path / "a.toml").write_text(
        'target = "dome"\n[design]\nrings = 1\nshrink = 0.7\nrod_width = [0.3, 0.35]\n',
        encoding="utf-8",
    )
    cache = str(tmp_path / "cache")
    done = _run([str(tmp_path / "a.toml"), "--scheduler", cluster, "--cache", cache], tmp_path)
    assert done.returncode == 1, done.stderr  # every point failed: the work failed
    summary = json.loads(done.stdout)
    assert (summary["points"], summary["done"], summary["failed"]) == (2, 0, 2)
    assert summary["computed"] == 2 and summary["best"] is None
    assert f"connected to {cluster}: 1 workers" in done.stderr
    assert "shrink must be in (0, 0.5), got 0.7" in done.stderr
    import pandas as pd

    table = pd.read_parquet(summary["results"])
    workers = {w.split(":")[-1] for w in table["worker"]}
    assert len(workers) == 1 and str(os.getpid()) not in workers
    # a wider sweep over the same target shares the finished points (no cluster needed
    # for them; the one new point runs serially here)
    (tmp_path / "b.toml").write_text(
        'target = "dome"\n[design]\nrings = 1\nshrink = 0.7\nrod_width = [0.3, 0.35, 0.4]\n',
        encoding="utf-8",
    )
    wider = _run([str(tmp_path / "b.toml"), "--serial", "--cache", cache], tmp_path)
    assert wider.returncode == 1, wider.stderr
    shared = json.loads(wider.stdout)
    assert (shared["points"], shared["cached"], shared["computed"]) == (3, 2, 1)
