"""Anycubic Photon Workshop container: fixed offsets, round trips, malformed files, fuzzing."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pmt_lab.drivers.errors import PrinterFileError
from pmt_lab.drivers.printer.anycubic import PhotonLayer, read_photon, write_photon
from pmt_lab.printers import PrinterProfile, get_profile
from tests.printer_profiles import TINY

MONO2 = get_profile("photon-mono-2")
SMALL = TINY


def one_layer(profile: PrinterProfile, exposure: float = 85.0) -> tuple[np.ndarray, bytes]:
    image = np.zeros(profile.shape, dtype=np.uint8)
    h, w = profile.shape
    image[h // 4 : h // 2, w // 8 : w // 3] = 255
    return image, write_photon(profile, [PhotonLayer(image, exposure)])


def test_one_layer_pm3n_matches_the_fixed_offsets_of_hardware_md() -> None:
    image, data = one_layer(MONO2)

    def u32(offset: int) -> int:
        value: int = struct.unpack_from("<I", data, offset)[0]
        return value

    assert data[:12] == b"ANYCUBIC\0\0\0\0"
    assert u32(12) == 517 and u32(16) == 9
    # FileMark pointers: header, software, preview, colour table, layerdef, extra, machine,
    # layer image, model.
    assert [u32(20 + 4 * i) for i in range(9)] == [
        0x38,
        0x127F4,
        0xA4,
        0x126C0,
        0x126DC,
        0x12710,
        0x12758,
        0x128C8,
        0x12898,
    ]
    assert data[0x38:0x44] == b"HEADER\0\0\0\0\0\0" and u32(0x44) == 92
    assert data[0xA4:0xAB] == b"PREVIEW" and u32(0xB0) == 75292
    assert u32(0xB4) == 224 and data[0xB8:0xBC] == b"x\0\0\0" and u32(0xBC) == 168
    assert data[0x126C0:0x126DC] == struct.pack("<II", 0, 16) + b"\xff" * 16 + bytes(4)
    assert data[0x126DC:0x126E4] == b"LAYERDEF" and u32(0x126E8) == 36 and u32(0x126EC) == 1
    assert u32(0x126F0) == 0x128C8  # layer 0 DataAddress
    assert data[0x12710:0x12715] == b"EXTRA" and u32(0x1271C) == 24
    assert data[0x12758:0x1275F] == b"MACHINE" and u32(0x12764) == 156
    assert data[0x12768 : 0x12768 + 13] == b"Photon Mono 2"
    assert data[0x127C8:0x127CE] == b"pw0Img"
    machine = struct.unpack_from("<II3fII", data, 0x127D8)
    assert machine[0] == 16 and machine[1] == 7 and machine[5] == 517 and machine[6] == 6506241
    assert machine[2:5] == pytest.approx((143.36, 89.6, 165.0))
    assert u32(0x127F4 + 32) == 164
    assert data[0x12898:0x1289D] == b"MODEL" and u32(0x128A4) == 48
    header = struct.unpack_from("<10f3I2f4s4I4sHHI", data, 0x48)
    assert header[0] == pytest.approx(35.0)  # PixelSizeUm
    assert header[2] == header[4] == 85.0  # exposure = bottom exposure
    assert header[5] == 1.0  # BottomLayersCount is a float
    assert header[11:13] == (4096, 2560)
    assert header[15] == b"$\0\0\0" and header[16] == 0  # per-layer settings off (one layer)
    lit = int(np.count_nonzero(image))
    record = struct.unpack_from("<II4fII", data, 0x126F0)
    assert record[4] == 85.0 and record[6] == lit
    assert len(data) == 0x128C8 + record[1]


def test_round_trip_multi_layer() -> None:
    rng = np.random.default_rng(2)
    images = [np.where(rng.random(SMALL.shape) < p, 255, 0).astype(np.uint8) for p in (0.1, 0.5)]
    layers = [PhotonLayer(images[0], 90.0, 0.1), PhotonLayer(images[1], 80.5, 0.05, 2.0, 3.0)]
    parsed = read_photon(write_photon(SMALL, layers))
    assert (parsed.resolution_x, parsed.resolution_y) == (64, 40)
    assert parsed.pixel_pitch_x == pytest.approx(0.035)
    assert parsed.pixel_pitch_y == pytest.approx(0.035)
    assert parsed.machine_name == "Tiny" and parsed.software == "pmt-lab"
    assert parsed.bottom_exposure_time == 90.0 and parsed.exposure_time == 80.5
    assert [layer.exposure_time for layer in parsed.layers] == [90.0, 80.5]
    assert [layer.layer_height for layer in parsed.layers] == pytest.approx([0.1, 0.05])
    for i, image in enumerate(images):
        assert np.array_equal(parsed.layer_image(i), image)


@pytest.mark.parametrize("version", [515, 516, 517])
def test_every_version_round_trips(version: int) -> None:
    image, _ = one_layer(SMALL)
    data = write_photon(SMALL, [PhotonLayer(image, 85.0)], version=version)
    parsed = read_photon(data)
    assert parsed.version == version
    assert np.array_equal(parsed.layer_image(0), image)
    assert struct.unpack_from("<I", data, 20)[0] == {515: 48, 516: 52, 517: 56}[version]


def corrupt(data: bytes, offset: int, value: bytes) -> bytes:
    return data[:offset] + value + data[offset + len(value) :]


@pytest.mark.parametrize(
    ("offset", "value", "code"),
    [
        (0, b"ANYCUBIX", "FILEMARK"),
        (12, struct.pack("<I", 600), "FILEMARK"),
        (16, struct.pack("<I", 8), "FILEMARK"),
        (20, struct.pack("<I", 10**9), "FILEMARK"),
        (0x38, b"HEADEX", "HEADER"),
        (0x44, struct.pack("<I", 84), "HEADER"),
        (0x48 + 44, struct.pack("<I", 0), "HEADER"),  # ResolutionX = 0
        (0x48, struct.pack("<f", float("nan")), "HEADER"),
        (0xB0, struct.pack("<I", 1000), "PREVIEW"),
    ],
)
def test_malformed_tables_raise_typed_errors(offset: int, value: bytes, code: str) -> None:
    _, data = one_layer(SMALL)
    with pytest.raises(PrinterFileError) as info:
        read_photon(corrupt(data, offset, value))
    assert info.value.code == code


def test_layer_data_problems() -> None:
    _, data = one_layer(SMALL)
    layerdef = struct.unpack_from("<I", data, 36)[0]
    with pytest.raises(PrinterFileError) as info:
        read_photon(corrupt(data, layerdef + 16, struct.pack("<I", 2)))
    assert info.value.code == "LAYERDEF"
    with pytest.raises(PrinterFileError) as info:
        read_photon(corrupt(data, layerdef + 24, struct.pack("<I", 10**8)))
    assert info.value.code == "LAYERDEF"
    with pytest.raises(PrinterFileError) as info:
        read_photon(corrupt(data, layerdef + 44, struct.pack("<I", 1)))  # NonZeroPixelCount
    assert info.value.code == "PW0"
    with pytest.raises(PrinterFileError) as info:
        read_photon(data[:-2])
    assert info.value.code == "LAYERDEF"


def test_truncated_files_raise_typed_errors() -> None:
    _, data = one_layer(SMALL)
    for cut in (0, 10, 47, 56, 100, 0xA4 + 20, 0x126C0, 0x12800):
        with pytest.raises(PrinterFileError):
            read_photon(data[:cut])


_, VALID = one_layer(SMALL)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.tuples(st.integers(0, len(VALID) - 1), st.integers(0, 255)), min_size=1, max_size=8)
)
def test_fuzz_mutated_files_parse_or_raise_typed(mutations: list[tuple[int, int]]) -> None:
    data = bytearray(VALID)
    for offset, value in mutations:
        data[offset] = value
    try:
        parsed = read_photon(bytes(data))
    except PrinterFileError:
        return
    for i in range(len(parsed.layers)):
        try:
            parsed.layer_image(i)
        except PrinterFileError:
            pass


HEAD_OFFSETS = st.integers(0, 0xC0) | st.integers(0x126C0, len(VALID) - 1)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(HEAD_OFFSETS, st.integers(0, 255)), min_size=1, max_size=4))
def test_fuzz_mutations_in_tables(mutations: list[tuple[int, int]]) -> None:
    """Mutations aimed at the tables rather than the preview pixels."""
    data = bytearray(VALID)
    for offset, value in mutations:
        data[offset] = value
    try:
        read_photon(bytes(data))
    except PrinterFileError:
        pass


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_random_bytes(data: bytes) -> None:
    try:
        read_photon(b"ANYCUBIC\0\0\0\0" + data)
    except PrinterFileError:
        pass


def test_layers_sharing_data_thousands_of_times_are_refused() -> None:
    """A file crafted to keep the reader busy (every layer pointing at the same data)."""
    rng = np.random.default_rng(0)
    image = np.where(rng.random(SMALL.shape) < 0.5, 255, 0).astype(np.uint8)
    data = bytearray(write_photon(SMALL, [PhotonLayer(image, 1.0)]))
    layerdef = struct.unpack_from("<I", data, 36)[0]
    record = bytes(data[layerdef + 20 : layerdef + 52])
    many = 50_000
    table = b"LAYERDEF\0\0\0\0" + struct.pack("<II", 4 + 32 * many, many) + record * many
    data[36:40] = struct.pack("<I", len(data))  # FileMark: LAYERDEF moved to the end
    with pytest.raises(PrinterFileError) as info:
        read_photon(bytes(data) + table)
    assert info.value.code == "LAYERDEF"
    assert "referenced" in info.value.detail
