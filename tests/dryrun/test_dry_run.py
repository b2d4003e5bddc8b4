"""The dry run end to end, and killed with SIGKILL at many instants then resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from pmt_lab.cli import main
from pmt_lab.config import load_settings
from pmt_lab.db import open_database
from pmt_lab.db.models import Event, Measurement, Run, Scan
from pmt_lab.dryrun import stored_film
from pmt_lab.folders import run_scan_folder

PMT_LAB = [sys.executable, "-P", "-m", "pmt_lab"]
STEPS = [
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


@pytest.mark.timeout(300)  # two dry runs (the second one reuses the first one's design and film)
def test_dry_run_json_contract_and_records(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = f"sqlite:///{tmp_path / 'dry.sqlite'}"
    assert main(["dry-run", "--db", url, "--json", "--seed", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {
        "run_id",
        "sample_id",
        "status",
        "steps",
        "measurements",
        "evaluation",
        "wall_seconds",
    } <= out.keys()
    assert out["status"] == "completed"
    evaluation = out["evaluation"]
    assert {
        "diagonal_mm",
        "mean_deviation_mm",
        "mean_deviation_pct",
        "max_deviation_mm",
        "max_deviation_pct",
        "rms_deviation_mm",
        "pose",
        "shells",
        "files",
    } <= evaluation.keys()
    assert evaluation["target"] == "dome" and evaluation["diagonal_mm"] == pytest.approx(60.0)
    assert 0.0 < evaluation["mean_deviation_pct"] < evaluation["max_deviation_pct"] < 50.0
    assert all(Path(path).is_file() for path in evaluation["files"].values())
    morph = out["morph"]
    assert morph["report"]["converged"] and morph["report"]["max_rod_strain"] < 0.05
    assert "mm mesh" in morph["note"]
    assert out["bitmap"].startswith("dome design, none perimeter")
    assert [s["name"] for s in out["steps"]] == STEPS
    by_name = {s["name"]: s for s in out["steps"]}
    assert by_name["exposure"]["protocol_seconds"] == 85.0
    assert by_name["swelling"]["protocol_seconds"] >= 12 * 3600
    assert out["exposure"]["planned"] == 85.0 and out["exposure"]["measured"] == 85.0
    assert out["table1"]["6"]["non"] == pytest.approx(0.644 * out["table1"]["2"]["non"], rel=0.05)
    db = open_database(load_settings(overrides={"database.url": url}).settings)
    with db.read() as session:
        run = session.get(Run, out["run_id"])
        assert run is not None and run.status == "completed"
        n = len(session.scalars(select(Measurement).where(Measurement.run_id == run.id)).all())
        assert n == out["measurements"]
        dose = session.scalars(
            select(Measurement.value).where(Measurement.quantity == "dose")
        ).one()
        kinds = [e.kind for e in session.scalars(select(Event).where(Event.run_id == run.id))]
        # the film morphed before the post-cure, and was scanned and evaluated after it
        assert kinds.index("dryrun.film_morphed") < kinds.index("lamp.on")
        assert kinds.index("lamp.off") < kinds.index("scan.named") < kinds.index("scan.evaluated")
        scan = session.scalars(select(Scan).where(Scan.sample_id == out["sample_id"])).one()
        named = session.scalars(select(Event).where(Event.kind == "scan.named")).one()
        # scans are filed by database: run 1 of another database gets another folder
        folder = Path(named.payload["file"]).parent
        data_dir = load_settings(overrides={"database.url": url}).settings.database.data_dir
        assert folder == run_scan_folder(data_dir, db.url, out["run_id"])
        assert folder != run_scan_folder(data_dir, db.url + "-other", out["run_id"])
        assert db.store.read_bytes(scan.file_sha256)[:80].startswith(b"pmt-lab simulated")
        film = session.scalars(select(Event).where(Event.kind == "dryrun.film_morphed")).one()
        assert db.store.read_bytes(film.payload["stl"])
    # a run resumed between the morph and the scan takes the stored film, not a new one
    stored = stored_film(db, out["run_id"])
    assert len(stored.faces) == out["morph"]["report"]["faces"]
    db.dispose()
    assert 5.0 < dose < 6.5  # ~20 mW/cm² (LED droops ~4 % when warm) for 300 s

    # The same target and specimen again: design and film found by their content keys,
    # and the scan and evaluation come out exactly the same.
    assert main(["dry-run", "--db", url, "--json", "--seed", "3"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["run_id"] != out["run_id"] and again["status"] == "completed"
    assert again["bitmap"].startswith("dome design, none perimeter")
    assert "(stored design" in again["bitmap"]
    assert f"reused from run {out['run_id']}" in again["morph"]["note"]
    assert again["morph"]["report"] == out["morph"]["report"]
    for key in ("mean_deviation_mm", "max_deviation_mm", "rms_deviation_mm", "shells"):
        assert again["evaluation"][key] == out["evaluation"][key]


@pytest.mark.slow
def test_killed_at_random_instants_and_resumed_loses_and_duplicates_nothing(
    tmp_path: Path,
) -> None:
    url = f"sqlite:///{tmp_path / 'kill.sqlite'}"
    env = {**os.environ, "PMT_LAB_DATABASE__URL": url}
    rng = np.random.default_rng(20261213)
    kills = 0
    command = [*PMT_LAB, "dry-run", "--seed", "5", "--target", "calibration-pattern"]
    # First mid-swelling, mid-exposure and mid-post-cure, then after a seeded number of
    # progress lines (the child is mid-work whenever the line arrives).
    swelling, exposure, postcure = (
        "swelling: mass_constancy",
        "exposure: step.started",
        "postcure: step.started",
    )
    targets = [swelling, None, None, None, None, None, None, exposure, None, None, postcure]
    while True:
        target = targets.pop(0) if targets else None
        kill_after = int(rng.integers(1, 6))
        proc = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True
        )
        assert proc.stderr is not None
        lines = 0
        killed = False
        for line in proc.stderr:
            lines += 1
            due = target in line if target else lines >= kill_after
            if due and kills < 12:
                proc.send_signal(signal.SIGKILL)
                killed = True
                break
        out, err = proc.communicate(timeout=120)
        if not killed:
            assert proc.returncode == 0, err
            break
        kills += 1
        assert proc.returncode == -signal.SIGKILL
        listed = subprocess.run(
            [*PMT_LAB, "runs", "list", "--unfinished", "--json"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        unfinished = json.loads(listed.stdout)["runs"]
        if not unfinished:  # killed after the run completed: nothing to resume
            break
        (run,) = unfinished
        command = [*PMT_LAB, "runs", "resume", str(run["run_id"])]
    assert kills >= 10

    db = open_database(load_settings(overrides={"database.url": url}).settings)
    with db.read() as session:
        (run,) = session.scalars(select(Run)).all()
        assert run.status == "completed"
        events = session.scalars(
            select(Event).where(Event.run_id == run.id).order_by(Event.id)
        ).all()
        measurements = session.scalars(
            select(Measurement).where(Measurement.run_id == run.id)
        ).all()
    db.dispose()
    completed = Counter(e.step for e in events if e.kind == "step.completed")
    assert completed == Counter(STEPS)  # every step completed exactly once
    lengths = Counter(
        (m.step, m.quantity, m.region)
        for m in measurements
        if m.quantity in ("length", "thickness")
    )
    assert set(lengths.values()) == {1} and len(lengths) == 11  # one copy of each reading
    weighings = [m for m in measurements if m.quantity == "mass"]
    times = [m.time for m in weighings]
    assert times == sorted(times) and len(set(times)) == len(times)
    resumed = [i for i, e in enumerate(events) if e.kind == "run.resumed"]
    assert resumed, "the run was resumed"
    for i in resumed:  # every (re)start put the devices safe (lamp off) before anything else
        assert events[i - 1].kind == "devices.safe"
    doses = [m for m in measurements if m.quantity == "dose"]
    assert len(doses) == 1
