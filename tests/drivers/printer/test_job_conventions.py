"""Job files as the printer and UVtools read them: table by table, in UVtools' field order.

The parser here is written independently of ``anycubic.read_photon`` from the field order
of UVtools' ``AnycubicFile.cs`` (``[FieldOrder(n)]`` of FileMark, Header, Preview,
LayerImageColorTable, LayerDefinition/LayerDef, Extra, Machine, Software, Model), so a
field written in the wrong slot shows up as a wrong named value. The conventions checked:
``PerLayerSettings`` is 0 unless layers differ, the lit-pixel count is what PW0 stores,
the HEADER's lift is the normal layers', exposures stay within the profile's limits, and
``.sl1`` keys say what UVtools and PrusaSlicer read.
"""

from __future__ import annotations

import io
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmt_lab.drivers.errors import PrinterFileError
from pmt_lab.drivers.pm100 import ThorlabsPM100
from pmt_lab.drivers.printer.anycubic import PhotonLayer, read_photon, write_photon
from pmt_lab.drivers.printer.calibration import calibration_pattern
from pmt_lab.drivers.printer.job import build_job
from pmt_lab.drivers.printer.pw0 import decode_pw0, encode_pw0, pw0_runs
from pmt_lab.drivers.printer.sl1 import read_sl1, write_sl1
from pmt_lab.errors import BadInputError
from pmt_lab.printers import PROFILES, PrinterProfile
from tests.printer_profiles import TINY

SMALL = TINY

# (field, struct code) in UVtools' FieldOrder; "12s" etc. are NUL-terminated strings.
FILEMARK = [("Mark", "12s"), ("Version", "I"), ("NumberOfTables", "I"), ("HeaderAddress", "I")]
FILEMARK += [("SoftwareAddress", "I"), ("PreviewAddress", "I")]
FILEMARK += [("LayerImageColorTableAddress", "I"), ("LayerDefinitionAddress", "I")]
FILEMARK += [("ExtraAddress", "I")]
HEADER = [
    ("PixelSizeUm", "f"),
    ("LayerHeight", "f"),
    ("ExposureTime", "f"),
    ("WaitTimeBeforeCure", "f"),
    ("BottomExposureTime", "f"),
    ("BottomLayersCount", "f"),
    ("LiftHeight", "f"),
    ("LiftSpeed", "f"),
    ("RetractSpeed", "f"),
    ("VolumeMl", "f"),
    ("AntiAliasing", "I"),
    ("ResolutionX", "I"),
    ("ResolutionY", "I"),
    ("WeightG", "f"),
    ("Price", "f"),
    ("PriceCurrencySymbol", "4s"),
    ("PerLayerSettings", "I"),
    ("PrintTime", "I"),
    ("TransitionLayerCount", "I"),
    ("TransitionLayerType", "I"),
]
HEADER_BY_LENGTH = [(84, "AdvancedMode", "I"), (86, "Grey", "H"), (88, "BlurLevel", "H")]
HEADER_BY_LENGTH += [(92, "ResinType", "I")]
PREVIEW = [("ResolutionX", "I"), ("Mark", "4s"), ("ResolutionY", "I")]
LAYERDEF = [
    ("DataAddress", "I"),
    ("DataLength", "I"),
    ("LiftHeight", "f"),
    ("LiftSpeed", "f"),
    ("ExposureTime", "f"),
    ("LayerHeight", "f"),
    ("NonZeroPixelCount", "I"),
    ("Padding1", "I"),
]
EXTRA = [("BottomLiftCount", "I"), ("BottomLiftHeight1", "f"), ("BottomLiftSpeed1", "f")]
EXTRA += [("BottomRetractSpeed2", "f"), ("BottomLiftHeight2", "f"), ("BottomLiftSpeed2", "f")]
EXTRA += [("BottomRetractSpeed1", "f"), ("NormalLiftCount", "I"), ("LiftHeight1", "f")]
EXTRA += [("LiftSpeed1", "f"), ("RetractSpeed2", "f"), ("LiftHeight2", "f")]
EXTRA += [("LiftSpeed2", "f"), ("RetractSpeed1", "f")]
MACHINE = [("MachineName", "96s"), ("LayerImageFormat", "16s"), ("MaxAntialiasingLevel", "I")]
MACHINE += [("PropertyFields", "I"), ("DisplayWidth", "f"), ("DisplayHeight", "f")]
MACHINE += [("MachineZ", "f"), ("MaxFileVersion", "I"), ("MachineBackground", "I")]
SOFTWARE = [("SoftwareName", "32s"), ("TableLength", "I"), ("Version", "32s")]
SOFTWARE += [("OperativeSystem", "64s"), ("OpenGLVersion", "32s")]
MODEL = [("MinX", "f"), ("MinY", "f"), ("MinZ", "f"), ("MaxX", "f"), ("MaxY", "f")]
MODEL += [("MaxZ", "f"), ("SupportsEnabled", "I"), ("SupportsDensity", "f")]


def _fields(data: bytes, offset: int, fields: list[tuple[str, str]]) -> tuple[dict[str, Any], int]:
    out: dict[str, Any] = {}
    for name, code in fields:
        (value,) = struct.unpack_from("<" + code, data, offset)
        if code.endswith("s") and code != "4s":
            value = value.split(b"\0", 1)[0].decode()
        out[name] = value
        offset += struct.calcsize("<" + code)
    return out, offset


def _named(data: bytes, offset: int, name: str) -> tuple[int, int]:
    """Check a named table's 12-byte name; return its TableLength and payload offset."""
    assert data[offset : offset + 12].split(b"\0", 1)[0] == name.encode(), name
    (length,) = struct.unpack_from("<I", data, offset + 12)
    return length, offset + 16


def uvtools_tables(data: bytes) -> dict[str, Any]:
    """Every table of an Anycubic file, by UVtools' names, in UVtools' field order."""
    fields = list(FILEMARK)
    version = struct.unpack_from("<I", data, 12)[0]
    if version >= 516:
        fields.append(("MachineAddress", "I"))
    fields.append(("LayerImageAddress", "I"))
    if version >= 517:
        fields.append(("ModelAddress", "I"))
    mark, end = _fields(data, 0, fields)
    tables: dict[str, Any] = {"FileMark": mark, "FileMarkSize": end}

    length, at = _named(data, mark["HeaderAddress"], "HEADER")
    header, at = _fields(data, at, HEADER)
    for minimum, name, code in HEADER_BY_LENGTH:
        if length >= minimum:
            (header[name],), at = (
                struct.unpack_from("<" + code, data, at),
                at + struct.calcsize(code),
            )
    tables["Header"] = {"TableLength": length, **header}

    length, at = _named(data, mark["PreviewAddress"], "PREVIEW")
    preview, at = _fields(data, at, PREVIEW)
    assert length == 16 + 12 + 2 * preview["ResolutionX"] * preview["ResolutionY"]
    tables["Preview"] = preview

    colours = mark["LayerImageColorTableAddress"]
    full, grey_count = struct.unpack_from("<II", data, colours)
    tables["LayerImageColorTable"] = {
        "UseFullGreyscale": full,
        "GreyMaxCount": grey_count,
        "Grey": data[colours + 8 : colours + 8 + grey_count],
        "Unknown": struct.unpack_from("<I", data, colours + 8 + grey_count)[0],
    }

    length, at = _named(data, mark["LayerDefinitionAddress"], "LAYERDEF")
    (count,) = struct.unpack_from("<I", data, at)
    assert length == 4 + 32 * count
    layers = []
    at += 4
    for _ in range(count):
        record, at = _fields(data, at, LAYERDEF)
        layers.append(record)
    tables["LayerDefinition"] = {"LayerCount": count, "Layers": layers}

    if version >= 516:
        length, at = _named(data, mark["ExtraAddress"], "EXTRA")
        assert length == 24  # UVtools: "Don't know why..."
        tables["Extra"] = _fields(data, at, EXTRA)[0]
        length, at = _named(data, mark["MachineAddress"], "MACHINE")
        assert length == 156
        tables["Machine"] = _fields(data, at, MACHINE)[0]
    if version >= 517:
        software = _fields(data, mark["SoftwareAddress"], SOFTWARE)[0]
        assert software["TableLength"] == 164
        tables["Software"] = software
        length, at = _named(data, mark["ModelAddress"], "MODEL")
        assert length == 48
        tables["Model"] = _fields(data, at, MODEL)[0]
    return tables


def check_job(profile: PrinterProfile, data: bytes, lit_image: np.ndarray) -> dict[str, Any]:
    """The acceptance conventions for a one-layer job of ``profile``."""
    t = uvtools_tables(data)
    mark, header = t["FileMark"], t["Header"]
    assert mark["Mark"] == "ANYCUBIC" and mark["Version"] == profile.file_version
    assert mark["NumberOfTables"] == {515: 5, 516: 8, 517: 9}[profile.file_version]
    assert header["TableLength"] == {515: 80, 516: 84, 517: 92}[profile.file_version]
    assert header["PerLayerSettings"] == 0
    assert (header["ResolutionX"], header["ResolutionY"]) == (
        profile.resolution_x,
        profile.resolution_y,
    )
    assert header["BottomLayersCount"] == 1.0
    limits = profile.exposure_limits
    assert limits.min_exposure <= header["ExposureTime"] <= limits.max_exposure
    assert limits.min_bottom_exposure <= header["BottomExposureTime"] <= limits.max_bottom_exposure
    (layer,) = t["LayerDefinition"]["Layers"]
    assert layer["ExposureTime"] == header["BottomExposureTime"] == header["ExposureTime"]
    rle = data[layer["DataAddress"] : layer["DataAddress"] + layer["DataLength"]]
    decoded = decode_pw0(rle, profile.resolution_x, profile.resolution_y)
    assert layer["NonZeroPixelCount"] == int(np.count_nonzero(decoded))
    assert np.array_equal(decoded > 0, lit_image)
    if profile.file_version >= 516:
        machine = t["Machine"]
        assert machine["MachineName"] == profile.machine_name
        assert machine["LayerImageFormat"] == "pw0Img"
        assert machine["DisplayWidth"] == pytest.approx(profile.display_width)
    assert read_photon(data).warnings == []
    return t


@pytest.mark.parametrize("key", sorted(PROFILES))
def test_calibration_pattern_job_for_every_profile(key: str) -> None:
    profile = PROFILES[key]
    pattern = calibration_pattern(profile)
    job = build_job(profile, pattern.design, 85.0, "pmt-calibration")
    grid = profile.to_file_grid(pattern.design) > 0
    check_job(profile, job.data, grid)
    assert job.lit_pixels == int(np.count_nonzero(grid))


@pytest.mark.parametrize("key", sorted(PROFILES))
def test_design_job_for_every_profile(key: str, tmp_path: Path) -> None:
    """A design's bitmap (a small dome, rasterised on each panel) as the design writes it."""
    from pmt_lab.design.exports import write_job
    from pmt_lab.design.pipeline import DesignParameters, design
    from pmt_lab.design.targets import builtin_target

    made = design(builtin_target("dome", rings=2, diagonal=30.0), DesignParameters(printer=key))
    profile = PROFILES[key]
    path = write_job(made, tmp_path / "design", 85.0)
    assert path.suffix == f".{profile.file_format}"
    lit = profile.to_file_grid(np.asarray(made.raster.pixels) > 0) > 0
    check_job(profile, path.read_bytes(), lit)


def test_grey_values_below_16_are_not_counted_lit() -> None:
    """PW0 keeps 4 bits: 1–15 store as dark, so they are not lit pixels."""
    image = np.zeros(SMALL.shape, dtype=np.uint8)
    image[0, :10] = 255
    image[1, :10] = 7  # dark after PW0
    image[2, :10] = 16  # the faintest grey that stays lit
    data = write_photon(SMALL, [PhotonLayer(image, 85.0)])
    layer = uvtools_tables(data)["LayerDefinition"]["Layers"][0]
    assert layer["NonZeroPixelCount"] == 20
    parsed = read_photon(data)  # the reader's own check agrees
    assert int(np.count_nonzero(parsed.layer_image(0))) == 20


def test_header_lift_is_the_normal_layers_and_per_layer_settings_only_when_they_differ() -> None:
    image = np.zeros(SMALL.shape, dtype=np.uint8)
    image[5:9, 5:30] = 255
    bottom = PhotonLayer(image, 200.0, 0.05, lift_height=6.0, lift_speed=1.0)
    normal = PhotonLayer(image, 80.0, 0.05, lift_height=3.0, lift_speed=2.5)
    same = uvtools_tables(write_photon(SMALL, [bottom, normal, normal]))
    header, extra = same["Header"], same["Extra"]
    assert header["PerLayerSettings"] == 0  # bottom and normal differ only by kind
    assert (header["LiftHeight"], header["LiftSpeed"]) == (3.0, 2.5)
    assert (header["BottomExposureTime"], header["ExposureTime"]) == (200.0, 80.0)
    assert (extra["BottomLiftHeight1"], extra["BottomLiftSpeed1"]) == (6.0, 1.0)
    assert (extra["LiftHeight1"], extra["LiftSpeed1"]) == (3.0, 2.5)
    longer = PhotonLayer(image, 90.0, 0.05, lift_height=3.0, lift_speed=2.5)
    differ = uvtools_tables(write_photon(SMALL, [bottom, normal, longer]))
    assert differ["Header"]["PerLayerSettings"] == 1
    assert [r["ExposureTime"] for r in differ["LayerDefinition"]["Layers"]] == [200.0, 80.0, 90.0]


@pytest.mark.parametrize(
    ("layers", "message"),
    [
        ([PhotonLayer(np.zeros((40, 64), np.uint8), 121.0)], r"normal-layer limits 1–120 s"),
        (
            [PhotonLayer(np.zeros((40, 64), np.uint8), 301.0)] * 2,
            r"layer 0 .*bottom-layer limits 1–300 s",
        ),
        ([PhotonLayer(np.zeros((40, 64), np.uint8), 0.5)], r"limits 1–"),
        ([PhotonLayer(np.zeros((40, 64), np.uint8), float("nan"))], r"limits"),
        ([PhotonLayer(np.zeros((40, 63), np.uint8), 85.0)], r"layer 0: image \(40, 63\)"),
        ([PhotonLayer(np.zeros((40, 64), np.float64), 85.0)], r"float64"),
        ([PhotonLayer(np.zeros((40, 64), np.uint8), 85.0, layer_height=0.0)], "layer_height"),
        ([PhotonLayer(np.zeros((40, 64), np.uint8), 85.0, lift_speed=-1.0)], "lift_speed"),
        ([], "at least one layer"),
    ],
)
def test_writer_bad_arguments_are_typed_errors(layers: list[PhotonLayer], message: str) -> None:
    with pytest.raises(BadInputError, match=message) as info:
        write_photon(SMALL, layers)
    assert info.value.exit_code == 2


@pytest.mark.parametrize(
    "kwargs",
    [{"version": 600}, {"bottom_layers": 0}, {"bottom_layers": 2}, {"retract_speed": 0.0}],
)
def test_writer_bad_options_are_typed_errors(kwargs: dict[str, Any]) -> None:
    with pytest.raises(BadInputError):
        write_photon(SMALL, [PhotonLayer(np.zeros(SMALL.shape, np.uint8), 85.0)], **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"exposure_time": 500.0},
        {"exposure_time": 85.0, "bottom_exposure_time": 400.0},
        {"exposure_time": 85.0, "job_dir": "a b"},
        {"exposure_time": 85.0, "layer_height": -1.0},
    ],
)
def test_sl1_writer_bad_arguments_are_typed_errors(kwargs: dict[str, Any]) -> None:
    with pytest.raises(BadInputError):
        write_sl1(SMALL, [np.zeros(SMALL.shape, np.uint8)], **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sensor_area": 0.0},
        {"sensor_area": -1.0},
        {"sensor_area": float("nan")},
        {"sensor_area": 1e6},
        {"sensor_area": 0.7, "wavelength": 0.0},
        {"sensor_area": 0.7, "timeout": 0.0},
    ],
)
def test_pm100_bad_arguments_are_typed_errors(kwargs: dict[str, Any]) -> None:
    with pytest.raises(BadInputError, match="radiometer: ") as info:
        ThorlabsPM100(None, **kwargs)  # type: ignore[arg-type]
    assert info.value.exit_code == 2


# ------------------------------------------------------------------ the tolerant reader


def _job_with_layer_data(rle: bytes) -> bytes:
    """A one-layer SMALL job whose layer data is replaced by ``rle`` (count fixed up)."""
    image = np.zeros(SMALL.shape, dtype=np.uint8)
    data = bytearray(write_photon(SMALL, [PhotonLayer(image, 85.0)]))
    t = uvtools_tables(bytes(data))
    layer = t["LayerDefinition"]["Layers"][0]
    record = t["FileMark"]["LayerDefinitionAddress"] + 20
    del data[layer["DataAddress"] :]
    lit = int(np.count_nonzero(decode_pw0(rle, 64, 40, tolerant=True)))
    struct.pack_into("<I", data, record + 4, len(rle))
    struct.pack_into("<I", data, record + 24, lit)
    return bytes(data) + rle


def test_reader_accepts_trailing_bytes_after_the_image_with_a_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    image = np.zeros(SMALL.shape, dtype=np.uint8)
    image[3, 3:40] = 255
    rle = encode_pw0(image) + b"\x00\x05\xff"
    parsed = read_photon(_job_with_layer_data(rle))
    assert np.array_equal(parsed.layer_image(0), image)
    assert parsed.warnings == ["layer 0: 3 bytes after the runs that complete the image"]
    assert "3 bytes after the runs" in caplog.text
    with pytest.raises(PrinterFileError):
        decode_pw0(rle, 64, 40)  # the strict decoder still refuses


def test_reader_fills_a_cut_final_run_like_uvtools_with_a_warning() -> None:
    image = np.zeros(SMALL.shape, dtype=np.uint8)
    image[-1, 20:] = 255  # the image ends with a white run
    rle = encode_pw0(image)[:-1]  # the last run's count byte is lost
    parsed = read_photon(_job_with_layer_data(rle))
    assert np.array_equal(parsed.layer_image(0), image)
    assert parsed.warnings == [
        "layer 0: the last run is cut short; its colour fills the rest of the image"
    ]


def test_reader_reports_bytes_after_the_last_layer() -> None:
    image = np.zeros(SMALL.shape, dtype=np.uint8)
    data = write_photon(SMALL, [PhotonLayer(image, 85.0)])
    assert read_photon(data + bytes(10)).warnings == ["10 bytes after the last layer's data"]


def test_reader_still_refuses_runs_that_overrun_the_image() -> None:
    with pytest.raises(PrinterFileError) as info:
        read_photon(_job_with_layer_data(bytes([0x0A, 0x01])))  # 2561 px > 64 × 40
    assert info.value.code == "PW0"


# ------------------------------------------------------------------ .sl1 keys


def _ini(archive: zipfile.ZipFile, name: str) -> dict[str, str]:
    lines = archive.read(name).decode().splitlines()
    return {k.strip(): v.strip() for k, _, v in (line.partition("=") for line in lines)}


@pytest.mark.parametrize("key", sorted(PROFILES))
def test_sl1_keys_as_uvtools_and_prusaslicer_read_them(key: str) -> None:
    profile = PROFILES[key]
    data = write_sl1(profile, [np.zeros(profile.shape, np.uint8)], exposure_time=85.0)
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        config = _ini(archive, "config.ini")
        printer = _ini(archive, "prusaslicer.ini")
    assert config["numFade"] == "1"  # UVtools' BottomLayerCount
    # UVtools maps printer_model and printerModel onto one property: they must agree.
    assert config["printerModel"] == printer["printer_model"] == "SL1"
    assert printer["printer_settings_id"] == profile.machine_name  # UVtools' MachineName
    notes = printer["printer_notes"].split("\\n")
    assert "PRINTER_VENDOR_ANYCUBIC" in notes
    assert f"PRINTER_MODEL_{key.upper().replace('-', '_')}" in notes
    assert f"FILEFORMAT_{profile.file_format.upper()}" in notes
    assert f"FILEVERSION_{profile.file_version}" in notes
    assert notes[notes.index("START_CUSTOM_VALUES") + 1 :].count("END_CUSTOM_VALUES") == 1
    assert printer["max_exposure_time"] == "120" and printer["max_initial_exposure_time"] == "300"
    assert read_sl1(data).bottom_layers == 1


def test_profile_versions_match_uvtools_profiles() -> None:
    """UVtools' PrusaSlicer profiles: FILEVERSION_517 for the Mono 2, 516 for the others."""
    assert {k: p.file_version for k, p in PROFILES.items()} == {
        "photon-mono-2": 517,
        "photon-mono-x-6k": 516,
        "photon-mono": 516,
        "photon-mono-se": 516,
    }
    for profile in PROFILES.values():
        assert "UVtools PrusaSlicer/printer/Anycubic " in profile.exposure_limits.source
        assert profile.machine_name in profile.exposure_limits.source


def test_calibration_pattern_cli_refuses_an_exposure_above_the_limit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pmt_lab.cli import main

    out = tmp_path / "cal"
    args = ["printer", "calibration-pattern", "--exposure", "200", "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "outside 1–120 s" in err and "Traceback" not in err
    assert not out.exists()  # refused before anything was written


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200), st.integers(1, 64), st.integers(1, 64))
def test_fuzz_tolerant_decode_gives_the_image_or_a_typed_error(
    rle: bytes, width: int, height: int
) -> None:
    try:
        runs = pw0_runs(rle, width, height, tolerant=True)
    except PrinterFileError as exc:
        assert exc.code == "PW0"
        return
    assert int(runs.count.sum()) == width * height
    image = decode_pw0(rle, width, height, tolerant=True)
    assert image.shape == (height, width)
    assert runs.lit == int(np.count_nonzero(image))
    if not runs.problems():  # nothing overlooked: the strict reading agrees
        assert np.array_equal(decode_pw0(rle, width, height), image)


@pytest.mark.parametrize(
    ("design", "name", "message"),
    [
        (np.zeros((40, 64), np.float32), "ok", "dtype is float32"),
        (np.zeros((3, 3), bool), "ok", "bitmap is 3 × 3 px"),
        (np.zeros(5, bool), "ok", "bitmap is"),
        (np.zeros((40, 64), bool), "../x", "job name"),
        (np.zeros((40, 64), bool), "", "job name"),
    ],
)
def test_build_job_bad_arguments_are_typed_errors(
    design: np.ndarray, name: str, message: str
) -> None:
    with pytest.raises(BadInputError, match=message):
        build_job(SMALL, design, 85.0, name)
