"""PW0 run-length coding: byte layout, round trips, malformed data, fuzzing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pmt_lab.drivers.errors import PrinterFileError
from pmt_lab.drivers.printer.pw0 import count_pw0, decode_pw0, encode_pw0


def test_binary_runs_are_two_bytes_with_12_bit_counts() -> None:
    image = np.array([[0, 0, 0, 255, 255]], dtype=np.uint8)
    assert encode_pw0(image) == bytes([0x00, 0x03, 0xF0, 0x02])


def test_long_runs_split_at_4095_full_chunks_first() -> None:
    image = np.full((1, 5000), 255, dtype=np.uint8)
    assert encode_pw0(image) == bytes([0xFF, 0xFF, 0xF3, 0x89])  # 4095 + 905


def test_grey_runs_are_one_byte_with_4_bit_counts() -> None:
    image = np.full((1, 20), 0x77, dtype=np.uint8)
    assert encode_pw0(image) == bytes([0x7F, 0x75])
    assert decode_pw0(encode_pw0(image), 20, 1).tolist() == [[0x77] * 20]


def test_low_nibble_is_dropped_like_the_printer() -> None:
    image = np.array([[0x0F, 0xF0, 0x3C]], dtype=np.uint8)
    assert decode_pw0(encode_pw0(image), 3, 1).tolist() == [[0x00, 0xFF, 0x33]]


def test_round_trip_large_binary_layer() -> None:
    rng = np.random.default_rng(0)
    image = np.where(rng.random((256, 400)) < 0.3, 255, 0).astype(np.uint8)
    rle = encode_pw0(image)
    assert np.array_equal(decode_pw0(rle, 400, 256), image)
    assert count_pw0(rle, 400, 256) == int(np.count_nonzero(image))


@pytest.mark.parametrize(
    ("rle", "width", "height"),
    [
        (bytes([0x00, 0x03]), 4, 1),  # ends short
        (bytes([0x00, 0x05]), 4, 1),  # runs off the end
        (bytes([0x00]), 1, 1),  # ends inside a 2-byte run
        (bytes([0x71, 0xF0]), 2, 1),  # grey then truncated white
        (b"", 1, 1),
    ],
)
def test_malformed_runs_raise_typed_errors(rle: bytes, width: int, height: int) -> None:
    with pytest.raises(PrinterFileError) as info:
        decode_pw0(rle, width, height)
    assert info.value.code == "PW0"


@settings(max_examples=200, deadline=None)
@given(arrays(np.uint8, st.tuples(st.integers(1, 12), st.integers(1, 40))))
def test_fuzz_round_trip_any_image(image: np.ndarray) -> None:
    height, width = image.shape
    decoded = decode_pw0(encode_pw0(image), width, height)
    assert np.array_equal(decoded >> 4, image >> 4)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200), st.integers(1, 64), st.integers(1, 64))
def test_fuzz_random_bytes_decode_or_raise_typed(rle: bytes, width: int, height: int) -> None:
    try:
        image = decode_pw0(rle, width, height)
    except PrinterFileError:
        return
    assert image.shape == (height, width)


def reference_encode(image: np.ndarray) -> bytes:
    """A plain per-pixel PW0 encoder, written from the format description (slow; tests only)."""
    out = bytearray()
    codes = [int(v) >> 4 for v in image.reshape(-1)]

    def put(code: int, count: int) -> None:
        while count > 0:
            limit = 4095 if code in (0, 15) else 15
            done = min(count, limit)
            if code in (0, 15):
                out.extend(((code << 4) | (done >> 8), done & 0xFF))
            else:
                out.append((code << 4) | done)
            count -= done

    current, count = codes[0], 0
    for code in codes:
        if code == current:
            count += 1
        else:
            put(current, count)
            current, count = code, 1
    put(current, count)
    return bytes(out)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from([0, 255, 0x47, 0x90]), st.integers(1, 9000)),
        min_size=1,
        max_size=12,
    )
)
def test_vectorised_encoder_matches_the_reference(runs: list[tuple[int, int]]) -> None:
    """Long runs (> 4095 px) in any position, mixed with greys, encode byte for byte alike."""
    flat = np.concatenate([np.full(count, value, dtype=np.uint8) for value, count in runs])
    image = flat.reshape(1, -1)
    assert encode_pw0(image) == reference_encode(image)
    assert np.array_equal(decode_pw0(encode_pw0(image), flat.size, 1) >> 4, image >> 4)
