"""SL1 interchange, profiles, atomic delivery, the exposure flow and the calibration pattern."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmt_lab.clock import VirtualClock
from pmt_lab.drivers.errors import PrinterError, PrinterFileError
from pmt_lab.drivers.printer.anycubic import read_photon
from pmt_lab.drivers.printer.calibration import calibration_pattern
from pmt_lab.drivers.printer.delivery import deliver
from pmt_lab.drivers.printer.job import ExposureFlow, build_job
from pmt_lab.drivers.printer.sl1 import read_sl1, write_sl1
from pmt_lab.errors import BadInputError
from pmt_lab.printers import PROFILES, PrinterProfile, get_profile, pitch_note
from tests.printer_profiles import tiny_profile

SMALL = tiny_profile(50, 30, transform="rotate-180")


def design(profile: PrinterProfile) -> np.ndarray:
    image = np.zeros(profile.shape, dtype=bool)
    image[2:5, 3:20] = True  # asymmetric: near the top-left corner
    return image


# ------------------------------------------------------------------ profiles


def test_shipped_profiles_and_pitches() -> None:
    assert get_profile("photon-mono-2").pixel_pitch_x == pytest.approx(0.035)
    assert get_profile("photon-mono-2").pixel_pitch_y == pytest.approx(0.035)
    assert get_profile("photon-mono").pixel_pitch_x == pytest.approx(0.051, abs=1e-4)
    assert get_profile("photon-mono-se").file_format == "pwms"
    assert get_profile("photon-mono-x-6k").file_format == "pwmb"
    assert all(not p.transform_verified for p in PROFILES.values())


def test_pitch_note_explains_the_51_um_claim() -> None:
    note = pitch_note(get_profile("photon-mono-2"))
    assert "35.0 µm" in note and "51 µm" in note and "Photon Mono / Mono SE" in note
    assert "the pitch the paper states" in pitch_note(get_profile("photon-mono"))


def test_unknown_profile_is_bad_input() -> None:
    with pytest.raises(BadInputError, match="photon-mono-2"):
        get_profile("nope")


@pytest.mark.parametrize("transform", ["none", "mirror-x", "mirror-y", "rotate-180"])
def test_transforms_are_their_own_inverse(transform: str) -> None:
    profile = SMALL.model_copy(update={"transform": transform})
    image = design(profile).astype(np.uint8) * 255
    grid = profile.to_file_grid(image)
    assert np.array_equal(profile.from_file_grid(grid), image)
    if transform == "rotate-180":
        assert np.array_equal(grid, image[::-1, ::-1])


def test_wrong_bitmap_size_is_bad_input() -> None:
    with pytest.raises(BadInputError, match="needs 50 × 30"):
        SMALL.to_file_grid(np.zeros((3, 3), dtype=bool))


# ------------------------------------------------------------------ sl1


def test_sl1_round_trip() -> None:
    image = SMALL.to_file_grid(design(SMALL))
    data = write_sl1(SMALL, [image, image // 2], exposure_time=85.0, bottom_exposure_time=90.0)
    job = read_sl1(data)
    assert job.job_dir == "pmt" and len(job.layers) == 2
    assert np.array_equal(job.layers[0], image)
    assert job.exposure_time == 85.0 and job.bottom_exposure_time == 90.0
    assert (job.resolution_x, job.resolution_y) == (50, 30)
    assert job.pixel_pitch_x == pytest.approx(0.035)
    names = zipfile.ZipFile(io.BytesIO(data)).namelist()
    assert "pmt00000.png" in names and "thumbnail/thumbnail400x400.png" in names


def _zip(files: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, content in files.items():
            archive.writestr(name, content)
    return buffer.getvalue()


@pytest.mark.parametrize(
    "data",
    [
        b"not a zip",
        _zip({"prusaslicer.ini": b""}),
        _zip({"config.ini": b"jobDir = a\nnumFast = 1\n", "prusaslicer.ini": b"x"}),
        _zip(
            {
                "config.ini": b"jobDir = a\nnumFast = 1\nexpTime = 5\nlayerHeight = 0.05\n",
                "prusaslicer.ini": b"display_pixels_x = 4\ndisplay_pixels_y = 4\n"
                b"display_width = 1\ndisplay_height = 1\n",
                "a00000.png": b"garbage",
            }
        ),
    ],
)
def test_sl1_malformed_archives(data: bytes) -> None:
    with pytest.raises(PrinterFileError) as info:
        read_sl1(data)
    assert info.value.code == "SL1"


VALID_SL1 = write_sl1(SMALL, [np.zeros(SMALL.shape, np.uint8)], exposure_time=85.0)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(VALID_SL1) - 1), st.integers(0, 255)), max_size=6))
def test_fuzz_mutated_sl1(mutations: list[tuple[int, int]]) -> None:
    data = bytearray(VALID_SL1)
    for offset, value in mutations:
        data[offset] = value
    try:
        read_sl1(bytes(data))
    except PrinterFileError:
        pass


# ------------------------------------------------------------------ delivery


def test_delivery_is_atomic_and_verified(tmp_path: Path) -> None:
    stick = tmp_path / "stick"
    stick.mkdir()
    receipt = deliver(b"abc" * 1000, stick, "job.pm3n")
    assert receipt.path.read_bytes() == b"abc" * 1000
    assert receipt.size == 3000 and len(receipt.sha256) == 64
    assert [p.name for p in stick.iterdir()] == ["job.pm3n"]  # no temp file left
    deliver(b"new", stick, "job.pm3n")
    assert (stick / "job.pm3n").read_bytes() == b"new"


def test_delivery_errors(tmp_path: Path) -> None:
    with pytest.raises(PrinterError) as info:
        deliver(b"x", tmp_path / "missing", "job.pm3n")
    assert info.value.code == "DELIVERY"
    with pytest.raises(PrinterError):
        deliver(b"x", tmp_path, "../escape.pm3n")


def test_delivery_detects_a_lying_stick(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    original = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: original(self)[:-1])
    with pytest.raises(PrinterError, match="read-back"):
        deliver(b"abcdef", tmp_path, "job.pm3n")


# ------------------------------------------------------------------ job + exposure flow


def test_build_job_applies_the_profile_transform() -> None:
    job = build_job(SMALL, design(SMALL), 85.0, "sample-1")
    assert job.filename == "sample-1.pm3n"
    parsed = read_photon(job.data)
    assert np.array_equal(parsed.layer_image(0), (design(SMALL)[::-1, ::-1] * 255).astype(np.uint8))
    assert parsed.layers[0].exposure_time == 85.0
    assert job.lit_pixels == int(design(SMALL).sum())
    sl1 = build_job(SMALL, design(SMALL), 85.0, "s", file_format="sl1")
    assert sl1.filename == "s.sl1" and read_sl1(sl1.data).exposure_time == 85.0


@pytest.mark.parametrize("exposure", [0.0, 0.5, 120.5, 300.0, 3600.0, float("nan")])
def test_exposure_time_is_held_to_the_profile_limits(exposure: float) -> None:
    with pytest.raises(BadInputError, match=r"outside 1–120 s.*UVtools") as info:
        build_job(get_profile("photon-mono-2"), design(get_profile("photon-mono-2")), exposure)
    assert info.value.exit_code == 2
    assert "Anycubic Photon Mono 2.ini" in str(info.value)


async def test_exposure_flow_records_times_hash_and_pitch(tmp_path: Path) -> None:
    clock = VirtualClock()
    questions: list[str] = []

    async def confirm(question: str) -> bool:
        questions.append(question)
        return True

    flow = ExposureFlow(clock, confirm, tmp_path)
    job = build_job(SMALL, design(SMALL), 85.0)
    with pytest.raises(PrinterError, match="deliver"):
        await flow.expose(job)
    receipt = flow.deliver(job)
    record = await flow.expose(job)
    assert record.measured_exposure == pytest.approx(85.0)
    assert (record.ended_at - record.started_at).total_seconds() == pytest.approx(85.0)
    assert record.file_sha256 == job.sha256 == receipt.sha256
    assert record.pixel_pitch_x == pytest.approx(0.035)
    assert len(questions) == 2 and "Print" in questions[0]


async def test_exposure_flow_operator_declines(tmp_path: Path) -> None:
    async def no(question: str) -> bool:
        return False

    flow = ExposureFlow(VirtualClock(), no, tmp_path)
    job = build_job(SMALL, design(SMALL), 85.0)
    flow.deliver(job)
    with pytest.raises(PrinterError) as info:
        await flow.expose(job)
    assert info.value.code == "NOT_STARTED"


# ------------------------------------------------------------------ calibration


def test_calibration_pattern_is_asymmetric_and_sized() -> None:
    profile = get_profile("photon-mono-2")
    pattern = calibration_pattern(profile)
    image = pattern.design
    assert image.shape == (2560, 4096)
    for flipped in (image[:, ::-1], image[::-1, :], image[::-1, ::-1], image.T[:2560, :2560]):
        assert not np.array_equal(flipped[: image.shape[0], : image.shape[1]], image)
    assert pattern.ruler_x == pytest.approx(pattern.nominal_x, abs=profile.pixel_pitch_x)
    assert pattern.ruler_y == pytest.approx(pattern.nominal_y, abs=profile.pixel_pitch_y)
    assert "F must read normally" in pattern.instructions(profile)
    # The origin is bottom-left: more exposed pixels in the left and bottom halves.
    assert image[:, :2048].sum() > image[:, 2048:].sum()
    assert image[1280:, :].sum() > image[:1280, :].sum()
