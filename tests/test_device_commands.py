"""``pmt-lab sim …`` and ``pmt-lab printer calibration-pattern`` end to end."""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pmt_lab.cli import main
from pmt_lab.drivers.mt_sics import MettlerToledoBalance
from pmt_lab.drivers.printer.anycubic import read_photon
from pmt_lab.drivers.transport import SerialTransport


def test_calibration_pattern_writes_png_job_and_instructions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cal"
    assert main(["printer", "calibration-pattern", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["printer"] == "photon-mono-2"
    assert result["pixel_pitch_mm"] == [0.035, 0.035]
    job = read_photon(Path(result["files"]["job"]).read_bytes())
    assert (job.resolution_x, job.resolution_y) == (4096, 2560)
    assert job.layers[0].exposure_time == 85.0
    assert "F must read normally" in Path(result["files"]["instructions"]).read_text()
    from PIL import Image

    with Image.open(result["files"]["png"]) as png:
        assert png.mode == "1" and png.size == (4096, 2560)
        assert png.info["dpi"][0] == pytest.approx(25.4 / 0.035, rel=1e-3)
        design = np.asarray(png)
    # The job holds the design turned by the profile's rotate-180.
    assert np.array_equal(job.layer_image(0) > 0, design[::-1, ::-1])


def test_calibration_pattern_for_the_51_um_printer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["printer", "calibration-pattern", "--printer", "photon-mono", "--out", str(tmp_path)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "51.0 µm" in text and (tmp_path / "calibration-photon-mono.pwmo").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["printer", "calibration-pattern", "--printer", "nope", "--out", "x"],
        ["printer", "calibration-pattern", "--exposure", "0", "--out", "x"],
        ["sim", "balance", "--listen", "socket://192.168.1.2:5000"],
        ["sim", "balance", "--listen", "tcp://127.0.0.1:5"],
        ["sim", "printer", "--listen", "pty"],
        ["sim", "lamp", "--speed", "-1"],
    ],
)
def test_bad_input_exits_2(
    argv: list[str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses an option's value before any handler runs
        code = int(exc.code or 0)
    assert code == 2
    assert "pmt-lab:" in capsys.readouterr().err


def test_devices_check_all_simulated(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["devices", "check", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["ok"] and [d["device"] for d in result["devices"]] == [
        "balance",
        "lamp",
        "radiometer",
        "caliper",
        "printer",
    ]


def test_devices_check_reports_an_unreachable_balance(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("PMT_LAB_BALANCE__URL", "socket://127.0.0.1:1")
    monkeypatch.setenv("PMT_LAB_CALIPER__URL", "sim")
    assert main(["devices", "check"]) == 1
    out = capsys.readouterr().out
    assert "FAIL balance" in out and "DISCONNECTED" in out and "ok   caliper" in out


@pytest.mark.slow
@pytest.mark.parametrize("listen", ["pty", "socket://127.0.0.1:0"])
async def test_standalone_balance_simulator(listen: str) -> None:
    command = [sys.executable, "-m", "pmt_lab", "sim", "balance", "--listen", listen]
    command += ["--load", "5", "--duration", "30"]
    process = await asyncio.create_subprocess_exec(
        *command, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL
    )
    try:
        assert process.stdout is not None
        line = (await asyncio.wait_for(process.stdout.readline(), 30)).decode()
        url = line.split(" on ", 1)[1].split(" ", 1)[0]
        balance = MettlerToledoBalance(SerialTransport(url), timeout=2.0, stable_timeout=10.0)
        await balance.open()
        try:
            assert (await balance.weigh()).mass == pytest.approx(5.0, abs=0.001)
        finally:
            await balance.close()
    finally:
        process.terminate()
        await asyncio.wait_for(process.wait(), 10)


def test_sim_lamp_and_printer_start_and_stop(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["sim", "lamp", "--listen", "pty", "--radiometer-listen", "socket://127.0.0.1:0"]
    assert main([*argv, "--fault", "busy", "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "lamp simulator (DC2200 SCPI, LF) on /dev/pts/" in out and "faults busy" in out
    assert "radiometer simulator (PM100 SCPI, LF) on socket://127.0.0.1:" in out
    stick = tmp_path / "stick"
    stick.mkdir()
    argv = ["sim", "printer", "--usb-folder", str(stick), "--listen", "socket://127.0.0.1:0"]
    assert main([*argv, "--speed", "100", "--duration", "0.2"]) == 0
    assert f"watching {stick}" in capsys.readouterr().out
